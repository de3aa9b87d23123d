"""Camera intrinsics from chessboard views (OpenCV), and their calibration file.

``calibrate_chessboard(images, board=(8, 5), square_m=9.56e-3)`` finds the inner corners
of every view (``findChessboardCorners`` then ``cornerSubPix``), calibrates the pinhole
+ radial/tangential model with ``calibrateCamera`` and reports the RMS reprojection
error in pixels, overall and per view. Views whose error is far above the others (a
blurred frame, a corner grid found in the wrong order) are dropped one at a time and
the calibration redone (``reject_factor``; 0 keeps every view), so one bad frame
cannot spoil the intrinsics; the dropped files are named in the result.

File format (TOML, written atomically)::

    [camera]
    image_size = [640, 480]
    K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    dist = [k1, k2, p1, p2, k3]
    rms_px = 0.44
    [camera.board]  ...          # what it was calibrated on
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DataError, FitError
from ..io import load_toml, save_toml

log = logging.getLogger(__name__)


@dataclass
class CameraCalibration:
    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]  # (width, height)
    rms_px: float = float("nan")
    per_view_px: dict[str, float] = field(default_factory=dict)
    used: list[str] = field(default_factory=list)
    rejected: dict[str, str] = field(default_factory=dict)  # file -> why
    board: tuple[int, int] = (0, 0)
    square_m: float = 0.0
    K_std: np.ndarray | None = None  # standard deviations of fx, fy, cx, cy

    def to_dict(self) -> dict:
        d = {"image_size": list(self.image_size), "K": self.K.tolist(), "dist": self.dist.ravel().tolist(),
             "rms_px": float(self.rms_px)}
        if self.board != (0, 0):
            d["board"] = {"inner_corners": list(self.board), "square_mm": self.square_m * 1e3,
                          "views_used": len(self.used), "views_rejected": sorted(self.rejected)}
        return d

    def summary(self) -> dict:
        """The numbers a user looks at (what ``calibrate-camera --json`` prints)."""
        out = {"rms_px": float(self.rms_px), "fx_px": float(self.K[0, 0]), "fy_px": float(self.K[1, 1]),
               "cx_px": float(self.K[0, 2]), "cy_px": float(self.K[1, 2]), "dist": self.dist.ravel().tolist(),
               "image_size": list(self.image_size), "n_views": len(self.used), "per_view_px": self.per_view_px,
               "rejected": self.rejected, "K": self.K.tolist()}
        if self.K_std is not None:
            out["K_std_px"] = {k: float(v) for k, v in zip(("fx", "fy", "cx", "cy"), self.K_std)}
        return out


def parse_board(text: str) -> tuple[int, int]:
    """'8x5' → (8, 5) inner corners."""
    try:
        a, b = text.lower().replace("×", "x").split("x")
        cols, rows = int(a), int(b)
    except ValueError:
        raise ConfigError(f"--board '{text}': give inner corners as COLSxROWS, e.g. 8x5") from None
    if cols < 2 or rows < 2:
        raise ConfigError(f"--board '{text}': a chessboard needs at least 2x2 inner corners")
    if cols > MAX_BOARD or rows > MAX_BOARD:  # 100000x100000 asked for 112 GiB of corner points
        raise ConfigError(f"--board '{text}': more than {MAX_BOARD} inner corners a side; count the inner corners "
                          "of the printed board (COLSxROWS, e.g. 8x5)")
    return cols, rows


MAX_BOARD = 100  # inner corners a side: no chessboard a camera resolves has more


def board_points(board: tuple[int, int], square_m: float) -> np.ndarray:
    cols, rows = board
    obj = np.zeros((cols * rows, 3), np.float32)
    obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    return obj


def find_corners(gray, board: tuple[int, int]) -> np.ndarray | None:
    import cv2

    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, corners = cv2.findChessboardCorners(gray, board, flags=flags)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    # the search window must stay inside one square: half a square side, at most 5 px
    c = corners.reshape(-1, 2)
    spacing = float(np.median(np.linalg.norm(np.diff(c[: board[0]], axis=0), axis=1)))
    win = int(max(2, min(5, spacing // 4)))
    return cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), crit)


def _calibrate(obj, img, size):
    import cv2

    rms, K, dist, rvecs, tvecs, std_in, _, per_view = cv2.calibrateCameraExtended(obj, img, size, None, None)
    return rms, K, dist, std_in.ravel()[:4], per_view.ravel()


def calibrate_chessboard(images, board=(8, 5), square_m: float = 9.56e-3, reject_factor: float = 3.0,
                         min_views: int = 3) -> CameraCalibration:
    """Intrinsics from chessboard image files (paths) or arrays."""
    import cv2

    if square_m <= 0:
        raise ConfigError(f"square size must be positive, got {square_m * 1e3:g} mm")
    names, obj, img, rejected = [], [], [], {}
    size = None
    pattern = board_points(board, square_m)
    for k, item in enumerate(images):
        if isinstance(item, (str, os.PathLike)):
            name = str(item)
            if not Path(name).is_file():
                raise DataError(f"{name}: no such image file")
            gray = cv2.imread(name, cv2.IMREAD_GRAYSCALE)
            if gray is None:
                raise DataError(f"{name}: not an image OpenCV can read")
        else:
            name = f"image[{k}]"
            gray = np.asarray(item)
            if gray.ndim == 3:
                gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
        here = (gray.shape[1], gray.shape[0])
        if size is None:
            size = here
        elif here != size:
            raise DataError(f"{name}: image is {here[0]}x{here[1]}, the others are {size[0]}x{size[1]}")
        c = find_corners(gray, board)
        if c is None:
            rejected[name] = "no chessboard found"
            log.info("%s: no %dx%d chessboard found", name, *board)
            continue
        names.append(name)
        obj.append(pattern)
        img.append(c.astype(np.float32))
    if len(names) < min_views:
        raise FitError(f"only {len(names)} of {len(names) + len(rejected)} images show a {board[0]}x{board[1]} "
                       f"chessboard; need at least {min_views} (check --board: inner corners, COLSxROWS)")
    rms, K, dist, std, per_view = _calibrate(obj, img, size)
    while reject_factor > 0 and len(names) > max(min_views, 5):
        worst = int(np.argmax(per_view))
        if per_view[worst] <= reject_factor * np.median(per_view):
            break
        rejected[names[worst]] = f"reprojection error {per_view[worst]:.2f} px (> {reject_factor:g}x the median)"
        del names[worst], obj[worst], img[worst]
        rms, K, dist, std, per_view = _calibrate(obj, img, size)
    return CameraCalibration(K=K, dist=dist.ravel(), image_size=tuple(int(v) for v in size), rms_px=float(rms),
                             per_view_px={n: float(e) for n, e in zip(names, per_view)}, used=names,
                             rejected=rejected, board=tuple(board), square_m=float(square_m), K_std=std)


def save_camera_calibration(path, cal: CameraCalibration, header: str = "") -> None:
    """Write the intrinsics into the [camera] table of ``path``, keeping the file's other
    tables (a robot or calibration file saved into is updated, not replaced)."""
    data = load_toml(path) if Path(path).is_file() else {}
    data["camera"] = cal.to_dict()
    save_toml(path, data, header=header or "Camera intrinsics (longreach calibrate-camera)")


def camera_from_dict(d: dict, where: str = "") -> CameraCalibration:
    try:
        K = np.asarray(d["K"], dtype=float)
        dist = np.asarray(d.get("dist", [0, 0, 0, 0, 0]), dtype=float)
        size = tuple(int(v) for v in d.get("image_size", (0, 0)))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: camera intrinsics need K (3x3) and dist ({exc})") from None
    if K.shape != (3, 3):
        raise ConfigError(f"{where}: camera K must be 3x3, got shape {K.shape}")
    return CameraCalibration(K=K, dist=dist, image_size=size, rms_px=float(d.get("rms_px", float("nan"))))


def load_camera_calibration(path) -> CameraCalibration:
    from ..io.schema import validate

    data = load_toml(path)
    if "camera" not in data:
        raise ConfigError(f"{path}: no [camera] table (write one with `longreach calibrate-camera --save`)")
    validate("camera", {"camera": data["camera"]}, path)  # the file may be a robot file holding [camera]
    return camera_from_dict(data["camera"], str(path))
