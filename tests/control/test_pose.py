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


def _damped_solve_iterating(J, v, damping, threshold):
    """The damped solve as it was before its shortcut: the inverse iteration for every
    configuration (plain Python, the kernel's operations in its order)."""
    import math

    from longreach.control.task import _chol_solve, _cholesky

    chol, solve = _cholesky.py_func, _chol_solve.py_func
    N, m, n = J.shape
    out = np.empty((N, n))
    for c in range(N):
        A, L, y = np.empty((m, m)), np.empty((m, m)), np.empty(m)
        for i in range(m):
            for j in range(i + 1):
                acc = 0.0
                for k in range(n):
                    acc += J[c, i, k] * J[c, j, k]
                A[i, j] = A[j, i] = acc
        chol(A, L, m)
        x = np.array([1.0 + 0.37 * i - 0.11 * i * i for i in range(m)])
        lam_min = 0.0
        for _ in range(12):
            nrm = 0.0
            for i in range(m):
                nrm += x[i] * x[i]
            x = x / math.sqrt(nrm)
            solve(L, x, y, m)
            dot = 0.0
            for i in range(m):
                dot += x[i] * y[i]
            lam_min = 1.0 / dot if dot > 0 else 0.0
            x = y.copy()
        ratio = (math.sqrt(lam_min) if lam_min > 0 else 0.0) / threshold
        if ratio < 1.0:
            for i in range(m):
                A[i, i] += damping * damping * (1.0 - ratio * ratio)
            chol(A, L, m)
        solve(L, v[c], y, m)
        for k in range(n):
            acc = 0.0
            for i in range(m):
                acc += J[c, i, k] * y[i]
            out[c, k] = acc
    return out


def test_the_damped_solve_skips_the_iteration_only_where_it_cannot_matter():
    # the lower bound 1/‖L⁻¹‖_F² of λ_min(JJᵀ) lets the kernel skip the inverse iteration well
    # above the threshold: the same numbers to the bit as iterating everywhere, damped or not
    from longreach.control.task import damped_solve_batch

    rng = np.random.default_rng(4)
    J = rng.normal(size=(300, 6, 6)) * rng.uniform(0.05, 2.0, (300, 1, 1))
    J[::4, :, 0] *= 1e-3  # near-singular: damped
    J[1::4] *= 0.1 / np.linalg.svd(J[1::4], compute_uv=False)[:, :1, None] * rng.uniform(0.9, 1.1, (75, 1, 1))
    v = rng.normal(size=(300, 6))
    out = np.empty((300, 6))
    for damping, threshold in ((0.05, 0.1), (1e-3, 1e-2)):
        damped_solve_batch(J, v, damping, threshold, out)
        assert np.array_equal(out, _damped_solve_iterating(J, v, damping, threshold))
    smin = np.linalg.svd(J, compute_uv=False)[:, -1]
    skipped = 1.0 / (np.linalg.inv(np.linalg.cholesky(J @ J.swapaxes(1, 2))) ** 2).sum(axis=(1, 2)) > 1.01 * 0.1**2
    assert (smin < 0.1).sum() > 75 and skipped.sum() > 50  # damped ones, and the shortcut taken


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
