"""The compiled eq. 13 + base-frame rotation against task.task_twist and numpy's products."""

import numpy as np
from scipy.spatial.transform import Rotation

from longreach.control.task import ControlGains, task_twist
from longreach.control.twist import base_twist


def test_base_twist_is_task_twist_rotated_into_the_base_frame():
    rng = np.random.default_rng(5)
    B = 500
    g = ControlGains(kp_task=0.7, feedforward=0.9, kr_task=1.3, max_task_speed_m_s=0.05)
    R_ee = Rotation.random(B, random_state=1).as_matrix()
    R_ref = Rotation.from_rotvec(rng.normal(0, 0.3, (B, 3))).as_matrix() @ R_ee
    R_ref[0] = R_ee[0]  # no orientation error: the small-angle branch
    p_ee, p_ref = rng.normal(0, 0.05, (B, 3)), rng.normal(0, 0.05, (B, 3))
    v_ref = rng.normal(0, 0.02, (B, 3))
    R_bt = Rotation.random(B, random_state=2).as_matrix()
    extra = rng.normal(0, 0.01, (B, 3))
    v_t, w_t = task_twist(p_ee, R_ee, p_ref, v_ref, R_ref, g)
    clamped = np.linalg.norm(g.feedforward * v_ref + g.kp_task * (p_ref - p_ee), axis=1) > g.max_task_speed_m_s
    assert 0 < clamped.sum() < B  # both sides of the clamp
    want = np.concatenate([(R_bt @ (v_t + extra)[..., None])[..., 0], (R_bt @ w_t[..., None])[..., 0]], axis=1)
    out = np.empty((B, 6))
    base_twist(p_ee, R_ee, p_ref, v_ref, R_ref, R_bt, extra, g.feedforward, g.kp_task, g.max_task_speed_m_s,
               g.kr_task, out)
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-15)
    assert np.all(out[0, 3:] == 0.0)
    assert np.abs(out[:, 3:]).max() > 0.1  # the orientation errors show
