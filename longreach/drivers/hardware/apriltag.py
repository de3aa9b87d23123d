"""AprilTag 36h11 poses from a camera: detection, per-tag pose, board fusion.

OpenCV's ``cv2.aruco`` finds the tags (``ArucoDetector`` with the ``DICT_APRILTAG_36h11``
dictionary and ``CORNER_REFINE_APRILTAG``) and ``solvePnP(..., SOLVEPNP_IPPE_SQUARE)``
gives each tag's pose. Tag frame (OpenCV's convention): origin at the tag centre, x to
the right and y up as the tag is printed, z out of the tag towards the viewer;
``size_m`` is the side of the black square.

A ``TagBoard`` (IDs and offsets from the robot file) fuses the visible tags into one
board pose: each tag proposes a board pose, the proposal that best fits all the tags'
corners seeds one refinement over every corner, and tags that still do not fit (a
mis-detection, a moved tag) are dropped. The driver does not filter in time: the trial
loop fuses the per-tag poses and filters them (``control.pose``), for every backend alike.

Poses are 4x4 homogeneous matrices (``kinematics.rotation``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ...errors import ConfigError
from ...kinematics.rotation import inv_pose, make_pose, pose_from_xyz_rpy, rotation_angle

log = logging.getLogger(__name__)


# ---- detection and single-tag pose ---------------------------------------------------
def tag_object_points(size_m: float) -> np.ndarray:
    """Corners in the tag frame in the order ArUco returns them (TL, TR, BR, BL)."""
    h = size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


class TagDetector:
    """``cv2.aruco.ArucoDetector`` set up for AprilTag 36h11 with AprilTag corner refinement."""

    def __init__(self, dictionary: str = "DICT_APRILTAG_36h11", **params):
        import cv2

        aruco = cv2.aruco
        if not hasattr(aruco, dictionary):
            raise ConfigError(f"unknown ArUco dictionary '{dictionary}'")
        self.dictionary = aruco.getPredefinedDictionary(getattr(aruco, dictionary))
        p = aruco.DetectorParameters()
        p.cornerRefinementMethod = aruco.CORNER_REFINE_APRILTAG
        for k, v in params.items():
            if not hasattr(p, k):
                raise ConfigError(f"unknown ArUco detector parameter '{k}'")
            setattr(p, k, v)
        self.detector = aruco.ArucoDetector(self.dictionary, p)
        # The AprilTag refinement puts pixel centres at (0.5, 0.5) where OpenCV puts them
        # at (0, 0) (AprilRobotics/apriltag#121): its corners come out half a pixel down and
        # right, which biases every pose sideways. Measured on rendered tags: +0.45 px.
        self.offset_px = 0.5 if p.cornerRefinementMethod == aruco.CORNER_REFINE_APRILTAG else 0.0

    def detect(self, image) -> dict[int, np.ndarray]:
        """{tag_id: corners (4, 2) px} of the tags seen in a grey or BGR image.

        A dict of corners (what ``emulators.camera.ProjectedTags`` delivers instead of an
        image) is taken as already detected."""
        import cv2

        if isinstance(image, dict):
            return {int(i): np.asarray(c, dtype=float).reshape(4, 2) for i, c in image.items()}
        img = np.asarray(image)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        corners, ids, _ = self.detector.detectMarkers(img)
        if ids is None:
            return {}
        out = {}
        for c, i in zip(corners, ids.ravel()):
            out.setdefault(int(i), np.asarray(c, dtype=float).reshape(4, 2) - self.offset_px)
        return out


def tag_pose(corners, size_m: float, K, dist=None) -> np.ndarray:
    """T_cam_tag from the four image corners (IPPE for squares)."""
    import cv2

    obj = tag_object_points(size_m)
    ok, rvec, tvec = cv2.solvePnP(obj, np.asarray(corners, dtype=float).reshape(4, 1, 2), np.asarray(K, float),
                                  None if dist is None else np.asarray(dist, float), flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        raise ValueError("solvePnP failed")
    R, _ = cv2.Rodrigues(rvec)
    return make_pose(R, tvec)


def tag_pose_candidates(corners, size_m: float, K, dist=None) -> list[np.ndarray]:
    """Both IPPE solutions (best reprojection first): a tag seen face-on is ambiguous."""
    import cv2

    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(tag_object_points(size_m), np.asarray(corners, float).reshape(4, 1, 2),
                                             np.asarray(K, float), None if dist is None else np.asarray(dist, float),
                                             flags=cv2.SOLVEPNP_IPPE_SQUARE)
    return [make_pose(cv2.Rodrigues(r)[0], t) for r, t in zip(rvecs[:n], tvecs[:n])]


# ---- boards --------------------------------------------------------------------------
@dataclass
class TagBoard:
    """Tags rigidly fixed together: {id: (side m, T_board_tag)}."""

    tags: dict[int, tuple[float, np.ndarray]]

    @classmethod
    def from_config(cls, entries, default_size_m: float | None = None) -> "TagBoard":
        """Entries like ``{id = 3, size_mm = 40, xyz_m = [0.1, 0, 0], rpy_deg = [0, 0, 0]}``."""
        tags = {}
        for e in entries:
            try:
                i = int(e["id"])
                size = float(e["size_mm"]) / 1000.0 if "size_mm" in e else float(e.get("size_m", default_size_m))
            except (KeyError, TypeError, ValueError) as exc:
                raise ConfigError(f"tag board entry {e!r}: needs id and size_mm ({exc})") from None
            tags[i] = (size, pose_from_xyz_rpy(e.get("xyz_m", [0, 0, 0]), e.get("rpy_deg", [0, 0, 0])))
        if not tags:
            raise ConfigError("tag board has no tags")
        return cls(tags)

    def object_points(self, tag_id: int) -> np.ndarray:
        size, T = self.tags[tag_id]
        p = tag_object_points(size)
        return p @ T[:3, :3].T + T[:3, 3]


@dataclass
class BoardPose:
    T_cam_board: np.ndarray
    ids: list[int]  # tags used
    per_tag: dict[int, np.ndarray] = field(default_factory=dict)  # T_cam_tag of every detected board tag
    rejected: list[int] = field(default_factory=list)
    rms_px: float = float("nan")


def _reprojection_px(T, obj, img, K, D) -> float:
    import cv2

    rvec, _ = cv2.Rodrigues(T[:3, :3])
    proj, _ = cv2.projectPoints(obj, rvec, T[:3, 3].reshape(3, 1), K, D)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))


def fuse_board(detections: dict[int, np.ndarray], board: TagBoard, K, dist=None,
               max_reprojection_px: float = 3.0) -> BoardPose | None:
    """One board pose from every visible board tag, or None when none is visible.

    Each tag's IPPE pose proposes a board pose; the proposal that best explains the
    corners of *all* tags (median per-tag reprojection error) seeds a Levenberg–Marquardt
    refinement over every corner. A seen-up-front tag's pose is ambiguous (IPPE's two
    solutions differ by a tilt), so proposals are ranked by how well they fit the other
    tags, not by their own fit. Tags whose corners stay further than
    ``max_reprojection_px`` from the fused pose (a mis-detection, a moved tag, a duplicate
    ID) are rejected and the pose refined again without them.
    """
    import cv2

    ids = [i for i in detections if i in board.tags]
    if not ids:
        return None
    Kf = np.asarray(K, float)
    D = None if dist is None else np.asarray(dist, float)
    per_tag, proposals = {}, {}
    for i in ids:
        size, T_board_tag = board.tags[i]
        try:
            T = tag_pose(detections[i], size, Kf, D)
        except (ValueError, cv2.error):
            continue
        per_tag[i] = T
        proposals[i] = T @ inv_pose(T_board_tag)
    if not proposals:
        return None
    keys = list(proposals)
    objs = {k: board.object_points(k) for k in keys}

    def tag_errors(T):
        return {k: _reprojection_px(T, objs[k], detections[k], Kf, D) for k in keys}

    def refine(T, use):
        if len(use) < 2:
            return T
        obj = np.concatenate([objs[k] for k in use])
        img = np.concatenate([detections[k] for k in use]).reshape(-1, 1, 2)
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, Kf, D, rvec, T[:3, 3].reshape(3, 1).copy())
        return make_pose(cv2.Rodrigues(rvec)[0], tvec)

    seed = min(keys, key=lambda k: np.median(list(tag_errors(proposals[k]).values())))
    err = tag_errors(proposals[seed])
    # first pass: only tags roughly consistent with the seed, so an outlier cannot pull the fit
    keep = [k for k in keys if err[k] <= 4 * max_reprojection_px] or [seed]
    for _ in range(2):
        T = refine(proposals[seed], keep)
        err = tag_errors(T)
        keep = [k for k in keys if err[k] <= max_reprojection_px] or [seed]
    rejected = [k for k in keys if k not in keep]
    # each tag's own pose: of its two IPPE solutions, the one that agrees with the board
    for k in keep:
        size, T_board_tag = board.tags[k]
        expect = T @ T_board_tag
        cands = tag_pose_candidates(detections[k], size, Kf, D)
        if cands:
            per_tag[k] = min(cands, key=lambda C: rotation_angle(C[:3, :3], expect[:3, :3]))
    obj = np.concatenate([objs[k] for k in keep])
    img = np.concatenate([detections[k] for k in keep])
    return BoardPose(T, keep, per_tag, rejected, _reprojection_px(T, obj, img, Kf, D))


# ---- the whole chain -------------------------------------------------------------------
@dataclass
class TagObservation:
    t_s: float
    tag_poses: dict[int, np.ndarray]  # {id: T_task_ee estimated from that tag alone}
    fused: np.ndarray | None  # T_task_ee from the whole board (this frame)
    ids: list[int]


class TagTracker:
    """Image → end-effector pose in the task frame.

    T_task_ee = T_task_board · T_board_tag · T_cam_tagⁱ⁻¹ · T_cam_ee, with the camera
    mounted on the end-effector (``T_ee_cam`` from the robot file) and the task frame
    fixed to the board (``T_task_board``, identity by default: the tag board *is* the task
    frame, as in the paper).
    """

    def __init__(self, K, dist, board: TagBoard, T_ee_cam=None, T_task_board=None, detector: TagDetector | None = None):
        self.K = np.asarray(K, dtype=float)
        self.dist = None if dist is None else np.asarray(dist, dtype=float)
        self.board = board
        self.T_cam_ee = inv_pose(np.eye(4) if T_ee_cam is None else np.asarray(T_ee_cam, float))
        self.T_task_board = np.eye(4) if T_task_board is None else np.asarray(T_task_board, float)
        self.detector = detector or TagDetector()

    def process(self, image, t_s: float) -> TagObservation:
        det = self.detector.detect(image)
        bp = fuse_board(det, self.board, self.K, self.dist)
        if bp is None:
            return TagObservation(t_s, {}, None, [])
        tag_poses = {}
        for i, T_cam_tag in bp.per_tag.items():
            T_board_tag = self.board.tags[i][1]
            tag_poses[i] = self.T_task_board @ T_board_tag @ inv_pose(T_cam_tag) @ self.T_cam_ee
        fused = self.T_task_board @ inv_pose(bp.T_cam_board) @ self.T_cam_ee
        return TagObservation(t_s, tag_poses, fused, bp.ids)
