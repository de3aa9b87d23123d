"""An AK-series motor on python-can's ``virtual`` bus that answers like the real driver.

It decodes the same MIT frames (``cubemars.unpack_command``), follows first-order
dynamics and replies with position, velocity, torque, temperature and error code.
The dynamics: the motor's velocity relaxes with time constant ``tau_s`` towards
``v_des + kp/kp_ref·(p_des − p)/tau_pos_s`` (position + feed-forward velocity, MIT
impedance law with kp > 0), ``v_des`` (kp = 0, kd > 0: velocity mode) or 0 (limp).
Time is the wall clock between frames, so it runs at whatever rate it is driven; a
frame acts at the instant it was put on the bus (its python-can timestamp), not when
this thread got round to it: on a loaded machine the emulator's thread waits for a core
and for the GIL, a real motor's CPU does not, and a late thread must not change what
the motor did or reports. ``position_now()`` (what the emulated world sees) predicts
from the last frame without moving the motor's clock, so a frame stamped earlier but
handled later still acts at its own instant.

Faults to inject: ``inject_error(code)`` (replies carry the code), ``silence()``
(stops answering: the host sees a CAN timeout).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

from ..cubemars import (AKModel, DEFAULT_MODELS, ENTER_MOTOR_MODE, EXIT_MOTOR_MODE, SET_ZERO, arbitration_id,
                        pack_reply, unpack_command)
from .device import DeviceThread


@dataclass
class Received:
    t: float
    kind: str  # "enter" | "exit" | "zero" | "command"
    p: float = 0.0
    v: float = 0.0
    kp: float = 0.0
    kd: float = 0.0
    t_ff: float = 0.0


class AKMotorEmulator(DeviceThread):
    """Use as a context manager; ``channel`` is any name shared with the host's bus."""

    def __init__(self, channel: str, motor_id: int, model: AKModel | str = "AK70-10", protocol: str = "legacy",
                 tau_s: float = 0.01, tau_pos_s: float = 0.02, kp_ref: float = 50.0, p0: float = 0.0,
                 temperature_c: int = 30, wrap: bool = True):
        super().__init__()
        self.channel = channel
        self.motor_id = int(motor_id)
        self.model = DEFAULT_MODELS[model] if isinstance(model, str) else model
        self.protocol = protocol
        self.arb_id, self.extended = arbitration_id(self.motor_id, protocol)
        self.tau_s, self.tau_pos_s, self.kp_ref = float(tau_s), float(tau_pos_s), float(kp_ref)
        self.temperature_c = int(temperature_c)
        self.wrap = wrap
        self.p = float(p0)  # multi-turn output angle (rad)
        self.v = 0.0
        self.torque = 0.0
        self.motor_mode = False
        self.error = 0
        self.silent = False
        self.cmd = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.log: list[Received] = []
        self._last_t: float | None = None
        self._lock = threading.Lock()
        self._bus = None

    # ---- fault injection --------------------------------------------------------------
    def inject_error(self, code: int) -> None:
        self.error = int(code)

    def silence(self, on: bool = True) -> None:
        self.silent = on

    # ---- life cycle (DeviceThread) ------------------------------------------------------
    @property
    def thread_name(self) -> str:
        return f"ak-emulator-{self.motor_id}"

    def _open(self) -> None:
        import can

        self._bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)

    def _close(self) -> None:
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    # ---- the motor ----------------------------------------------------------------------
    def reported_position(self) -> float:
        if not self.wrap:
            return self.p
        span = 2 * self.model.p_max
        return (self.p + self.model.p_max) % span - self.model.p_max

    def position_now(self) -> float:
        """The output angle (rad, multi-turn) at this instant: the motor moves on between frames
        (what the emulated world sees), not only when a command arrives. A prediction from the
        last frame under its command: the motor's own clock stays at that frame's instant."""
        return self.state_now()[0]

    def state_now(self) -> tuple[float, float]:
        """``(angle, velocity)`` at this instant, predicted as ``position_now`` is (the boom this
        spool pays out rolls the encoder wheel: it turns by the angle, not by a sampled speed)."""
        now = time.monotonic()
        with self._lock:
            if self._last_t is None:
                return self.p, self.v
            p, v = self.p, self.v
            for dt in self._steps(now):
                p, v, _ = self._step(dt, p, v)
            return p, v

    def _steps(self, now: float) -> list[float]:
        # the whole gap (a late frame on a loaded machine is late, the motor did not pause), in
        # steps short against tau so that a position target far away does not overshoot
        dt = min(max(now - self._last_t, 0.0), 5.0)
        n = max(1, int(math.ceil(dt / (0.25 * min(self.tau_s, self.tau_pos_s)))))
        return [dt / n] * n

    def _advance(self, now: float) -> None:
        if self._last_t is None:
            self._last_t = now
            return
        if now <= self._last_t:  # frames act in bus order; never back in time
            return
        for dt in self._steps(now):
            self.p, self.v, self.torque = self._step(dt, self.p, self.v)
        self._last_t = now

    def _step(self, dt: float, p: float, v: float) -> tuple[float, float, float]:
        """One step of the dynamics from (p, v): the new (p, v, torque)."""
        p_des, v_des, kp, kd, t_ff = self.cmd
        if not self.motor_mode:
            target = 0.0
        elif kp > 0:
            target = v_des + (kp / self.kp_ref) * (p_des - self.p) / self.tau_pos_s
        elif kd > 0:
            target = v_des
        else:
            target = 0.0
        a = 1.0 - math.exp(-dt / self.tau_s) if dt > 0 else 0.0
        v_new = v + (target - v) * a
        v_new = max(-self.model.v_max, min(self.model.v_max, v_new))
        p += 0.5 * (v + v_new) * dt
        torque = 0.0
        if self.motor_mode:
            torque = max(-self.model.t_max, min(self.model.t_max, kp * (p_des - p) + kd * (v_des - v_new) + t_ff))
        return p, v_new, torque

    def _handle(self, data: bytes, sent_t: float | None = None) -> bytes | None:
        """Act on one frame at ``sent_t`` (``time.monotonic``; default now) and build the reply."""
        now = time.monotonic() if sent_t is None else min(float(sent_t), time.monotonic())
        with self._lock:
            self._advance(now)
            if data == ENTER_MOTOR_MODE:
                self.motor_mode = True
                self.log.append(Received(now, "enter"))
            elif data == EXIT_MOTOR_MODE:
                self.motor_mode = False
                self.cmd = (0.0, 0.0, 0.0, 0.0, 0.0)
                self.log.append(Received(now, "exit"))
            elif data == SET_ZERO:
                self.p = 0.0
                self.log.append(Received(now, "zero"))
            else:
                p, v, kp, kd, t = unpack_command(data, self.model, self.protocol)
                self.log.append(Received(now, "command", p, v, kp, kd, t))
                if self.motor_mode:
                    self.cmd = (p, v, kp, kd, t)
            if self.silent:
                return None
            return pack_reply(self.motor_id, self.reported_position(), self.v, self.torque, self.temperature_c,
                              self.error, self.model)

    def _serve(self) -> None:
        import can

        while not self._stop.is_set():
            msg = self._bus.recv(timeout=0.02)
            if msg is None or msg.arbitration_id != self.arb_id or msg.is_extended_id != self.extended:
                continue
            # the frame's instant on the bus (the virtual bus stamps it with time.time() on send)
            sent = time.monotonic() - max(0.0, time.time() - msg.timestamp) if msg.timestamp else None
            reply = self._handle(bytes(msg.data), sent)
            if reply is not None:
                # legacy replies go to the master ID 0; v3 answers on its extended ID. Either
                # way the payload's first byte names the driver.
                out = can.Message(arbitration_id=self.arb_id if self.extended else 0,
                                  is_extended_id=self.extended, data=reply)
                self._bus.send(out)

    # ---- what tests look at -----------------------------------------------------------
    def commands(self) -> list[Received]:
        with self._lock:
            return [r for r in self.log if r.kind == "command"]

    def kinds(self) -> list[str]:
        with self._lock:
            return [r.kind for r in self.log]
