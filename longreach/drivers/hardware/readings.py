"""What ``HardwareRobot`` reads from its devices each tick: the motors' replies (unwrapped,
in joint units), one sync read of the servos and the wheel, the camera's tags and pose, the
mocap samples since the last read, each stamped with the instant it was taken."""

from __future__ import annotations

import time

import numpy as np

from ...errors import HardwareError
from ..base import JointState, Sensors
from .dynamixel import TICKS_PER_REV


class DeviceReadings:
    """The reading half of ``HardwareRobot`` (a mixin: the devices and state are the driver's)."""

    def _read_dxl(self, force: bool = False) -> None:
        if self._group is None:
            return
        if force or time.monotonic() - self._dxl_t > self.period_s * 0.5:
            self._dxl_read = self._group.read()
            # the readings' instant is the request's, not the replies' arrival: behind a busy CPU
            # the host reads them tens of ms after the servos sampled (as the motors' last_t)
            self._dxl_t = self._group.sent_t

    def _motor_joint(self, idx: int, p_raw: float, v: float) -> tuple[float, float]:
        j = self.cfg.joints[idx]
        P = self._motors[idx].model.p_max
        dp = p_raw - self._raw[idx]
        if dp > P:  # the reported angle wrapped at ±p_max
            dp -= 2 * P
        elif dp < -P:
            dp += 2 * P
        self._raw[idx] = p_raw
        self._unwrapped[idx] += dp
        p = self._unwrapped[idx]
        if j.mode == "position":
            return j.offset + j.sign * p / j.ratio, j.sign * v / j.ratio
        scale = j.m_per_rad if j.prismatic else 1.0 / j.ratio
        base = self.cfg.start_d3_m if j.prismatic else j.offset
        return base + j.sign * scale * (p - self._p0[idx]), j.sign * scale * v

    def _read_state_now(self) -> None:
        now = time.monotonic()
        stamps = []
        for idx, m in self._motors.items():
            if now - m.last_t > self.period_s * 0.5:
                m.command(*self._last_cmd[idx])  # MIT mode answers every command: re-send to refresh
            self._q[idx], self._qd[idx] = self._motor_joint(idx, m.last.p, m.last.v)
            stamps.append(m.last_t)
        if self._group is not None:
            self._read_dxl()
            for j in self.cfg.dxl_joints:
                r = self._dxl_read[j.id]
                self._q[j.index] = j.offset + j.sign * (r.ticks - j.zero_ticks) * 2 * np.pi / TICKS_PER_REV
                self._qd[j.index] = j.sign * r.rad_s
            stamps.append(self._dxl_t)
        # the instant the readings were taken (their replies' arrival), not the end of reading
        # them all: behind a busy CPU these differ by tens of ms, millimetres of tip motion
        self._state_t = float(np.mean(stamps)) if stamps else time.monotonic()

    def _read_state(self) -> JointState:
        if not self._enabled and not self._motors and self._group is None:
            raise HardwareError("hardware: read_state before enable()")
        self._guard_tripped()
        try:
            with self._io:
                self._read_state_now()
        except HardwareError as exc:
            self._trip(str(exc), raise_=False, reported=True)
            raise
        return JointState(self._state_t - self._t0, self._q.copy(), self._qd.copy())

    def _read_sensors(self) -> Sensors:
        self._guard_tripped()
        t = self.clock()
        s = Sensors(t_s=t)
        try:
            with self._io:
                if self._wheel is not None:
                    self._read_dxl()
                    r = self._dxl_read[self._wheel.id]
                    s.boom_wheel_m = self._wheel.length_m(r.ticks)
                    s.boom_wheel_m_s = self._wheel.velocity_m_s(r.velocity_raw)
            if self._camera is not None:
                if self._camera.error:
                    raise HardwareError(self._camera.error)
                obs, seen = self._camera.snapshot()
                if obs is not None and obs.ids:
                    s.tag_poses = obs.tag_poses
                    s.tag_t_s = obs.t_s
                cam = self.cfg.camera
                if cam.required and self._camera_needed is not None:
                    # only while the trial servoes on the camera, counted from when it began to
                    last = max(self._camera_needed, -np.inf if seen is None else seen)
                    if t - last > cam.lost_timeout_s:
                        since = ("since the hold began" if seen is None or seen < self._camera_needed
                                 else f"for {(t - seen) * 1e3:.0f} ms")
                        raise HardwareError(f"lost tags: no AprilTag of the board seen {since} "
                                            f"(limit {cam.lost_timeout_s * 1e3:.0f} ms)")
            if self._mocap is not None:
                s.mocap_m, s.mocap_t_s = self._mocap.read(t)
        except HardwareError as exc:
            self._trip(str(exc), raise_=False, reported=True)
            raise
        return s
