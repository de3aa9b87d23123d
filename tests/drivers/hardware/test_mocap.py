"""NatNet frames → task-frame gripper positions, checked against the authors' converted files."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from longreach.drivers.hardware.emulators.natnet import FakeNatNetClient
from longreach.drivers.hardware.mocap import MocapConfig, MocapStream
from longreach.errors import HardwareError
from longreach.robot import Robot


def stream(fake, robot_file, clock):
    cfg = MocapConfig.from_table(Robot.load(robot_file).extra["hardware"]["mocap"] | {"server": "fake"})
    return MocapStream(cfg, clock, lambda _c: fake).start()


def test_live_frames_reproduce_the_authors_conversion(giraf, robot_file):
    raw = pd.read_csv(giraf / "grid/raw_optitrack/0722_length_48in_speed_6X.csv")
    truth = np.loadtxt(giraf / "grid/processed/0722_length_48in_speed_6X_CONVERTED.csv", delimiter=",")
    fake = FakeNatNetClient()
    t = [0.0]
    s = stream(fake, robot_file, lambda: t[0])
    got, pending = [], None
    for row in raw.itertuples(index=False):
        body = (int(row.rigid_body_id), (row.x, row.y, row.z), (row.qx, row.qy, row.qz, row.qw))
        if body[0] == 6:
            pending = body
        elif pending is not None:  # a gripper sample with the next table sample: one NatNet frame
            t[0] += 1 / 120
            fake.push([body, pending], row.timestamp)
            p, _ = s.read(t[0])
            got.append(p[-1])
            pending = None
    got = np.array(got)
    assert got.shape == truth.shape
    assert np.abs(got - truth).max() < 1e-6
    rec = s.recording()
    assert len(rec) == 2 * len(truth) and list(rec.columns[:3]) == ["t_s", "timestamp", "rigid_body_id"]


def test_dropout_and_untracked_bodies(robot_file):
    fake = FakeNatNetClient()
    t = [0.0]
    s = stream(fake, robot_file, lambda: t[0])
    with pytest.raises(HardwareError, match="mocap dropout.*since start"):
        s.read(0.0)
    fake.push([(10, (0, 0, 0), (0, 0, 0, 1)), (6, (0.1, 0.2, 0.3), (0, 0, 0, 1))])
    p, ts = s.read(0.1)
    assert np.allclose(p, [[0.1113, 0.3663, -0.237]]) and list(ts) == [0.0]
    assert s.read(0.1) == (None, None)  # nothing new, but not yet a dropout
    t[0] = 1.0
    with pytest.raises(HardwareError, match="mocap dropout.*for 1000 ms"):
        s.read(1.0)


def test_no_server_and_silent_server(robot_file):
    cfg = MocapConfig.from_table({"server": ""})
    with pytest.raises(HardwareError, match="no server configured"):
        MocapStream(cfg, lambda: 0.0).start()
    cfg = MocapConfig.from_table({"server": "fake", "connect_timeout_s": 0.05})
    with pytest.raises(HardwareError, match="did not answer"):
        MocapStream(cfg, lambda: 0.0, lambda _c: FakeNatNetClient(answer=False)).start()


def test_base_frame_from_a_body_on_the_robot_base():
    """frame = "base": p_base = B · T_body⁻¹ · p_gripper, whatever the world frame of Motive."""
    from longreach.kinematics.rotation import make_pose, quat_from_matrix, rotation_rpy

    R_body = rotation_rpy(0.1, -0.2, 0.7)
    T_body = make_pose(R_body, [1.0, -0.5, 0.2])  # the base body somewhere in Motive's world
    B = make_pose(rotation_rpy(0.0, 0.0, np.pi / 2), [0.05, 0.0, -0.1])  # base frame ← body frame
    table = {"server": "fake", "gripper_body": 6, "table_body": 10, "base_body": 3,
             "base_from_body_rows": B[:3, :3].tolist(), "base_from_body_m": B[:3, 3].tolist()}
    cfg = MocapConfig.from_table(table, frame="base")
    assert cfg.base_given and cfg.reference_body == 3
    p_base = np.array([1.2, 0.3, 0.8])  # where the gripper really is, in the robot base frame
    p_world = T_body @ np.linalg.inv(B) @ np.r_[p_base, 1.0]
    fake = FakeNatNetClient()
    s = MocapStream(cfg, lambda: 0.0, lambda _c: fake).start()
    fake.push([(3, tuple(T_body[:3, 3]), tuple(quat_from_matrix(R_body))), (6, tuple(p_world[:3]), (0, 0, 0, 1)),
               (10, (9.0, 9.0, 9.0), (0, 0, 0, 1))])
    p, _ = s.read(0.0)
    assert np.allclose(p[-1], p_base, atol=1e-9)
    # the task frame of the same stream still comes from the table body
    assert MocapConfig.from_table(table).reference_body == 10
    with pytest.raises(Exception, match="frame must be"):
        MocapConfig.from_table(table, frame="world")


def test_the_real_robot_needs_the_base_transform_for_base_frame_mocap(robot_file):
    from longreach.drivers.hardware import HardwareRobot
    from longreach.errors import ConfigError

    robot = Robot.load(robot_file)
    with pytest.raises(ConfigError, match="base_from_body"):
        HardwareRobot(robot, mocap=True, mocap_server="192.0.2.1", mocap_frame="base")
