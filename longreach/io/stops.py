"""Stops from outside the command: a Ctrl-C (SIGINT) and a termination (SIGTERM: ``timeout``,
systemd, ``docker stop``, a cancelled CI or batch job).

The command line takes SIGTERM as a Ctrl-C (:func:`take_sigterm`, at its start): the signal
raises ``KeyboardInterrupt`` where a Ctrl-C would, so every path that keeps finished work on
a Ctrl-C keeps it on a SIGTERM too, and the places that hold a Ctrl-C back (``ctrl_c_held``,
the pool's start) hold both (:func:`signals`). Only the last line differs:
:func:`outcome` is ("terminated", 143) once a SIGTERM came, else ("interrupted", 130).
A library caller (a notebook, a test) keeps Python's defaults: nothing here is installed on
import.
"""

from __future__ import annotations

import os
import signal
import threading

TERMINATED_EXIT = 128 + signal.SIGTERM  # 143: what a shell reports for a process ended by SIGTERM
INTERRUPTED_EXIT = 128 + signal.SIGINT  # 130

_came = {"sigterm": False, "pid": None}


def _on_sigterm(signum, frame) -> None:
    if os.getpid() != _came["pid"]:
        # a forked child (a pool's worker, the loop's side process) inherits the handler: it
        # ends at a SIGTERM as by default (its parent's terminate, the group's signal) — its
        # parent is the one that keeps the finished work and says so
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        return
    _came["sigterm"] = True
    raise KeyboardInterrupt


def take_sigterm() -> None:
    """From now on a SIGTERM to this process is a Ctrl-C that says "terminated". Left alone
    where SIGTERM was ignored by whoever started the process (its choice), and outside the
    main thread (no handler can be set there)."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        _came["pid"] = os.getpid()
        signal.signal(signal.SIGTERM, _on_sigterm)


def signals() -> tuple[int, ...]:
    """The signals this process takes as a Ctrl-C: SIGINT, and SIGTERM once taken (not in a
    forked child, which inherits the handler but ends at a SIGTERM)."""
    taken = signal.getsignal(signal.SIGTERM) is _on_sigterm and os.getpid() == _came["pid"]
    return (signal.SIGINT, signal.SIGTERM) if taken else (signal.SIGINT,)


def note(signum: int) -> None:
    """A held-back stop came (a handler that only notes it): remember a SIGTERM's."""
    if signum == signal.SIGTERM:
        _came["sigterm"] = True


def outcome() -> tuple[str, int]:
    """How a stopped command ends: ("terminated", 143) after a SIGTERM, else ("interrupted", 130)."""
    return ("terminated", TERMINATED_EXIT) if _came["sigterm"] else ("interrupted", INTERRUPTED_EXIT)


def worker_start() -> None:
    """A worker process's start-up (its parent handles stops: it keeps what finished and ends
    the workers): a Ctrl-C is ignored, a SIGTERM (the parent's ``terminate``, or the group's
    from a scheduler) ends it as the default does — a forked worker would otherwise inherit
    :func:`take_sigterm`'s handler and die of it with a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})  # a SIGTERM held: it ends here
