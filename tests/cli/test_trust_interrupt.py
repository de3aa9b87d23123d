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

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from longreach.io import load_toml

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONHASHSEED="0", PYTHONWARNINGS="ignore")  # LR_DEBUG=FILE: where each hook fired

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
                if os.environ.get("LR_DEBUG"):  # where it fired, for a test that failed
                    with open(os.environ["LR_DEBUG"], "a") as fh:
                        fh.write(f"{sys.argv[1:3]} {target_of[stage]} {args[:2]} {threading.current_thread().name}\\n")
                os.kill(os.getpid(), sig)
                if threading.current_thread() is threading.main_thread():
                    for _ in range(2000):  # Python's handler raises here, before the call
                        time.sleep(0.001)
            return real(*args, **kwargs)
        return hooked

    os_replace = os.replace
    target_of = [t for t, _ in stages]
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
                          text=True, timeout=900, preexec_fn=ctrl_c_default)


def ctrl_c_default() -> None:
    """The child takes Ctrl-C as a terminal's command does, even when the tests run where SIGINT
    is ignored (a background job of a non-interactive shell: its children inherit SIG_IGN, and
    Python then installs no KeyboardInterrupt handler)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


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


# -- loop --resume: an interrupted loop finishes as the uninterrupted one ----------------------

LOOP_SPEC = """\
[grid]
name = "loop_interrupt"
pitch_deg = [0]
length_m = [1.8]
speed_mm_s = [50]
repetitions = 2

[path]
size_m = 0.10
standoff_m = 0.278
wrist_deg = [90, 120, 0]

[controller]
fusion_tau_s = 0.5
vibration_damping = 1.0
"""


def _loop_result(d: Path) -> dict:
    """What a loop leaves, without the times it was made at: each RUN's trials and samples, the
    maps, the poses, the corrected calibration's tables and the comparison."""
    from longreach.experiments import trials as trials_io

    out = {}
    for run in ("before", "repeat", "after", "oracle"):
        t, smp = trials_io.read_run(d / run)
        out[run] = (t.sort_values("trial_id").reset_index(drop=True),
                    smp.sort_values(["trial_id", "t_s"]).reset_index(drop=True))
    for f in ("before_map.parquet", "after_map.parquet", "poses.parquet", "corrected.history.parquet"):
        # not when, nor the poses file's path (the loop's folder) and hash (its provenance's time)
        df = pd.read_parquet(d / f).drop(columns=["time_utc", "data_sha256"], errors="ignore")
        if "data_file" in df:
            df["data_file"] = df["data_file"].str.replace(f"{d.name}/", "OUT/", regex=False)
        out[f] = df
    text = json.dumps(load_toml(d / "corrected.toml"), sort_keys=True).replace(f"{d.name}/", "OUT/")
    out["corrected.toml"] = re.sub(r'"data_sha256": "[0-9a-f]*"', "", text)
    out["compare.csv"] = (d / "compare.csv").read_bytes()
    return out


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], tuple):
            assert a[k][0].equals(b[k][0]) and a[k][1].equals(b[k][1]), k
        elif isinstance(a[k], pd.DataFrame):
            assert a[k].equals(b[k]), k
        else:
            assert a[k] == b[k], k


@pytest.mark.slow
def test_loop_ctrl_c_then_crash_then_resume_is_the_uninterrupted_loop(tmp_path):
    (tmp_path / "tiny.toml").write_text(LOOP_SPEC)
    args = ["loop", "--truth", ROOT / "experiments" / "hidden_shoulder.toml", "--spec", "tiny.toml",
            "--workers", "1", "--json"]
    res = lr([*args, "--out", "clean"], tmp_path)
    assert res.returncode == 0, res.stderr
    clean = _loop_result(tmp_path / "clean")

    # Ctrl-C as the nominal grid's map is written (its 9th output): a one-line stop, the RUN kept
    interrupted(lr([*args, "--out", "L"], tmp_path, at=9), "loop")
    assert (tmp_path / "L" / "before" / "trials.parquet").is_file()
    # a crash in the resumed loop, between the corrected grid's samples and its index
    # (the 7th output after the calibration is saved: corrected.toml, its history, after/'s
    # marker, run.toml, reference, compacted samples, then the index)
    killed(lr([*args, "--out", "L", "--resume"], tmp_path, at="longreach.analysis.loop:save_calibration@1,"
              "os:replace@7", sig="SIGKILL"))
    assert (tmp_path / "L" / "after" / "samples").is_dir()
    res = lr([*args, "--out", "L", "--resume"], tmp_path)
    assert res.returncode == 0, res.stderr
    _same(_loop_result(tmp_path / "L"), clean)
    assert "Traceback" not in res.stderr

    # two workers (a side process runs the repeat and the oracle grids): a Ctrl-C from the
    # terminal (SIGINT to the whole process group) once the nominal grid's index is on disk
    two = [a if a != "1" else "2" for a in args]
    proc = subprocess.Popen([sys.executable, "-m", "longreach", *map(str, two), "--out", "W"], cwd=tmp_path,
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=ctrl_c_default)
    index = tmp_path / "W" / "before" / "trials.parquet"
    t_end = time.time() + 900  # a last guard only: the wait is for the file
    while proc.poll() is None and not index.exists() and time.time() < t_end:
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    interrupted(subprocess.CompletedProcess(proc.args, proc.returncode, "", err), "loop")
    res = lr([*two, "--out", "W", "--resume"], tmp_path)
    assert res.returncode == 0, res.stderr
    _same(_loop_result(tmp_path / "W"), clean)


# -- measure-poses: the poses measured are kept -------------------------------------------------

POSES = "[poses]\npitches_deg = [0, 30]\nlengths_m = [0.8, 1.2]\nloads_n = [0.0]\nwrists = 1\n"


def test_measure_poses_ctrl_c_keeps_the_poses_measured(tmp_path):
    (tmp_path / "design.toml").write_text(POSES)
    args = ["measure-poses", "--design", "design.toml", "--record-s", "0.2", "--json"]
    res = lr([*args, "--out", "clean.parquet"], tmp_path)
    assert res.returncode == 0, res.stderr
    clean = pd.read_parquet(tmp_path / "clean.parquet")
    assert len(clean) == 4
    # Ctrl-C as the third pose is begun: the two measured are written, the robot stopped
    res = lr([*args, "--out", "cut.parquet"], tmp_path, at="longreach.experiments.measure:_measure_one@3")
    interrupted(res, "measure-poses")
    assert "the 2 of 4 poses measured are kept in cut.parquet" in res.stderr
    cut = pd.read_parquet(tmp_path / "cut.parquet")
    assert cut.equals(clean.iloc[:2])  # the uninterrupted run's first two, to the bit
    # before any pose: nothing written
    res = lr([*args, "--out", "none.parquet"], tmp_path, at="longreach.experiments.measure:_measure_one@1")
    interrupted(res, "measure-poses")
    assert "no pose was measured" in res.stderr and not (tmp_path / "none.parquet").exists()
    # a crash as the table is written: only a temporary file, and the re-run writes it whole
    killed(lr([*args, "--out", "kill.parquet"], tmp_path, at=1, sig="SIGKILL"))
    assert "kill.parquet" not in final(tmp_path)
    assert lr([*args, "--out", "kill.parquet"], tmp_path).returncode == 0
    assert pd.read_parquet(tmp_path / "kill.parquet").equals(clean)


# -- boom-test and import-trials: one output, whole or absent -----------------------------------

def test_boom_test_ctrl_c_mid_lap_and_crash_at_the_write(tmp_path):
    args = ["boom-test", "--laps", "2", "--out", "log.parquet"]
    # mid-lap (the trial is the unit of work: a lap cut short is not kept)
    interrupted(lr(args, tmp_path, at="longreach.control.trial:_TrialLoop.record@200"), "boom-test")
    assert final(tmp_path) == [] and not temps(tmp_path)
    killed(lr(args, tmp_path, at=1, sig="SIGKILL"))
    assert final(tmp_path) == []
    res = lr(args, tmp_path)
    assert res.returncode == 0, res.stderr
    assert final(tmp_path) == ["log.parquet"] and len(pd.read_parquet(tmp_path / "log.parquet")) > 100


def test_import_trials_ctrl_c_and_crash_leave_no_partial_run(tmp_path):
    import numpy as np

    from longreach.experiments import trials as trials_io
    from longreach.experiments.tube import square_path

    ref = square_path(0.1, [0, 0, 0], "xy", 200)
    np.savetxt(tmp_path / "square_goal.csv", ref, delimiter=",")
    mapping = (ROOT / "experiments" / "giraf_grid.toml").read_text()

    (tmp_path / "m.toml").write_text(re.sub(r'reference = "[^"]*"', 'reference = "square_goal.csv"', mapping))
    logs = []
    for length in (24, 36, 48):
        logs.append(f"0722_length_{length}in_speed_2X_CONVERTED.csv")
        np.savetxt(tmp_path / logs[-1], ref[np.arange(600) % 200] + 1e-4 * length, delimiter=",")
    args = ["import-trials", *logs, "--mapping", "m.toml", "--out", "R"]
    for at in (2, 4):  # in the middle of the RUN's files, and before the folder is renamed into place
        left = set(temps(tmp_path))  # by the crash before
        interrupted(lr(args, tmp_path, at=at), "import-trials")
        assert not (tmp_path / "R").exists() and set(temps(tmp_path)) == left
        killed(lr(args, tmp_path, at=at, sig="SIGKILL"))
        assert not (tmp_path / "R").exists()
    res = lr(args, tmp_path)  # what a crash left does not stand in the way
    assert res.returncode == 0, res.stderr
    t, _ = trials_io.read_run(tmp_path / "R")
    assert len(t) == 9  # three laps of three files
