"""What a late thread may not change: the emulated devices' physics and the host's time stamps,
and the real-time priority that keeps the loop and the device threads on time beside busy
processes (longreach/drivers/hardware/priority.py)."""

from __future__ import annotations

import logging
import os
import threading
import time
import uuid

import numpy as np
import pytest

from longreach.drivers import open_robot
from longreach.drivers.hardware import priority
from longreach.drivers.hardware.cubemars import (AKBus, AKMotor, DEFAULT_MODELS, ENTER_MOTOR_MODE, pack_command,
                                                 unpack_command, unpack_reply)
from longreach.drivers.hardware.emulators.ak_motor import AKMotorEmulator
from longreach.errors import ConfigError
from longreach.robot import Robot

AK70 = DEFAULT_MODELS["AK70-10"]
KD = 2.0
DEVICE_THREADS = ("ak-emulator", "dynamixel-emulator", "fake-natnet", "longreach-watchdog")


def rt_permitted() -> bool:
    try:
        me = threading.get_native_id()
        before = os.sched_getscheduler(me), os.sched_getparam(me)
        os.sched_setscheduler(me, os.SCHED_RR, os.sched_param(1))
        os.sched_setscheduler(me, *before)
        return True
    except (AttributeError, OSError):
        return False


needs_rt = pytest.mark.skipif(not rt_permitted(), reason="no permission for SCHED_RR here")


def velocity_frame(v: float) -> bytes:
    return pack_command(0.0, v, 0.0, KD, 0.0, AK70, "legacy")


def test_a_frame_acts_at_its_bus_instant_however_late_it_is_handled():
    """A motor told 1 rad/s at t0: a frame stamped t0 + 0.5 s reports the motor at 0.5 rad
    whenever the emulator's thread gets to it (a loaded machine: 0.3 s later here), and the
    world's look at the motor in between does not move the motor's own clock."""
    emu = AKMotorEmulator("unused", 1, AK70, tau_s=0.01)
    t0 = time.monotonic() - 1.0  # everything below is handled late, as a starved thread would
    emu._handle(ENTER_MOTOR_MODE, t0)
    v = unpack_command(velocity_frame(1.0), AK70, "legacy")[1]  # 1 rad/s as the 12-bit field carries it
    emu._handle(velocity_frame(1.0), t0)
    seen_now = emu.position_now()  # ~1 s after t0: the motor ran on under its command
    assert seen_now == pytest.approx(v * (1.0 - 0.01), abs=0.02)
    r = unpack_reply(emu._handle(velocity_frame(1.0), t0 + 0.5), AK70)
    # first-order lag tau behind the command: v·(0.5 − tau); not 0.8 (its handling) nor 1.0 (the look)
    assert r.p == pytest.approx(v * (0.5 - 0.01), abs=2e-3) and r.v == pytest.approx(v, abs=0.01)
    r = unpack_reply(emu._handle(velocity_frame(0.0), t0 + 0.6), AK70)
    assert r.p == pytest.approx(v * (0.6 - 0.01), abs=2e-3)
    # frames act in bus order: one stamped before the last never runs the motor backwards
    r = unpack_reply(emu._handle(velocity_frame(0.0), t0 + 0.55), AK70)
    assert r.p == pytest.approx(v * (0.6 - 0.01), abs=2e-3)


def test_the_host_stamps_a_reading_at_its_request_not_at_its_late_arrival(monkeypatch):
    """The reply of a motor turning at 1 rad/s comes back 0.2 s late (the emulator's thread
    starved): the reading's time stamp is the request's, so (t, p) lies on the motor's true
    trajectory — stamped at the arrival it would be 0.2 rad off."""
    channel = f"timing-{uuid.uuid4().hex[:8]}"
    handle = AKMotorEmulator._handle
    delay = {"s": 0.0}

    def late(self, data, sent_t=None):
        time.sleep(delay["s"])
        return handle(self, data, sent_t)

    monkeypatch.setattr(AKMotorEmulator, "_handle", late)
    bus = AKBus.open("virtual", channel, timeout_s=1.0)
    try:
        with AKMotorEmulator(channel, 1, AK70, tau_s=0.01) as emu:
            m = AKMotor(bus, 1, AK70)
            m.enter_motor_mode()
            m.command(0.0, 1.0, 0.0, KD)
            t_start, p_start = m.last_t, m.last.p
            time.sleep(0.3)
            delay["s"] = 0.2
            t_sent = time.monotonic()
            m.command(0.0, 1.0, 0.0, KD)
            t_back = time.monotonic()
            assert t_back - t_sent >= 0.2
            assert t_sent <= m.last_t < t_sent + 0.05
            # 1 rad/s from t_start on (less the lag tau = 10 ms): the reading is where the motor was
            assert m.last.p - p_start == pytest.approx(m.last_t - t_start - 0.01, abs=0.02)
            assert emu.position_now() > m.last.p + 0.15  # the motor ran on meanwhile
    finally:
        bus.shutdown()


@pytest.fixture(scope="module")
def robot(robot_file):
    return Robot.load(robot_file)


def policies_of(names) -> dict[str, int]:
    return {t.name: os.sched_getscheduler(t.native_id) for t in threading.enumerate() if t.name.startswith(names)}


@needs_rt
def test_the_loop_and_every_device_thread_run_round_robin_while_enabled(robot):
    me = threading.get_native_id()
    before = os.sched_getscheduler(me)
    assert before == os.SCHED_OTHER
    with open_robot("hardware", robot, emulate=True, camera=None, watchdog_periods=1000) as drv:
        drv.command_velocity(np.zeros(6))
        assert os.sched_getscheduler(me) & ~os.SCHED_RESET_ON_FORK == os.SCHED_RR
        assert os.sched_getparam(me).sched_priority == priority.RT_PRIORITY
        seen = policies_of(DEVICE_THREADS)
        for kind in ("ak-emulator", "dynamixel-emulator", "fake-natnet", "longreach-watchdog"):
            assert any(n.startswith(kind) for n in seen), (kind, seen)
        assert all(p & ~os.SCHED_RESET_ON_FORK == os.SCHED_RR for p in seen.values()), seen
        # a process forked from the loop does not inherit it (SCHED_RESET_ON_FORK)
        pid = os.fork()
        if pid == 0:
            os._exit(0 if os.sched_getscheduler(0) == os.SCHED_OTHER else 1)
        assert os.waitpid(pid, 0)[1] == 0
    assert os.sched_getscheduler(me) == before  # the enabling thread back where it was
    assert os.sched_getparam(me).sched_priority == 0


@needs_rt
def test_every_python_thread_runs_at_the_loops_priority_while_enabled_and_gets_its_own_back(robot):
    """Threads the driver did not start share the GIL with the loop too: run-grid's writer thread,
    at normal priority beside two busy loops, held the GIL while pre-empted and stalled the
    100 Hz loop for up to 0.2 s (a tip 16 mm behind the square). From the loop's next tick on,
    every Python thread is at its policy; at shutdown the ones still alive get theirs back."""
    stop = threading.Event()
    early = threading.Thread(target=stop.wait, name="started-before-enable", daemon=True)
    early.start()
    nice_before = os.getpriority(os.PRIO_PROCESS, early.native_id)
    late = None
    try:
        with open_robot("hardware", robot, emulate=True, camera=None, watchdog_periods=1000) as drv:
            late = threading.Thread(target=stop.wait, name="started-while-enabled", daemon=True)
            late.start()
            assert os.sched_getscheduler(late.native_id) == os.SCHED_OTHER  # nobody has adopted it yet
            drv.command_velocity(np.zeros(6))
            drv.wait_tick()
            for t in (early, late):
                assert os.sched_getscheduler(t.native_id) & ~os.SCHED_RESET_ON_FORK == os.SCHED_RR, t.name
                assert os.sched_getparam(t.native_id).sched_priority == priority.RT_PRIORITY, t.name
        for t in (early, late):
            assert os.sched_getscheduler(t.native_id) == os.SCHED_OTHER, t.name
            assert os.sched_getparam(t.native_id).sched_priority == 0, t.name
        assert os.getpriority(os.PRIO_PROCESS, early.native_id) == nice_before
    finally:
        stop.set()
        early.join()
        if late is not None:
            late.join()


def test_priority_normal_leaves_the_threads_alone_and_a_bad_one_is_refused(robot):
    me = threading.get_native_id()
    with open_robot("hardware", robot, emulate=True, camera=None, watchdog_periods=1000, priority="normal"):
        assert os.sched_getscheduler(me) == os.SCHED_OTHER
        assert all(p == os.SCHED_OTHER for p in policies_of(DEVICE_THREADS).values())
    with pytest.raises(ConfigError, match="priority must be one of rr, nice, normal"):
        open_robot("hardware", robot, emulate=True, priority="fifo")


def test_without_permission_the_driver_says_so_once_and_runs(robot, monkeypatch, caplog):
    def refuse(*a, **k):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(priority, "_warned", False)
    with caplog.at_level(logging.WARNING, logger="longreach.drivers.hardware.priority"):
        with open_robot("hardware", robot, emulate=True, camera=None, watchdog_periods=1000) as drv:
            drv.command_velocity(np.zeros(6))
            drv.wait_tick()
    warnings = [r for r in caplog.records if "cannot raise the control threads' priority" in r.getMessage()]
    assert len(warnings) == 1, [r.getMessage() for r in caplog.records]


def test_the_emulated_wheel_rolls_with_the_boom_however_late_its_servo_thread_runs(robot, monkeypatch):
    """The boom pays out and stops while the servos' emulator handles every packet 40 ms late (a
    starved thread): the encoder wheel still reads where the spool put the boom, to its tick. It
    used to integrate the spool's speed as sampled at each (late) packet, and a loaded machine
    left the wheel 0.4–1.2 mm off the boom after a move (measure-poses' static poses off by that)."""
    from longreach.drivers.hardware.emulators.dynamixel import DynamixelEmulator

    handle = DynamixelEmulator._handle

    def late(self, packet):
        time.sleep(0.04)
        return handle(self, packet)

    monkeypatch.setattr(DynamixelEmulator, "_handle", late)
    b = robot.boom_joint

    def seen():  # the wheel's reading, and the boom where it really was then (bracketed)
        before = drv.world.q()[b]
        wheel = drv.read_sensors().boom_wheel_m
        after = drv.world.q()[b]
        return wheel, (before + after) / 2, abs(after - before) / 2

    with open_robot("hardware", robot, emulate=True, camera=None, mocap=False, watchdog_periods=1000) as drv:
        wheel0, boom0, slack0 = seen()
        v = np.zeros(robot.n_joints)
        for i in range(30):
            v[b] = 0.05 if i < 20 else 0.0
            drv.command_velocity(v)
            drv.wait_tick()
        wheel1, boom1, slack1 = seen()
    assert boom1 - boom0 > 0.02  # the boom really moved (accelerated, stopped)
    tick_m = 0.1725 / 4096
    # the wheel turned by what the boom travelled, to its ticks (the old wheel: 2-4 mm off here)
    assert (wheel1 - wheel0) == pytest.approx(boom1 - boom0, abs=2 * tick_m + slack0 + slack1)
