"""run-grid and the files around it: a user's file is never removed or replaced, a RUN is
locked while it is written, files get the umask's mode, resume repairs the index, the
runner's own numbers are checked."""

from __future__ import annotations

import logging
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.errors import ConfigError, DataError, HardwareError
from longreach.experiments import gridchunk
from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, run_grid
from longreach.io import atomic_write_text, save_toml, write_parquet
from longreach.io.files import LOCK, MARKER, RunLock, claim_output, is_own

TINY = {"grid": {"pitch_deg": [0, 90], "length_m": [0.6], "speed_mm_s": [60, 80], "repetitions": 2},
        "path": {"size_m": 0.04}, "trial": {"hold_s": 0.5}, "run": {"batch": 2}}


def tiny_spec() -> GridSpec:
    return GridSpec.from_dict({k: dict(v) for k, v in TINY.items()}, "tiny")


def snapshot(folder: Path) -> dict:
    """Every entry below ``folder`` with its bytes (None for folders)."""
    return {str(p.relative_to(folder)): (None if p.is_dir() else p.read_bytes()) for p in sorted(folder.rglob("*"))}


def user_folder(tmp_path, name="mine") -> Path:
    d = tmp_path / name
    (d / "notes").mkdir(parents=True)
    (d / "thesis.tex").write_text("\\chapter{results}\n")
    (d / ".draft.tmp").write_text("my editor's swap file")  # looks like the writer's temp files
    (d / "notes" / ".trials.parquet.x1.tmp").write_text("also mine")
    return d


@pytest.fixture
def umask022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


# ---- permissions ------------------------------------------------------------------------------

def test_every_file_and_folder_of_a_run_gets_the_umask_mode(tmp_path, umask022):
    run = tmp_path / "run"
    run_grid(tiny_spec(), run, seed=1, limit=2)
    entries = [run, *run.rglob("*")]
    assert len(entries) > 5
    for p in entries:
        assert mode(p) == (0o755 if p.is_dir() else 0o644), p
    # the atomic writers and a figure (the demo's HTML report shows these)
    import matplotlib.pyplot as plt

    from longreach.plotting import save_figure

    atomic_write_text(tmp_path / "a.txt", "x")
    write_parquet(pd.DataFrame({"x_m": [1.0]}), tmp_path / "b.parquet")
    save_toml(tmp_path / "c.toml", {"a": 1}, header="longreach test")
    save_figure(plt.figure(), tmp_path / "fig" / "d.png")
    for name in ("a.txt", "b.parquet", "c.toml", "fig/d.png"):
        assert mode(tmp_path / name) == 0o644, name


def test_a_private_umask_gives_private_files(tmp_path):
    old = os.umask(0o077)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        trials_io.write_run(tmp_path / "R", pd.DataFrame([{"trial_id": "t0", "status": "failed"}]),
                            pd.DataFrame(columns=["trial_id", "t_s", "x_m", "y_m", "z_m"]))
    finally:
        os.umask(old)
    assert mode(tmp_path / "a.txt") == 0o600
    assert mode(tmp_path / "R") == 0o700
    assert mode(tmp_path / "R" / trials_io.TRIALS_FILE) == 0o600


# ---- ownership ----------------------------------------------------------------------------------

def _one_trial_run(path: Path, overwrite=False, x=0.0) -> Path:
    trials = pd.DataFrame([{"trial_id": "t0", "pitch_deg": 0.0, "length_m": 1.0, "speed_mm_s": 20.0}])
    samples = pd.DataFrame({"trial_id": "t0", "t_s": [0.0, 0.1, 0.2], "x_m": [x, x, x], "y_m": 0.0, "z_m": 0.0})
    return trials_io.write_run(path, trials, samples, overwrite=overwrite)


def test_import_overwrite_replaces_only_a_run_it_wrote_and_nothing_beside_it(tmp_path):
    mine = user_folder(tmp_path)
    before = snapshot(mine)
    with pytest.raises(DataError, match="not a RUN longreach wrote"):
        _one_trial_run(mine, overwrite=True)
    assert snapshot(mine) == before
    # a run of the toolkit's is replaced with --overwrite; a sibling with the old fixed name stays
    run = _one_trial_run(tmp_path / "RUN")
    assert is_own(run) and (run / MARKER).is_file()
    sibling = tmp_path / ".RUN.old"
    sibling.mkdir()
    (sibling / "keep.txt").write_text("a user's folder that happens to have this name")
    with pytest.raises(DataError, match="pass --overwrite"):
        _one_trial_run(run, x=1.0)
    _one_trial_run(run, overwrite=True, x=1.0)
    assert trials_io.read_run(run)[1]["x_m"].tolist() == [1.0, 1.0, 1.0]
    assert (sibling / "keep.txt").read_text().startswith("a user's")
    assert sorted(p.name for p in tmp_path.iterdir()) == [".RUN.old", "RUN", "mine"]  # no temp folders left


def test_run_grid_resume_on_a_foreign_folder_touches_nothing(tmp_path):
    mine = user_folder(tmp_path)
    before = snapshot(mine)
    with pytest.raises(ConfigError, match="not a run-grid RUN"):
        run_grid(tiny_spec(), mine, seed=1, resume=True)
    with pytest.raises(ConfigError, match="already holds"):
        run_grid(tiny_spec(), mine, seed=1)
    assert snapshot(mine) == before
    # a file where the RUN folder should be
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match="not a folder"):
        run_grid(tiny_spec(), tmp_path / "f", seed=1)
    assert (tmp_path / "f").read_text() == "x"


def test_resume_takes_a_folder_holding_only_a_killed_starts_leftovers(tmp_path):
    """A run killed while it undid its start (a Ctrl-C to the loop's process group, then the
    side process ended) leaves its lock and a trial's temporary file, no marker: --resume
    starts it afresh and clears them; a user's file beside them still refuses it."""
    clean = run_grid(tiny_spec(), tmp_path / "clean", seed=1)
    out = tmp_path / "left"
    (out / trials_io.SAMPLES_DIR).mkdir(parents=True)
    (out / trials_io.SAMPLES_DIR / ".p0_L1.8_s50_r0.parquet.sm5jju7x.tmp").write_bytes(b"half")
    with pytest.raises(ConfigError, match="already holds"):
        run_grid(tiny_spec(), out, seed=1)
    res = run_grid(tiny_spec(), out, seed=1, resume=True)
    assert res.n_ok == clean.n_ok > 0 and res.n_skipped == 0
    assert not list((out / trials_io.SAMPLES_DIR).glob("*.tmp"))
    assert trials_io.read_run(out)[1].equals(trials_io.read_run(tmp_path / "clean")[1])
    mine = tmp_path / "mine"
    (mine / trials_io.SAMPLES_DIR).mkdir(parents=True)
    (mine / trials_io.SAMPLES_DIR / ".x.parquet.abc.tmp").write_bytes(b"")
    (mine / "notes.txt").write_text("a user's")
    with pytest.raises(ConfigError, match="not a run-grid RUN"):
        run_grid(tiny_spec(), mine, seed=1, resume=True)
    assert (mine / "notes.txt").read_text() == "a user's"
    # a hidden .tmp of a name run-grid never gives is the user's, not a leftover
    draft = tmp_path / "draft"
    draft.mkdir()
    (draft / ".my_notes.tmp").write_text("a user's")
    with pytest.raises(ConfigError, match="not a run-grid RUN"):
        run_grid(tiny_spec(), draft, seed=1, resume=True)
    assert (draft / ".my_notes.tmp").read_text() == "a user's"


def test_a_failed_start_leaves_a_folder_as_it_was(tmp_path, monkeypatch):
    def no_robot(ctx, trials, *rest):
        raise HardwareError("hardware: no motor answered on can0")
        yield  # pragma: no cover

    monkeypatch.setattr(gridchunk, "iter_chunk", no_robot)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(HardwareError):
        run_grid(tiny_spec(), empty, seed=1)
    assert empty.is_dir() and list(empty.iterdir()) == []  # there before, empty before: so it stays
    with pytest.raises(HardwareError):
        run_grid(tiny_spec(), tmp_path / "new", seed=1)
    assert not (tmp_path / "new").exists()  # made by the failed start: gone again


def test_claim_output_replaces_only_the_toolkits_own_files(tmp_path):
    precious = tmp_path / "precious.csv"
    precious.write_text("a,b\n1,2\n")
    with pytest.raises(ConfigError, match="not a file longreach wrote"):
        claim_output(precious, overwrite=True)
    user_parquet = tmp_path / "user.parquet"
    pd.DataFrame({"a": [1]}).to_parquet(user_parquet)
    with pytest.raises(ConfigError, match="not a file longreach wrote"):
        claim_output(user_parquet, overwrite=True)
    ours = tmp_path / "ours.parquet"
    write_parquet(pd.DataFrame({"a": [1]}), ours)
    with pytest.raises(ConfigError, match="pass --overwrite"):
        claim_output(ours)
    assert claim_output(ours, overwrite=True) == ours
    assert claim_output(tmp_path / "new.parquet") == tmp_path / "new.parquet"
    with pytest.raises(ConfigError, match="is a folder"):
        claim_output(tmp_path)
    with pytest.raises(ConfigError, match="--plot .*not a folder"):
        claim_output(precious, option="--plot", directory=True)


def test_tube_report_never_replaces_a_users_file(tmp_path):
    run = tmp_path / "run"
    run_grid(tiny_spec(), run, seed=1, limit=4)
    precious = tmp_path / "precious.csv"
    precious.write_text("pitch_deg,e_mm\n0,3\n")
    res = CliRunner().invoke(app, ["tube-report", str(run), "--out", str(precious)])
    assert res.exit_code == 2
    assert "precious.csv" in res.stderr and "Traceback" not in res.stderr
    assert precious.read_text() == "pitch_deg,e_mm\n0,3\n"
    # its own table is replaced as before (tube-report run twice on one RUN)
    for _ in range(2):
        assert CliRunner().invoke(app, ["tube-report", str(run)]).exit_code == 0


def test_loop_resume_refuses_a_folder_the_loop_did_not_make(tmp_path):
    from longreach.analysis.loop import claim_loop_folder

    mine = user_folder(tmp_path)
    before = snapshot(mine)
    with pytest.raises(ConfigError, match="not a folder the loop made"):
        claim_loop_folder(mine, resume=True)
    with pytest.raises(ConfigError, match="already holds files"):
        claim_loop_folder(mine, resume=False)
    assert snapshot(mine) == before
    truth = Path(__file__).resolve().parents[2] / "experiments" / "hidden_shoulder.toml"
    res = CliRunner().invoke(app, ["loop", "--truth", str(truth), "--out", str(mine), "--resume"])
    assert res.exit_code == 2 and "not a folder the loop made" in res.stderr
    assert snapshot(mine) == before
    (tmp_path / "theirs").mkdir()
    assert claim_loop_folder(tmp_path / "theirs", resume=True) == tmp_path / "theirs"  # empty: nothing to lose


# ---- the lock ---------------------------------------------------------------------------------

def test_a_run_folder_is_written_by_one_run_at_a_time(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    with RunLock(out, "run-grid"):  # as another run-grid would hold it
        with pytest.raises(ConfigError, match=rf"another run-grid \(PID {os.getpid()}\)"):
            run_grid(tiny_spec(), out, seed=1, resume=True)
        env = dict(os.environ, PYTHONWARNINGS="ignore")
        spec_file = tmp_path / "tiny.toml"
        save_toml(spec_file, TINY)
        proc = subprocess.run([sys.executable, "-m", "longreach", "run-grid", "--spec", str(spec_file), "--out",
                               str(out), "--resume", "--json"], capture_output=True, text=True, timeout=300, env=env)
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "another run-grid" in lines[0] and str(os.getpid()) in lines[0], proc.stderr
        assert [p.name for p in out.iterdir()] == [LOCK]  # the refused run wrote nothing
    res = run_grid(tiny_spec(), out, seed=1, resume=True, limit=2)
    assert res.n_run == 2
    assert not (out / LOCK).exists()  # released at the end


def test_a_lock_left_by_a_killed_run_is_taken_over(tmp_path, caplog):
    out = tmp_path / "run"
    run_grid(tiny_spec(), out, seed=1, limit=2)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK).write_text(f"{dead.pid}\n")  # what a SIGKILLed writer leaves (the kernel freed its flock)
    with caplog.at_level(logging.WARNING):
        res = run_grid(tiny_spec(), out, seed=1, resume=True)
    assert res.n_run == 6 and res.n_skipped == 2
    assert f"PID {dead.pid}" in caplog.text and "no longer running" in caplog.text
    assert not (out / LOCK).exists()


# ---- resume repairs the index -------------------------------------------------------------------

def test_resume_writes_trials_found_only_as_samples_back_into_the_index(tmp_path, caplog):
    clean = tmp_path / "clean"
    run_grid(tiny_spec(), clean, seed=2)
    out = tmp_path / "killed"
    run_grid(tiny_spec(), out, seed=2)
    # a kill between the samples files and the index: the index lacks the last three trials
    index = pd.read_parquet(out / trials_io.TRIALS_FILE)
    write_parquet(index.iloc[:5], out / trials_io.TRIALS_FILE)
    res = run_grid(tiny_spec(), out, seed=2, resume=True)
    assert (res.n_run, res.n_skipped) == (0, 8)  # nothing is run again: the samples were complete
    assert len(pd.read_parquet(out / trials_io.TRIALS_FILE)) == 8  # repaired for good …
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        a_trials, a_samples = trials_io.read_run(out)
    assert "recovered" not in caplog.text  # … so reading it warns no more
    b_trials, b_samples = trials_io.read_run(clean)
    key = ["trial_id"]
    pd.testing.assert_frame_equal(a_trials.sort_values(key).reset_index(drop=True),
                                  b_trials.sort_values(key).reset_index(drop=True))
    pd.testing.assert_frame_equal(a_samples.sort_values(["trial_id", "t_s"]).reset_index(drop=True),
                                  b_samples.sort_values(["trial_id", "t_s"]).reset_index(drop=True))


# ---- the runner's own numbers --------------------------------------------------------------------

@pytest.mark.parametrize("change, match", [
    ({"repetitions": 1e9}, r"\[grid\] repetitions: must be a whole number"),
    ({"repetitions": 1_000_000_000}, r"\[grid\] repetitions: must be ≤ 10000"),
    ({"repetitions": 10_000, "length_m": [0.6 + 0.01 * i for i in range(10)]},
     r"expands to 400,000 trials"),
    ({"repetitions": True}, r"\[grid\] repetitions: must be a whole number"),
    ({"pitch_deg": [0, float("nan")]}, "finite"),
])
def test_specs_the_runner_cannot_run_are_refused_at_once(change, match):
    data = {k: dict(v) for k, v in TINY.items()}
    data["grid"].update(change)
    with pytest.raises(ConfigError, match=match):
        GridSpec.from_dict(data, "spec.toml")


@pytest.mark.parametrize("table, value, match", [
    ("run", {"batch": "many"}, r"\[run\] batch: must be a whole number"),
    ("run", {"batch": 2.5}, r"\[run\] batch: must be a whole number"),
    ("path", {"size_m": "ten"}, r"\[path\] size_m"),
    ("path", {"laps": 1.5}, r"\[path\]"),
])
def test_bad_run_and_path_values_are_config_errors(table, value, match):
    data = {k: dict(v) for k, v in TINY.items()}
    data[table].update(value)
    with pytest.raises(ConfigError, match=match):
        GridSpec.from_dict(data, "spec.toml")


@pytest.mark.parametrize("args, match", [
    (["--workers", "0"], "--workers must be an integer >= 1"),
    (["--workers", "-3"], "--workers must be an integer >= 1"),
    (["--limit", "-1"], "--limit must be an integer >= 0"),
])
def test_cli_refuses_bad_runner_numbers_in_one_line(tmp_path, args, match):
    res = CliRunner().invoke(app, ["run-grid", "--out", str(tmp_path / "run"), *args])
    assert res.exit_code == 2
    assert res.stderr.strip().count("\n") == 0 and match in res.stderr
    assert not (tmp_path / "run").exists()
    with pytest.raises(ConfigError):
        run_grid(tiny_spec(), tmp_path / "run", workers=0)


def test_a_run_of_an_older_version_without_the_marker_still_resumes(tmp_path):
    out = tmp_path / "old"
    run_grid(tiny_spec(), out, seed=1, limit=3)
    (out / MARKER).unlink()  # as written before runs carried the marker: its run.toml tells
    res = run_grid(tiny_spec(), out, seed=1, resume=True)
    assert (res.n_skipped, res.n_run) == (3, 5)
    assert (out / MARKER).is_file()


def test_the_demo_clears_only_folders_the_toolkit_made(tmp_path):
    from longreach.demo import _clear_own

    mine = user_folder(tmp_path)
    before = snapshot(mine)
    with pytest.raises(SystemExit, match="not made by longreach run-grid"):
        _clear_own(mine, "run-grid")
    assert snapshot(mine) == before
    run = tmp_path / "run"
    run_grid(tiny_spec(), run, seed=1, limit=1)
    with pytest.raises(SystemExit):
        _clear_own(run, "loop")  # a RUN is not a loop's folder
    _clear_own(run, "run-grid")
    assert not run.exists()


def test_progress_knows_the_totals_at_once_and_moves_before_the_first_trial_ends(tmp_path):
    spec = tiny_spec()
    calls = []
    run_grid(spec, tmp_path / "run", seed=1, progress=lambda *a: calls.append(a))
    total = spec.motion_time_s(spec.trials(1))
    assert calls[0] == (0, 8, 0.0, total)  # not "0/?": the bar has its totals before anything runs
    # between finished trials (a lockstep chunk finishes all its trials on one tick) the lap
    # motion of the running trials moves the bar, once a second of controller time
    assert any(done == 0 and motion > 0 for done, _, motion, _ in calls)
    motions = [m for _, _, m, _ in calls]
    assert all(b >= a - 1e-9 for a, b in zip(motions, motions[1:]))  # never steps back
    dones = [d for d, *_ in calls]
    assert sorted(set(dones)) == list(range(9)) and dones == sorted(dones)  # each written trial counted, in turn
    assert calls[-1][:2] == (8, 8) and calls[-1][2] == pytest.approx(total)


@pytest.mark.parametrize("trial_id", ["p0_L0.6_s60_r1", "p0_L0.6_s80_r0"])  # in the index / not in it
def test_resume_names_a_samples_file_that_is_not_parquet(tmp_path, trial_id):
    out = tmp_path / "run"
    run_grid(tiny_spec(), out, seed=1, limit=2)
    (out / trials_io.SAMPLES_DIR / f"{trial_id}.parquet").write_bytes(b"PAR1 cut short")  # not the atomic writer's
    with pytest.raises(DataError, match=rf"{trial_id}.parquet: cannot be read as parquet"):
        run_grid(tiny_spec(), out, seed=1, resume=True)


def test_a_batch_of_trials_writes_the_files_each_trial_would_write_alone(tmp_path):
    # a lockstep chunk's trials are converted to arrow together: every samples file is the same,
    # byte for byte, as writing the trials one at a time (odd ones out take their own path)
    rng = np.random.default_rng(0)

    def samples(n, extra=None):
        df = pd.DataFrame({c: rng.normal(size=n) for c in ("t_s", "x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m")})
        df["source"] = "mocap"
        return df if extra is None else df.assign(**extra)

    rows = [{"trial_id": f"t{i}", "pitch_deg": 0.0, "length_m": 0.6, "speed_mm_s": 50.0, "repetition": i,
             "seed": i, "backend": "sim", "status": "ok", "reason": "", "reference_id": "square"} for i in range(7)]
    frames = [samples(40), samples(3), samples(0), samples(25, {"note_m": 1.0}),  # a column more: its own path
              samples(11).assign(trial_id="t4"), None, samples(17)]
    rows[5]["status"], rows[5]["reason"] = "failed", "did not reach the start configuration"
    trials_io.write_trials(tmp_path / "batch", rows, frames, provenance={"seed": 1})
    for row, df in zip(rows, frames):
        trials_io.write_trials(tmp_path / "alone", [row], [df], provenance={"seed": 1})
    for row in rows:
        name = f"{trials_io.SAMPLES_DIR}/{row['trial_id']}.parquet"
        assert (tmp_path / "batch" / name).read_bytes() == (tmp_path / "alone" / name).read_bytes(), name
    t, s = trials_io.read_run(tmp_path / "batch")
    assert sorted(t["n_samples"]) == [0, 0, 3, 11, 17, 25, 40] and len(s) == 96
    with pytest.raises(DataError, match="t4: samples carry a different trial_id"):
        trials_io.write_trials(tmp_path / "bad", rows[:5], frames[:4] + [samples(2).assign(trial_id="t9")])
    assert not (tmp_path / "bad").exists()
