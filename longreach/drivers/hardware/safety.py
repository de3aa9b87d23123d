"""Limits checked before every hardware command, and the control-loop watchdog.

``SafetyLimits`` adds to the joint and velocity limits that ``RobotDriver`` already
enforces a workspace box for the (rigid) tip and a maximum boom deflection, both from
the robot file's ``[hardware.safety]`` table::

    [hardware.safety]
    workspace_min_m = [-3.5, -3.5, -0.5]    # base frame, tip position
    workspace_max_m = [3.5, 3.5, 3.5]
    max_deflection_m = 0.25                 # static sag at the tip, by the boom model
    watchdog_periods = 2                    # missed 100 Hz periods before a safe stop

The deflection is the boom model's (``BoomModel.deflection`` through ``Arm``: the robot
description's boom by default, or the model the driver is given, with all its effects).
A command that would carry the tip out of the box (further than it already is) or
sag the boom past the limit is refused with a ``HardwareError``; motion back inside is
always allowed, so a robot that starts outside can be driven home.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError, HardwareError

log = logging.getLogger(__name__)


def nominal_model(robot):
    """The robot description's boom (its EI, mass per length, end mass, g) as a ``BoomModel``:
    what the controller believes when no calibration is given."""
    from ...physics.model import BoomModel

    return BoomModel.from_robot(robot)


@dataclass
class SafetyLimits:
    robot: object
    workspace_min_m: np.ndarray | None = None
    workspace_max_m: np.ndarray | None = None
    max_deflection_m: float | None = None
    watchdog_periods: float = 2.0
    model: object = None  # the static BoomModel the deflection limit is judged with (None: nominal)

    def __post_init__(self):
        from ...physics.arm import Arm

        if self.model is None:
            self.model = nominal_model(self.robot)
        # the physics lives in the model (its base law and every effect it carries), not here
        self._arm = Arm(self.robot, self.model)

    @classmethod
    def from_robot(cls, robot, table: dict | None = None, model=None) -> "SafetyLimits":
        t = dict(table if table is not None else robot.extra.get("hardware", {}).get("safety", {}))
        lo, hi = t.get("workspace_min_m"), t.get("workspace_max_m")
        try:
            lo = None if lo is None else np.asarray(lo, dtype=float).reshape(3)
            hi = None if hi is None else np.asarray(hi, dtype=float).reshape(3)
        except ValueError:
            raise ConfigError(f"{robot.source}: [hardware.safety] workspace_min_m/max_m need 3 numbers") from None
        if lo is not None and hi is not None and np.any(lo >= hi):
            raise ConfigError(f"{robot.source}: [hardware.safety] workspace_min_m must be below workspace_max_m")
        dmax = t.get("max_deflection_m")
        return cls(robot, lo, hi, None if dmax is None else float(dmax), float(t.get("watchdog_periods", 2)), model)

    def _outside(self, p) -> float:
        """Distance (m) of tip position ``p`` outside the box (0 inside)."""
        d = 0.0
        if self.workspace_min_m is not None:
            d = max(d, float(np.max(self.workspace_min_m - p)))
        if self.workspace_max_m is not None:
            d = max(d, float(np.max(p - self.workspace_max_m)))
        return max(d, 0.0)

    def deflection_m(self, q, load_n: float = 0.0) -> float:
        """The boom's static tip deflection (m) at ``q`` by the model."""
        delta, _ = self._arm.deflection(np.asarray(q, dtype=float), load_n)
        return abs(float(delta))

    def check(self, q, qd, period_s: float) -> None:
        """Raise HardwareError if commanding ``qd`` from ``q`` for one period breaks a limit."""
        q = np.asarray(q, dtype=float)
        nxt = q + np.asarray(qd, dtype=float) * period_s
        if self.workspace_min_m is not None or self.workspace_max_m is not None:
            from ...kinematics import fk

            p_now, p_next = fk(self.robot, np.stack([q, nxt]))[:, :3, 3]
            out_next = self._outside(p_next)
            if out_next > 0 and out_next > self._outside(p_now) + 1e-9:
                raise HardwareError(f"safety: the tip would leave the workspace box at "
                                    f"{np.round(p_next, 3).tolist()} m ({out_next * 1e3:.0f} mm outside)")
        if self.max_deflection_m is not None:
            d_next = self.deflection_m(nxt)
            if d_next > self.max_deflection_m and d_next > self.deflection_m(q) + 1e-12:
                raise HardwareError(f"safety: boom deflection would reach {d_next * 1e3:.0f} mm "
                                    f"(limit {self.max_deflection_m * 1e3:.0f} mm in [hardware.safety])")


class Watchdog:
    """Calls ``on_trip(reason)`` once when ``kick()`` has not come for ``periods`` periods.

    Armed by the first kick after ``arm()``; ``disarm()`` (a deliberate stop) silences it.
    """

    def __init__(self, period_s: float, periods: float, on_trip):
        self.period_s = float(period_s)
        self.periods = float(periods)
        # a command is due every period: missing `periods` of them means a gap of periods + 1
        self.limit_s = (self.periods + 1.0) * self.period_s
        self.on_trip = on_trip
        self._last: float | None = None
        self._armed = False
        self.tripped = False
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="longreach-watchdog", daemon=True)
        self._thread.start()

    def kick(self) -> None:
        with self._lock:
            self._last = time.monotonic()
            self._armed = True

    def disarm(self) -> None:
        with self._lock:
            self._armed = False

    def late_by(self) -> float:
        """Seconds past the limit since the last kick (≤ 0 when in time)."""
        with self._lock:
            if not self._armed or self._last is None:
                return 0.0
            return time.monotonic() - self._last - self.limit_s

    def _run(self) -> None:
        from .priority import join

        join()  # the loop's priority: a watchdog starved by a busy CPU would trip late
        step = max(self.period_s / 4, 0.001)
        while not self._stop.wait(step):
            late = self.late_by()
            if late > 0 and not self.tripped:
                with self._lock:
                    self._armed = False
                    self.tripped = True
                try:
                    self.on_trip(f"watchdog: the control loop missed {self.periods:g} periods "
                                 f"({(late + self.limit_s) * 1e3:.0f} ms without a command)")
                except Exception as exc:  # the trip must not kill the thread silently
                    log.error("watchdog trip handler failed: %s", exc)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)
