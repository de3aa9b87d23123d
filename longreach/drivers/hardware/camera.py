"""Frames for the tag tracker: a live ``cv2.VideoCapture`` or image files, read on a thread.

``open_source(source)``: an int (camera index) or device path → ``cv2.VideoCapture``; a
folder, a glob or a list of image files → ``ImageFiles`` (played once, in name order);
anything with ``read() -> (ok, frame)`` is used as it is (``SyntheticCamera``).
``CameraWorker`` grabs, detects and keeps the latest ``TagObservation`` so that the
100 Hz loop never waits for the camera.
"""

from __future__ import annotations

import glob
import logging
import os
import threading
from pathlib import Path

from ...errors import HardwareError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


class ImageFiles:
    """A VideoCapture-like reader over image files."""

    def __init__(self, files):
        self.files = [str(f) for f in files]
        self.i = 0

    def isOpened(self) -> bool:
        return bool(self.files)

    def read(self):
        import cv2

        if self.i >= len(self.files):
            return False, None
        img = cv2.imread(self.files[self.i], cv2.IMREAD_GRAYSCALE)
        self.i += 1
        return img is not None, img

    def release(self) -> None:
        self.i = len(self.files)


def open_source(source, width: int = 0, height: int = 0):
    import cv2

    if hasattr(source, "read"):
        return source
    if isinstance(source, (list, tuple)):
        return ImageFiles(sorted(source))
    if isinstance(source, (str, os.PathLike)):
        p = Path(source)
        if p.is_dir():
            return ImageFiles(sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES))
        if any(ch in str(source) for ch in "*?["):
            return ImageFiles(sorted(glob.glob(str(source))))
        if p.suffix.lower() in IMAGE_SUFFIXES:
            return ImageFiles([p])
    cap = cv2.VideoCapture(source)
    if not cap.isOpened():
        raise HardwareError(f"camera {source!r}: cannot open (is it plugged in, and not used by another program?)")
    if width:
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
    if height:
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
    return cap


class CameraWorker:
    """Background grab → ``TagTracker.process`` → latest observation."""

    def __init__(self, source, tracker, clock, max_failures: int = 30):
        self.source = source
        self.tracker = tracker
        self.clock = clock
        self.max_failures = max_failures
        self.latest = None
        self.last_seen_t: float | None = None  # controller time of the last frame with board tags
        self.frames = 0
        self.error: str | None = None
        self.ended = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="longreach-camera", daemon=True)

    def start(self) -> "CameraWorker":
        import atexit

        # a daemon thread still inside OpenCV at interpreter exit aborts the process
        atexit.register(self.stop)
        self._thread.start()
        return self

    def _run(self) -> None:
        from .priority import join

        join()  # the loop's priority (priority.py)
        failures = 0
        while not self._stop.is_set():
            try:
                ok, frame = self.source.read()
            except Exception as exc:
                ok, frame = False, None
                log.debug("camera read: %s", exc)
            if not ok:
                if isinstance(self.source, ImageFiles) and self.source.i >= len(self.source.files):
                    self.ended = True
                    return
                failures += 1
                if failures >= self.max_failures:
                    self.error = f"camera: {failures} frames in a row could not be read"
                    return
                self._stop.wait(0.01)
                continue
            failures = 0
            try:
                obs = self.tracker.process(frame, self.clock())
            except Exception as exc:  # a bad frame must not kill the camera
                log.warning("tag tracking failed on a frame: %s", exc)
                continue
            with self._lock:
                self.latest = obs
                self.frames += 1
                if obs.ids:
                    self.last_seen_t = obs.t_s

    def snapshot(self):
        with self._lock:
            return self.latest, self.last_seen_t

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        try:
            self.source.release()
        except Exception:
            pass
