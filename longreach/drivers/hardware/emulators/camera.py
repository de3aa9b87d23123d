"""Synthetic camera: AprilTags rendered at known poses through a pinhole camera model.

``render_tags`` draws each tag with ``cv2.aruco.generateImageMarker`` and maps it into
the image with ``cv2.warpPerspective`` by the homography K·[r1 r2 t] of its pose,
supersampled (area-averaged down to the sensor) so that edges are anti-aliased the
way real optics blur them, then adds blur and sensor noise. ``SyntheticCamera``
plays the role of ``cv2.VideoCapture`` (``read() -> (ok, frame)``) for a scene whose
camera pose may change with time, with occlusion on demand. ``ProjectedTags`` is its
cheap twin: the same scene, but each "frame" is the tag corners projected through
the pinhole model with pixel noise (``{tag_id: corners (4, 2)}``, what the detector
would find), so the pose chain (IPPE, board fusion, filter) runs without the cost
of drawing and detecting images.
"""

from __future__ import annotations

import threading

import numpy as np


def render_tags(K, image_size, tags, dictionary: str = "DICT_APRILTAG_36h11", supersample: int = 4,
                noise_std: float = 2.0, blur_sigma_px: float = 0.6, background: int = 150,
                rng: np.random.Generator | int | None = None, cell_px: int = 24) -> np.ndarray:
    """Grey image (H, W) uint8 of ``tags`` = [(tag_id, size_m, T_cam_tag 4x4), …].

    ``image_size`` is (width, height). The tag frame is OpenCV's (x right, y up, z out
    of the printed face); the white quiet zone of one cell around the black border is
    drawn as part of the tag.
    """
    import cv2

    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    W, H = int(image_size[0]), int(image_size[1])
    k = int(supersample)
    Kf = np.asarray(K, dtype=float)
    # a sensor pixel's centre u is at k·(u + ½) − ½ on the supersampled grid
    Ks = Kf.copy()
    Ks[0, 0] *= k
    Ks[1, 1] *= k
    Ks[0, 1] *= k
    Ks[0, 2] = k * (Kf[0, 2] + 0.5) - 0.5
    Ks[1, 2] = k * (Kf[1, 2] + 0.5) - 0.5
    canvas = np.full((H * k, W * k), background, np.uint8)
    dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    bits = dic.markerSize + 2  # data bits + the black border
    for tag_id, size_m, T in tags:
        T = np.asarray(T, dtype=float)
        side = bits * cell_px
        marker = cv2.aruco.generateImageMarker(dic, int(tag_id), side, borderBits=1)
        m = cell_px  # quiet zone
        sheet = np.full((side + 2 * m, side + 2 * m), 255, np.uint8)
        sheet[m:m + side, m:m + side] = marker
        # sheet pixel (u, v) → tag-plane (x, y): the black square spans [−s/2, s/2]
        s = float(size_m)
        A = np.array([[s / side, 0.0, -s / 2 + (0.5 - m) * s / side],
                      [0.0, -s / side, s / 2 - (0.5 - m) * s / side],
                      [0.0, 0.0, 1.0]])
        Hm = Ks @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ A
        cv2.warpPerspective(sheet, Hm, (W * k, H * k), dst=canvas, flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_TRANSPARENT)
    img = cv2.resize(canvas, (W, H), interpolation=cv2.INTER_AREA).astype(np.float32)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    if noise_std > 0:
        img = img + rng.normal(0.0, noise_std, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_cam of a camera at ``eye`` looking at ``target`` (OpenCV camera: z forward, y down)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


class SyntheticCamera:
    """A ``VideoCapture``-like source rendering a tag board seen from ``T_board_cam(t)``."""

    def __init__(self, K, image_size, board, T_board_cam, noise_std: float = 2.0, seed: int = 0, clock=None,
                 fps: float = 15.0):
        self.K = np.asarray(K, dtype=float)
        self.image_size = tuple(image_size)
        self.board = board
        self.T_board_cam = T_board_cam if callable(T_board_cam) else (lambda t, T=np.asarray(T_board_cam): T)
        self.noise_std = noise_std
        self.rng = np.random.default_rng(seed)
        self.occluded = False
        self.opened = True
        self.clock = clock
        self.fps = float(fps)
        self._next = None
        self._lock = threading.Lock()

    def isOpened(self) -> bool:
        return self.opened

    def read(self):
        import time

        from ....kinematics.rotation import inv_pose

        if not self.opened:
            return False, None
        if self.fps > 0:  # a camera delivers frames at its rate, not as fast as asked
            now = time.monotonic()
            self._next = now if self._next is None else max(self._next + 1.0 / self.fps, now)
            time.sleep(max(0.0, self._next - now))
        t = self.clock() if self.clock else time.monotonic()
        with self._lock:
            T_cam_board = inv_pose(self.T_board_cam(t))
            tags = [] if self.occluded else [(i, size, T_cam_board @ T) for i, (size, T) in self.board.tags.items()]
            tags = [tag for tag in tags if _in_front(tag[1], tag[2])]
            img = render_tags(self.K, self.image_size, tags, noise_std=self.noise_std, rng=self.rng, supersample=2)
        return True, img

    def release(self) -> None:
        self.opened = False


def _in_front(size_m: float, T_cam_tag, min_z_m: float = 0.02) -> bool:
    """Every corner of the tag in front of the camera (a homography of a tag behind it is garbage)."""
    from ..apriltag import tag_object_points

    T = np.asarray(T_cam_tag, float)
    z = tag_object_points(size_m) @ T[:3, :3].T[:, 2] + T[2, 3]
    return bool(np.all(z > min_z_m))


class ProjectedTags(SyntheticCamera):
    """The scene of ``SyntheticCamera``, delivered as projected tag corners (no image).

    ``read() -> (True, {tag_id: corners (4, 2) px})`` with Gaussian pixel noise
    ``noise_px``; only tags whose four corners fall inside the image and face the
    camera are reported (``TagDetector.detect`` passes such a dict through).
    """

    def __init__(self, K, image_size, board, T_board_cam, noise_px: float = 0.1, seed: int = 0, clock=None,
                 fps: float = 30.0):
        super().__init__(K, image_size, board, T_board_cam, noise_std=0.0, seed=seed, clock=clock, fps=fps)
        self.noise_px = float(noise_px)

    def read(self):
        import time

        import cv2

        from ....kinematics.rotation import inv_pose
        from ..apriltag import tag_object_points

        if not self.opened:
            return False, None
        if self.fps > 0:
            now = time.monotonic()
            self._next = now if self._next is None else max(self._next + 1.0 / self.fps, now)
            time.sleep(max(0.0, self._next - now))
        t = self.clock() if self.clock else time.monotonic()
        W, H = self.image_size
        out = {}
        with self._lock:
            T_cam_board = inv_pose(self.T_board_cam(t))
            if self.occluded:
                return True, out
            for i, (size, T) in self.board.tags.items():
                T_cam_tag = T_cam_board @ T
                if not _in_front(size, T_cam_tag):
                    continue
                # facing the camera: the tag's z (out of the printed face) points back at it
                if float(T_cam_tag[:3, 2] @ T_cam_tag[:3, 3]) >= 0:
                    continue
                px, _ = cv2.projectPoints(tag_object_points(size), cv2.Rodrigues(T_cam_tag[:3, :3])[0],
                                          T_cam_tag[:3, 3].reshape(3, 1), self.K, None)
                px = px.reshape(4, 2) + self.rng.normal(0.0, self.noise_px, (4, 2))
                if np.all((px[:, 0] >= 0) & (px[:, 0] <= W - 1) & (px[:, 1] >= 0) & (px[:, 1] <= H - 1)):
                    out[int(i)] = px
        return True, out
