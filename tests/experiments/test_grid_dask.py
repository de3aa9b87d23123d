"""run-grid on Dask worker processes: each worker encodes its chunk's samples files
(``trials.encode_trials``) and the client only writes them; the data is the serial run's, a
Dask run resumes like any other, and an encoded batch travels with its own rows only."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from procs import KILL_AT_INDEX

from longreach.errors import DataError
from longreach.experiments import samples_files
from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, run_grid

distributed = pytest.importorskip("distributed")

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
batch = 2
"""


@pytest.fixture(scope="module")
def cluster():
    # worker processes (processes=True): every result crosses a socket, pickled, as on a real cluster
    import dask

    from longreach.experiments.gridexec import CLUSTER_CONFIG

    with dask.config.set(CLUSTER_CONFIG), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        yield c


@pytest.fixture
def spec(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return GridSpec.load(p)


def dataset(run):
    trials, samples = trials_io.read_run(run)
    keep = [c for c in trials.columns if c not in ("time", "provenance")]
    return (trials[keep].sort_values("trial_id").reset_index(drop=True),
            samples.sort_values(["trial_id", "t_s"]).reset_index(drop=True))


def assert_same(a, b):
    ta, sa = dataset(a)
    tb, sb = dataset(b)
    pd.testing.assert_frame_equal(ta, tb)
    pd.testing.assert_frame_equal(sa, sb)


def test_a_dask_run_is_the_serial_run(tmp_path, spec, cluster):
    serial = run_grid(spec, tmp_path / "serial", seed=3)
    dask = run_grid(spec, tmp_path / "dask", seed=3, scheduler=cluster.scheduler_address)
    assert (dask.n_run, dask.n_ok) == (serial.n_run, serial.n_ok) == (8, 8)
    assert_same(tmp_path / "serial", tmp_path / "dask")
    # a whole grid ends as one compacted file carrying every trial's row, as the serial run's
    files = sorted(p.name for p in (tmp_path / "dask" / "samples").iterdir())
    assert files == [samples_files.COMPACTED]
    meta = pq.read_metadata(tmp_path / "dask" / "samples" / samples_files.COMPACTED).metadata
    rows = {r["trial_id"]: r for r in json.loads(meta[b"longreach_trials"])}
    assert set(rows) == {t.trial_id for t in spec.trials(3)}
    assert all(r["n_samples"] > 0 for r in rows.values())


def test_the_workers_files_are_the_serial_writers_files(tmp_path, spec, cluster):
    # a run that is not whole keeps one file per trial: the workers' encoding of each (its
    # samples, its own row in the metadata) reads back as the serial run's
    serial = run_grid(spec, tmp_path / "serial", seed=3, limit=5)
    dask = run_grid(spec, tmp_path / "dask", seed=3, limit=5, scheduler=cluster.scheduler_address)
    assert serial.n_run == dask.n_run == 5
    names = sorted(p.name for p in (tmp_path / "serial" / "samples").glob("*.parquet"))
    assert len(names) == 5
    assert sorted(p.name for p in (tmp_path / "dask" / "samples").glob("*.parquet")) == names
    for name in names:
        a, b = (pq.read_table(tmp_path / run / "samples" / name) for run in ("serial", "dask"))
        assert a.replace_schema_metadata(None).equals(b.replace_schema_metadata(None))
        assert a.schema.metadata[b"longreach_trial"] == b.schema.metadata[b"longreach_trial"]
        # text columns in dictionary pages, the trajectory's floats in plain ones
        col = {pq.ParquetFile(tmp_path / "dask" / "samples" / name).metadata.row_group(0).column(i).path_in_schema:
               pq.ParquetFile(tmp_path / "dask" / "samples" / name).metadata.row_group(0).column(i).encodings
               for i in range(b.num_columns)}
        assert any("DICTIONARY" in e for e in col["trial_id"])
        assert not any("DICTIONARY" in e for e in col["x_m"])


def test_a_dask_run_cut_short_resumes_on_dask_to_the_serial_run(tmp_path, spec, cluster):
    run_grid(spec, tmp_path / "serial", seed=3)
    part = run_grid(spec, tmp_path / "dask", seed=3, limit=3, scheduler=cluster.scheduler_address)
    assert part.n_run == 3
    assert len(trials_io.read_run(tmp_path / "dask")[0]) == 3  # what was reported written is there
    rest = run_grid(spec, tmp_path / "dask", seed=3, resume=True, scheduler=cluster.scheduler_address)
    assert (rest.n_run, rest.n_skipped) == (5, 3)
    assert_same(tmp_path / "serial", tmp_path / "dask")


def test_workers_are_warmed_once_each(tmp_path, spec, cluster):
    from distributed import Client

    from longreach.experiments.gridchunk import RunContext
    from longreach.experiments.gridexec import warm_workers

    ctx = RunContext(spec=spec.raw, spec_source=spec.source)
    with Client(cluster) as client:
        assert warm_workers(client, ctx, spec.trials(0)[-1:]) == 2
    assert not any(tmp_path.glob("**/*.parquet"))  # a warm-up writes nothing


def _batch(n_trials=4, n=50):
    rng = np.random.default_rng(1)
    rows = [{"trial_id": f"t{i}", "pitch_deg": 0, "length_m": 0.6, "speed_mm_s": 50, "rep": i, "seed": i,
             "backend": "sim", "status": "ok"} for i in range(n_trials)]
    samples = [pd.DataFrame({c: rng.normal(size=n) for c in ("t_s", "x_m", "y_m", "z_m")})
               for _ in range(n_trials)]
    return rows, samples


def test_an_encoded_batch_travels_with_its_own_rows_only():
    rows, samples = _batch(n_trials=4, n=20_000)
    enc = trials_io.encode_trials(rows, samples, {"seed": 1})
    back = pickle.loads(pickle.dumps(enc, protocol=5))
    assert back.rows == enc.rows
    assert [bytes(f) for f in back.files] == [bytes(f) for f in enc.files]
    for a, b, s in zip(enc.tables, back.tables, samples):
        assert a.equals(b)
        np.testing.assert_array_equal(b["x_m"].to_numpy(), s["x_m"].to_numpy())
    # the tables are slices of one conversion of the batch: one trial alone pickles its
    # 20,000 rows × 5 columns (~0.9 MB), not the batch's 80,000
    one = trials_io.EncodedTrials(enc.rows[:1], enc.files[:1], enc.tables[:1])
    assert len(pickle.dumps(one.tables[0])) > 2_500_000  # what pickle would send without the IPC
    assert len(pickle.dumps(one, protocol=5)) < 2 * 20_000 * 5 * 8 + 2 * enc.files[0].size


def test_encode_then_write_is_write_trials(tmp_path):
    rows, samples = _batch()
    trials_io.write_trials(tmp_path / "a", rows, samples, provenance={"seed": 1})
    trials_io.write_encoded(tmp_path / "b", trials_io.encode_trials(rows, samples, {"seed": 1}), {"seed": 1})
    for i in range(4):
        a, b = ((tmp_path / r / "samples" / f"t{i}.parquet").read_bytes() for r in ("a", "b"))
        assert a == b
    ta, tb = (trials_io.read_run(tmp_path / r)[0] for r in ("a", "b"))
    pd.testing.assert_frame_equal(ta, tb)


@pytest.mark.parametrize("bad", [{"status": "weird"}, {"trial_id": "a b"}, {"speed_mm_s": "fast"}])
def test_a_bad_batch_is_refused_where_it_is_encoded(tmp_path, bad):
    rows, samples = _batch()
    rows[2] = {**rows[2], **bad}
    with pytest.raises(DataError):
        trials_io.encode_trials(rows, samples)
    assert not (tmp_path / "RUN").exists()


def test_samples_files_keep_dictionaries_for_text_only():
    table = pa.table({"trial_id": pa.array(["a"] * 10, pa.large_string()), "x_m": np.arange(10.0),
                      "source": pa.array(["mocap"] * 10)})
    assert samples_files.parquet_options(table.schema) == {"use_dictionary": ["trial_id", "source"]}
    assert pq.read_table(pa.BufferReader(samples_files.encode(table))).equals(table)




def test_a_killed_dask_client_loses_no_written_trial_and_resumes(tmp_path, spec, cluster):
    import os
    import signal
    import subprocess
    import sys

    run_grid(spec, tmp_path / "serial", seed=3)
    out = tmp_path / "dask"
    env = dict(os.environ, KILL_AT_INDEX="2", PYTHONWARNINGS="ignore")
    cmd = [sys.executable, "-c", KILL_AT_INDEX, "run-grid", "--spec", str(tmp_path / "tiny.toml"), "--out", str(out),
           "--seed", "3", "--scheduler", cluster.scheduler_address]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    on_disk = {p.stem for p in (out / "samples").glob("*.parquet")}
    assert len(on_disk) == 4  # two chunks of 2: the first indexed, the second's files only
    assert len(trials_io.read_run(out)[0]) == 4  # the index is rebuilt from the files' own rows
    from typer.testing import CliRunner

    from longreach.cli import app

    r = CliRunner().invoke(app, [*cmd[3:], "--resume", "--json"])  # as it was started, on Dask
    assert r.exit_code == 0, r.output
    assert (json.loads(r.stdout)["n_run"], json.loads(r.stdout)["n_skipped"]) == (4, 4)
    assert_same(tmp_path / "serial", out)
    assert len(pd.read_parquet(out / trials_io.TRIALS_FILE)) == 8
