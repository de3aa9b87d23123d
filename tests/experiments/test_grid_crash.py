"""Crash campaign on run-grid: SIGKILL between a samples file and the index, SIGKILL at a
random moment, Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while
the worker processes start. After ``--resume`` the RUN is the uninterrupted run's,
its index complete, and no process printed a traceback.

Sized for a loaded 2-core machine: 8 trials in lockstep chunks of 2, four interruptions.
"""

from __future__ import annotations

import io
import json
import logging
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
from procs import KILL_AT_INDEX, children, group_alive

from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, run_grid
from longreach.io import save_toml
from longreach.io.files import LOCK

TINY = {"grid": {"pitch_deg": [0, 90], "length_m": [0.6], "speed_mm_s": [60, 80], "repetitions": 2},
        "path": {"size_m": 0.04}, "trial": {"hold_s": 0.5}, "run": {"batch": 2}}
ENV = dict(os.environ, PYTHONHASHSEED="0", PYTHONWARNINGS="ignore")

# run-grid with the index write replaced by a SIGKILL of the whole process at its Nth call:
# the samples files of that chunk are on disk, their rows never reach trials.parquet


def _ctrl_c_default() -> None:
    """The child takes Ctrl-C as from a terminal even where the tests run with SIGINT ignored (a
    background job: its children inherit SIG_IGN and Python installs no KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _n_samples(out: Path) -> int:
    d = out / trials_io.SAMPLES_DIR
    return len(list(d.glob("*.parquet"))) if d.is_dir() else 0






def _dataset(run: Path):
    trials, samples = trials_io.read_run(run)
    return (trials.sort_values("trial_id").reset_index(drop=True),
            samples.sort_values(["trial_id", "t_s"]).reset_index(drop=True))


def _n_indexed(out: Path) -> int:
    """Rows of the index of a run being written: one read of one file (the writer renames a new
    index into place; reading the path twice could mix the old file with the new)."""
    return len(pd.read_parquet(io.BytesIO((out / trials_io.TRIALS_FILE).read_bytes())))


def test_kills_and_ctrl_c_then_resume_give_the_uninterrupted_dataset(tmp_path, caplog):
    spec_file = tmp_path / "tiny.toml"
    save_toml(spec_file, TINY)
    run_grid(GridSpec.load(spec_file), tmp_path / "clean", seed=5)
    out = tmp_path / "crashed"
    args = ["run-grid", "--spec", str(spec_file), "--out", str(out), "--seed", "5", "--json"]
    stderr = []

    # 1. SIGKILL between the samples files and the index (the second index write: chunk two)
    proc = subprocess.run([sys.executable, "-c", KILL_AT_INDEX, *args], capture_output=True, text=True,
                          timeout=900, env=dict(ENV, KILL_AT_INDEX="2"))
    assert proc.returncode == -signal.SIGKILL
    stderr.append(proc.stderr)
    assert len(pd.read_parquet(out / trials_io.TRIALS_FILE)) == 2 and _n_samples(out) == 4
    assert (out / LOCK).is_file()  # what a killed writer leaves: taken over by the next run

    # 2. SIGKILL at a random moment of a resumed run, once it has written something
    rng = random.Random(3)
    proc = subprocess.Popen([sys.executable, "-m", "longreach", *args, "--resume"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)
    t_end = time.time() + 120
    while proc.poll() is None and time.time() < t_end and _n_indexed(out) < 4:
        time.sleep(0.01)
    time.sleep(rng.uniform(0.0, 0.2))
    if proc.poll() is None:
        proc.kill()
    stderr.append(proc.communicate(timeout=600)[1])

    # 3. Ctrl-C to the process group while the two worker processes start
    n_before = _n_samples(out)
    proc = subprocess.Popen([sys.executable, "-m", "longreach", *args, "--resume", "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True, preexec_fn=_ctrl_c_default)
    t_end = time.time() + 120
    while proc.poll() is None and time.time() < t_end and len(children(proc.pid)) < 2:
        time.sleep(0.005)
    assert proc.poll() is None  # a worker needs seconds to import: the signal lands during start-up
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    stderr.append(err)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("longreach run-grid: interrupted"), err  # the parent's only
    assert _n_samples(out) >= n_before  # nothing finished was lost
    t_end = time.time() + 300
    while group_alive(proc.pid) and time.time() < t_end:  # the workers end with their parent
        time.sleep(0.05)
    assert not group_alive(proc.pid)

    # 4. resume to the end
    done = subprocess.run([sys.executable, "-m", "longreach", *args, "--resume"], capture_output=True, text=True,
                          timeout=900, env=ENV)
    stderr.append(done.stderr)
    assert done.returncode == 0, done.stderr
    payload = json.loads(done.stdout)
    assert payload["n_skipped"] + payload["n_run"] == 8
    assert len(pd.read_parquet(out / trials_io.TRIALS_FILE)) == 8  # the index is complete on disk
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        a = _dataset(out)
    assert "recovered" not in caplog.text
    b = _dataset(tmp_path / "clean")
    assert a[0].equals(b[0]) and a[1].equals(b[1])  # bit-identical to the uninterrupted run
    assert not list(out.rglob("*.tmp")) and not (out / LOCK).exists()
    for err in stderr:
        assert "Traceback" not in err, err


def test_ctrl_c_in_a_serial_run_keeps_every_finished_trial_and_says_so(tmp_path):
    spec = {k: dict(v) for k, v in TINY.items()}
    spec["grid"]["speed_mm_s"] = [20, 30, 40, 60]  # slower laps: the run lasts well past its first chunk
    spec_file = tmp_path / "slow.toml"
    save_toml(spec_file, spec)
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "longreach", "run-grid", "--spec", str(spec_file), "--out", str(out),
                             "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True, preexec_fn=_ctrl_c_default)
    t_end = time.time() + 120
    while proc.poll() is None and time.time() < t_end and _n_samples(out) < 2:
        time.sleep(0.005)
    assert proc.poll() is None
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 130, err
    kept = _n_samples(out)
    assert 2 <= kept < 16
    assert err.strip().splitlines() == [f"longreach run-grid: interrupted: the {kept} trial(s) this run finished are "
                                        f"kept in {out}; finish the grid with --resume"], err
    assert len(pd.read_parquet(out / trials_io.TRIALS_FILE)) == kept  # indexed, not only on disk
