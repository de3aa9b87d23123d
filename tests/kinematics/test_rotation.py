"""The one rotation module against scipy's Rotation (the reference, x, y, z, w like ours)
and against the (w, x, y, z) code it replaced, bit for bit where the grid depends on it."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from longreach.kinematics.rotation import (
    IDENTITY_QUAT, average_quaternions, board_frame, compose, inv_pose, make_pose, matrix_from_quat,
    pose_from_position_quat, pose_from_xyz_rpy, quat_from_matrix, quat_mean, rot_exp, rot_log, rotation_angle, rotation_rpy, slerp,
)


def test_quaternions_are_scipys_order_and_round_trip():
    R = Rotation.random(500, random_state=3).as_matrix()
    q = quat_from_matrix(R)
    assert np.allclose(matrix_from_quat(q), R, atol=1e-12)
    ref = Rotation.from_matrix(R).as_quat()  # scalar last
    ref *= np.sign(ref[:, 3:])
    assert np.allclose(q, ref, atol=1e-12) and np.all(q[:, 3] >= 0)
    assert np.allclose(matrix_from_quat(np.asarray(IDENTITY_QUAT)), np.eye(3))
    assert np.allclose(matrix_from_quat(2.0 * q[:3], normalise=True), R[:3], atol=1e-12)


def test_batched_over_leading_axes():
    R = Rotation.random(24, random_state=1).as_matrix().reshape(2, 3, 4, 3, 3)
    q = quat_from_matrix(R)
    assert q.shape == (2, 3, 4, 4)
    assert np.allclose(q[1, 2, 3], quat_from_matrix(R[1, 2, 3]))


def test_slerp_matches_scipys_slerp_and_takes_the_short_arc():
    r = Rotation.from_rotvec([[0.1, -0.2, 0.3], [0.5, 0.4, -0.1]])
    q0, q1 = quat_from_matrix(r.as_matrix())
    s = Slerp([0.0, 1.0], r)
    for t in (0.0, 0.25, 0.5, 1.0):
        assert np.allclose(matrix_from_quat(slerp(q0, q1, t)), s([t]).as_matrix()[0], atol=1e-12)
        assert np.allclose(slerp(q0, -q1, t), slerp(q0, q1, t), atol=1e-15)
    qb = slerp(np.stack([q0, q0]), np.stack([q1, q0]), np.array([0.5, 0.5]))  # batch, one pair identical
    assert np.allclose(qb[1], q0)


def test_means_of_close_rotations_are_the_middle_one():
    qs = quat_from_matrix(np.stack([rotation_rpy(0, 0, a) for a in (-0.1, 0.1)]))
    assert np.allclose(matrix_from_quat(average_quaternions(qs)), np.eye(3), atol=1e-12)
    qs[1] *= -1  # either sign of the same rotation
    assert np.allclose(matrix_from_quat(quat_mean(qs, [1.0, 1.0])), np.eye(3), atol=1e-12)
    assert np.all(np.isnan(quat_mean(qs, [0.0, 0.0])))


def test_log_exp_are_scipys_rotation_vectors():
    v = np.array([[0.3, -0.2, 0.1], [0.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    assert np.allclose(rot_log(Rotation.from_rotvec(v).as_matrix()), v, atol=1e-9)
    assert np.allclose(rot_exp(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-12)
    assert np.allclose(rotation_angle(np.eye(3), rot_exp(v)), np.linalg.norm(v, axis=1))


def test_rpy_is_scipys_extrinsic_xyz():
    rpy = np.array([[0.1, -0.2, 0.7], [1.0, 0.3, -2.0]])
    ref = Rotation.from_euler("xyz", rpy).as_matrix()
    assert np.allclose(rotation_rpy(*rpy[0]), ref[0], atol=1e-14)
    assert np.allclose(rotation_rpy(*rpy.T), ref, atol=1e-14)
    T = pose_from_xyz_rpy([1, 2, 3], np.degrees(rpy[0]))
    assert np.allclose(T[:3, :3], ref[0]) and np.allclose(T[:3, 3], [1, 2, 3])


def test_inverse_and_compose_of_homogeneous_transforms():
    rng = np.random.default_rng(0)
    T = make_pose(Rotation.random(10, random_state=2).as_matrix(), rng.normal(size=(10, 3)))
    assert np.allclose(compose(T, inv_pose(T)), np.eye(4), atol=1e-12)
    assert np.allclose(inv_pose(T), np.linalg.inv(T), atol=1e-12)
    assert np.allclose(compose(T[0], T[1], T[2]), T[0] @ T[1] @ T[2])


def test_board_frame_faces_the_camera_at_the_standoff():
    T = make_pose(rotation_rpy(0.3, -0.4, 1.0), [0.5, 0.1, 0.9])
    B = board_frame(T, [0.0, 0.0, 1.0], 0.278)
    assert np.allclose(B[:3, 2], T[:3, 2]) and np.allclose(B[:3, :3].T @ B[:3, :3], np.eye(3))
    assert np.allclose(B[:3, 3], T[:3, 3] + 0.278 * T[:3, 2])
    assert abs(np.linalg.det(B[:3, :3]) - 1) < 1e-12
    along = board_frame(T, T[:3, 2], 0.278)  # the boom along the camera axis: x = the ee's x
    assert np.allclose(along[:3, 0], T[:3, 0])


def _old_mat_to_quat(R):  # the replaced control/pose.mat_to_quat, (w, x, y, z), verbatim
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-300)) * 2
    r21, r12, r02, r20, r10, r01 = R[..., 2, 1], R[..., 1, 2], R[..., 0, 2], R[..., 2, 0], R[..., 1, 0], R[..., 0, 1]
    q0 = np.stack([s / 4, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s], -1)
    q1 = np.stack([(r21 - r12) / s, s / 4, (r01 + r10) / s, (r02 + r20) / s], -1)
    q2 = np.stack([(r02 - r20) / s, (r01 + r10) / s, s / 4, (r12 + r21) / s], -1)
    q3 = np.stack([(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, s / 4], -1)
    q = np.select([k[..., None] == 0, k[..., None] == 1, k[..., None] == 2], [q0, q1, q2], q3)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def _old_slerp(q0, q1, t):
    t = np.asarray(t, float)[..., None]
    d = (q0 * q1).sum(-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-9
    safe = np.where(near, 1.0, sin)
    a = np.where(near, 1 - t, np.sin((1 - t) * theta) / safe)
    b = np.where(near, t, np.sin(t * theta) / safe)
    out = a * q0 + b * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def test_bit_identical_to_the_scalar_first_code_it_replaced():
    R = Rotation.random(4000, random_state=5).as_matrix()
    xyzw = [1, 2, 3, 0]  # (w, x, y, z) → (x, y, z, w)
    old = _old_mat_to_quat(R)
    assert np.array_equal(quat_from_matrix(R), old[:, xyzw])
    q0, q1 = old[:2000], old[2000:]
    t = np.random.default_rng(1).uniform(0, 1, 2000)
    assert np.array_equal(slerp(q0[:, xyzw], q1[:, xyzw], t), _old_slerp(q0, q1, t)[:, xyzw])


def test_pose_from_a_streamed_position_and_quaternion():
    r = Rotation.from_rotvec([0.2, -0.1, 0.4])
    T = pose_from_position_quat([1.0, 2.0, 3.0], 3.0 * r.as_quat())  # not unit: normalised
    assert np.allclose(T[:3, :3], r.as_matrix(), atol=1e-12) and np.allclose(T[:3, 3], [1, 2, 3])
