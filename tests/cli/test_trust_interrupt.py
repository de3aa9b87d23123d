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
    import importlib, os, signal, sys, threading, time
    sig = getattr(signal, os.environ["LR_SIG"])
    stages = [(t.rpartition("@")[0], int(t.rpartition("@")[2])) for t in os.environ["LR_AT"].split(",")]
    state, lock = {"stage": 0, "calls": 0}, threading.Lock()

    def wrap(stage, real):
        def hooked(*args, **kwargs):
            if real is os_replace and "__pycache__" in str(args[1]):
                return real(*args, **kwargs)  # numba's kernel cache: not an output
            with lock:
                fire = False
                if state["stage"] == stage:
                    state["calls"] += 1
                    if state["calls"] == stages[stage][1]:
                        state["stage"], state["calls"] = stage + 1, 0
                        fire = stage + 1 == len(stages)
            if fire:
                os.kill(os.getpid(), sig)
                if threading.current_thread() is threading.main_thread():
                    for _ in range(2000):  # Python's handler raises here, before the call
                        time.sleep(0.001)
            return real(*args, **kwargs)
        return hooked

    os_replace = os.replace
    for i, (target, _) in enumerate(stages):
        mod, _, attr = target.partition(":")
        owner = importlib.import_module(mod)
        *path, name = attr.split(".")
        for p in path:
            owner = getattr(owner, p)
        setattr(owner, name, wrap(i, getattr(owner, name)))
    sys.argv = ["longreach", *sys.argv[1:]]
    from longreach.cli import main
    main()
""")


def lr(args, cwd: Path, at: int | str | None = None, sig: str = "SIGINT") -> subprocess.CompletedProcess:
    """``longreach ARGS`` in ``cwd``; ``at``: ``sig`` just before the ``at``-th output rename,
    or (``"module:function@N,…"``) before the Nth call of the last function, counted once
    the stages before it have been reached."""
    if at is None:
        at = "os:replace@0"
    elif isinstance(at, int):
        at = f"os:replace@{at}"
    env = dict(ENV, LR_AT=at, LR_SIG=sig)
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


# -- route: the hooks that ended are kept ------------------------------------------------------

PRIMITIVE = "x,y,z\n" + "".join(f"{-0.36 + 0.001 * i:.4f},-0.057,{-0.222 + 0.0005 * i:.4f}\n" for i in range(60))


def _run(path: Path):
    from longreach.experiments import trials as trials_io

    trials, samples = trials_io.read_run(path)
    return trials.set_index("trial_id"), samples


def test_route_ctrl_c_keeps_the_hooks_that_ended(tmp_path):
    (tmp_path / "prim.csv").write_text(PRIMITIVE)
    args = ["route", "--primitive", "prim.csv", "--extrapolate", "--out", "R", "--json"]
    clean = tmp_path / "clean"
    clean.mkdir()
    (clean / "prim.csv").write_text(PRIMITIVE)
    res = lr(args, clean)
    assert res.returncode == 0, res.stderr
    ct, cs = _run(clean / "R")
    assert sorted(ct.index) == ["hook_1", "hook_2", "hook_3", "hook_4"]

    # between hooks 2 and 3, and in the middle of hook 2 (its 50th control tick)
    for name, at, ended, failed in [
            ("between", "longreach.control.trial:run_trials@3", ["hook_1", "hook_2"], None),
            ("during", "longreach.control.trial:run_trials@2,longreach.control.trial:_TrialLoop.record@50",
             ["hook_1"], "hook_2")]:
        d = tmp_path / name
        d.mkdir()
        (d / "prim.csv").write_text(PRIMITIVE)
        res = lr(args, d, at=at)
        interrupted(res, "route")
        assert f"the {len(ended)} hook trial(s) that ended are kept in R" in res.stderr
        t, smp = _run(d / "R")
        assert sorted(t.index) == sorted(ended + ([failed] if failed else []))
        for h in ended:  # what ended is the uninterrupted run's, to the bit
            assert t.loc[h, "status"] == ct.loc[h, "status"]
            a = smp[smp.trial_id == h].reset_index(drop=True)
            b = cs[cs.trial_id == h].reset_index(drop=True)
            assert a.equals(b), h
        if failed:
            assert t.loc[failed, "status"] == "failed" and "interrupted" in t.loc[failed, "reason"]
        assert not temps(d)

    # a crash while the RUN is written: no RUN (only temporary files), and the re-run is whole
    d = tmp_path / "crash"
    d.mkdir()
    (d / "prim.csv").write_text(PRIMITIVE)
    killed(lr(args, d, at=1, sig="SIGKILL"))
    assert not (d / "R").exists()
    res = lr(args, d)
    assert res.returncode == 0, res.stderr
    t, smp = _run(d / "R")
    assert t.equals(ct) and smp.equals(cs)
