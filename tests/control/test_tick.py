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


def _numpy_control(robot, arm, gains, max_error_m, st):
    """The trial loop's command as it was in numpy calls (before ``tick.control_batch``): the
    reference the kernel must equal bit for bit. ``st`` is changed in place as the loop's state."""
    from longreach.control.joint import BoomPI, JointVelocityControl
    from longreach.control.pose import PoseFilter
    from longreach.control.twist import base_twist

    RESET, HOLD, RUN, DONE, FAILED = range(5)
    phase, q, q_kin = st["phase"], st["q"], st["q_kin"]
    B, n = q.shape
    boom = robot.boom_joint
    filt = PoseFilter(B)
    filt.p, filt.q = st["fp"], st["fq"]
    joint = JointVelocityControl(robot, B, gains.k_joint, joints=[j for j in range(n) if j != boom])
    joint.target = st["target"]
    pi = BoomPI(B, gains.boom_kp, gains.boom_ki, gains.boom_integral_max_m, gains.boom_pi)
    pi.integral = st["integral"]
    v_cmd = np.zeros((B, n))
    reset = phase == RESET
    if reset.any():
        v_cmd[reset] = np.clip(2.0 * (st["q_start"] - q), -0.5 * robot.velocity, 0.5 * robot.velocity)[reset]
    servo = ((phase == HOLD) | (phase == RUN)) & filt.valid
    p_ref, v_ref = st["p_ref"], st["v_ref"]
    diverged = np.zeros(B, bool)
    if servo.any():
        T_ee = filt.matrix().copy()
        T_ee[:, :3, 3] = np.where(st["over"][:, None], st["p_over"], T_ee[:, :3, 3])
        err = np.linalg.norm(p_ref - T_ee[:, :3, 3], axis=1)
        run = (phase == RUN) & servo
        st["max_err"] = np.where(run, np.maximum(st["max_err"], err), st["max_err"])
        st["sum_err2"] = st["sum_err2"] + np.where(run, err**2, 0.0)
        st["n_err"] = st["n_err"] + run
        div = servo & (err > max_error_m)
        diverged |= div
        phase[div] = FAILED
        servo &= ~div
        tw = np.empty((B, 6))
        base_twist(np.ascontiguousarray(T_ee[:, :3, 3]), np.ascontiguousarray(T_ee[:, :3, :3]), p_ref, v_ref,
                   st["R_te"], st["R_bt"], st["extra"], gains.feedforward, gains.kp_task, gains.max_task_speed_m_s,
                   gains.kr_task, tw)
        qd_ref = resolved_rates(arm, q_kin, tw[:, :3], tw[:, 3:], gains, rows=servo)
        v = joint.step(qd_ref, q, 0.01)
        v[:, boom] = pi.step(qd_ref[:, boom], st["wheel_v"], 0.01)
        v_cmd[servo] = v[servo]
    bad = ~np.all(np.isfinite(v_cmd), axis=1)
    phase[bad] = FAILED
    v_cmd[(phase == DONE) | (phase == FAILED)] = 0.0
    st["target"], st["integral"] = joint.target, pi.integral
    return v_cmd, np.where(bad, 2, np.where(diverged, 1, 0))  # why a trial failed: control_batch's flags


def _loop_state(robot, B, rng):
    """B trials' loop state with every case in the first 14 rows (a batch of one: the last row)."""
    from longreach.kinematics.rotation import quat_from_matrix

    n, B_all, B = robot.n_joints, max(B, 16), B
    B, keep = B_all, B
    q = np.array([0.0, 0.3, 1.2, np.pi / 2, 2 * np.pi / 3, 0.0]) + rng.normal(0, 0.1, (B, n))
    fp = rng.normal(0, 0.05, (B, 3))
    fq = quat_from_matrix(rot_exp(rng.normal(0, 0.3, (B, 3))))
    fp[:4], fq[:4] = np.nan, np.nan  # no camera pose yet: no servo
    target = q + rng.normal(0, 0.01, (B, n))
    target[4:6] = np.nan  # never reset (the approach)
    target[6, 0] = robot.upper[0] + 0.5  # beyond a limit: clipped
    st = {"phase": rng.integers(0, 5, B), "q": q, "q_kin": q + rng.normal(0, 1e-3, (B, n)),
          "q_start": q + rng.normal(0, 0.3, (B, n)), "fp": fp, "fq": fq,
          "p_over": rng.normal(0, 0.05, (B, 3)), "over": rng.random(B) < 0.3,
          "p_ref": fp + rng.normal(0, 0.02, (B, 3)), "v_ref": rng.normal(0, 0.02, (B, 3)),
          "R_te": rot_exp(rng.normal(0, 0.3, (B, 3))), "R_bt": rot_exp(rng.normal(0, 1.0, (B, 3))),
          "extra": rng.normal(0, 0.01, (B, 3)), "max_err": rng.uniform(0, 0.05, B), "sum_err2": rng.uniform(0, 1, B),
          "n_err": rng.integers(0, 100, B).astype(float), "target": target,
          "integral": rng.uniform(-0.35, 0.35, B), "wheel_v": rng.normal(0, 0.05, B)}
    st["phase"][7:9] = 2  # running, far off the path: diverged
    st["fp"][7:9] = st["p_ref"][7:9] + 0.3
    st["over"][7:9] = False
    st["p_ref"][10:14] += 2.0  # the speed clamp
    st["phase"][10:14] = 2
    return {key: (v[B - keep:] if isinstance(v, np.ndarray) else v) for key, v in st.items()}


def test_the_compiled_command_is_the_numpy_command_bit_for_bit():
    from longreach.control.tick import FAILED, control_batch, table_args

    robot = Robot.load()
    rng = np.random.default_rng(11)
    for model, pi_on in ((BoomModel(end_mass=0.5, params={"gravity_bending": {"EI": robot.EI_Nm2}}), True),
                         (None, False)):  # with a boom model and PI; rigid and no wheel
        fast = FastArm(Arm(robot, model))
        g = ControlGains(boom_pi=pi_on, max_task_speed_m_s=0.05)
        for B in (1, 40, 375):
            st = _loop_state(robot, B, rng)
            if B == 1:
                st["phase"][:], st["fp"][0], st["fq"][0] = 2, st["p_ref"][0] + 0.01, [0.0, 0.0, 0.0, 1.0]
            k = {key: (v.copy() if isinstance(v, np.ndarray) else v) for key, v in st.items()}
            want, why = _numpy_control(robot, fast, g, 0.15, st)
            err, flag, got = np.empty(B), np.empty(B, np.int64), np.empty((B, robot.n_joints))
            control_batch(*table_args(fast), k["phase"], k["q"], k["q_kin"], k["q_start"], -0.5 * robot.velocity,
                          0.5 * robot.velocity, k["fp"], k["fq"], k["p_over"], k["over"], k["p_ref"], k["v_ref"],
                          k["R_te"], k["R_bt"], k["extra"], g.feedforward, g.kp_task, g.max_task_speed_m_s, g.kr_task,
                          g.damping, g.threshold, 0.15, k["max_err"], k["sum_err2"], k["n_err"], robot.lower,
                          robot.upper, 0.01, g.k_joint, np.arange(robot.n_joints) != robot.boom_joint, k["target"],
                          pi_on, k["wheel_v"], k["integral"], g.boom_kp, g.boom_ki, g.boom_integral_max_m, err,
                          flag, got)
            assert np.array_equal(got, want)
            assert np.array_equal(k["phase"], st["phase"]) and np.array_equal(flag, why)
            for key in ("max_err", "sum_err2", "n_err", "target", "integral"):
                assert np.array_equal(k[key], st[key], equal_nan=True), key
            if B > 1:  # every branch was taken: servo, approach, idle, diverged, clamped
                assert (np.abs(want) > 1e-3).any(axis=1).sum() > B // 4
                assert (st["phase"] == FAILED).sum() >= 2 and np.all(flag[7:9] == 1)
