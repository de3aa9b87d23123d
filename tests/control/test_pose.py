"""Tag fusion and the SLERP filter (paper §IV-D) against known rotations (the rotation
helpers themselves: tests/kinematics/test_rotation.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from longreach.control.pose import PoseFilter, fuse_tags
from longreach.kinematics.rotation import IDENTITY_QUAT, matrix_from_quat


def test_fusion_averages_the_seen_tags_and_ignores_the_unseen():
    T = np.tile(np.eye(4), (2, 3, 1, 1))
    T[0, :, :3, 3] = [[0.0, 0.0, 0.0], [0.002, 0.0, 0.0], [0.004, 0.0, 0.0]]
    T[0, 0, :3, :3] = Rotation.from_rotvec([0.0, 0.0, 0.01]).as_matrix()
    T[0, 1, :3, :3] = Rotation.from_rotvec([0.0, 0.0, -0.01]).as_matrix()
    T[0, 2] = np.nan  # not seen
    T[1] = np.nan  # robot 1 saw nothing
    p, q, n = fuse_tags(T)
    assert n.tolist() == [2, 0]
    assert np.allclose(p[0], [0.001, 0, 0])
    assert np.allclose(matrix_from_quat(q[0]), np.eye(3), atol=1e-12)
    assert np.all(np.isnan(p[1]))


def test_filter_takes_the_first_measurement_then_blends_by_alpha():
    f = PoseFilter(2, alpha=0.25)
    q_id = np.array([IDENTITY_QUAT] * 2)
    f.update(np.array([[1.0, 0, 0], [np.nan] * 3]), q_id, np.array([True, False]), 0.1)
    assert np.allclose(f.p[0], [1, 0, 0]) and not f.valid[1]
    f.update(np.array([[2.0, 0, 0], [5.0, 0, 0]]), q_id, np.array([True, True]), 0.2)
    assert np.allclose(f.p[0], [1.25, 0, 0]) and np.allclose(f.p[1], [5, 0, 0])
    with pytest.raises(ValueError):
        PoseFilter(1, alpha=0.0)


def test_batched_damped_solve_follows_the_damped_pinv_law():
    from longreach.control.task import damped_solve_batch
    from longreach.kinematics import damped_pinv

    rng = np.random.default_rng(0)
    J = rng.normal(size=(60, 6, 6))
    J[::3, :, 0] *= 1e-3  # near-singular: damped
    v = rng.normal(size=(60, 6))
    out = np.empty((60, 6))
    for damping, threshold in ((0.05, 0.1), (1e-3, 1e-2)):
        damped_solve_batch(J, v, damping, threshold, out)
        ref = (damped_pinv(J, damping, threshold) @ v[..., None])[..., 0]
        assert np.allclose(out, ref, rtol=1e-4, atol=1e-6 * np.abs(ref).max())


def test_the_compiled_batch_fusion_gives_the_numpy_fusions_numbers_bit_for_bit():
    # a (B, K, 4, 4) batch goes through the compiled kernel, one more leading axis through numpy
    rng = np.random.default_rng(1)
    B, K = 2000, 4
    base = Rotation.random(B, random_state=2).as_matrix()
    T = np.zeros((B, K, 4, 4))
    T[..., 3, 3] = 1.0
    for k in range(K):
        T[:, k, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.01, (B, 3))).as_matrix() @ base
    T[..., :3, 3] = rng.normal(0, 1, (B, K, 3))
    T[rng.random((B, K)) < 0.3] = np.nan
    T[0] = np.nan  # nothing seen
    T[1, 0, :3, :3] = np.diag([1.0, -1.0, -1.0])  # Shepperd's x branch
    p, q, n = fuse_tags(T)
    p_ref, q_ref, n_ref = (a[0] for a in fuse_tags(T[None]))
    assert n.tolist() == n_ref.tolist() and 0 in n and K in n
    assert np.array_equal(p, p_ref, equal_nan=True) and np.array_equal(q, q_ref, equal_nan=True)
    assert np.all(np.isnan(p[0])) and np.all(np.isnan(q[0]))
