"""run-grid: the spec, per-trial seeds, determinism across executors, resume after a kill."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.errors import ConfigError
from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, run_grid, trial_seed

ROOT = Path(__file__).resolve().parents[2]

TINY = """
[grid]
pitch_deg = [0, 90]
length_m = [0.6]
speed_mm_s = [60, 80]
repetitions = 2
[path]
size_m = 0.04
[trial]
hold_s = 0.5
[run]
batch = {batch}
"""


def tiny(tmp_path, batch=2) -> Path:
    p = tmp_path / f"tiny_{batch}.toml"
    p.write_text(TINY.format(batch=batch))
    return p


def dataset(run) -> tuple[pd.DataFrame, pd.DataFrame]:
    trials, samples = trials_io.read_run(run)
    trials = trials.sort_values("trial_id").reset_index(drop=True)
    samples = samples.sort_values(["trial_id", "t_s"]).reset_index(drop=True)
    return trials, samples


def assert_same(run_a, run_b):
    ta, sa = dataset(run_a)
    tb, sb = dataset(run_b)
    assert ta.equals(tb)
    assert sa.equals(sb)


def test_the_papers_grid_spec():
    spec = GridSpec.load(ROOT / "experiments" / "grid_375.toml")
    trials = spec.trials(seed=0)
    assert len(trials) == 375
    assert len({t.trial_id for t in trials}) == 375
    assert sorted({t.pitch_deg for t in trials}) == [0, 45, 90]
    assert sorted({t.speed_mm_s for t in trials}) == [17, 33, 50, 67, 80]
    assert spec.motion_time_s(trials) == pytest.approx(68.3 * 60, rel=0.01)  # "about 68 minutes"
    # one lockstep chunk (batch = 375) on one worker; on two, the duration-sorted trials cut in
    # two of equal estimated cost (a tick's fixed cost × the longest lap + each trial's running
    # time): the slowest speed's long run of ticks in one, more trials in fewer ticks in the
    # other; every trial once
    assert [len(c) for c in spec.chunks(trials)] == [375]
    two = spec.chunks(trials, parallel=2)
    assert sorted(t.trial_id for c in two for t in c) == sorted(t.trial_id for t in trials)
    assert {t.speed_mm_s for t in two[0]} == {17, 33} and 17 not in {t.speed_mm_s for t in two[1]}

    def cost(chunk):
        run = [spec.timing.hold_s + spec.trial_duration_s(t) for t in chunk]
        return spec.TICK_COST_TRIALS * max(run) + sum(r + spec.TRIAL_COST_S for r in run)

    t33 = next(t for t in trials if t.speed_mm_s == 33)
    assert abs(cost(two[0]) - cost(two[1])) <= spec.timing.hold_s + spec.trial_duration_s(t33) + spec.TRIAL_COST_S
    dealt = sorted(trials, key=lambda t: t.speed_mm_s)  # round-robin halves: each runs every speed's ticks
    assert max(map(cost, two)) < 0.93 * max(cost(dealt[0::2]), cost(dealt[1::2]))
    # a batch cap cuts the duration-sorted trials: chunks of 75 are the five speeds
    capped = GridSpec.from_dict(spec.raw | {"run": {"batch": 75}}).chunks(trials)
    assert [{t.speed_mm_s for t in c} for c in capped] == [{17}, {33}, {50}, {67}, {80}]


def test_seeds_depend_on_run_seed_and_trial_id_only():
    spec = GridSpec.load(ROOT / "experiments" / "grid_375.toml")
    a = {t.trial_id: t.seed for t in spec.trials(seed=7)}
    assert a["p45_L1.2_s50_r3"] == trial_seed(7, "p45_L1.2_s50_r3")
    assert len(set(a.values())) == 375
    b = {t.trial_id: t.seed for t in spec.trials(seed=8)}
    assert all(a[k] != b[k] for k in a)
    smaller = GridSpec.from_dict({"grid": {"pitch_deg": [45], "length_m": [1.2], "speed_mm_s": [50],
                                           "repetitions": 4}})
    assert {t.trial_id: t.seed for t in smaller.trials(seed=7)}["p45_L1.2_s50_r3"] == a["p45_L1.2_s50_r3"]


def test_design_axes_make_more_trials_with_their_own_ids():
    spec = GridSpec.from_dict({"grid": {"pitch_deg": [0], "length_m": [1.0], "speed_mm_s": [50], "repetitions": 1,
                                        "g_m_s2": [9.81, 1.62]}})
    ids = [t.trial_id for t in spec.trials(0)]
    assert ids == ["p0_L1_s50_r0_g9.81", "p0_L1_s50_r0_g1.62"]
    assert len(spec.chunks(spec.trials(0))) == 2


@pytest.mark.parametrize("text, match", [
    ("[path]\nsize_m = 0.1\n", r"missing \[grid\]"),
    ("[grid]\npitch_deg = [0]\nlength_m = [1]\nspeed_mm_s = [10]\nspeeds = [1]\n", "unknown key"),
    ("[grid]\npitch_deg = [0]\nlength_m = []\nspeed_mm_s = [10]\n", r"\[grid\] length_m: must be a non-empty list"),
    ("[grid]\npitch_deg = [0]\nlength_m = [1]\nspeed_mm_s = [10]\n[controller]\nkp = 1\n",
     r"\[controller\] kp: unknown key \(did you mean kp_task\?\)"),
])
def test_bad_specs_are_refused(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        GridSpec.load(p)


def test_serial_processes_and_dask_give_identical_datasets(tmp_path):
    spec = GridSpec.load(tiny(tmp_path))
    serial = run_grid(spec, tmp_path / "serial", seed=3)
    assert serial.n_run == 8 and serial.n_ok == 8
    from longreach.experiments import gridexec

    for method in ("fork", "spawn"):  # workers that start imported, or fresh interpreters
        os.environ["LONGREACH_START_METHOD"] = method
        try:
            assert gridexec.start_method() == method
            procs = run_grid(spec, tmp_path / method, seed=3, workers=2)
        finally:
            del os.environ["LONGREACH_START_METHOD"]
        assert procs.n_ok == 8
        assert_same(tmp_path / "serial", tmp_path / method)
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        res = run_grid(spec, tmp_path / "dask", seed=3, scheduler=cluster.scheduler_address)
    assert res.n_ok == 8
    assert_same(tmp_path / "serial", tmp_path / "dask")
    # another seed is another dataset
    run_grid(spec, tmp_path / "other", seed=4)
    assert not dataset(tmp_path / "serial")[1].equals(dataset(tmp_path / "other")[1])
    # and the samples are what tube-report needs: mocap in the task frame + the reference
    trials, samples = trials_io.read_run(tmp_path / "serial")
    assert {"x_m", "y_m", "z_m", "t_s", "x_ref_m", "y_ref_m", "z_ref_m", "d3_m", "boom_wheel_m"} <= set(samples)
    assert set(trials["reference_id"]) == {"square"}
    assert trials_io.read_reference(tmp_path / "serial", "square").shape == (200, 3)


def test_a_lockstep_chunk_of_mixed_speeds_gives_each_trial_its_own_numbers(tmp_path):
    # all 8 trials (two speeds: one finishes its lap early and waits, masked) in one chunk
    # against one trial per chunk: the same samples and trial rows, to the last bit
    mixed = GridSpec.load(tiny(tmp_path, batch=8))
    assert [len({t.speed_mm_s for t in c}) for c in mixed.chunks(mixed.trials(3))] == [2]
    run_grid(mixed, tmp_path / "mixed", seed=3)
    run_grid(GridSpec.load(tiny(tmp_path, batch=1)), tmp_path / "single", seed=3)
    assert_same(tmp_path / "mixed", tmp_path / "single")
    trials, _ = dataset(tmp_path / "mixed")
    # the early finisher counted camera frames (30 Hz) only while it ran (hold 0.5 s + its
    # 2 s lap), not while it waited for the slower trials (0.67 s more: 20 frames)
    for speed, trial_s in ((80, 2.5), (60, 0.5 + 0.16 / 0.06)):
        frames = trials.loc[trials["speed_mm_s"] == speed, "camera_frames"]
        assert ((frames > 30 * (trial_s - 0.3)) & (frames < 30 * (trial_s + 0.3))).all(), frames


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "longreach", *args]


def test_resume_after_kills_at_random_points_gives_the_uninterrupted_dataset(tmp_path):
    spec_file = tiny(tmp_path, batch=1)  # one trial per chunk: kills land between and during writes
    run_grid(GridSpec.load(spec_file), tmp_path / "clean", seed=5)
    out = tmp_path / "killed"
    rng = random.Random(12)
    env = dict(os.environ, PYTHONHASHSEED="0")
    kills = 0
    for attempt in range(3):
        args = ["run-grid", "--spec", str(spec_file), "--out", str(out), "--seed", "5", "--json"]
        if out.exists():
            args.append("--resume")
        proc = subprocess.Popen(_cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        # wait until this run has written something new, then kill it at a random moment
        before = len(list((out / "samples").glob("*.parquet"))) if (out / "samples").is_dir() else 0
        t_end = time.time() + 600  # a last guard: the wait is for the file (a loaded machine starts slowly)
        while proc.poll() is None and time.time() < t_end:
            n = len(list((out / "samples").glob("*.parquet"))) if (out / "samples").is_dir() else 0
            if n > before:
                break
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.3))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.communicate(timeout=600)
    assert kills >= 1
    done = subprocess.run(_cli("run-grid", "--spec", str(spec_file), "--out", str(out), "--seed", "5", "--resume",
                               "--json"), capture_output=True, text=True, timeout=900, env=env)
    assert done.returncode == 0, done.stderr
    payload = json.loads(done.stdout)
    assert payload["n_skipped"] + payload["n_run"] == 8
    assert not list(out.rglob("*.tmp"))  # nothing half-written left behind
    assert_same(tmp_path / "clean", out)


def test_cli_run_grid_json_existing_run_and_changed_seed(tmp_path):
    spec_file = tiny(tmp_path)
    runner = CliRunner()
    out = tmp_path / "run"
    r = runner.invoke(app, ["run-grid", "--spec", str(spec_file), "--out", str(out), "--limit", "2", "--json"])
    assert r.exit_code == 0, r.output
    payload = json.loads(r.stdout)
    assert payload["n_run"] == 2 and payload["n_trials"] == 8 and payload["real_time_factor"] > 0
    r = runner.invoke(app, ["run-grid", "--spec", str(spec_file), "--out", str(out), "--json"])
    assert r.exit_code == 2 and "--resume" in r.stderr
    r = runner.invoke(app, ["run-grid", "--spec", str(spec_file), "--out", str(out), "--resume", "--seed", "9"])
    assert r.exit_code == 2 and "different seed" in r.stderr
    r = runner.invoke(app, ["run-grid", "--spec", str(spec_file), "--out", str(tmp_path / "x"), "--backend", "nope"])
    assert r.exit_code == 2 and "unknown backend" in r.stderr
    assert not (tmp_path / "x").exists()


def test_cli_boom_test(tmp_path):
    runner = CliRunner()
    r = runner.invoke(app, ["boom-test", "--pi", "off", "--laps", "2", "--speed-mm-s", "80", "--plot", str(tmp_path),
                            "--json"])
    assert r.exit_code == 0, r.output
    payload = json.loads(r.stdout)
    assert {"ratio", "lag_s", "boom_rms_error_m", "cmd_swing_m", "real_swing_m"} <= set(payload)
    assert Path(payload["files"][0]).is_file()
    r = runner.invoke(app, ["boom-test", "--pi", "maybe"])
    assert r.exit_code == 2 and "'--pi'" in r.stderr and "'on', 'off'" in r.stderr  # the option and its choices


def test_a_backend_without_lockstep_batches_runs_the_same_trials(tmp_path, monkeypatch):
    """The runner and trial loop only use the driver interface: a one-robot backend (as the
    hardware is) runs the chunk's trials one by one and gets the same numbers."""
    import longreach.drivers.registry as registry
    from longreach.drivers.sim import SimRobot

    class OneRobot(SimRobot):
        backend = "one"
        supports_batch = False

    monkeypatch.setitem(registry.BACKENDS, "one", OneRobot)
    spec = GridSpec.load(tiny(tmp_path))
    run_grid(spec, tmp_path / "sim", seed=2)
    run_grid(spec, tmp_path / "one", seed=2, backend="one")
    ta, sa = dataset(tmp_path / "sim")
    tb, sb = dataset(tmp_path / "one")
    assert sa.equals(sb)
    assert (tb["backend"] == "one").all()
    assert ta.drop(columns="backend").equals(tb.drop(columns="backend"))
