"""AprilTag poses from rendered images with known poses (generateImageMarker + warpPerspective), board fusion."""

from __future__ import annotations

import numpy as np
import pytest

from longreach.drivers.hardware.apriltag import TagBoard, TagDetector, TagTracker, fuse_board, tag_pose
from longreach.kinematics.rotation import inv_pose as invert_pose, make_pose, pose_from_xyz_rpy, rotation_angle, rotation_rpy
from longreach.drivers.hardware.emulators.camera import look_at, render_tags

# the wrist camera's own intrinsics (calibrate-camera on the authors' images), 640x480
K = np.array([[682.7, 0.0, 329.7], [0.0, 681.3, 247.4], [0.0, 0.0, 1.0]])
SIZE = (640, 480)
FACING = rotation_rpy(np.pi, 0.0, 0.0)  # tag z towards the camera


def random_tag_pose(rng, z):
    R = rotation_rpy(*np.radians(rng.uniform(-35, 35, 3))) @ FACING
    t = np.array([rng.uniform(-0.12, 0.12) * z, rng.uniform(-0.08, 0.08) * z, z])
    return make_pose(R, t)


@pytest.fixture(scope="module")
def detector():
    return TagDetector()


@pytest.mark.parametrize("size_m", [0.06, 0.04])
def test_single_tag_pose_accuracy_at_working_distances(detector, size_m):
    rng = np.random.default_rng(7)
    pos_mm, rot_deg, missed = [], [], 0
    for z in np.linspace(0.25, 0.6, 24):
        T = random_tag_pose(rng, z)
        img = render_tags(K, SIZE, [(5, size_m, T)], noise_std=2.0, blur_sigma_px=0.6, rng=rng)
        det = detector.detect(img)
        if 5 not in det:
            missed += 1
            continue
        E = tag_pose(det[5], size_m, K)
        pos_mm.append(np.linalg.norm(E[:3, 3] - T[:3, 3]) * 1e3)
        rot_deg.append(np.degrees(rotation_angle(E[:3, :3], T[:3, :3])))
    assert missed == 0
    assert np.median(pos_mm) <= 1.0, np.median(pos_mm)
    assert np.median(rot_deg) <= 0.5, np.median(rot_deg)


def test_detector_corrects_the_apriltag_half_pixel_convention(detector):
    import cv2

    T = make_pose(rotation_rpy(np.pi + 0.3, 0.2, 0.1), [0.01, 0.02, 0.5])
    img = render_tags(K, SIZE, [(7, 0.06, T)], noise_std=0.0, rng=0)
    from longreach.drivers.hardware.apriltag import tag_object_points

    truth, _ = cv2.projectPoints(tag_object_points(0.06), cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, None)
    err = detector.detect(img)[7] - truth.reshape(4, 2)
    assert np.abs(err.mean(axis=0)).max() < 0.15  # no systematic half-pixel shift left
    assert np.abs(err).max() < 0.3


BOARD = TagBoard.from_config([
    {"id": 0, "size_mm": 40, "xyz_m": [-0.05, 0.05, 0]}, {"id": 1, "size_mm": 40, "xyz_m": [0.05, 0.05, 0]},
    {"id": 2, "size_mm": 40, "xyz_m": [0.05, -0.05, 0]}, {"id": 3, "size_mm": 40, "xyz_m": [-0.05, -0.05, 0],
                                                          "rpy_deg": [0, 0, 90]},
])


def board_image(T_cam_board, ids=(0, 1, 2, 3), rng=None, extra=()):
    tags = [(i, BOARD.tags[i][0], T_cam_board @ BOARD.tags[i][1]) for i in ids] + list(extra)
    return render_tags(K, SIZE, tags, noise_std=2.0, rng=rng)


def test_board_fusion_beats_single_tags_and_survives_occlusion(detector):
    rng = np.random.default_rng(11)
    fused_err, single_err = [], []
    for k in range(8):
        eye = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.35, 0.55)])
        T_board_cam = look_at(eye, [0, 0, 0], up=(0, 1, 0))
        T_cam_board = invert_pose(T_board_cam)
        img = board_image(T_cam_board, rng=rng)
        bp = fuse_board(detector.detect(img), BOARD, K)
        assert sorted(bp.ids) == [0, 1, 2, 3] and bp.rms_px < 1.0
        fused_err.append(np.linalg.norm(bp.T_cam_board[:3, 3] - T_cam_board[:3, 3]))
        for i, T_cam_tag in bp.per_tag.items():
            est = T_cam_tag @ invert_pose(BOARD.tags[i][1])
            single_err.append(np.linalg.norm(est[:3, 3] - T_cam_board[:3, 3]))
        # two tags hidden: the board pose still comes from the other two
        part = fuse_board(detector.detect(board_image(T_cam_board, ids=(1, 3), rng=rng)), BOARD, K)
        assert sorted(part.ids) == [1, 3]
        assert np.linalg.norm(part.T_cam_board[:3, 3] - T_cam_board[:3, 3]) < 2e-3
    assert np.median(fused_err) < np.median(single_err)
    assert np.median(fused_err) < 1e-3


def test_board_fusion_rejects_a_tag_that_disagrees(detector):
    T_cam_board = invert_pose(look_at([0.02, 0.01, 0.45], [0, 0, 0], up=(0, 1, 0)))
    # tag 2 is where the board says, but a second copy of tag 3 sits 8 cm off
    moved = T_cam_board @ pose_from_xyz_rpy([0.13, 0.13, 0.0], [0, 0, 90])
    img = board_image(T_cam_board, ids=(0, 1, 2), rng=1, extra=[(3, 0.04, moved)])
    bp = fuse_board(detector.detect(img), BOARD, K)
    assert bp.rejected == [3] and sorted(bp.ids) == [0, 1, 2]
    assert np.linalg.norm(bp.T_cam_board[:3, 3] - T_cam_board[:3, 3]) < 1.5e-3


def test_fuse_board_none_when_no_board_tag(detector):
    img = render_tags(K, SIZE, [(20, 0.04, make_pose(FACING, [0, 0, 0.4]))], rng=0)
    assert fuse_board(detector.detect(img), BOARD, K) is None


def test_tracker_gives_the_end_effector_in_the_task_frame(detector):
    # camera 5 cm along the end-effector's z; task frame = board frame shifted 1 m in x
    T_ee_cam = pose_from_xyz_rpy([0, 0, 0.05], [0, 0, 0])
    T_task_board = pose_from_xyz_rpy([1.0, 0, 0], [0, 0, 0])
    T_board_cam = look_at([0.03, -0.02, 0.4], [0, 0, 0], up=(0, 1, 0))
    img = board_image(invert_pose(T_board_cam), rng=4)
    tr = TagTracker(K, None, BOARD, T_ee_cam, T_task_board, detector)
    obs = tr.process(img, 0.0)
    truth = T_task_board @ T_board_cam @ invert_pose(T_ee_cam)
    assert np.linalg.norm(obs.fused[:3, 3] - truth[:3, 3]) < 2e-3
    assert sorted(obs.tag_poses) == [0, 1, 2, 3]
    # one 40 mm tag seen face-on pins its tilt only to a few degrees, and the camera sits
    # 0.4 m away: single-tag estimates scatter by centimetres, which is why the board is fused
    single = [np.linalg.norm(T[:3, 3] - truth[:3, 3]) for T in obs.tag_poses.values()]
    assert max(single) < 0.06
    assert np.linalg.norm(obs.fused[:3, 3] - truth[:3, 3]) < 0.2 * np.median(single)
