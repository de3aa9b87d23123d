"""The compiled tick and batch kernels agree with the numpy reference."""

import numpy as np

from longreach.kinematics import resolved_rate
from longreach.physics import Arm, BoomModel
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot


def test_fast_fk_jacobian_match_reference_with_effects():
    robot = Robot.load()
    model = BoomModel(end_mass=0.5).with_effect("shoulder_compliance", {"k": 600.0}).with_effect("beam_column")
    arm = Arm(robot, model)
    fast = FastArm(arm)
    rng = np.random.default_rng(5)
    q = rng.uniform([-1, -0.4, 0.6, -1, -1, -1], [1, 1.5, 2.9, 1, 1, 1], (300, 6))
    T, J = fast.fk_and_jacobian(q)
    T0, J0 = arm.fk_and_jacobian(q)
    assert np.abs(T[:, :3, 3] - T0[:, :3, 3]).max() < 1e-8  # 10 nm
    assert np.abs(J - J0).max() < 1e-6


def test_tick_equals_numpy_resolved_rate():
    robot = Robot.load()
    arm = Arm(robot, BoomModel(end_mass=0.5))
    fast = FastArm(arm)
    q = np.array([0.2, 0.3, 1.5, 0.1, -0.2, 0.4])
    v = np.array([0.02, -0.01, 0.015])
    p, qd = fast.tick(q, v)
    T, J = arm.fk_and_jacobian(q)
    np.testing.assert_allclose(p, T[:3, 3], atol=1e-9)
    np.testing.assert_allclose(qd, resolved_rate(J[:3], v), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(J[:3] @ qd, v, atol=1e-9)


def test_fk_jacobian_into_out_gives_the_same_numbers_in_little_more_than_the_outputs():
    import tracemalloc

    import pytest

    robot = Robot.load()
    fast = FastArm(Arm(robot, BoomModel(end_mass=0.5)))
    rng = np.random.default_rng(6)
    N = 100_000  # several blocks, the last one partial
    q = rng.uniform([-1, -0.4, 0.6, -1, -1, -1], [1, 1.5, 2.9, 1, 1, 1], (N, 6))
    T0, J0 = fast.fk_and_jacobian(q)
    T, J = np.empty((N, 4, 4)), np.empty((N, 6, 6))
    fast.fk_and_jacobian(q[:10], out=(T[:10], J[:10]))  # compiled before the measurement
    tracemalloc.start()
    got = fast.fk_and_jacobian(q, out=(T, J))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert got[0] is T and got[1] is J
    assert np.array_equal(T, T0) and np.array_equal(J, J0)  # the same kernel, row by row
    # the allocating path holds the outputs and 0.4× them in deflection terms at once;
    # into out= only one block's terms (16384 configurations, ~270 B each) are ever alive:
    # a bound that does not grow with N (at 1e6 it is 1 % of the 416 MB of outputs)
    assert peak < 300 * 16384, peak
    assert peak < 0.15 * (T.nbytes + J.nbytes), peak
    with pytest.raises(ValueError, match="out"):
        fast.fk_and_jacobian(q, out=(T[:, :3], J))


def test_fk_batch_is_fk_jac_batchs_pose_bit_for_bit():
    from longreach.kinematics.fast import fk_batch, fk_jac_batch, robot_arrays

    robot = Robot.load()
    rng = np.random.default_rng(7)
    q = rng.uniform([-1, -0.4, 0.6, -1, -1, -1], [1, 1.5, 2.9, 1, 1, 1], (500, 6))
    delta, phi = rng.normal(0, 0.02, 500), rng.normal(0, 0.02, 500)
    T0, J0 = np.empty((500, 4, 4)), np.empty((500, 6, 6))
    fk_jac_batch(*robot_arrays(robot), q, delta, phi, np.zeros((500, 6)), np.zeros((500, 6)), T0, J0)
    T = np.empty((500, 4, 4))
    fk_batch(*robot_arrays(robot), q, delta, phi, T)
    assert np.array_equal(T, T0)
    assert np.abs(T0[:, :3, 3]).max() > 0.5  # real poses


def test_fk_batch_pre_is_the_frame_times_fk_batchs_pose():
    from scipy.spatial.transform import Rotation

    from longreach.kinematics.fast import fk_batch, fk_batch_pre, robot_arrays

    robot = Robot.load()
    rng = np.random.default_rng(8)
    B, k = 100, 3
    q = rng.uniform([-1, -0.4, 0.6, -1, -1, -1], [1, 1.5, 2.9, 1, 1, 1], (B * k, 6))
    delta, phi = rng.normal(0, 0.02, B * k), rng.normal(0, 0.02, B * k)
    pre = np.tile(np.eye(4), (B, 1, 1))
    pre[:, :3, :3] = Rotation.random(B, random_state=3).as_matrix()
    pre[:, :3, 3] = rng.normal(0, 1, (B, 3))
    T = np.empty((B * k, 4, 4))
    fk_batch(*robot_arrays(robot), q, delta, phi, T)
    want = pre[:, None] @ T.reshape(B, k, 4, 4)  # trial b's frame for its k configurations
    out = np.empty((B * k, 4, 4))
    live = np.ones(B, bool)
    fk_batch_pre(*robot_arrays(robot), q, delta, phi, pre, k, live, out)
    np.testing.assert_allclose(out.reshape(B, k, 4, 4), want, rtol=0, atol=1e-14)
    assert not np.allclose(out, T, atol=1e-3)
    live[::3] = False  # retired trials: nothing computed (NaN), the others the same bits
    out2 = np.empty((B * k, 4, 4))
    fk_batch_pre(*robot_arrays(robot), q, delta, phi, pre, k, live, out2)
    out, out2 = out.reshape(B, k, 4, 4), out2.reshape(B, k, 4, 4)
    assert np.isnan(out2[~live]).all() and np.array_equal(out2[live], out[live])
