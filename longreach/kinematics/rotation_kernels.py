"""``control.pose.fuse_tags`` for a batch (B, K, 4, 4) as one compiled kernel: the compiled
twin of ``rotation.py``'s quaternion functions, in the same (x, y, z, w) order.

The same arithmetic in the same order as the numpy version (``quat_from_matrix``'s
Shepperd branches, ``quat_mean``'s sign alignment and sums over the tags, the w, x, y, z
order of ``rotation._dot``), one element at a time: the numbers are bit for bit those
of the numpy path (tests/control/test_pose.py), without its hundred array temporaries
per call — the trial loop fuses every camera frame of every trial.
"""

from __future__ import annotations

import math

import numpy as np

from .fast import _jit


@_jit
def _quat(R, q):
    """Shepperd as ``rotation.quat_from_matrix`` (before its normalisation)."""
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    c0, c1, c2, c3 = 1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22
    k, best = 0, c0
    if c1 > best:
        k, best = 1, c1
    if c2 > best:
        k, best = 2, c2
    if c3 > best:
        k, best = 3, c3
    s = math.sqrt(max(best, 1e-300)) * 2
    r21, r12, r02, r20, r10, r01 = R[2, 1], R[1, 2], R[0, 2], R[2, 0], R[1, 0], R[0, 1]
    if k == 0:
        q[0], q[1], q[2], q[3] = (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, s / 4
    elif k == 1:
        q[0], q[1], q[2], q[3] = s / 4, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s
    elif k == 2:
        q[0], q[1], q[2], q[3] = (r01 + r10) / s, s / 4, (r12 + r21) / s, (r02 - r20) / s
    else:
        q[0], q[1], q[2], q[3] = (r02 + r20) / s, (r12 + r21) / s, s / 4, (r10 - r01) / s


@_jit
def _normalise(q):
    nrm = math.sqrt(q[3] * q[3] + q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    for i in range(4):
        q[i] = q[i] / nrm


@_jit
def fuse_tags_batch(poses, p_out, q_out, n_out):
    """poses (B, K, 4, 4), NaN = not seen → p_out (B, 3), q_out (B, 4), n_out (B,) int."""
    B, K = poses.shape[0], poses.shape[1]
    Q = np.empty((K, 4))
    eye = np.eye(3)
    for b in range(B):
        n = 0
        for k in range(K):
            seen = math.isfinite(poses[b, k, 0, 0])
            n += seen
            R = poses[b, k, :3, :3] if seen else eye
            _quat(R, Q[k])
            _normalise(Q[k])
            if Q[k, 3] < 0:
                for i in range(4):
                    Q[k, i] = -Q[k, i]
        n_out[b] = n
        if n == 0:
            p_out[b, :] = np.nan
            q_out[b, :] = np.nan
            continue
        first = 0
        while not math.isfinite(poses[b, first, 0, 0]):
            first += 1
        for i in range(3):  # Σ over the tags of P·w (unseen: 0·0), from the first tag on
            acc = 0.0
            for k in range(K):
                w = 1.0 if math.isfinite(poses[b, k, 0, 0]) else 0.0
                v = (poses[b, k, i, 3] if w > 0 else 0.0) * w
                acc = v if k == 0 else acc + v
            p_out[b, i] = acc / n
        for i in range(4):  # Σ of Q·sign·w, signs aligned to the first seen tag
            acc = 0.0
            for k in range(K):
                w = 1.0 if math.isfinite(poses[b, k, 0, 0]) else 0.0
                d = (Q[k, 3] * Q[first, 3] + Q[k, 0] * Q[first, 0] + Q[k, 1] * Q[first, 1]
                     + Q[k, 2] * Q[first, 2])
                v = Q[k, i] * (-1.0 if d < 0 else 1.0) * w
                acc = v if k == 0 else acc + v
            q_out[b, i] = acc
        _normalise(q_out[b])


@_jit
def matrix_from_quat_row(q, R):
    """R (3, 3) ← ``rotation.matrix_from_quat`` of one unit quaternion q (4,) (x, y, z, w), the
    same expressions element by element; a non-finite component counts as the identity's
    (as ``PoseFilter.matrix`` does before it converts)."""
    x = q[0] if math.isfinite(q[0]) else 0.0
    y = q[1] if math.isfinite(q[1]) else 0.0
    z = q[2] if math.isfinite(q[2]) else 0.0
    w = q[3] if math.isfinite(q[3]) else 1.0
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
