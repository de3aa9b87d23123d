"""A crash or a Ctrl-C mid-run loses no finished work and leaves nothing half-written.

Each long-running writer command runs in a subprocess whose ``os.replace`` (the rename that
puts every output of the toolkit in place, ``io.files.atomic_path``) is wrapped: at its Nth
call the process first sends itself SIGINT (a Ctrl-C) or SIGKILL (a crash). The point of
interruption is so fixed by what has been written, not by a time: the test waits for
nothing and means the same on a loaded machine. Then:

- SIGINT: exit 130, one line on stderr "longreach CMD: interrupted…", no traceback;
- at a final path there is either nothing or a whole output (temporary files, named
  ``.NAME.*.tmp``, may stay after a SIGKILL, and the next run neither minds nor keeps them);
- the finished work is kept, and ``--resume``/a re-run completes to the uninterrupted result.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from longreach.io import load_toml

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONHASHSEED="0", PYTHONWARNINGS="ignore")

HOOK = textwrap.dedent("""
    import os, signal, sys, threading, time
    at, sig = int(os.environ["LR_AT"]), getattr(signal, os.environ["LR_SIG"])
    real, calls, lock = os.replace, [0], threading.Lock()
    def replace(src, dst, *args, **kwargs):
        if "__pycache__" in str(dst):  # numba's kernel cache: not an output
            return real(src, dst, *args, **kwargs)
        with lock:
            calls[0] += 1
            n = calls[0]
        if n == at:
            os.kill(os.getpid(), sig)
            if threading.current_thread() is threading.main_thread():
                for _ in range(2000):  # Python's handler raises here, before the rename
                    time.sleep(0.001)
        return real(src, dst, *args, **kwargs)
    os.replace = replace
    sys.argv = ["longreach", *sys.argv[1:]]
    from longreach.cli import main
    main()
""")


def lr(args, cwd: Path, at: int | None = None, sig: str = "SIGINT") -> subprocess.CompletedProcess:
    """``longreach ARGS`` in ``cwd``; with ``at``: ``sig`` just before its ``at``-th output rename."""
    env = dict(ENV, LR_AT=str(at or 0), LR_SIG=sig)
    return subprocess.run([sys.executable, "-c", HOOK, *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)


def interrupted(res, cmd: str) -> None:
    """What a Ctrl-C must give: exit 130 and one line naming the command, no traceback."""
    assert res.returncode == 130, (res.returncode, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"longreach {cmd}: interrupted"), res.stderr
    assert "Traceback" not in res.stderr


def killed(res) -> None:
    assert res.returncode == -signal.SIGKILL, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr


def final(folder: Path) -> list[str]:
    """The files at final paths below ``folder`` (not the temporary ``.NAME.*.tmp`` of a write)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")
                  if p.is_file() and not (p.name.startswith(".") and p.name.endswith(".tmp")))


def temps(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(".*.tmp")]


@pytest.fixture(scope="module")
def deflection(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("defl")
    res = lr(["simulate", "deflection", "hidden_shoulder", "--out", d / "defl.csv"], d)
    assert res.returncode == 0, res.stderr
    return d / "defl.csv"


# -- a calibration and its history: both or neither -------------------------------------------

def test_calibrate_ei_save_ctrl_c_and_crash(tmp_path, deflection):
    args = ["calibrate-ei", deflection, "--save", "cal.toml"]
    clean = tmp_path / "clean"
    clean.mkdir()
    assert lr(args, clean).returncode == 0
    assert final(clean) == ["cal.history.parquet", "cal.toml"]

    # a Ctrl-C while the calibration is written: it and its history are written whole, then it stops
    for at in (1, 2):
        d = tmp_path / f"int{at}"
        d.mkdir()
        interrupted(lr(args, d, at=at), "calibrate-ei")
        assert final(d) == ["cal.history.parquet", "cal.toml"] and not temps(d)
        assert load_toml(d / "cal.toml") == load_toml(clean / "cal.toml")
        assert len(pd.read_parquet(d / "cal.history.parquet")) == 1

    # a crash before the first rename: nothing at a final path; the re-run is whole
    d = tmp_path / "kill1"
    d.mkdir()
    killed(lr(args, d, at=1, sig="SIGKILL"))
    assert final(d) == []
    assert lr(args, d).returncode == 0
    assert final(d) == ["cal.history.parquet", "cal.toml"]
    assert load_toml(d / "cal.toml") == load_toml(clean / "cal.toml")
    assert len(pd.read_parquet(d / "cal.history.parquet")) == 1

    # a crash while replacing a calibration that has a history: the old one is as it was
    before = {p: (d / p).read_bytes() for p in final(d)}
    killed(lr(args, d, at=1, sig="SIGKILL"))
    assert {p: (d / p).read_bytes() for p in final(d)} == before
