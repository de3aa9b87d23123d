"""The compiled camera frame against the 4 × 4 homogeneous-transform version it replaced
(written out here with scipy's rotation vectors, independently of the kernel)."""

import math

import numpy as np
from scipy.spatial.transform import Rotation

from longreach.kinematics.camera import camera_frame


def _hom(R, p):
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, p, 1.0
    return T


def _reference(T_task_cam, tag_xy, nom_xy, rot, pos, occluded, fov_deg):
    B, nt = tag_xy.shape[:2]
    T_task_tag = _hom(np.tile(np.eye(3), (B, nt, 1, 1)), np.concatenate([tag_xy, np.zeros((B, nt, 1))], -1))
    T_cam_tag = np.linalg.inv(T_task_cam)[:, None] @ T_task_tag
    pc = T_cam_tag[..., :3, 3]
    in_view = (pc[..., 2] > 0) & (pc[..., 2] >= np.linalg.norm(pc, axis=-1) * math.cos(math.radians(fov_deg / 2)))
    est = T_cam_tag.copy()
    est[..., :3, :3] = Rotation.from_rotvec(rot.reshape(-1, 3)).as_matrix().reshape(B, nt, 3, 3) @ T_cam_tag[..., :3, :3]
    est[..., :3, 3] += pos
    T_nom = _hom(np.tile(np.eye(3), (B, nt, 1, 1)), np.concatenate([np.broadcast_to(nom_xy, (B, nt, 2)),
                                                                    np.zeros((B, nt, 1))], -1))
    poses = T_nom @ np.linalg.inv(est)
    poses[~(in_view & ~occluded)] = np.nan
    return poses


def test_camera_frame_is_the_homogeneous_transform_chain_with_the_field_of_view_and_occlusion():
    rng = np.random.default_rng(3)
    B, nt, fov = 40, 4, 60.0
    # the camera 0.3–0.5 m in front of the board, looking at it (z towards the board), tilted
    R_look = Rotation.from_euler("x", 180, degrees=True).as_matrix()
    R = Rotation.from_rotvec(rng.normal(0, 0.4, (B, 3))).as_matrix() @ R_look
    p = np.column_stack([rng.normal(0, 0.05, B), rng.normal(0, 0.05, B), rng.uniform(0.3, 0.5, B)])
    T_task_cam = _hom(R, p)
    nom = np.array([[-0.09, -0.09], [0.09, -0.09], [0.09, 0.09], [-0.09, 0.09]])
    tag_xy = nom[None] + rng.normal(0, 1e-3, (B, nt, 2))
    rot = rng.normal(0, 5e-3, (B, nt, 3))
    rot[0, 0] = 0.0  # the small-angle branch
    pos = rng.normal(0, 1e-3, (B, nt, 3))
    occluded = rng.random((B, nt)) < 0.2
    out = np.empty((B, nt, 4, 4))
    camera_frame(T_task_cam, tag_xy, nom, rot, pos, occluded, math.cos(math.radians(fov / 2)), out)
    ref = _reference(T_task_cam, tag_xy, nom, rot, pos, occluded, fov)
    seen = ~np.isnan(ref[..., 0, 0])
    assert np.array_equal(seen, ~np.isnan(out[..., 0, 0]))
    assert 0 < (~seen & ~occluded).sum() and seen.sum() > B  # some out of view, most seen
    assert np.all(np.isnan(out[~seen]))
    np.testing.assert_allclose(out[seen], ref[seen], rtol=0, atol=1e-12)
    assert not np.allclose(out[seen][:, :3, 3], _hom(R, p)[np.nonzero(seen)[0]][:, :3, 3], atol=1e-4)  # noise shows
