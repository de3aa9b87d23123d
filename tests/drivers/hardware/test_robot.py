"""HardwareRobot on the emulators: tracking, the boom wheel, and every fault ending safely."""

from __future__ import annotations

import time

import numpy as np
import pytest

from longreach.drivers import open_robot
from longreach.drivers.hardware import HardwareRobot
from longreach.errors import ConfigError, HardwareError
from longreach.robot import Robot


@pytest.fixture(scope="module")
def robot(robot_file):
    return Robot.load(robot_file)


def emulated(robot, **kw):
    kw.setdefault("camera", None)
    kw.setdefault("watchdog_periods", 1000)  # the shared 2-core test machine is no real-time box
    kw.setdefault("mocap", False)  # these tests are about the motors; the mocap has its own
    return open_robot("hardware", robot, emulate=True, **kw)


def run(drv, qd, seconds):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        drv.command_velocity(qd)
        drv.wait_tick()


def assert_ended_safely(drv, broken=()):
    """Every motor: a zero-velocity command, then motor mode exited (the last frame it saw)."""
    for name, emu in drv.emulators["ak"].items():
        kinds = emu.kinds()
        assert kinds[-1] == "exit", (name, kinds[-3:])
        if name in broken:
            continue
        last_cmd = emu.commands()[-1]
        assert abs(last_cmd.v) < 0.05, (name, last_cmd)
    assert drv.fault


def test_open_robot_makes_the_driver_and_without_hardware_enable_says_what_is_missing(robot):
    drv = open_robot("hardware", robot, can_interface="socketcan", can_channel="nonexistent0")
    assert isinstance(drv, HardwareRobot)
    with pytest.raises(HardwareError, match="nonexistent0"):
        drv.enable()
    drv.shutdown()
    drv.shutdown()  # idempotent


def test_unknown_option_is_a_config_error(robot):
    with pytest.raises(ConfigError, match="can_interfce"):
        HardwareRobot(robot, can_interfce="virtual")


def test_joints_track_position_based_velocity_commands(robot):
    qd = np.array([0.3, -0.2, 0.05, 0.5, -0.4, 0.2])
    with emulated(robot, period_s=0.01) as drv:
        q0 = drv.read_state().q
        # (the spool's velocity field has no zero: until the first dithered command it creeps at
        # one LSB, 0.37 mm/s; a loaded machine's first command may come a while after enable)
        assert q0[2] == pytest.approx(0.39, abs=1e-4)
        t0 = time.monotonic()
        run(drv, qd, 0.5)
        elapsed = time.monotonic() - t0
        drv.safe_stop()
        time.sleep(0.05)
        q = drv.read_state().q
        s = drv.read_sensors()
        n_ticks = drv._tick
    # eq. 2 integrates every tick: the target moved qd·Δt per tick; joints follow within a lag
    expected = q0 + qd * n_ticks * 0.01
    assert np.allclose(q, expected, atol=0.03), (q, expected, elapsed)
    # the encoder wheel rolled with the boom (the emulated boom does not blossom)
    assert s.boom_wheel_m == pytest.approx(q[2], abs=3e-3)
    assert drv.emulators == {}  # shutdown stopped them


def test_spool_runs_past_the_mit_position_range(robot):
    with emulated(robot, period_s=0.01) as drv:
        emu = drv.emulators["ak"]["d3"]
        run(drv, np.array([0, 0, 0.4, 0, 0, 0]), 1.2)  # 0.48 m at 0.03 m/rad = 16 rad of spool
        q = drv.read_state().q
        assert emu.p > 12.5
        assert q[2] == pytest.approx(0.39 + emu.p * 0.03, abs=2e-3)


def test_can_timeout_ends_safely(robot):
    with emulated(robot) as drv:
        run(drv, np.array([0.2, 0.1, 0.0, 0.1, 0, 0]), 0.1)
        drv.emulators["ak"]["theta1"].silence()
        with pytest.raises(HardwareError, match=r"theta1 \(id 1\) did not answer"):
            run(drv, np.array([0.2, 0.1, 0.0, 0.1, 0, 0]), 0.2)
        assert_ended_safely(drv, broken=("theta1",))
        assert "did not answer" in drv.fault
        with pytest.raises(HardwareError, match="stopped after a fault"):
            drv.command_velocity(np.zeros(6))
        dx = drv.emulators["dynamixel"]
        assert all(not dx.servos[i].torque_on for i in (11, 12, 13, 14))  # torque_policy = "off"


def test_motor_error_code_ends_safely(robot):
    with emulated(robot) as drv:
        run(drv, np.array([0.1, 0, 0, 0, 0, 0]), 0.05)
        drv.emulators["ak"]["theta2"].inject_error(4)
        with pytest.raises(HardwareError, match=r"theta2 \(id 2\) reports error 4 \(under-voltage\)"):
            run(drv, np.array([0.1, 0, 0, 0, 0, 0]), 0.1)
        assert_ended_safely(drv, broken=("theta2",))


def test_dynamixel_failure_is_retried_then_named_and_ends_safely(robot):
    with emulated(robot) as drv:
        dx = drv.emulators["dynamixel"]
        dx.drop(2)  # transient: retried, the trial goes on
        run(drv, np.array([0, 0, 0, 0.3, 0, 0]), 0.1)
        assert drv.fault is None
        dx.silence(12)
        with pytest.raises(HardwareError, match=r"Dynamixel ID 12 on .* failed after 3 tries"):
            run(drv, np.array([0, 0, 0, 0.3, 0, 0]), 0.5)
        assert_ended_safely(drv)


def test_a_dynamixel_alert_during_motion_ends_safely(robot):
    with emulated(robot) as drv:
        run(drv, np.array([0, 0, 0, 0.3, 0, 0]), 0.1)
        drv.emulators["dynamixel"].alert(12)
        with pytest.raises(HardwareError, match=r"Dynamixel ID 12 .*hardware alert .*overload"):
            run(drv, np.array([0, 0, 0, 0.3, 0, 0]), 0.5)
        assert_ended_safely(drv)
        assert "hardware alert" in drv.fault


def test_lost_tags_end_safely(robot):
    with emulated(robot, camera="config") as drv:
        drv.cfg.camera.required = True
        cam = drv.emulators["camera"]
        deadline = time.monotonic() + 5
        s = drv.read_sensors()
        while not s.tag_poses and time.monotonic() < deadline:
            time.sleep(0.05)
            s = drv.read_sensors()
        assert sorted(s.tag_poses) == [0, 1, 2, 3]
        drv.need_camera(True)  # the trial servoes on the camera from here on
        cam.occluded = True
        with pytest.raises(HardwareError, match="lost tags"):
            t_end = time.monotonic() + 5
            while time.monotonic() < t_end:
                drv.command_velocity(np.zeros(6))
                drv.read_sensors()
                drv.wait_tick()
        assert_ended_safely(drv)


def test_a_required_camera_is_checked_only_while_the_trial_needs_it(robot):
    """During the approach the board is not in view: ``required = true`` must not fault there;
    from the hold on (``need_camera(True)``) losing the tags for ``lost_timeout_s`` does."""
    with emulated(robot, camera="config") as drv:
        drv.cfg.camera.required = True
        drv.emulators["camera"].occluded = True  # the approach: no tag in view
        t_end = time.monotonic() + 3 * drv.cfg.camera.lost_timeout_s
        while time.monotonic() < t_end:
            drv.command_velocity(np.array([0.05, 0, 0, 0, 0, 0]))
            drv.read_sensors()
            drv.wait_tick()
        assert drv.fault is None
        drv.need_camera(True)
        t_needed = drv.clock()
        with pytest.raises(HardwareError, match="lost tags: no AprilTag of the board seen since the hold began"):
            t_end = time.monotonic() + 5
            while time.monotonic() < t_end:
                drv.command_velocity(np.zeros(6))
                drv.read_sensors()
                drv.wait_tick()
        t_fault = drv.fault_log[-1][0]
        # counted from when the camera became needed, not from start-up
        assert t_fault - t_needed >= drv.cfg.camera.lost_timeout_s
        assert_ended_safely(drv)


def test_mocap_dropout_ends_safely(robot):
    from longreach.drivers.hardware.emulators.natnet import FakeNatNetClient

    fake = FakeNatNetClient(lambda t: [(10, (0, 0, 0), (0, 0, 0, 1)), (6, (0.1, 0.2, 0.3), (0, 0, 0, 1))])
    with emulated(robot, mocap_client_factory=lambda cfg: fake) as drv:
        s = drv.read_sensors()
        time.sleep(0.05)
        s = drv.read_sensors()
        assert s.mocap_m.shape[1] == 3 and np.allclose(s.mocap_m[-1], [0.1113, 0.3663, -0.237])
        assert len(s.mocap_t_s) == len(s.mocap_m)
        fake.pause()
        with pytest.raises(HardwareError, match="mocap dropout"):
            t_end = time.monotonic() + 3
            while time.monotonic() < t_end:
                drv.command_velocity(np.zeros(6))
                drv.read_sensors()
                drv.wait_tick()
        assert_ended_safely(drv)
        rec = drv.mocap_recording()
        assert set(rec["rigid_body_id"]) == {6, 10}


def test_watchdog_safe_stops_a_stalled_loop(robot):
    with emulated(robot, period_s=0.01, watchdog_periods=2) as drv:
        drv.command_velocity(np.array([0.2, 0, 0, 0, 0, 0]))
        time.sleep(0.3)  # the loop stalls: no command for 30 periods
        assert drv.fault and drv.fault.startswith("watchdog")
        assert_ended_safely(drv)
        with pytest.raises(HardwareError, match="watchdog"):
            drv.command_velocity(np.zeros(6))


def test_safe_stop_with_a_reason_from_the_trial_loop(robot):
    with emulated(robot) as drv:
        run(drv, np.array([0.1, 0, 0, 0, 0, 0]), 0.05)
        drv.safe_stop("trial loop: tracking error too large")
        assert_ended_safely(drv)
        assert drv.fault == "trial loop: tracking error too large"
        drv.enable()  # the next trial: motor mode again, fault cleared
        assert drv.fault is None
        kinds = drv.emulators["ak"]["theta1"].kinds()
        last_exit = max(i for i, k in enumerate(kinds) if k == "exit")
        assert kinds[last_exit + 1] == "enter" and set(kinds[last_exit + 2:]) == {"command"}
        run(drv, np.array([0.1, 0, 0, 0, 0, 0]), 0.05)


def test_safety_limit_refuses_and_ends_safely(robot):
    table = dict(robot.extra["hardware"])
    table["safety"] = {"max_deflection_m": 1e-5}  # the start pose sags ~4e-5 m
    with emulated(robot, config=table) as drv:
        with pytest.raises(HardwareError, match="deflection"):
            drv.command_velocity(np.array([0, 0, 0.3, 0, 0, 0]))  # longer boom, more sag
        assert_ended_safely(drv)


def test_v3_protocol_end_to_end(robot):
    with emulated(robot, can_protocol="v3") as drv:
        emu = drv.emulators["ak"]["theta1"]
        assert emu.extended and emu.arb_id == 0x801
        run(drv, np.array([0.3, 0, 0, 0, 0, 0]), 0.3)
        assert drv.read_state().q[0] > 0.05


def test_enable_after_a_fault_keeps_the_boom_where_it_is(robot):
    """The spool and wheel counts are relative: a second enable must not put the boom back at start_d3_m."""
    with emulated(robot) as drv:
        run(drv, np.array([0, 0, 0.3, 0, 0, 0]), 0.5)
        drv.safe_stop()
        time.sleep(0.05)
        before = drv.read_state().q[2], drv.read_sensors().boom_wheel_m
        assert before[0] > 0.45
        drv.safe_stop("operator: e-stop pressed")
        t_before = drv.clock()
        drv.enable()
        assert drv.clock() >= t_before  # the controller's clock runs on
        after = drv.read_state().q[2], drv.read_sensors().boom_wheel_m
    assert after[0] == pytest.approx(before[0], abs=2e-3)
    assert after[1] == pytest.approx(before[1], abs=2e-3)


def test_a_stopped_spool_does_not_creep(robot):
    """0 rad/s has no code in the 12-bit MIT velocity field (it arrives as -v_max/4095): the
    driver carries the rounding over, so a boom told to stand still stands still."""
    from longreach.drivers.hardware.cubemars import DEFAULT_MODELS, float_to_uint, uint_to_float

    m = DEFAULT_MODELS["AK60-6"]
    assert uint_to_float(float_to_uint(0.0, -m.v_max, m.v_max, 12), -m.v_max, m.v_max, 12) == pytest.approx(
        -m.v_max / 4095, rel=1e-6)
    with emulated(robot, period_s=0.01) as drv:
        emu = drv.emulators["ak"]["d3"]
        p0 = emu.p
        run(drv, np.zeros(6), 1.0)
        assert abs(emu.p - p0) < 2e-3  # rad of spool; without the carry: -0.011 rad/s ≈ -0.011 rad
        q0 = drv.read_state().q[2]
        run(drv, np.array([0, 0, 0.001, 0, 0, 0]), 1.0)  # 1 mm/s: ~3 steps of the field
        moved = drv.read_state().q[2] - q0
    assert moved == pytest.approx(0.001 * 1.0, abs=3e-4)
