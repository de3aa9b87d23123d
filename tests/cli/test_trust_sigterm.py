"""SIGTERM (``timeout``, systemd, ``docker stop``, a cancelled CI or batch job) ends a
long-running writer command as a Ctrl-C does: the finished work is kept, nothing is
half-written at a final path, ``--resume`` finishes the work, and the command says so in one
line "longreach CMD: terminated…" with exit code 143 (128 + SIGTERM), no traceback.

The signal is sent at a fixed point of the work, never at a time: inside the command (the
``os.replace`` or function wrapper of ``test_trust_interrupt``) or, for the process group a
scheduler signals, by the test once a file it waits for is on disk.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from procs import children, group_alive
from test_trust_interrupt import PRIMITIVE, POSES, ctrl_c_default, deflection, final, lr, temps  # noqa: F401,F811 (deflection: a fixture)

from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, run_grid
from longreach.io import load_toml, save_toml
from longreach.io.files import LOCK

ENV = dict(os.environ, PYTHONHASHSEED="0", PYTHONWARNINGS="ignore")
TINY = {"grid": {"pitch_deg": [0, 90], "length_m": [0.6], "speed_mm_s": [60, 80], "repetitions": 2},
        "path": {"size_m": 0.04}, "trial": {"hold_s": 0.5}, "run": {"batch": 2}}


def terminated(res, cmd: str) -> None:
    """What a SIGTERM must give: exit 143 and one line naming the command, no traceback."""
    assert res.returncode == 143, (res.returncode, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"longreach {cmd}: terminated"), res.stderr
    assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr, res.stderr




def test_sigterm_between_a_calibration_and_its_history_writes_both(tmp_path, deflection):
    args = ["calibrate-ei", deflection, "--save", "cal.toml"]
    clean = tmp_path / "clean"
    clean.mkdir()
    assert lr(args, clean).returncode == 0
    for at in (1, 2):  # before the calibration's rename, and between it and its history's
        d = tmp_path / f"term{at}"
        d.mkdir()
        terminated(lr(args, d, at=at, sig="SIGTERM"), "calibrate-ei")
        assert final(d) == ["cal.history.parquet", "cal.toml"] and not temps(d)
        assert load_toml(d / "cal.toml") == load_toml(clean / "cal.toml")
        assert len(pd.read_parquet(d / "cal.history.parquet")) == 1


def test_sigterm_keeps_the_hooks_that_ended(tmp_path):
    (tmp_path / "prim.csv").write_text(PRIMITIVE)
    args = ["route", "--primitive", "prim.csv", "--extrapolate", "--out", "R", "--json"]
    res = lr(args, tmp_path, at="longreach.control.trial:run_trials@3", sig="SIGTERM")
    terminated(res, "route")
    assert "the 2 hook trial(s) that ended are kept in R" in res.stderr
    t, _ = trials_io.read_run(tmp_path / "R")
    assert sorted(t["trial_id"]) == ["hook_1", "hook_2"] and not temps(tmp_path)


def test_sigterm_keeps_the_poses_measured(tmp_path):
    (tmp_path / "design.toml").write_text(POSES)
    args = ["measure-poses", "--design", "design.toml", "--record-s", "0.2", "--json", "--out", "cut.parquet"]
    res = lr(args, tmp_path, at="longreach.experiments.measure:_measure_one@3", sig="SIGTERM")
    terminated(res, "measure-poses")
    assert "the 2 of 4 poses measured are kept in cut.parquet" in res.stderr
    assert len(pd.read_parquet(tmp_path / "cut.parquet")) == 2


def test_sigterm_mid_lap_writes_nothing(tmp_path):
    args = ["boom-test", "--laps", "2", "--out", "log.parquet"]
    terminated(lr(args, tmp_path, at="longreach.control.trial:_TrialLoop.record@200", sig="SIGTERM"), "boom-test")
    assert final(tmp_path) == [] and not temps(tmp_path)


# -- run-grid: serial and on worker processes; the signal to the process or to its group ---------

def _dataset(run: Path):
    trials, samples = trials_io.read_run(run)
    return (trials.sort_values("trial_id").reset_index(drop=True),
            samples.sort_values(["trial_id", "t_s"]).reset_index(drop=True))


def _n_indexed(out: Path) -> int:
    try:  # one read of one file: the writer renames a new index into place
        return len(pd.read_parquet(io.BytesIO((out / trials_io.TRIALS_FILE).read_bytes())))
    except (FileNotFoundError, OSError, ValueError):
        return 0






def _until(cond, proc, what: str, guard_s: float = 900.0) -> None:
    """Wait for ``cond()`` (a file on disk, a process started), not for a time: the guard is a
    last resort against a hang only."""
    t_end = time.time() + guard_s
    while proc.poll() is None and not cond() and time.time() < t_end:
        time.sleep(0.005)
    assert proc.poll() is None, (what, proc.communicate())
    assert cond(), what


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    d = tmp_path_factory.mktemp("grid")
    spec_file = d / "tiny.toml"
    save_toml(spec_file, TINY)
    run_grid(GridSpec.load(spec_file), d / "clean", seed=5)
    return spec_file, _dataset(d / "clean")


def _resume_to_the_end(args, out: Path, clean) -> None:
    done = subprocess.run([sys.executable, "-m", "longreach", *args, "--resume"], capture_output=True, text=True,
                          timeout=900, env=ENV)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    a, b = _dataset(out), clean
    assert a[0].equals(b[0]) and a[1].equals(b[1])  # bit-identical to the uninterrupted run
    assert not list(out.rglob("*.tmp")) and not (out / LOCK).exists()


def test_sigterm_in_a_serial_run_grid_keeps_the_trials_written(tmp_path, grid):
    spec_file, clean = grid
    out = tmp_path / "run"
    args = ["run-grid", "--spec", spec_file, "--out", out, "--seed", "5", "--json"]
    # the signal as the second chunk's trials are written (the writer thread's 2nd index write)
    res = lr(args, tmp_path, at="longreach.experiments.trials:write_trials@2", sig="SIGTERM")
    terminated(res, "run-grid")
    kept = _n_indexed(out)
    assert 2 <= kept < 8
    assert res.stderr.strip() == (f"longreach run-grid: terminated: the {kept} trial(s) this run finished are kept "
                                  f"in {out}; finish the grid with --resume")
    _resume_to_the_end([str(a) for a in args], out, clean)


@pytest.mark.parametrize("when, to_group", [("start", True), ("indexed", True), ("indexed", False)],
                         ids=["group-as-workers-start", "group-mid-run", "parent-only-mid-run"])
def test_sigterm_to_run_grid_on_two_workers(tmp_path, grid, when, to_group):
    """``timeout``/systemd signal the whole group (parent and workers at once), ``docker stop``
    and ``kill PID`` the parent only: either way the parent keeps what finished, ends its
    workers and says so; nothing of the group outlives it."""
    spec_file, clean = grid
    out = tmp_path / "run"
    args = ["run-grid", "--spec", str(spec_file), "--out", str(out), "--seed", "5", "--json"]
    proc = subprocess.Popen([sys.executable, "-m", "longreach", *args, "--workers", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True,
                            preexec_fn=ctrl_c_default)
    if when == "start":  # a worker needs seconds to import: the signal lands during start-up
        _until(lambda: len(children(proc.pid)) >= 2, proc, "two workers")
    else:
        _until(lambda: _n_indexed(out) >= 2, proc, "two trials indexed")
    if to_group:
        os.killpg(proc.pid, signal.SIGTERM)
    else:
        os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=600)
    terminated(subprocess.CompletedProcess(proc.args, proc.returncode, "", err), "run-grid")
    if when == "indexed":
        kept = _n_indexed(out)
        assert kept >= 2 and f"the {kept} trial(s) this run finished are kept" in err, err
    t_end = time.time() + 300  # the workers end with their parent
    while group_alive(proc.pid) and time.time() < t_end:
        time.sleep(0.05)
    assert not group_alive(proc.pid)
    _resume_to_the_end(args, out, clean)


def test_sigterm_ignored_by_whoever_started_us_stays_ignored(tmp_path, deflection):
    """A launcher that ignores SIGTERM for its children (``nohup``-like) is obeyed: the command
    runs to its end (the signal sent at its first output is ignored)."""
    def ignore_term():
        ctrl_c_default()
        signal.signal(signal.SIGTERM, signal.SIG_IGN)

    env = dict(ENV, LR_AT="os:replace@1", LR_SIG="SIGTERM")
    from test_trust_interrupt import HOOK

    res = subprocess.run([sys.executable, "-c", HOOK, "calibrate-ei", str(deflection), "--save", "cal.toml"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900, preexec_fn=ignore_term)
    assert res.returncode == 0, res.stderr
    assert final(tmp_path) == ["cal.history.parquet", "cal.toml"]
    json.dumps(load_toml(tmp_path / "cal.toml"))  # a whole TOML


FORKED = """
import os, signal, sys, time
from longreach.io import stops
stops.take_sigterm()
r, w = os.pipe()
pid = os.fork()
if pid == 0:  # a forked child inherits the handler: it must end at a SIGTERM, silently
    os.close(r)
    os.write(w, b"x")
    while True:
        time.sleep(0.01)
os.close(w)
os.read(r, 1)  # the child runs
os.kill(pid, signal.SIGTERM)
_, status = os.waitpid(pid, 0)
print(os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGTERM, stops.signals() == (signal.SIGINT, signal.SIGTERM))
"""


def test_a_forked_child_ends_at_sigterm_as_by_default():
    """The loop's side process and the pool's workers are forks of the command: the parent keeps
    the finished work and says so, the child only ends (no "KeyboardInterrupt" traceback)."""
    res = subprocess.run([sys.executable, "-c", FORKED], capture_output=True, text=True, timeout=300, env=ENV)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["True", "True"] and res.stderr == "", (res.stdout, res.stderr)
