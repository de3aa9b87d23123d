"""``HardwareRobot``: the paper's robot behind ``RobotDriver``, composed of its devices.

* base joints (θ1, θ2): AK motors in MIT mode, **position-based velocity control**
  (paper eq. 2): the commanded joint velocity is integrated into a position target,
  θ_{t+1} = θ_t + Δt·θ̇_ref, sent every tick with the joint's kp/kd and θ̇_ref as
  feed-forward velocity; the target may lead the measured joint by at most
  ``max_lead_rad`` so a blocked joint cannot wind up a jump;
* boom (d3): the spool's AK motor in velocity mode (kp = 0, kd > 0) — its travel
  exceeds the MIT position range — and the encoder wheel (a torque-off XL430 in
  extended-position mode) measuring the boom itself for the PI loop;
* wrist (θ4–θ6): XL430 servos in position mode, the same eq. 2 integration, one
  ``GroupSyncWrite`` of goal positions and one ``GroupSyncRead`` of present
  velocity + position (wheel included) per tick;
* camera: AprilTag board → end-effector pose in the task frame, on its own thread;
* mocap (optional): OptiTrack NatNet, the gripper in the task frame.

Faults — a CAN timeout, a motor error code, a Dynamixel that stops answering, lost
tags, a mocap dropout, a watchdog trip (the loop missed ``watchdog_periods``), a
safety limit — all go one way: zero velocity on every joint, held ``stop_hold_s``,
motor mode exited, the wrist's torque policy applied, ``fault`` set to the reason,
and the ``HardwareError`` raised to the trial loop, which marks the trial failed.

The ``emulated`` backend (``longreach.drivers.emulated``; ``open_robot("hardware", robot,
emulate=True)`` too) runs the very same code against the emulators of
``longreach.drivers.hardware.emulators`` (virtual CAN bus, pty Dynamixels, a camera and a
NatNet stream that see the emulated robot through its kinematics), handed in as
``devices=`` — this module never imports them: ``driver.emulators`` holds them for fault
injection. ``prepare_trial(task_frame=…)`` places the emulated tag board where the
trial expects it (a real robot's board is where the operator put it).
``emulate_camera = "project"`` (default) hands the detector the projected tag corners (the
same pose chain at a fraction of the CPU); ``"render"`` draws the tags and runs the real
detector (~70 ms a frame: on a loaded 2-core machine it starves the 100 Hz loop).

Options (``open_robot("hardware", robot, **options)``, ``run-grid --option``): ``HardwareRobot.option_names()``,
any other a ``ConfigError``. ``mocap_frame = "base"``: the gripper in the robot base frame (``measure-poses``).
``priority = "rr"`` (default; ``"nice"``, ``"normal"``): while enabled, every Python thread of the process
runs in ``SCHED_RR`` (``priority.py``: a real robot's loop runs above its neighbours, the
emulators stand in for devices with CPUs of their own, and the threads share the GIL).

By job: this module enables, commands and stops the devices; ``readings.py`` reads them
(``DeviceReadings``, the reading half of the driver); ``drivers/emulated.py`` starts and
stops the emulators and the emulated world.
"""

from __future__ import annotations

import gc
import logging
import threading
import time

import numpy as np

from ...errors import ConfigError, HardwareError
from ..base import RobotDriver
from .config import HardwareConfig, parse_hardware
from .cubemars import AKBus, AKMotor
from .dynamixel import (MODE_POSITION, DynamixelBus, EncoderWheel, ServoGroup, TICKS_PER_REV)
from . import priority as _priority
from .priority import check_policy
from .readings import DeviceReadings
from .safety import SafetyLimits, Watchdog

log = logging.getLogger(__name__)

OVERRIDES = {"can_interface", "can_channel", "can_protocol", "serial_port", "baudrate", "start_d3_m",
             "mocap_server", "watchdog_periods"}
OPTIONS = {"period_s", "emulate", "emulate_camera", "camera", "mocap", "mocap_frame", "mocap_client_factory",
           "config", "priority"}


def _flag(value, name: str):
    """A yes/no option given as a bool or as text from the command line."""
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, (int, float)) and value in (0, 1):
        return bool(value)
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    if name == "mocap" and text == "auto":
        return "auto"
    raise ConfigError(f"hardware backend: option {name} must be true or false, not {value!r}")


class HardwareRobot(DeviceReadings, RobotDriver):
    backend = "hardware"

    @classmethod
    def backend_for(cls, options: dict) -> str | None:
        """``emulate=true``: the ``emulated`` backend runs (this driver on emulated devices)."""
        return "emulated" if _flag(options.get("emulate", False), "emulate") else None

    def __init__(self, robot, period_s: float | None = None, *, emulate: bool = False, camera="config",
                 mocap="auto", mocap_frame: str = "task", mocap_client_factory=None, config: dict | None = None,
                 emulate_camera: str = "project", priority: str = "rr", devices=None, **options):
        if _flag(emulate, "emulate") and devices is None:
            raise ConfigError("hardware backend: emulate=true is the 'emulated' backend "
                              "(open_robot('hardware', …) or --backend emulated starts it)")
        unknown = set(options) - OVERRIDES
        if unknown:
            raise ConfigError(f"hardware backend: unknown option(s) {', '.join(sorted(unknown))} "
                              f"(known: {', '.join(sorted(self.option_names() - {'mocap_client_factory', 'config'}))})")
        if period_s is not None:
            period_s = float(period_s)
        self.cfg: HardwareConfig = parse_hardware(robot, table=config, period_s=period_s, camera=camera,
                                                  **{k: v for k, v in options.items() if v is not None})
        super().__init__(robot, self.cfg.period_s)
        self.safety = SafetyLimits.from_robot(robot, self.cfg.safety)
        self._devices = devices  # devices handed in (the emulated backend's), started at the first enable
        self.emulate = devices is not None
        if emulate_camera not in ("render", "project"):
            raise ConfigError(f"hardware backend: emulate_camera must be 'render' or 'project', not {emulate_camera!r}")
        self.emulate_camera = emulate_camera
        self.priority = check_policy(priority)  # of the loop and the device threads: priority.py
        self._priority_token = None  # the enabling thread's policy before enable (priority.release)
        if mocap_frame not in ("task", "base"):
            raise ConfigError(f"hardware backend: mocap_frame must be 'task' or 'base', not {mocap_frame!r}")
        self.mocap_frame = mocap_frame
        mocap = _flag(mocap, "mocap")
        # "auto": live mocap when Motive is configured, or the emulated stream when emulating
        want = bool(self.cfg.mocap.get("server")) or self.emulate if mocap == "auto" else bool(mocap)
        self.use_mocap = want or mocap_client_factory is not None
        if self.use_mocap and mocap_frame == "base" and not self.emulate:
            from .mocap import MocapConfig

            if not MocapConfig.from_table(self.cfg.mocap, self.cfg.where).base_given:
                raise ConfigError(f"{self.cfg.where}.mocap: the robot base frame needs base_from_body_rows and "
                                  f"base_from_body_m (the pose of the robot base in the base body's frame; "
                                  f"base_body = the rigid body fixed to the base, default the table body)")
        self.mocap_client_factory = mocap_client_factory
        self.world = None
        self._referenced = False  # spool and wheel counts tied to the boom coordinate (first enable)
        self._rebase = True  # restart the tick schedule at the next tick (after a stop)
        self._sched0 = time.monotonic()
        self.emulators: dict = {}
        self._io = threading.RLock()
        self._trip_lock = threading.Lock()
        self._tripped = False
        self._t0 = time.monotonic()
        self._tick = 0
        self._can: AKBus | None = None
        self._motors: dict[int, AKMotor] = {}  # joint index → motor
        self._dxl: DynamixelBus | None = None
        self._group: ServoGroup | None = None
        self._wheel: EncoderWheel | None = None
        self._camera = None
        self._mocap = None
        self.watchdog: Watchdog | None = None
        n = robot.n_joints
        self._target = np.zeros(n)
        self._q = np.full(n, np.nan)
        self._qd = np.zeros(n)
        self._state_t = -np.inf
        self._raw: dict[int, float] = {}  # last raw motor position (for unwrapping)
        self._unwrapped: dict[int, float] = {}
        self._p0: dict[int, float] = {}  # velocity-mode joints: motor angle at start-up
        self._last_cmd: dict[int, tuple] = {}
        self._v_carry: dict[int, float] = {}  # velocity-mode motors: rounding carried to the next frame
        self._dxl_read: dict = {}
        self._camera_needed: float | None = None  # controller time since the trial servoes on the camera
        self._dxl_t = -np.inf
        self.fault_log: list[tuple[float, str]] = []

    @property
    def ground_truth(self) -> str:
        """The trials' ground truth: the mocap stream when there is one, else the camera's pose
        (the controller's own feedback: evaluation reports such a trial as camera-scored)."""
        return "mocap" if self.use_mocap else "camera"

    @classmethod
    def option_names(cls) -> frozenset:
        """Every option the constructor takes (``run-grid --option`` routes only these here)."""
        return frozenset(OVERRIDES | OPTIONS)

    # ---- clock ----------------------------------------------------------------------------
    def clock(self) -> float:
        """Controller time (s) since enable()."""
        return time.monotonic() - self._t0

    # ---- emulation (emulated.py) ---------------------------------------------------------
    def _start_emulators(self) -> None:
        """Start the devices handed in (``devices=``: the ``emulated`` backend's emulators)."""
        if self._devices is not None:
            self._devices.start(self)

    def _stop_emulators(self) -> None:
        if self._devices is not None:
            self._devices.stop(self)
        self.emulators.clear()
        self.world = None

    # ---- enable -------------------------------------------------------------------------
    def _open_devices(self) -> None:
        cfg = self.cfg
        if self.emulate and not self.emulators:
            self._start_emulators()
        if cfg.ak_joints and self._can is None:
            self._can = AKBus.open(cfg.can.interface, cfg.can.channel, cfg.can.bitrate, cfg.can.timeout_s)
            for j in cfg.ak_joints:
                self._motors[j.index] = AKMotor(self._can, j.id, cfg.can.models[j.model], cfg.can.protocol, j.name)
        if cfg.dxl_ids and self._dxl is None:
            self._dxl = DynamixelBus(cfg.dynamixel.port, cfg.dynamixel.baudrate, cfg.dynamixel.retries,
                                     timeout_ms=cfg.dynamixel.timeout_ms).open()
            for i in cfg.dxl_ids:
                self._dxl.ping(i)
            self._group = ServoGroup(self._dxl, cfg.dxl_ids)
            if cfg.wheel.id is not None:
                self._wheel = EncoderWheel(self._dxl, cfg.wheel.id, cfg.wheel.m_per_rev, cfg.wheel.sign)
                self._wheel.setup()
        if cfg.camera.source is not None and self._camera is None:
            self._open_camera()
        if self.use_mocap and self._mocap is None:
            from .mocap import MocapConfig, MocapStream

            mc = MocapConfig.from_table(cfg.mocap, cfg.where, frame=self.mocap_frame)
            if not mc.server and self.emulate:
                mc.server = "emulated"
            self._mocap = MocapStream(mc, self.clock, self.mocap_client_factory).start()

    def _open_camera(self) -> None:
        from .apriltag import TagBoard, TagDetector, TagTracker
        from .camera import CameraWorker, open_source

        cam = self.cfg.camera
        if cam.K is None:
            raise ConfigError(f"{self.cfg.where}.camera: no intrinsics K (run `longreach calibrate-camera` "
                              f"and copy K/dist into [hardware.camera])")
        if not cam.tags:
            raise ConfigError(f"{self.cfg.where}.camera: no tags (the board's IDs and offsets)")
        source = self.emulators.get("camera", cam.source)
        tracker = TagTracker(cam.K, cam.dist, TagBoard.from_config(cam.tags), cam.T_ee_cam, cam.T_task_board,
                             TagDetector(cam.dictionary, **cam.detector))
        self._camera = CameraWorker(open_source(source, cam.width, cam.height), tracker, self.clock).start()

    def _enable(self) -> None:
        self.fault = None
        self._tripped = False
        # a full collection of the cyclic GC walks every object of the process (~0.1 s in a big
        # one) and stops every thread meanwhile: the 100 Hz loop, the device threads. What is
        # alive now is moved out of its reach until shutdown, so the collections stay short.
        gc.freeze()
        self._frozen = True
        if self._priority_token is None:
            # before any device thread starts (each joins it): priority.py says why and how
            self._priority_token = _priority.request(self.priority)
        try:
            with self._io:
                self._open_devices()
                if not self._referenced:
                    self._t0 = time.monotonic()  # the controller's clock runs from the first enable
                self._tick = 0
                self._rebase = True
                for idx, m in self._motors.items():
                    j = self.cfg.joints[idx]
                    r = m.enter_motor_mode()
                    if self._referenced:
                        # enabled again after a fault: the joint keeps its coordinate (the spool's
                        # count is relative: re-referencing it would put the boom back at start_d3_m)
                        self._motor_joint(idx, r.p, r.v)
                    else:
                        self._raw[idx] = r.p
                        self._unwrapped[idx] = r.p
                        self._p0[idx] = r.p
                    if j.mode == "position":
                        self._last_cmd[idx] = (r.p, 0.0, j.kp, j.kd, 0.0)
                    else:  # 0 rad/s has no code: the dithered nearest step, not a steady creep
                        self._last_cmd[idx] = (r.p, self._dithered(idx, 0.0), 0.0, j.kd, 0.0)
                    m.command(*self._last_cmd[idx])
                if self._group is not None:
                    ids = [j.id for j in self.cfg.dxl_joints]
                    if self.cfg.dynamixel.gripper_id is not None:
                        ids.append(self.cfg.dynamixel.gripper_id)
                    self._group.setup(MODE_POSITION, self.cfg.dynamixel.profile_velocity, ids=ids)
                    self._read_dxl(force=True)
                    if self._wheel is not None and not self._referenced:
                        self._wheel.reference(self.cfg.start_d3_m, self._dxl_read[self._wheel.id].ticks)
                self._read_state_now()
                self._referenced = True
                self._target = self._q.copy()
        except HardwareError as exc:
            self._trip(f"enable: {exc}", raise_=False, reported=True)
            raise
        if self.watchdog is not None:
            self.watchdog.stop()
        self.watchdog = Watchdog(self.period_s, self.safety.watchdog_periods, lambda why: self._trip(why, False))
        if self._mocap is not None:
            # a fresh sample, not the last one before a dropout (enabled again after it, the stale
            # one would trip the dropout check at the first read)
            since = self.clock()
            deadline = time.monotonic() + self._mocap.cfg.connect_timeout_s
            while (self._mocap.latest_t_s is None or self._mocap.latest_t_s < since) and time.monotonic() < deadline:
                time.sleep(0.005)

    # ---- commands -------------------------------------------------------------------------
    def _guard_tripped(self) -> None:
        if self._tripped:
            raise HardwareError(f"hardware: stopped after a fault ({self.fault}); enable() again to go on")

    def _send_velocity(self, qd: np.ndarray) -> None:
        self._guard_tripped()
        dt = self.period_s
        try:
            self.safety.check(self._q, qd, dt)
            with self._io:
                for idx, m in self._motors.items():
                    j = self.cfg.joints[idx]
                    if j.mode == "position":
                        lead = self.cfg.max_lead_rad
                        self._target[idx] = np.clip(self._target[idx] + qd[idx] * dt,
                                                    self._q[idx] - lead, self._q[idx] + lead)
                        p = (self._target[idx] - j.offset) * j.ratio * j.sign
                        cmd = (p, qd[idx] * j.ratio * j.sign, j.kp, j.kd, 0.0)
                    else:
                        scale = j.m_per_rad if j.prismatic else 1.0 / j.ratio
                        cmd = (m.last.p, self._dithered(idx, qd[idx] * j.sign / scale), 0.0, j.kd, 0.0)
                    self._last_cmd[idx] = cmd
                    r = m.command(*cmd)
                    self._q[idx], self._qd[idx] = self._motor_joint(idx, r.p, r.v)
                if self._group is not None and self.cfg.dxl_joints:
                    goals = {}
                    for j in self.cfg.dxl_joints:
                        lead = self.cfg.max_lead_rad
                        self._target[j.index] = np.clip(self._target[j.index] + qd[j.index] * dt,
                                                        self._q[j.index] - lead, self._q[j.index] + lead)
                        goals[j.id] = j.zero_ticks + int(round(j.sign * (self._target[j.index] - j.offset)
                                                               * TICKS_PER_REV / (2 * np.pi)))
                    self._group.write_goal_ticks(goals)
        except HardwareError as exc:
            self._trip(str(exc), raise_=False, reported=True)
            raise
        if self.watchdog is not None:
            if np.any(qd):
                self.watchdog.kick()
            else:  # holding still (between trials, after a trial): a pause cannot run a joint away
                self.watchdog.disarm()

    def _prepare_trial(self, q_start=None, task_frame=None, seed=None, **_ignored) -> None:
        """A real robot drives to ``q_start`` in the trial loop; the emulated world puts the
        tag board where the trial expects it."""
        self._rebase = True
        if self.world is not None:
            if task_frame is not None:
                self.world.set_board(task_frame)
            self.world.reseed(seed)

    def _need_camera(self, needed: bool) -> None:
        if not needed:
            self._camera_needed = None
        elif self._camera_needed is None:
            self._camera_needed = self.clock()

    def set_payload(self, load_n: float) -> None:
        """Hang ``load_n`` (N) at the tip: only the emulated world can (on the robot a person does)."""
        if self.world is None:
            raise ConfigError("hardware: a payload is hung on the real robot by hand, not by the driver")
        self.world.load_n = float(load_n)

    def _dithered(self, idx: int, v: float) -> float:
        """A velocity-mode motor's speed as the MIT frame can carry it, the rounding carried over.

        The 12-bit velocity field has no zero (4095 steps over ±v_max: 0 rad/s arrives as
        −v_max/4095, 0.011 rad/s for an AK60-6, a boom creeping 0.3 mm/s); sending the
        nearest step and carrying the error into the next command averages it out."""
        from .cubemars import uint_to_float

        vm = self._motors[idx].model.v_max
        step = 2 * vm / 4095
        want = v + self._v_carry.get(idx, 0.0)
        code = int(np.clip(round((want + vm) / step), 0, 4095))
        sent = uint_to_float(code, -vm, vm, 12)
        self._v_carry[idx] = float(np.clip(want - sent, -step, step))
        return sent + 0.25 * step  # float_to_uint truncates: a quarter step up lands on `code`

    def _wait_tick(self) -> float:
        self._guard_tripped()
        _priority.adopt()  # a Python thread started by anyone meanwhile: the loop's priority (priority.py)
        if self._rebase:  # after a deliberate stop (between trials) the schedule starts afresh
            self._rebase = False
            self._sched0 = time.monotonic()
            self._tick = 0
        self._tick += 1
        deadline = self._sched0 + self._tick * self.period_s
        now = time.monotonic()
        if now < deadline:
            time.sleep(deadline - now)
            return self.clock()
        late = now - deadline
        skipped = int(late // self.period_s)
        if skipped:
            # behind the schedule: go on from now, never a burst of catch-up ticks; and a loop
            # that is merely slow does not pile its delays up into one that looks like a stall
            self._tick += skipped
        if late > self.safety.watchdog_periods * self.period_s:
            reason = (f"watchdog: the control loop missed {skipped} periods "
                      f"({late * 1e3:.0f} ms late at tick {self._tick - skipped})")
            self._trip(reason, raise_=False, reported=True)
            raise HardwareError(reason)
        return self.clock()

    # ---- stopping ------------------------------------------------------------------------
    def _hold_all(self) -> list[str]:
        """Zero velocity on every joint now; returns the errors met on the way (not raised)."""
        errors = []
        for idx, m in self._motors.items():
            j = self.cfg.joints[idx]
            hold_p = m.last.p if m.last is not None else 0.0
            cmd = (hold_p, 0.0, j.kp, j.kd, 0.0) if j.mode == "position" else (hold_p, 0.0, 0.0, j.kd, 0.0)
            self._last_cmd[idx] = cmd
            try:
                m.command(*cmd)
            except HardwareError as exc:
                errors.append(str(exc))
        self._target = self._q.copy()
        if self._group is not None and self.cfg.dxl_joints:
            try:
                goals = {j.id: int(self._dxl_read[j.id].ticks) for j in self.cfg.dxl_joints if j.id in self._dxl_read}
                if goals:
                    self._group.write_goal_ticks(goals)
            except HardwareError as exc:
                errors.append(str(exc))
        return errors

    def _leave_motor_mode(self) -> None:
        for m in self._motors.values():
            m.exit_motor_mode()
        if self._group is not None and self.cfg.torque_policy == "off":
            ids = [j.id for j in self.cfg.dxl_joints]
            if self.cfg.dynamixel.gripper_id is not None:
                ids.append(self.cfg.dynamixel.gripper_id)
            self._group.torque(False, best_effort=True, ids=ids)

    def _trip(self, reason: str, raise_: bool = True, reported: bool = False) -> None:
        """The one way out of a fault (any thread): stop, hold, leave motor mode, policy."""
        with self._trip_lock:
            if self._tripped:
                return
            self._tripped = True
        self.fault = self.fault or reason
        self.fault_log.append((self.clock(), reason))
        # a fault raised to the caller reaches the user as the exception itself; log loudly
        # only those nobody raises (the watchdog's thread, a stop requested by the loop)
        (log.info if raise_ or reported else log.error)("hardware fault: %s", reason)
        if self.watchdog is not None:
            self.watchdog.disarm()
        with self._io:
            for e in self._hold_all():
                log.error("while stopping: %s", e)
            if self.cfg.stop_hold_s > 0:
                time.sleep(self.cfg.stop_hold_s)
            self._leave_motor_mode()
        if raise_:
            raise HardwareError(reason)

    def _stop(self) -> None:
        self._rebase = True
        if self.watchdog is not None:
            self.watchdog.disarm()
        if self._tripped:
            return
        if self.fault:  # safe_stop(reason) from the trial loop: a fault like any other
            self._trip(self.fault, raise_=False)
            return
        with self._io:
            for e in self._hold_all():
                log.error("while stopping: %s", e)

    def _disable(self) -> None:
        if not self._tripped:
            with self._io:
                self._leave_motor_mode()

    def _shutdown(self) -> None:
        if getattr(self, "_frozen", False):
            gc.unfreeze()
            self._frozen = False
        if self.watchdog is not None:
            self.watchdog.stop()
        if self._camera is not None:
            self._camera.stop()
            self._camera = None
        if self._mocap is not None:
            self._mocap.stop()
        with self._io:
            if self._can is not None:
                self._can.shutdown()
                self._can = None
            if self._dxl is not None:
                self._dxl.close()
                self._dxl = None
        self._stop_emulators()
        _priority.release(self._priority_token)
        self._priority_token = None

    # ---- extras ---------------------------------------------------------------------------
    def mocap_recording(self):
        """Raw NatNet rows recorded since enable (for the trials dataset), or None."""
        return None if self._mocap is None else self._mocap.recording()
