"""A RUN's samples in their two forms: one file per trial (while a run goes on, older runs) and
one compacted file (a finished run). Both read the same; the compacted form keeps every
guarantee of the per-trial one (rows recoverable, a kill at any moment loses nothing)."""

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from longreach.errors import DataError
from longreach.experiments import samples_files as SF
from longreach.experiments import trials as T
from longreach.experiments.tube import evaluate_run, read_for_tubes, square_path


def samples(n, seed, source=None):
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({"t_s": np.arange(n) / 100.0, "x_m": rng.normal(0, 0.05, n), "y_m": rng.normal(0, 0.05, n),
                       "z_m": rng.normal(0, 0.001, n)})
    if source is not None:
        df["source"] = source
    return df


def row(tid, rep=0, speed=17, **kw):
    return {"trial_id": tid, "pitch_deg": 0, "length_m": 0.6, "speed_mm_s": speed, "rep": rep, "seed": rep,
            "backend": "sim", "reference_id": "sq", **kw}


def make_run(run, n_trials=9, batch=4):
    """A run written as run-grid writes it: batches of trials, one file each, then the index."""
    rows = [row(f"t{k:02d}", rep=k % 3, speed=17 + 16 * (k // 3)) for k in range(n_trials)]
    data = [samples(50 + 7 * k, k) for k in range(n_trials)]
    rows[4]["status"], rows[4]["reason"], data[4] = "failed", "diverged", None  # a failed trial: no samples
    T.write_reference(run, "sq", square_path(0.1, [0, 0, 0], "xy"))
    for k in range(0, n_trials, batch):
        T.write_trials(run, rows[k:k + batch], data[k:k + batch])
    return rows, data


def files(run):
    return sorted(p.name for p in (run / T.SAMPLES_DIR).iterdir())


def test_compacted_run_reads_as_the_one_file_per_trial_run(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    make_run(a)
    make_run(b)
    assert T.compact_samples(b) == 9
    assert files(b) == [SF.COMPACTED] and len(files(a)) == 9
    for cols in (None, ["x_m", "z_m"], []):
        ta, sa = T.read_run(a, columns=cols)
        tb, sb = T.read_run(b, columns=cols)
        pd.testing.assert_frame_equal(ta, tb)
        pd.testing.assert_frame_equal(sa, sb)
    # in index order, each trial's samples as written (known data, not only a == b)
    _, s = T.read_run(b)
    assert list(pd.unique(s["trial_id"])) == [f"t{k:02d}" for k in range(9) if k != 4]
    assert np.array_equal(s.loc[s["trial_id"] == "t07", "x_m"].to_numpy(), samples(99, 7)["x_m"].to_numpy())
    # the compacted file is a plain parquet table any reader takes (trial_id column, one row per sample)
    raw = pd.read_parquet(b / T.SAMPLES_DIR / SF.COMPACTED)
    assert len(raw) == len(s) and list(raw["trial_id"]) == list(s["trial_id"])
    # categorical ids: the same trials and points
    _, sc = T.read_run(b, ids="category")
    assert isinstance(sc["trial_id"].dtype, pd.CategoricalDtype)
    assert list(sc["trial_id"].astype(str)) == list(s["trial_id"]) and np.array_equal(sc["x_m"], s["x_m"])


def test_a_lost_index_is_rebuilt_from_the_compacted_file(tmp_path, caplog):
    run = tmp_path / "RUN"
    rows, _ = make_run(run)
    T.compact_samples(run)
    before = T.read_run(run)
    (run / T.TRIALS_FILE).unlink()  # every row gone: the compacted file holds them all
    trials, s = T.read_run(run)
    assert "recovered" in caplog.text
    assert list(trials["trial_id"]) == [r["trial_id"] for r in rows]
    assert trials.loc[4, "status"] == "failed" and trials.loc[4, "reason"] == "diverged"
    assert T.repair_index(run) == 9 and T.repair_index(run) == 0
    after = T.read_run(run)
    pd.testing.assert_frame_equal(before[1], after[1])
    pd.testing.assert_frame_equal(before[0][list(after[0].columns)], after[0], check_dtype=False)


def test_a_trial_written_after_compaction_is_read_from_its_own_file(tmp_path):
    run = tmp_path / "RUN"
    make_run(run)
    T.compact_samples(run)
    new = samples(12, 99)
    T.write_trial(run, row("t02", rep=2), new)  # a resumed runner writes a trial again
    _, s = T.read_run(run)
    assert np.array_equal(s.loc[s["trial_id"] == "t02", "x_m"].to_numpy(), new["x_m"].to_numpy())
    assert (s["trial_id"] == "t02").sum() == 12
    # compacting again takes the new copy and leaves one file
    T.compact_samples(run)
    assert files(run) == [SF.COMPACTED]
    _, s2 = T.read_run(run)
    assert np.array_equal(s2.loc[s2["trial_id"] == "t02", "x_m"].to_numpy(), new["x_m"].to_numpy())


def test_a_compaction_killed_after_its_rename_loses_nothing(tmp_path, monkeypatch):
    run = tmp_path / "RUN"
    make_run(run)
    clean = T.read_run(run)

    def killed(self, *a, **k):  # the kill lands after the rename, before the merged files are removed
        raise KeyboardInterrupt

    monkeypatch.setattr(SF.Path, "unlink", killed)
    with pytest.raises(KeyboardInterrupt):
        T.compact_samples(run)
    monkeypatch.undo()
    assert SF.COMPACTED in files(run) and len(files(run)) == 10  # both copies on disk
    for a, b in zip(clean, T.read_run(run)):
        pd.testing.assert_frame_equal(a, b)


def test_a_cut_compacted_file_is_named(tmp_path):
    run = tmp_path / "RUN"
    make_run(run)
    T.compact_samples(run)
    path = run / T.SAMPLES_DIR / SF.COMPACTED
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(DataError, match=r"@compacted.parquet: cannot be read as parquet"):
        T.read_run(run)


def test_the_sink_writes_what_compaction_would(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    make_run(a)
    T.compact_samples(a)
    sink = T.compaction_sink(b)
    sink.FLUSH_ROWS = 100  # written batch by batch (a real run: every 65,536 rows)
    rows = [row(f"t{k:02d}", rep=k % 3, speed=17 + 16 * (k // 3)) for k in range(9)]
    data = [samples(50 + 7 * k, k) for k in range(9)]
    rows[4]["status"], rows[4]["reason"], data[4] = "failed", "diverged", None
    T.write_reference(b, "sq", square_path(0.1, [0, 0, 0], "xy"))
    for k in range(0, 9, 4):
        T.write_trials(b, rows[k:k + 4], data[k:k + 4], sink=sink)
    assert any(p.name.startswith(f".{SF.COMPACTED}.") for p in (b / T.SAMPLES_DIR).iterdir())  # along the way
    assert T.compact_samples(b, sink) == 9 and files(b) == [SF.COMPACTED]
    for x, y in zip(T.read_run(a), T.read_run(b)):
        pd.testing.assert_frame_equal(x, y)
    meta = pq.read_metadata(b / T.SAMPLES_DIR / SF.COMPACTED).metadata
    assert [t for t, _ in json.loads(meta[b"longreach_runs"])] == [r["trial_id"] for r in rows]


def test_tube_metric_is_the_same_from_either_form_and_from_categorical_sources(tmp_path):
    """Samples whose source is not their trial's ground truth are dropped the same way when
    ``source`` is read as a Categorical (a known count: 5 camera samples in one trial)."""
    run = tmp_path / "RUN"
    ref = square_path(0.1, [0, 0, 0], "xy")
    T.write_reference(run, "sq", ref)
    rows, data = [], []
    for k in range(6):
        src = np.where(np.arange(200) < (5 if k == 2 else 0), "camera", "mocap").astype(object)
        if k == 3:
            src[:3] = None  # no source: not the declared mocap either
        s = samples(200, k, source=src)
        rows.append(row(f"t{k}", rep=k % 3, speed=17 + 16 * (k // 3), sample_source="mocap"))
        data.append(s)
    T.write_trials(run, rows, data)
    trials, s = T.read_run(run)
    expect = evaluate_run(trials, s, {"sq": ref})
    assert list(expect.trials["n_not_ground_truth"]) == [0, 0, 5, 3, 0, 0]
    for compact in (False, True):
        if compact:
            T.compact_samples(run)
        tr, sc = read_for_tubes(run)
        assert isinstance(sc["source"].dtype, pd.CategoricalDtype)
        got = evaluate_run(tr, sc, {"sq": ref})
        pd.testing.assert_frame_equal(got.trials, expect.trials)
        pd.testing.assert_frame_equal(got.conditions, expect.conditions)
        assert got.warnings == expect.warnings
