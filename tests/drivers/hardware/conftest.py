"""Hardware-driver tests run against emulators; none may hang.

Every test here is armed with ``faulthandler.dump_traceback_later``: a test still
running after HANG_S seconds (times the load per core, ``hang_s``) dumps every thread's stack and ends the run (a deadlock
on a pty or the virtual CAN bus shows up as a failure with a traceback, never as a
stuck CI job). No plugin needed.
"""

from __future__ import annotations

import faulthandler
import sys

import pytest

HANG_S = 60


@pytest.fixture(scope="session", autouse=True)
def _kernels_compiled(robot_file):
    """The numba kernels of the trial loop (FK + Jacobian, the damped solves, the deflection
    table) compiled before any test's hang timer starts: on a loaded machine a cold cache
    (a fresh clone) takes over a minute to compile them, which is no hang (the first
    end-to-end test of a fresh checkout used to be ended by the timer there)."""
    import numpy as np

    from longreach.control.task import ControlGains, resolved_rates
    from longreach.experiments.grid import controller_model
    from longreach.kinematics.fast import damped_solve
    from longreach.physics.arm import Arm
    from longreach.physics.fastarm import FastArm
    from longreach.robot import Robot

    robot = Robot.load(robot_file)
    arm = FastArm(Arm(robot, controller_model(robot, None)))
    q = np.ascontiguousarray(((np.asarray(robot.lower, float) + np.asarray(robot.upper, float)) / 2)[None, :])
    _, J = arm.fk_and_jacobian(q)
    resolved_rates(arm, q, np.zeros((1, 3)), np.zeros((1, 3)), ControlGains())
    damped_solve(np.ascontiguousarray(J[0]), np.zeros(6), 1e-3, 1e-2)  # the square's IK (control.reference)


def _real_stderr(config):
    """The terminal's stderr, past pytest's capture: the stacks of a hung test are dumped by a C
    thread and the process ends at once, so whatever pytest captured is lost (a hang used to end
    a run with exit 1 and not a line of output)."""
    import os

    capman = config.pluginmanager.get_plugin("capturemanager")
    err = getattr(getattr(getattr(capman, "_global_capturing", None), "err", None), "targetfd_save", None)
    if isinstance(err, int):
        try:
            os.fstat(err)
            return err
        except OSError:
            pass
    return sys.stderr


def hang_s() -> float:
    """HANG_S in this machine's time: stretched by the run queue per core (a test that gets a
    sixth of a core is slow, not hung — a CPU-bound test, the tag detector's, ran past 60 s
    beside two busy loops on the 2-core box and the timer ended the whole run)."""
    import os

    return HANG_S * max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))


@pytest.fixture(autouse=True)
def _never_hang(request):
    faulthandler.dump_traceback_later(hang_s(), exit=True, file=_real_stderr(request.config))
    yield
    faulthandler.cancel_dump_traceback_later()


@pytest.fixture(autouse=True)
def _never_left_real_time():
    """A driver raises the test's thread to SCHED_RR while enabled (priority.py) and must give
    it back at shutdown: a test thread left real-time would run the rest of the suite above
    every other process on the machine."""
    import os
    import threading

    tid = threading.get_native_id()
    try:
        before = os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority
    except (AttributeError, OSError):
        yield
        return
    yield
    after = os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority
    if after != before:
        os.sched_setscheduler(tid, before[0], os.sched_param(before[1]))
        raise AssertionError(f"the test left its thread at scheduling policy {after} (was {before})")


@pytest.fixture(autouse=True)
def _tick_gaps(request):
    """``LONGREACH_TICK_LOG=FILE``: each test appends the longest gap between two control ticks
    of a hardware driver (a tick after a deliberate stop, when the schedule restarts, does not
    count) — the evidence of a loop stall when a test beside busy processes fails. Off by default."""
    import os
    import time

    path = os.environ.get("LONGREACH_TICK_LOG")
    if not path:
        yield
        return
    from longreach.drivers.hardware import HardwareRobot

    worst = [0.0]
    orig = HardwareRobot._wait_tick

    def timed(self):
        restart = self._rebase
        out = orig(self)
        now = time.monotonic()
        last = getattr(self, "_probe_last_tick", None)
        if last is not None and not restart:
            worst[0] = max(worst[0], now - last)
        self._probe_last_tick = now
        return out

    HardwareRobot._wait_tick = timed
    try:
        yield
    finally:
        HardwareRobot._wait_tick = orig
        with open(path, "a") as f:
            f.write(f"{request.node.nodeid}\t{worst[0] * 1e3:.1f}\n")
