"""Rotations and rigid poses: the one place in longreach that knows a quaternion's layout.

**Quaternion order: (x, y, z, w)**, scalar last — scipy's ``Rotation.as_quat()`` order,
ROS's and NatNet's; unit quaternions with w ≥ 0 where a function picks the sign.
Poses are 4x4 homogeneous matrices ``T = [[R, t], [0, 1]]`` (``T_a_b`` maps b-frame
coordinates to a). Every function takes leading batch axes (``R`` is ``(…, 3, 3)``,
``q`` is ``(…, 4)``, ``T`` is ``(…, 4, 4)``) and returns new arrays.

The functions are hand-written numpy, not scipy's ``Rotation``/``Slerp``, because the
grid runs must stay bit-identical to the (w, x, y, z) code these replace (sums over a
quaternion's components run scalar part first, as before) and scipy's conversions differ
in the last bits. Measured in the controller's tick (B = 75, ``make bench``
bench_rotation): scipy converts matrices ↔ quaternions 1.2–1.9x faster, ours SLERPs
pairs 5x faster; importing this module costs no scipy. scipy stays the reference the
tests check against.
"""

from __future__ import annotations

import numpy as np

IDENTITY_QUAT = (0.0, 0.0, 0.0, 1.0)  # (x, y, z, w)


def _dot(a, b) -> np.ndarray:
    """⟨a, b⟩ over the last axis (…), summed w, x, y, z (the order the grid's numbers came from)."""
    return a[..., 3] * b[..., 3] + a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _normalised(q) -> np.ndarray:
    return q / np.sqrt(_dot(q, q))[..., None]


def quat_from_matrix(R) -> np.ndarray:
    """Rotation matrices (…, 3, 3) → unit quaternions (…, 4) (x, y, z, w), w ≥ 0 (Shepperd)."""
    R = np.asarray(R, float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-300)) * 2
    r21, r12, r02, r20, r10, r01 = R[..., 2, 1], R[..., 1, 2], R[..., 0, 2], R[..., 2, 0], R[..., 1, 0], R[..., 0, 1]
    q0 = np.stack([(r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, s / 4], -1)  # largest: w
    q1 = np.stack([s / 4, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s], -1)  # x
    q2 = np.stack([(r01 + r10) / s, s / 4, (r12 + r21) / s, (r02 - r20) / s], -1)  # y
    q3 = np.stack([(r02 + r20) / s, (r12 + r21) / s, s / 4, (r10 - r01) / s], -1)  # z
    q = np.select([k[..., None] == 0, k[..., None] == 1, k[..., None] == 2], [q0, q1, q2], q3)
    q = _normalised(q)
    return np.where(q[..., 3:] < 0, -q, q)


def matrix_from_quat(q, normalise: bool = False) -> np.ndarray:
    """Unit quaternions (…, 4) (x, y, z, w) → rotation matrices (…, 3, 3).

    ``normalise=True`` for quaternions from outside (a motion-capture stream)."""
    q = np.asarray(q, float)
    if normalise:
        q = _normalised(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def slerp(q0, q1, t) -> np.ndarray:
    """Spherical linear interpolation from q0 to q1 (…, 4) by fraction t (…), shortest arc."""
    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    t = np.asarray(t, float)[..., None]
    d = _dot(q0, q1)[..., None]
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-9
    safe = np.where(near, 1.0, sin)
    a = np.where(near, 1 - t, np.sin((1 - t) * theta) / safe)
    b = np.where(near, t, np.sin(t * theta) / safe)
    return _normalised(a * q0 + b * q1)


def quat_mean(Q, weights) -> np.ndarray:
    """Weighted chordal mean of quaternions (…, K, 4) with weights (…, K) → (…, 4).

    Signs are aligned to the first quaternion of positive weight; exact for one, the
    chordal mean for close ones; NaN where every weight is 0."""
    Q = np.asarray(Q, float)
    w = np.asarray(weights, float)[..., None]
    first = np.argmax(w[..., 0] > 0, axis=-1)
    ref = np.take_along_axis(Q, first[..., None, None], -2)
    sign = np.where(_dot(Q, ref)[..., None] < 0, -1.0, 1.0)
    qs = (Q * sign * w).sum(-2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return _normalised(qs)


def average_quaternions(qs, weights=None) -> np.ndarray:
    """Weighted mean rotation of quaternions (N, 4) (Markley: dominant eigenvector of Σ w q qᵀ), w ≥ 0."""
    qs = np.asarray(qs, dtype=float).reshape(-1, 4)
    w = np.ones(len(qs)) if weights is None else np.asarray(weights, dtype=float)
    vals, vecs = np.linalg.eigh(np.einsum("n,ni,nj->ij", w, qs, qs))
    q = vecs[:, -1]
    return q if q[3] >= 0 else -q


def rot_log(R) -> np.ndarray:
    """Rotation vectors (…, 3) of rotation matrices (…, 3, 3) (any angle below π)."""
    R = np.asarray(R, float)
    v = 0.5 * np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.linalg.norm(v, axis=-1, keepdims=True)  # sin θ
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)[..., None]  # cos θ
    ang = np.arctan2(s, c)
    small = s < 1e-12
    return np.where(small, v, v * ang / np.where(small, 1.0, s))


def rot_exp(w) -> np.ndarray:
    """Rotation matrices (…, 3, 3) of rotation vectors w (…, 3) (Rodrigues)."""
    w = np.asarray(w, float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    small = th < 1e-12
    ths = np.where(small, 1.0, th)
    A = np.where(small, 1.0, np.sin(ths) / ths)
    Bc = np.where(small, 0.5, (1 - np.cos(ths)) / ths**2)
    return np.eye(3) + A * K + Bc * (K @ K)


def rotation_angle(R_a, R_b) -> np.ndarray:
    """Angle (rad) of R_aᵀ R_b (…)."""
    R = np.swapaxes(np.asarray(R_a), -1, -2) @ np.asarray(R_b)
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def rotation_rpy(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll), radians (scipy's extrinsic ``"xyz"``); scalars → (3, 3)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    R = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                  [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                  [-sp, cp * sr, cp * cr]])
    return np.moveaxis(R, (0, 1), (-2, -1)) if R.ndim > 2 else R


# ---- homogeneous transforms ----------------------------------------------------------------
def make_pose(R, t) -> np.ndarray:
    """T (…, 4, 4) from rotations R (…, 3, 3) and translations t (…, 3)."""
    R = np.asarray(R, float)
    t = np.asarray(t, float).reshape(R.shape[:-2] + (3,))
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose_from_position_quat(p, q) -> np.ndarray:
    """T from a position (…, 3) and a quaternion (…, 4) from outside (normalised here)."""
    return make_pose(matrix_from_quat(q, normalise=True), p)


def pose_from_xyz_rpy(xyz_m, rpy_deg) -> np.ndarray:
    """T from a position (m) and roll/pitch/yaw (degrees), as the robot file writes poses."""
    r = np.radians(np.asarray(rpy_deg, dtype=float))
    return make_pose(rotation_rpy(*r), np.asarray(xyz_m, dtype=float))


def inv_pose(T) -> np.ndarray:
    """Inverses of homogeneous transforms (…, 4, 4): [[Rᵀ, −Rᵀt], [0, 1]]."""
    T = np.asarray(T, float)
    out = np.zeros_like(T)
    R = T[..., :3, :3]
    out[..., :3, :3] = R.swapaxes(-1, -2)
    out[..., :3, 3] = -(R.swapaxes(-1, -2) @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def compose(*Ts) -> np.ndarray:
    """T₁·T₂·…·Tₙ, broadcasting the batch axes."""
    out = np.asarray(Ts[0], float)
    for T in Ts[1:]:
        out = out @ np.asarray(T, float)
    return out


def board_frame(T_base_ee, boom_axis, standoff_m: float) -> np.ndarray:
    """Tag board (task frame) facing the camera: z = camera axis, x = boom axis in the board plane.

    The end-effector sits at task (0, 0, −standoff) and looks along task +z. Where the
    boom is along the camera axis, x is the end-effector's x axis instead.
    """
    T_base_ee = np.asarray(T_base_ee, float)
    zt = T_base_ee[..., :3, 2]
    b = np.asarray(boom_axis, float)
    xt = b - (b * zt).sum(-1, keepdims=True) * zt
    bad = np.linalg.norm(xt, axis=-1, keepdims=True) < 1e-6
    xt = np.where(bad, T_base_ee[..., :3, 0], xt)
    xt = xt / np.linalg.norm(xt, axis=-1, keepdims=True)
    yt = np.cross(zt, xt)
    out = np.zeros(T_base_ee.shape)
    out[..., :3, 0], out[..., :3, 1], out[..., :3, 2] = xt, yt, zt
    out[..., :3, 3] = T_base_ee[..., :3, 3] + standoff_m * zt
    out[..., 3, 3] = 1.0
    return out
