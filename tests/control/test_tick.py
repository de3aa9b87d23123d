"""The compiled servo tick is the trial loop's numpy servo (eq. 13, J† with deflection)."""

import numpy as np

from longreach.control.task import ControlGains, resolved_rates, task_twist
from longreach.control.tick import servo_rates
from longreach.kinematics.rotation import rot_exp
from longreach.physics import Arm, BoomModel
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot


def test_servo_rates_match_the_numpy_servo_to_rounding():
    robot = Robot.load()
    fast = FastArm(Arm(robot, BoomModel(end_mass=0.5, params={"gravity_bending": {"EI": robot.EI_Nm2}})))
    rng = np.random.default_rng(2)
    B = 40
    q = np.array([0.0, 0.3, 1.2, np.pi / 2, 2 * np.pi / 3, 0.0]) + rng.normal(0, 0.2, (B, 6))
    T_ee = np.tile(np.eye(4), (B, 1, 1))
    T_ee[:, :3, :3] = rot_exp(rng.normal(0, 0.3, (B, 3)))
    T_ee[:, :3, 3] = rng.normal(0, 0.05, (B, 3))
    p_ref = rng.normal(0, 0.05, (B, 3))
    p_ref[:5] += 2.0  # far off: the speed clamp acts
    v_ref = rng.normal(0, 0.02, (B, 3))
    R_ref, R_bt = rot_exp(rng.normal(0, 0.3, (B, 3))), rot_exp(rng.normal(0, 1.0, (B, 3)))
    g = ControlGains()
    v, w = task_twist(T_ee[:, :3, 3], T_ee[:, :3, :3], p_ref, v_ref, R_ref, g)
    want = resolved_rates(fast, q, (R_bt @ v[..., None])[..., 0], (R_bt @ w[..., None])[..., 0], g)
    got = servo_rates(fast, q, T_ee, p_ref, v_ref, R_ref, R_bt, g)
    scale = np.abs(want).max()
    assert scale > 0.1  # the clamp and real motion, not zeros
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * scale)
    # one configuration alone is the same row
    one = servo_rates(fast, q[7], T_ee[7], p_ref[7], v_ref[7], R_ref[7], R_bt[7], g)
    np.testing.assert_allclose(one[0], want[7], rtol=1e-9, atol=1e-12 * scale)


def test_the_compiled_path_is_the_numpy_path_bit_for_bit():
    from longreach.control import reference
    from longreach.control.reference import BatchPath, square_points

    pts = np.stack([square_points(0.1, (0.0, 0.0, -0.278)), square_points(0.04, (0.01, 0.0, -0.3), laps=1)])
    path = BatchPath(pts, [0.017, 0.08])
    rng = np.random.default_rng(3)
    t = np.concatenate([rng.uniform(-2, 30, (2, 500)), np.full((2, 1), -np.inf),
                        path.duration[:, None] * np.array([0.0, 0.25, 0.5, 1.0, 1.5])], axis=1)
    got = path.at(t), path.at(t[:, 7])
    compiled, reference._path_at = reference._path_at, None  # the numpy fallback
    try:
        want = path.at(t), path.at(t[:, 7])
    finally:
        reference._path_at = compiled
    assert compiled is not None
    for g, w in zip(got, want):
        assert np.array_equal(g[0], w[0]) and np.array_equal(g[1], w[1])
    assert np.abs(want[0][0]).max() > 0.01 and np.abs(want[0][1]).max() > 0.01  # real positions, speeds
