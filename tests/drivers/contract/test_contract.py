"""Every backend keeps the RobotDriver contract: the same tests over sim, emulated and toy."""

from __future__ import annotations

import numpy as np
import pytest

from longreach.drivers import RobotDriver, open_robot, registry
from longreach.errors import ConfigError, HardwareError

from .conftest import NEEDS_DEVICES, OPEN

BACKENDS = list(OPEN)


@pytest.fixture(params=BACKENDS)
def name(request):
    return request.param


def make(name, robot, **kw):
    return open_robot(name, robot, **{**OPEN[name], **kw})


def test_every_registered_backend_is_in_the_suite():
    names = registry.backend_names()
    assert "toy" in names  # found through the entry point alone
    assert set(names) - NEEDS_DEVICES == set(OPEN), names


def test_capabilities_are_declared_with_their_types(name):
    cls = registry.driver_class(name)
    assert issubclass(cls, RobotDriver)
    for flag in ("supports_batch", "supports_design", "supports_payload"):
        assert isinstance(getattr(cls, flag), bool), flag
    assert isinstance(cls.file_options, tuple)
    names = cls.option_names()
    assert names is None or (isinstance(names, frozenset) and "robot" not in names)
    assert set(cls.file_options) <= (names or set(cls.file_options))


def test_command_before_enable_and_after_shutdown_is_refused(name, robot):
    drv = make(name, robot)
    with pytest.raises(HardwareError, match="before enable"):
        drv.command_velocity(np.zeros(robot.n_joints))
    drv.shutdown()
    drv.shutdown()  # idempotent
    with pytest.raises(HardwareError, match="shut down"):
        drv.enable()


def test_commands_are_clamped_checked_and_move_the_joint(name, robot):
    with make(name, robot) as drv:
        st = drv.read_state()
        assert st.q.shape == (robot.n_joints,) and np.all(np.isfinite(st.q))
        too_fast = np.zeros(robot.n_joints)
        too_fast[0] = 100.0
        sent = drv.command_velocity(too_fast)
        assert sent[0] == pytest.approx(robot.velocity[0]) and np.all(sent[1:] == 0)
        with pytest.raises(HardwareError, match="bad joint velocity"):
            drv.command_velocity(np.zeros(robot.n_joints - 1))
        with pytest.raises(HardwareError, match="bad joint velocity"):
            drv.command_velocity(np.full(robot.n_joints, np.nan))
        v = np.zeros(robot.n_joints)
        v[0] = 0.2  # rad/s on the base joint, for 50 ticks: 0.1 rad
        t0, q0 = drv.read_state().t_s, drv.read_state().q[0]
        for _ in range(50):
            drv.command_velocity(v)
            t = drv.wait_tick()
        assert t > t0
        assert drv.read_state().q[0] - q0 > 0.02  # it moved the way it was told


def test_safe_stop_names_the_fault_and_enable_starts_afresh(name, robot):
    with make(name, robot) as drv:
        drv.safe_stop("the operator pressed stop")
        drv.safe_stop()  # any number of times
        assert drv.fault == "the operator pressed stop"
        drv.enable()
        assert drv.fault is None
        drv.command_velocity(np.zeros(robot.n_joints))
        drv.wait_tick()


def test_sensors_and_trial_setup(name, robot):
    with make(name, robot) as drv:
        drv.prepare_trial(q_start=np.asarray(drv.read_state().q), task_frame=np.eye(4), seed=3)
        drv.need_camera(False)
        drv.wait_tick()
        se = drv.read_sensors()
        assert np.isfinite(se.t_s)
        for pose in se.tag_poses.values():
            assert np.shape(pose) == (4, 4)
        assert drv.ground_truth in ("mocap", "camera")


def test_a_payload_only_where_the_backend_says_it_can(name, robot):
    with make(name, robot) as drv:
        if type(drv).supports_payload:
            drv.set_payload(2.0)
        else:
            with pytest.raises(ConfigError, match="payload"):
                drv.set_payload(2.0)


def test_lockstep_batches_where_declared(name, robot):
    cls = registry.driver_class(name)
    if not cls.supports_batch:
        pytest.skip(f"{name}: no lockstep batches (the runner runs its trials one by one)")
    with make(name, robot, batch=3) as drv:
        assert drv.read_state().q.shape == (3, robot.n_joints)
        assert drv.command_velocity(np.zeros((3, robot.n_joints))).shape == (3, robot.n_joints)


def test_an_unknown_backend_is_one_line_naming_the_known_ones(robot):
    with pytest.raises(ConfigError) as exc:
        open_robot("tyo", robot)
    msg = str(exc.value)
    assert "\n" not in msg and "unknown backend 'tyo'" in msg
    for known in ("sim", "emulated", "hardware", "toy"):
        assert known in msg
