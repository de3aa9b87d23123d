"""What every emulated device with a thread of its own shares: its life cycle.

``start()`` opens the device's end of the link (``_open``: a virtual CAN bus, a pty) and
starts its thread, which first takes the enabled driver's priority (a device stands in for
one with a CPU of its own: ``priority.py``) and then serves (``_serve``) until ``stop()``;
``stop()`` ends the thread and closes the link (``_close``). A context manager, too.
"""

from __future__ import annotations

import threading


class DeviceThread:
    """Base of an emulated device: subclasses give ``thread_name``, ``_open``, ``_serve`` and ``_close``."""

    def __init__(self):
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def thread_name(self) -> str:
        raise NotImplementedError

    def _open(self) -> None:
        """Open the device's end of the link (before the thread starts)."""

    def _serve(self) -> None:
        """Answer the host until ``self._stop`` is set."""
        raise NotImplementedError

    def _close(self) -> None:
        """Close the link (after the thread ended)."""

    def _run(self) -> None:
        from ..priority import join

        join()  # a device with its own CPU: the loop's priority, not a busy process's leftovers
        self._serve()

    def start(self):
        self._open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
