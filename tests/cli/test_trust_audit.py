"""An adversarial audit of what the bad-input suites did not try (on the synthetic stand-in of
the authors' data, so it runs in any clone):

- ``--overwrite`` of a RUN that holds a file of the user's *under a RUN's own name or folder*: a
  parquet of theirs in ``samples/`` or ``references/``, a ``tubes.parquet`` or ``run.toml`` they
  wrote, ``samples/`` a link to their folder, the RUN itself a link: refused, nothing deleted
  (a RUN was replaced whole before, these with it);
- a RUN index or samples file with the right columns but the wrong types (text, flags): one line,
  exit 2 (a pyarrow traceback before, or speeds of True/False taken as 1/0 mm/s);
- a square metres wide in a grid spec: the one "cannot reach" line, no numpy overflow warning.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import pandas as pd
import pytest
from cli_cases import snapshot
from synthetic_giraf import make_world
from typer.testing import CliRunner

from longreach.cli import app

runner = CliRunner()


def invoke(args):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = runner.invoke(app, [str(a) for a in args])
    return res, [w for w in caught if not issubclass(w.category, (DeprecationWarning, PendingDeprecationWarning))]


def refused(res, shown, *words) -> str:
    err = res.stderr.strip()
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert res.exit_code == 2, res.output
    assert len(err.splitlines()) == 1 and "Traceback" not in res.output, err
    assert not shown, [str(w.message) for w in shown]
    for w in words:
        assert w in err, (w, err)
    return err


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    base = tmp_path_factory.mktemp("audit")
    world = make_world(base)
    logs = sorted((world.G / "grid" / "processed").glob("*.csv"))
    mapping = world.X / "giraf_grid.toml"
    res, _ = invoke(["import-trials", *logs, "--mapping", mapping, "--out", base / "RUN"])
    assert res.exit_code == 0, res.output
    res, _ = invoke(["tube-report", base / "RUN"])
    assert res.exit_code == 0, res.output
    return base / "RUN", logs[0], mapping


def _mine(p: Path) -> None:
    pd.DataFrame({"my_numbers": [1.0, 2.0]}).to_parquet(p)


USERS = {
    "a parquet of the user's in samples/": lambda r: _mine(r / "samples" / "mine.parquet"),
    "a parquet of the user's in references/": lambda r: _mine(r / "references" / "mine.parquet"),
    "the user's own tubes.parquet": lambda r: _mine(r / "tubes.parquet"),
    "the user's own run.toml": lambda r: (r / "run.toml").write_text("# my notes on this run\n"),
}


@pytest.mark.parametrize("what", list(USERS))
def test_overwrite_never_deletes_a_users_file_under_a_runs_own_name(run, what, tmp_path):
    src, log, mapping = run
    target = tmp_path / "R"
    shutil.copytree(src, target)
    USERS[what](target)
    before = snapshot(target)
    for cmd in (["import-trials", log, "--mapping", mapping, "--out", target, "--overwrite"],
                ["route", "--primitive", mapping.parents[2] / "shared" / "data" / "giraf" / "cable_routing" /
                 "CLIVE_TRAJ_SMOOTH.csv", "--out", target, "--overwrite"]):
        refused(*invoke(cmd), "never deletes files longreach did not write")
        assert snapshot(target) == before


def test_overwrite_never_follows_a_link(run, tmp_path):
    src, log, mapping = run
    theirs = tmp_path / "their_samples"
    shutil.copytree(src / "samples", theirs)  # the same files, but the user's folder
    target = tmp_path / "R"
    shutil.copytree(src, target)
    shutil.rmtree(target / "samples")
    (target / "samples").symlink_to(theirs)
    kept = snapshot(theirs)
    refused(*invoke(["import-trials", log, "--mapping", mapping, "--out", target, "--overwrite"]), "samples")
    assert (target / "samples").is_symlink() and snapshot(theirs) == kept
    # the RUN folder itself a link to a RUN: the link is no RUN of the toolkit's to replace
    link = tmp_path / "L"
    link.symlink_to(src)
    kept = snapshot(src)
    refused(*invoke(["import-trials", log, "--mapping", mapping, "--out", link, "--overwrite"]), str(link))
    assert link.is_symlink() and snapshot(src) == kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["L", "R", "their_samples"]  # no folder left beside


def test_overwrite_still_replaces_a_run_of_only_its_own_files(run, tmp_path):
    """The other side: a RUN with its index, samples, references, tubes and run.toml all the
    toolkit's is replaced."""
    src, log, mapping = run
    target = tmp_path / "R"
    shutil.copytree(src, target)
    res, _ = invoke(["import-trials", log, "--mapping", mapping, "--out", target, "--overwrite"])
    assert res.exit_code == 0, res.output
    assert not (target / "tubes.parquet").exists()


def _retyped(src: Path, dst: Path, table: str, col: str, how) -> Path:
    shutil.copytree(src, dst)
    for p in ([dst / "trials.parquet"] if table == "trials" else sorted((dst / "samples").glob("*.parquet"))):
        df = pd.read_parquet(p)
        df[col] = how(df[col])
        df.to_parquet(p)
    return dst


@pytest.mark.parametrize("table, col, how, kind", [
    ("trials", "speed_mm_s", lambda s: s.astype(str), "str"),
    ("trials", "pitch_deg", lambda s: s.astype(str), "str"),
    ("trials", "speed_mm_s", lambda s: s > 20, "bool"),
    ("trials", "rep", lambda s: s.astype(str), "str"),
    ("samples", "x_m", lambda s: s.astype(str), "string"),
], ids=["speed-text", "pitch-text", "speed-flags", "rep-text", "x-text"])
def test_a_run_of_the_right_columns_but_wrong_types_is_refused_in_one_line(run, tmp_path, table, col, how, kind):
    src, _, _ = run
    bad = _retyped(src, tmp_path / "BAD", table, col, how)
    before = snapshot(tmp_path)
    err = refused(*invoke(["tube-report", bad, "--out", tmp_path / "t.parquet"]), col, "not numbers")
    assert kind in err, err
    assert snapshot(tmp_path) == before


def test_samples_times_of_flags_are_refused_where_they_are_read(run, tmp_path):
    """tube-report reads only the positions; whatever reads the times (compare-grid, fit-plant,
    the twin) gets the RUN through ``read_run``, which refuses them."""
    from longreach.errors import DataError
    from longreach.experiments import trials as trials_io

    src, _, _ = run
    bad = _retyped(src, tmp_path / "BAD", "samples", "t_s", lambda s: s > 1.0)
    with pytest.raises(DataError, match="column t_s of the samples holds bool values, not numbers"):
        trials_io.read_run(bad)


def test_a_square_metres_wide_is_one_line_without_a_numpy_warning(tmp_path, capfd):
    spec = tmp_path / "huge.toml"
    spec.write_text("[grid]\npitch_deg = [0]\nlength_m = [0.6]\nspeed_mm_s = [80]\nrepetitions = 1\n"
                    "[path]\nsize_m = 1e300\n")
    res, shown = invoke(["run-grid", "--spec", spec, "--out", tmp_path / "R"])
    refused(res, shown, "cannot reach the square's start corner")
    assert "RuntimeWarning" not in capfd.readouterr().err
    assert not (tmp_path / "R").exists()
