"""An in-process stand-in for ``natnet.NatNetClient`` (no network): it plays rigid-body
frames to the registered handlers, from a pose function of time or pushed by hand.

Frames look like the natnet package's: ``frame.rigid_bodies`` of objects with
``id_num``, ``pos`` (x, y, z), ``rot`` (qx, qy, qz, qw), ``tracking_valid``, and
``frame.suffix.timestamp``. ``pause()`` stops the stream (a dropout).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from types import SimpleNamespace


@dataclass(frozen=True)
class RigidBody:
    id_num: int
    pos: tuple
    rot: tuple
    tracking_valid: bool = True


class _Event:
    def __init__(self):
        self.handlers = []

    def call(self, *args):
        for h in list(self.handlers):
            h(*args)


class FakeNatNetClient:
    def __init__(self, bodies=None, rate_hz: float = 120.0, answer: bool = True):
        """``bodies(t) -> [(id, (x, y, z), (qx, qy, qz, qw)), …]`` or None (push frames yourself)."""
        self.bodies = bodies
        self.rate_hz = float(rate_hz)
        self.answer = answer
        self.on_data_frame_received_event = _Event()
        self.paused = False
        self.frames_sent = 0
        self._stop = threading.Event()
        self._thread = None
        self.connected = False

    def connect(self, timeout: float = 5.0) -> None:
        if not self.answer:
            time.sleep(min(timeout, 0.05))
            raise TimeoutError()
        self.connected = True

    def run_async(self) -> None:
        if self.bodies is None or self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="fake-natnet", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from ..priority import join

        join()  # Motive runs on its own computer: the loop's priority here
        t0 = time.monotonic()
        while not self._stop.wait(1.0 / self.rate_hz):
            if not self.paused:
                self.push(self.bodies(time.monotonic() - t0), time.monotonic() - t0)

    def push(self, bodies, timestamp: float = 0.0) -> None:
        frame = SimpleNamespace(rigid_bodies=tuple(RigidBody(int(i), tuple(p), tuple(q)) for i, p, q in bodies),
                                suffix=SimpleNamespace(timestamp=float(timestamp)))
        self.frames_sent += 1
        self.on_data_frame_received_event.call(frame)

    def pause(self, on: bool = True) -> None:
        self.paused = on

    def shutdown(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        self.connected = False
