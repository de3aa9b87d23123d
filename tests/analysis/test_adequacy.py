"""Adequacy against the noise, and the data sanity around it (issue 11 items 1 and 5).

Known answers: residuals that are pure noise of a known σ, or noise plus a known shape;
the authors' cantilever file (whole-mm readings); files with mm under `_m` headers,
planted outliers and copied rows.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.analysis.adequacy import assess, duplicate_groups, grid_step, model_free_noise
from longreach.analysis.diagnose import diagnose
from longreach.analysis.measurements import read_measurements
from longreach.analysis.simulate import simulate_deflection
from longreach.cli import app
from longreach.errors import DataError
from longreach.physics import BoomModel

runner = CliRunner()


def grid_design(repeats: int = 1) -> pd.DataFrame:
    L, F = np.meshgrid([0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0], [0.0, 1.0, 2.5, 5.0, 7.5, 10.0])
    d = pd.DataFrame({"length_m": L.ravel(), "load_n": F.ravel()})
    return pd.concat([d] * repeats, ignore_index=True)


def base(**kw) -> BoomModel:
    return BoomModel("static", end_mass=0.5, rho=0.188, params={"gravity_bending": {"EI": 91.246}}, **kw)


# ---- the noise and its source -------------------------------------------------------------------

def test_pure_noise_is_adequate_and_the_model_free_sigma_is_right():
    design = grid_design()
    hits, sig = [], []
    for seed in range(40):
        r = np.random.default_rng(seed).normal(0, 0.5e-3, len(design))
        a = assess(r, design, 1)
        hits.append(a.adequate)
        sig.append(a.noise)
        assert a.noise_source == "model-free"
    assert np.mean(hits) >= 0.95
    assert np.median(sig) == pytest.approx(0.5e-3, rel=0.1)


def test_a_missing_term_is_found_along_the_variables_it_lives_on():
    design = grid_design()
    L, F = design["length_m"].to_numpy(), design["load_n"].to_numpy()
    flagged = []
    for seed in range(20):
        r = np.random.default_rng(seed).normal(0, 0.3e-3, len(design)) + 2e-4 * F * L**3
        a = assess(r, design, 1)
        flagged.append(not a.adequate)
        if not a.adequate:
            assert any("length_m" in v or "load_n" in v for v in a.structured)
    assert np.mean(flagged) >= 0.95
    a = assess(np.random.default_rng(0).normal(0, 0.3e-3, len(design)) + 2e-4 * F * L**3, design, 1)
    assert "still missing something" in a.summary() and "at long lengths" in a.summary()
    assert a.ratio > 2


def test_replicates_give_the_pure_error_and_a_lack_of_fit_test():
    design = grid_design(repeats=3)
    rng = np.random.default_rng(1)
    noise = rng.normal(0, 0.4e-3, len(design))
    a = assess(noise, design, 1)
    assert a.noise_source == "replicates" and a.adequate
    assert a.noise == pytest.approx(0.4e-3, rel=0.15)
    # a residual that differs between conditions but is smooth in neither: only replicates can see it
    bumps = np.tile(rng.normal(0, 1.0e-3, len(design) // 3), 3)
    b = assess(noise + bumps, design, 1)
    assert not b.adequate and b.p_value < 1e-6 and b.ratio > 2


def test_whole_mm_readings_set_the_noise_floor_at_the_quantisation():
    assert grid_step(np.arange(0, 0.05, 0.001)) == pytest.approx(1e-3)
    assert grid_step(np.random.default_rng(0).uniform(0, 0.05, 40)) is None
    design = grid_design()
    measured = np.round(np.random.default_rng(2).uniform(0, 0.05, len(design)), 3)
    a = assess(np.zeros(len(design)), design, 1, measured=measured)
    assert a.noise_source == "resolution" and a.noise == pytest.approx(1e-3 / np.sqrt(12))


def test_the_users_noise_is_used_when_the_data_cannot_tell():
    design = grid_design()
    r = np.random.default_rng(3).normal(0, 1e-3, len(design))
    a = assess(r, design, 1, noise=0.25e-3)
    assert a.noise_source == "user" and a.noise == 0.25e-3
    assert not a.adequate and a.ratio > 3  # the residual is 4× what the user says the noise is


def test_copied_rows_are_named_and_not_counted_as_repeats():
    frame = pd.DataFrame({"length_m": [0.5, 0.5, 1.0, 1.5], "load_n": [0, 0, 1, 2], "y": [1.0, 1.0, 2.0, 3.0]})
    assert duplicate_groups(frame) == [[0, 1]]
    design = grid_design()
    r = np.random.default_rng(4).normal(0, 0.5e-3, len(design))
    # copies of 10 rows: identical readings would fake a zero pure error
    idx = np.arange(10)
    d2 = pd.concat([design, design.iloc[idx]], ignore_index=True)
    r2 = np.concatenate([r, r[idx]])
    meas = np.concatenate([np.arange(len(design)) * 1e-4 + 1e-5, (np.arange(len(design)) * 1e-4 + 1e-5)[idx]])
    a = assess(r2, d2, 1, measured=meas)
    assert len(a.duplicates) == 10 and a.replicate_groups == 0
    assert a.noise_source == "model-free"


def test_model_free_needs_neighbours():
    assert model_free_noise(np.zeros(3), pd.DataFrame({"length_m": [1.0, 2.0, 3.0]})) is None


# ---- the authors' cantilever file --------------------------------------------------------------

def test_authors_file_precurvature_and_shear_against_the_1_mm_resolution(giraf):
    data = read_measurements(giraf / "cantilever_deflection" / "deflection_test_040425.csv")
    model = BoomModel("static", end_mass=0.25 / 9.81, rho=0.188, params={"gravity_bending": {"EI": 91.246}})
    from longreach.analysis.adequacy import assess_fit

    bare = assess_fit(data, data.fit(model))
    fit = data.fit(model.with_effect("precurvature").with_effect("shear"))
    a = assess_fit(data, fit)
    # the readings are whole millimetres: the floor is the quantisation, 0.29 mm
    assert a.noise_source == "resolution" and a.noise == pytest.approx(1e-3 / np.sqrt(12))
    # the base model is structured along length and load; with precurvature + shear the residual
    # (1.7 mm) is still 6× that floor, but no longer a smooth function of length or load
    assert not bare.adequate and bare.structured
    assert not a.adequate and not a.structured
    assert 5 < a.ratio < 7.5
    assert a.scatter is not None and a.rms > 1.5 * a.scatter
    assert "no smooth structure" in a.summary()


# ---- data sanity --------------------------------------------------------------------------------

def test_mm_under_m_headers_is_an_error_naming_the_column(tmp_path):
    df = simulate_deflection(base(), noise_m=0.5e-3, seed=0)
    bad = df.copy()
    bad["deflection_m"] *= 1e3
    p = tmp_path / "mm_deflection.csv"
    bad.to_csv(p, index=False)
    with pytest.raises(DataError, match="deflection_m.*row .*look like mm"):
        read_measurements(p)
    res = runner.invoke(app, ["diagnose", str(p)])
    assert res.exit_code == 2 and "deflection_m" in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1
    bad = df.copy()
    bad["length_m"] *= 1e3
    p2 = tmp_path / "mm_length.csv"
    bad.to_csv(p2, index=False)
    res = runner.invoke(app, ["calibrate-ei", str(p2)])
    assert res.exit_code == 2 and "'length_m', row 2" in res.output and "mm" in res.output


def _with_outliers(tmp_path):
    truth = base().with_effect("shear", {"GA": 2000.0})
    df = simulate_deflection(truth, noise_m=0.5e-3, seed=5)
    rows = [17, 60]
    df.loc[rows[0], "deflection_m"] += 10 * 0.5e-3
    df.loc[rows[1], "deflection_m"] -= 10 * 0.5e-3
    p = tmp_path / "outliers.csv"
    df.to_csv(p, index=False)
    return p, [r + 2 for r in rows]  # file rows (the header is row 1)


def test_outliers_are_named_by_row_and_robust_is_the_remedy(tmp_path):
    p, rows = _with_outliers(tmp_path)
    data = read_measurements(p)
    diag = diagnose(data, base(), cv="none")
    assert sorted(o["row"] for o in diag.outliers) == rows
    assert any("--robust" in w and f"{rows[0]}" in w for w in diag.warnings)
    rob = diagnose(data, base(), cv="none", robust=True)
    assert "shear" in rob.selected
    ga = rob.final.param("shear.GA").value
    assert ga == pytest.approx(2000.0, rel=0.25)


def test_cli_diagnose_json_reports_adequacy_and_robust(tmp_path):
    p, rows = _with_outliers(tmp_path)
    res = runner.invoke(app, ["diagnose", str(p), "--json", "--folds", "3", "--robust"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["robust"] is True and "shear" in out["selected"]
    assert set(out) >= {"adequate", "noise_m", "noise_source", "lack_of_fit", "verdict"}
    assert set(out["lack_of_fit"]) >= {"statistic", "p_value", "variables"}


def test_cli_copied_rows_are_named(tmp_path):
    df = simulate_deflection(base(), noise_m=0.5e-3, seed=1)
    df = pd.concat([df, df.iloc[[3]]], ignore_index=True)
    p = tmp_path / "copied.csv"
    df.to_csv(p, index=False)
    res = runner.invoke(app, ["diagnose", str(p), "--json", "--folds", "3"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert any("rows 5, " in w and "identical" in w for w in out["warnings"]), out["warnings"]


def test_calibrate_ei_reports_adequacy(giraf):
    res = runner.invoke(app, ["calibrate-ei", str(giraf / "cantilever_deflection" / "deflection_test_040425.csv"),
                              "--effects", "precurvature,shear", "--tip-mass-kg", str(0.25 / 9.81), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["adequate"] is False and out["noise_source"] == "resolution"
    assert out["noise_m"] == pytest.approx(1e-3 / np.sqrt(12))
    res = runner.invoke(app, ["calibrate-ei", str(giraf / "cantilever_deflection" / "deflection_test_040425.csv"),
                              "--noise-mm", "-1"])
    assert res.exit_code == 2 and "--noise-mm" in res.output
