"""What compare-grid and fit-plant refuse or state before simulating (analysis.gridchecks)."""

from __future__ import annotations


import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.analysis.gridchecks import check_conditions, check_same_robot, feature_exclusions
from longreach.analysis.gridcompare import GridData
from longreach.cli import app
from longreach.errors import DataError


def _data(**cols):
    tr = pd.DataFrame({"trial_id": ["a", "b"], "pitch_deg": [0.0, 90.0], "length_m": [0.6, 1.2],
                       "speed_mm_s": [17.0, 33.0], **cols})
    return GridData(tr, pd.DataFrame(), {})


def test_conditions_a_truth_needs():
    check_conditions(_data(), "RUN")
    with pytest.raises(DataError, match="trial b has speed_mm_s = nan"):
        check_conditions(_data(speed_mm_s=[17.0, np.nan]), "RUN")
    with pytest.raises(DataError, match="trial a has length_m = 0"):
        check_conditions(_data(length_m=[0.0, 1.0]), "RUN")
    with pytest.raises(DataError, match="no 'pitch_deg' column"):
        check_conditions(GridData(_data().trials.drop(columns="pitch_deg"), pd.DataFrame(), {}), "RUN")


def test_runs_of_different_robots(tmp_path):
    runs = []
    for name, sha in (("A", "1" * 64), ("B", "1" * 64), ("C", None), ("D", "2" * 64)):
        (tmp_path / name).mkdir()
        if sha:
            (tmp_path / name / "run.toml").write_text(f'[robot]\npath = "r{name}.toml"\nsha256 = "{sha}"\n')
        runs.append(tmp_path / name)
    check_same_robot(runs[:3])  # the same description twice, and a run that names none
    with pytest.raises(DataError, match="different robots"):
        check_same_robot(runs)


def test_feature_exclusions_are_stated():
    cells = pd.DataFrame({"pitch_deg": [0.0, 0.0], "length_m": [0.6, 0.9], "speed_mm_s": [17.0, 17.0],
                          "point95_m": [0.003, 0.004], "lag_s": [0.5, np.nan], "osc_amp_m": [0.001, np.nan]})
    (w,) = feature_exclusions(cells)
    assert w.startswith("1 condition(s)") and "length 0.9 m" in w
    assert feature_exclusions(cells.iloc[:1]) == []


def test_fit_plant_states_conditions_without_features(giraf, tmp_path):
    proc = giraf / "grid" / "processed"
    run = tmp_path / "RUN"
    res = CliRunner().invoke(app, ["import-trials", str(proc / "0722_length_24in_speed_10X_CONVERTED.csv"),
                                   "--mapping", "experiments/giraf_grid.toml", "--out", str(run), "--json"])
    assert res.exit_code == 0, res.output
    for f in (run / "samples").glob("*.parquet"):  # every lap cut to 40 samples: a task error, no features
        pd.read_parquet(f).iloc[:40].to_parquet(f)
    out = tmp_path / "twin.toml"
    res = CliRunner().invoke(app, ["fit-plant", str(run), "--out", str(out), "--params", "blossoming.beta",
                                   "--max-iter", "1", "--scan", "0", "--json"])
    assert res.exit_code == 0, res.output
    assert "1 condition(s) have no trajectory features" in res.stderr
    assert out.is_file()
