"""Atomic outputs, ownership of outputs, run locks and provenance.

Every output is written to a temporary file in the destination folder and renamed
into place, so a crash or Ctrl-C never leaves a half-written file behind. The
temporary file gets the mode a plain ``open()`` would have given it (0666 less the
umask: 0644 with the usual 022), not ``mkstemp``'s private 0600, so a figure or a
table is readable by a colleague or a web server as any other file of theirs.

The toolkit removes or replaces an existing output only when it is its own
(:func:`is_own`): a directory carrying the marker file :data:`MARKER` (written by
:func:`mark_dir` with the command and version that made it), or a parquet file whose
metadata names longreach as its writer, or a TOML file that starts with the
toolkit's header. :func:`claim_output` is the one check a command makes before it
writes ``--out``. A directory a run writes is locked (:class:`RunLock`): a second
run on the same directory is refused while the first one lives.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import hashlib
import json
import logging
import os
import sys
import tempfile
import threading
from pathlib import Path
from typing import Iterator

from .. import __version__
from ..errors import ConfigError

log = logging.getLogger(__name__)

MARKER = ".longreach-run"  # in every directory the toolkit made (a RUN, a loop's folder)
LOCK = ".longreach-lock"  # while a run writes its directory: the writer's PID
_umask_lock = threading.Lock()


def current_umask() -> int:
    """The process umask (read without changing it where /proc allows)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _umask_lock:  # os.umask can only be read by setting it: put it back at once
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def normal_mode(path: str | os.PathLike, directory: bool = False) -> None:
    """Give ``path`` the mode ``open()``/``mkdir()`` would have: 0666/0777 less the umask."""
    os.chmod(path, (0o777 if directory else 0o666) & ~current_umask())


def make_temp_dir(prefix: str, dir: str | os.PathLike) -> Path:
    """``tempfile.mkdtemp`` with a normal mode (not 0700), for a directory renamed into place."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=dir))
    normal_mode(tmp, directory=True)
    return tmp


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        normal_mode(tmp_path)  # after the writer: whether it truncated tmp or made it anew
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def ctrl_c_held() -> Iterator[None]:
    """Hold a Ctrl-C back until the block has ended, then raise it: outputs written together (a
    calibration and its history, a truth and its grid spec) are then both written or, if the
    block failed, as far as it got — never one of them cut off by the user's interrupt. A
    SIGTERM the command line takes as a Ctrl-C (``io.stops``) is held the same way. Outside
    the main thread (no signal handler to swap) the block runs as it is."""
    import signal

    from . import stops

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list = []

    def hold(signum, frame):
        stops.note(signum)
        came.append(signum)

    old = {sig: signal.signal(sig, hold) for sig in stops.signals()}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    if came:
        raise KeyboardInterrupt


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def provenance(inputs: list[str | os.PathLike] | None = None, **parameters) -> dict:
    """What made an output: command line, version, time, input hashes, parameters."""
    hashes = {}
    for p in inputs or []:
        p = Path(p)
        if p.is_file():
            hashes[str(p)] = file_sha256(p)
    return {
        "tool": "longreach",
        "version": __version__,
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "inputs": hashes,
        "parameters": parameters,
    }


# ---- what is the toolkit's own ---------------------------------------------------------------

def mark_dir(path: str | os.PathLike, kind: str) -> Path:
    """Write the marker that makes directory ``path`` the toolkit's own (``kind``: the
    command that made it, e.g. ``run-grid``); kept if already there."""
    marker = Path(path) / MARKER
    if not marker.is_file():
        info = {"tool": "longreach", "kind": kind, "version": __version__,
                "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
                "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        atomic_write_text(marker, json.dumps(info, indent=1) + "\n")
    return marker


def dir_marker(path: str | os.PathLike) -> dict | None:
    """The marker of directory ``path`` (None: not the toolkit's own)."""
    marker = Path(path) / MARKER
    try:
        info = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return info if isinstance(info, dict) and info.get("tool") == "longreach" else None


def _own_file(path: Path) -> bool:
    suffix = path.suffix.lower()
    try:
        if suffix in (".parquet", ".pq"):
            import pyarrow.parquet as pq

            return b"longreach" in (pq.read_schema(path).metadata or {})
        if suffix == ".toml":
            with open(path, "rb") as fh:
                return fh.read(64).startswith(b"# longreach")
    except Exception:  # unreadable, not parquet at all …: not something we wrote
        return False
    return False


def is_own(path: str | os.PathLike) -> bool:
    """Did the toolkit write ``path``? A directory with the marker, a parquet file whose
    metadata names longreach, a TOML file with the toolkit's header. Anything else
    (a CSV, a PNG, a folder without the marker) cannot be told apart from a user's file."""
    path = Path(path)
    if path.is_symlink():
        return False
    if path.is_dir():
        return dir_marker(path) is not None
    return path.is_file() and _own_file(path)


def claim_output(path: str | os.PathLike, overwrite: bool = False, option: str = "--out",
                 directory: bool = False) -> Path:
    """Check before writing ``path`` that nothing of the user's is replaced.

    A missing path is fine. An existing one is replaced only when ``overwrite`` and it
    is the toolkit's own (:func:`is_own`); an existing file where a directory is
    wanted, or the reverse, is always refused. Raises ``ConfigError`` naming ``option``.
    """
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        if path.parent.exists() and not path.parent.is_dir():
            raise ConfigError(f"{option} {path}: {path.parent} is a file, not a folder")
        return path
    if directory and not path.is_dir():
        raise ConfigError(f"{option} {path}: exists and is not a folder")
    if not directory and path.is_dir():
        raise ConfigError(f"{option} {path}: is a folder; name a file")
    if directory and not any(path.iterdir()):
        return path  # an empty folder holds nothing to lose
    if not is_own(path):
        what = "folder" if directory else "file"
        raise ConfigError(f"{option} {path}: exists and is not a {what} longreach wrote; it is never replaced "
                          f"(choose another {option})")
    if not overwrite:
        raise ConfigError(f"{option} {path}: exists; pass --overwrite to replace it, or choose another {option}")
    return path


# ---- one writer per run directory ------------------------------------------------------------

class RunLock:
    """An exclusive lock on a run directory while a run writes it (``with RunLock(dir):``).

    ``flock`` on ``DIR/.longreach-lock`` holding the writer's PID: the kernel drops the
    lock when the writer dies however it dies (SIGKILL included), so a lock file left
    by a dead writer is taken over (with a warning naming its PID) and a live writer's
    lock is refused with a ``ConfigError``. The file is removed on release.
    """

    def __init__(self, run_dir: str | os.PathLike, what: str = "run"):
        self.path = Path(run_dir) / LOCK
        self.what = what
        self._fd: int | None = None

    def acquire(self) -> "RunLock":
        import fcntl

        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError as exc:
                raise ConfigError(f"{self.path.parent}: cannot write in this folder ({exc.strerror}); "
                                  "choose another --out") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _read_pid(fd)
                if exc.errno not in (errno.EAGAIN, errno.EACCES):  # a filesystem without locks
                    log.warning("%s: cannot lock (%s): nothing stops a second run from writing it too",
                                self.path.parent, exc.strerror)
                    self._fd = fd
                    return self
                os.close(fd)
                who = f" (PID {holder})" if holder else ""
                raise ConfigError(f"{self.path.parent}: another {self.what}{who} is writing this folder; "
                                  f"wait for it to end, or choose another --out") from None
            # the file may have been removed by the previous holder between our open and our
            # lock: a lock on an unlinked file locks nothing, so start again on the new one
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            stale = _read_pid(fd)
            if stale and stale != os.getpid():
                log.warning("%s: taking over the lock of %s PID %d, which is no longer running",
                            self.path.parent, self.what, stale)
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self._fd = fd
            return self

    def holder(self) -> int | None:
        """The PID of a live run holding this lock (0 if it wrote none yet), else None; changes nothing."""
        import fcntl

        try:
            fd = os.open(self.path, os.O_RDWR)
        except OSError:
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return _read_pid(fd) or 0
        else:
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        finally:
            os.close(fd)

    def refuse_if_held(self) -> None:
        pid = self.holder()
        if pid is not None:
            who = f" (PID {pid})" if pid else ""
            raise ConfigError(f"{self.path.parent}: another {self.what}{who} is writing this folder; "
                              f"wait for it to end, or choose another --out")

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)  # still holding the lock: nobody else has it
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 32).decode(errors="replace").strip()
        return int(text) if text else None
    except (OSError, ValueError):
        return None
