"""``design``: planning the deflection readings that separate rival models (issue 15).

Known answers: a shoulder spring's extra sag c·L·(F L + w L²/2)/k grows with length and
load and falls with pitch, so against the base model the best first reading is the
longest length under the largest load, horizontal; the refit-aware χ² equals the RSS a
rival really gains when it is refitted to old + new readings (exact for models linear in
their compliances); and on confounded simulated truths measuring the plan makes diagnose
select the truth (the full count is bench/bench_design.py).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.analysis.design import (Limits, Rival, candidate_grid, expected_extra_chi2, limits_for,
                                       plan_deflection, plan_from_rivals, read_plan, reading_resolution)
from longreach.analysis.design_search import (_fitted_u, _jacobian, _pair_scores, _pairs, deflection_predictor,
                                              posterior_draws)
from longreach.analysis.measurements import measurements_from_frame
from longreach.analysis.simulate import DeflectionDesign, simulate_deflection
from longreach.cli import app
from longreach.errors import DataError
from longreach.physics import BoomModel
from longreach.robot import Robot

ROOT = Path(__file__).resolve().parents[2]
AUTHORS = ROOT.parent / "shared" / "data" / "giraf" / "cantilever_deflection" / "deflection_test_040425.csv"
needs_authors = pytest.mark.skipif(not AUTHORS.is_file(), reason="the authors' data folder is absent")
runner = CliRunner()


def base(end_mass=0.025484) -> BoomModel:
    return BoomModel("static", end_mass=end_mass, rho=0.188, params={"gravity_bending": {"EI": 91.246}})


def some_data(model, seed=0, noise=0.5e-3):
    rows = pd.DataFrame({"length_m": np.repeat([0.3, 0.8, 1.3, 1.8], 3), "load_n": np.tile([0.0, 2.0, 4.0], 4),
                         "pitch_deg": 0.0})
    return measurements_from_frame(simulate_deflection(model, DeflectionDesign(rows=rows), noise_m=noise, seed=seed),
                                   "static")


def fixed_rival(data, model, effects):
    keys = frozenset(f"{e}.{p}" for e, p in model.free_parameters())
    return Rival(effects, data.fit(model, fixed=keys))


def test_first_point_is_where_the_rivals_differ_most():
    """Base vs base + shoulder spring: the difference grows with L and F and with cos θ2."""
    spring = base().with_effect("shoulder_compliance", {"k": 500.0})
    data = some_data(spring)
    rivals = [fixed_rival(data, base(), []), fixed_rival(data, spring, ["shoulder_compliance"])]
    limits = Limits(0.135, 2.745, 20.0, 10.0, pitches_deg=(0.0, 45.0))  # no deflection cap: the corner is allowed
    grid = candidate_grid(rivals[0].fit.model, limits)
    chosen, curve, *_ = plan_from_rivals(data, rivals, grid, 0.5e-3, 3, refit=False)
    first = grid.iloc[chosen[0]]
    assert (first["length_m"], first["load_n"], first["pitch_deg"]) == (2.745, 20.0, 0.0)
    assert np.all(np.diff(curve) > 0)  # every reading adds evidence
    assert len(set(chosen)) == len(chosen)  # no condition twice


def test_refit_aware_chi2_is_what_a_real_refit_gains():
    """shoulder spring true, shear the rival (both linear in their compliances and 1/EI): the linearised
    χ²_extra equals the rival's RSS increase when it is refitted to the old readings plus new ones that
    are exactly the true rival's predictions."""
    truth = base().with_effect("shoulder_compliance", {"k": 600.0})
    noisy = some_data(truth, seed=3)  # the rival fitted to noisy data: its old RSS is not zero
    rival_model = base().with_effect("shear")
    rival = Rival(["shear"], noisy.fit(rival_model))
    true = Rival(["shoulder_compliance"], noisy.fit(base().with_effect("shoulder_compliance")))
    new = pd.DataFrame({"length_m": [0.2, 2.5, 2.7], "load_n": [20.0, 1.0, 0.0], "pitch_deg": 0.0})
    sigma = 1e-3
    predicted = expected_extra_chi2(noisy, true, rival, new, sigma) * sigma**2
    # the real thing: the noisy old data plus new readings that are exactly the truth rival's predictions
    y_new = true.fit.model.deflection(new["length_m"].to_numpy(), new["load_n"].to_numpy(), 0.0)[0]
    both = measurements_from_frame(pd.concat([noisy.frame, new.assign(deflection_m=y_new)], ignore_index=True),
                                   "static")
    refit = both.fit(rival_model)
    # the truth rival misses nothing on the new readings, so the rival's gain over its old RSS is the χ²
    assert refit.rss - rival.fit.rss == pytest.approx(predicted, rel=1e-3)
    no_refit = expected_extra_chi2(noisy, true, rival, new, sigma, refit=False) * sigma**2
    assert no_refit > predicted  # refitting lets EI and GA absorb part of the difference


def test_default_space_pitches_the_boom_where_precurvature_alone_bends_it():
    """Pre-curvature against a tip-mass offset, data taken level: at pitch 0 κ0·L²/2 and Δm·g·L³/(3EI) differ
    only by a shape EI and the rest absorb, but pointing the boom up (θ2 = 90°) gravity's part vanishes
    (cos θ2 = 0) and the pre-curvature's stays. The default design space is the robot's pitches
    0, 45, 90° (its θ2 range is −30…100°), so the plan must read at 90°, first on the longest boom
    (κ0·L²/2 grows with L; the tip-mass rival predicts 0 there at any load)."""
    truth = base().with_effect("precurvature", {"kappa0": 0.002})
    data = some_data(truth, seed=2, noise=1.0e-3)
    robot = Robot.load()
    limits = limits_for(robot, data)
    assert limits.pitches_deg == (0.0, 45.0, 90.0)
    plan = plan_deflection(data, base(), 4, limits, between=["precurvature", "tip_mass_offset"],
                           max_extra_length_m=robot.boom_length_offset_m)
    pts = plan.points
    assert pts["pitch_deg"].iloc[0] == 90.0 and pts["length_m"].iloc[0] == pytest.approx(2.745)
    # that one reading decides "pre-curvature true" (the tip-mass rival, refitted, still predicts 0 there);
    # the other order (a tip mass true, pre-curvature refitted) needs gravity, so the plan goes level too
    assert pts["expected_delta_bic"].iloc[0] > 0 and (pts["pitch_deg"] == 90.0).sum() >= 2, pts
    names = [r.name for r in plan.rivals]
    at90 = pts[pts["pitch_deg"] == 90.0]
    kappa = plan.rivals[names.index("precurvature")].fit.model.params["precurvature"]["kappa0"]
    assert at90[f"pred_{names.index('tip_mass_offset')}_m"].abs().max() < 1e-9  # gravity's terms: cos 90° = 0
    assert at90[f"pred_{names.index('precurvature')}_m"].to_numpy() == pytest.approx(
        kappa * at90["length_m"].to_numpy() ** 2 / 2, rel=1e-6)
    level = plan_deflection(data, base(), 4, limits_for(robot, data, pitches_deg=[0.0]),
                            between=["precurvature", "tip_mass_offset"], max_extra_length_m=robot.boom_length_offset_m)
    assert set(level.points["pitch_deg"]) == {0.0}  # --pitch-deg overrides the default space
    assert plan.curve[3] >= 10 > level.curve[3]  # pitched, 4 readings are expected to decide; level, not


def test_posterior_draws_have_the_posterior_mean_and_covariance():
    """The 2p sigma points of a fit's parameters: their mean is the fit, their covariance M⁻¹ exactly."""
    truth = base().with_effect("shoulder_compliance", {"k": 600.0})
    data = some_data(truth, seed=4)
    model = data.fit(base().with_effect("shoulder_compliance")).model
    free = [("gravity_bending", "EI", "inverse"), ("shoulder_compliance", "k", "inverse")]
    J = _jacobian(model, free, lambda m: np.asarray(data.predictor()(m), float)) / 0.5e-3
    M = J.T @ J
    u = np.array([_fitted_u(m, free) for m in posterior_draws(model, free, M)])
    assert len(u) == 4
    assert u.mean(axis=0) == pytest.approx(_fitted_u(model, free), rel=1e-9)
    dev = u - _fitted_u(model, free)
    assert dev.T @ dev / len(u) == pytest.approx(np.linalg.inv(M), rel=1e-6)


def test_expected_difference_over_the_posterior_adds_the_truths_own_spread():
    """A truth linear in its fitted parameters (1/EI, 1/k): over the draws, the mean squared difference to
    a rival is the difference at the fit plus the truth's prediction variance J C Jᵀ (C = M⁻¹), point by point."""
    truth = base().with_effect("shoulder_compliance", {"k": 600.0})
    data = some_data(truth, seed=5)
    rivals = [Rival(["shoulder_compliance"], data.fit(base().with_effect("shoulder_compliance"))),
              fixed_rival(data, base(), [])]
    grid = candidate_grid(rivals[0].fit.model, Limits(0.135, 2.745, 20.0, 10.0))
    predict = deflection_predictor(grid)
    preds = [predict(r.fit.model) for r in rivals]
    sigma = 0.5e-3
    pair = _pairs(data, rivals, preds, predict, sigma, np.ones(len(grid), bool))[0]
    assert (pair.truth, pair.refit) == (0, 1) and pair.d.shape == (4, len(grid), 1)
    Ja = _jacobian(rivals[0].fit.model, rivals[0].free, predict) / sigma
    Jo = _jacobian(rivals[0].fit.model, rivals[0].free, lambda m: np.asarray(data.predictor()(m), float)) / sigma
    spread = np.einsum("gp,pq,gq->g", Ja, np.linalg.inv(Jo.T @ Jo), Ja)
    d_hat = (preds[0] - preds[1]) / sigma
    assert (pair.d[:, :, 0] ** 2).mean(axis=0) == pytest.approx(d_hat**2 + spread, rel=1e-5, abs=1e-9)
    point = _pairs(data, rivals, preds, predict, sigma, np.ones(len(grid), bool), posterior=False)[0]
    assert point.d.shape == (1, len(grid), 1) and point.d[0, :, 0] == pytest.approx(d_hat)


def test_a_rival_that_can_follow_the_truths_draws_gains_nothing_from_them():
    """The base (EI) true, base + shoulder spring refitted: the rival nests the truth (linear in 1/EI, 1/k),
    so whatever draw of EI the truth takes, on the old data and on the new alike, the rival follows it;
    averaged over the posterior, its expected ΔBIC at every grid point is the point estimate's, draw by
    draw. (Were the draws scored against the rival's fit to the old data, they would earn credit that no
    reading provides.) The other order is not nested: there the draws change the score."""
    data = some_data(base(), seed=6)
    rivals = [Rival([], data.fit(base())),
              Rival(["shoulder_compliance"], data.fit(base().with_effect("shoulder_compliance", {"k": 2000.0})))]
    grid = candidate_grid(rivals[0].fit.model, Limits(0.135, 2.745, 20.0, 10.0, pitches_deg=(0.0, 45.0)))
    predict = deflection_predictor(grid)
    preds = [predict(r.fit.model) for r in rivals]
    ok = np.ones(len(grid), bool)
    drawn = _pairs(data, rivals, preds, predict, 0.5e-3, ok)
    point = _pairs(data, rivals, preds, predict, 0.5e-3, ok, posterior=False)
    n_after = data.targets().size + 1
    nested = [_pair_scores(p, p.start(True), n_after, True) for p in (drawn[0], point[0])]
    assert (drawn[0].truth, drawn[0].refit) == (0, 1) and nested[0].shape == (2, len(grid))
    assert nested[0] == pytest.approx(np.broadcast_to(nested[1], nested[0].shape), rel=1e-4, abs=1e-6)
    other = [_pair_scores(p, p.start(True), n_after, True) for p in (drawn[1], point[1])]
    assert np.abs(other[0].mean(axis=0) - other[1][0]).max() > 1e-3


def test_reading_resolution_and_limits():
    assert reading_resolution(np.array([0.0, 0.004, 0.013, 0.216])) == pytest.approx(0.001)
    assert reading_resolution(np.array([0.0012345, 0.0457891, 0.1])) == 0.0
    lo, hi = limits_for(Robot.load()).min_length_m, limits_for(Robot.load()).max_length_m
    assert (lo, hi) == pytest.approx((0.39 - 0.255, 3.0 - 0.255))


def test_bad_plans_are_refused(tmp_path):
    limits = limits_for(Robot.load())
    cases = {"empty.csv": "length_m,load_n,pitch_deg\n", "dup.csv": "length_m,load_n\n1.0,2\n1.5,0\n1.0,2\n",
             "long.csv": "length_m,load_n\n1.0,2\n4.0,0\n", "neg.csv": "length_m,load_n\n1.0,-2\n",
             "nolen.csv": "load_n\n1\n"}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(DataError) as exc:
            read_plan(tmp_path / name, limits)
        assert name in str(exc.value) and "\n" not in str(exc.value)
    assert "row 4 repeats the condition of row 2" in _err(read_plan, tmp_path / "dup.csv", limits)
    assert "row 3, column 'length_m'" in _err(read_plan, tmp_path / "long.csv", limits)


def _err(fn, *args):
    try:
        fn(*args)
    except DataError as exc:
        return str(exc)
    return ""


def _one_line_exit_2(result):
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_cli_bad_inputs_exit_2_and_write_nothing(tmp_path):
    data = tmp_path / "d.csv"
    simulate_deflection(base().with_effect("shear", {"GA": 2000.0}), noise_m=0.5e-3).to_csv(data, index=False)
    out = tmp_path / "plan.csv"
    for args in (["--n", "0"], ["--n", "3", "--between", "shear,no_such_effect"], ["--n", "3", "--between", "shear"],
                 ["--n", "3", "--min-length-m", "2.0", "--max-length-m", "1.0"], ["--n", "3", "--max-load-n", "-1"],
                 ["--n", "3", "--max-length-m", "5"], ["--n", "3", "--pitch-deg", "120"]):
        _one_line_exit_2(runner.invoke(app, ["design", str(data), "--out", str(out), *args]))
        assert not out.exists()
    out.write_text("keep me\n")
    _one_line_exit_2(runner.invoke(app, ["design", str(data), "--out", str(out), "--n", "3"]))
    assert out.read_text() == "keep me\n"
    bad = tmp_path / "bad_plan.csv"
    bad.write_text("length_m,load_n\n1.0,2\n1.0,2\n")
    truth = tmp_path / "t.toml"
    truth.write_text('[static]\nbase = "gravity_bending"\n[static.effects.gravity_bending]\nEI = 91.246\n'
                     '[static.effects.shear]\nGA = 2000.0\n')
    res = runner.invoke(app, ["simulate", "deflection", str(truth), "--at", str(bad), "--out", str(tmp_path / "r.csv")])
    _one_line_exit_2(res)
    assert not (tmp_path / "r.csv").exists()


def test_diagnose_reads_several_files_of_one_kind(tmp_path):
    a, b, f = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "f.csv"
    df = simulate_deflection(base().with_effect("shear", {"GA": 2000.0}), noise_m=0.5e-3)
    df.iloc[:60].to_csv(a, index=False)
    df.iloc[60:].to_csv(b, index=False)
    pd.DataFrame({"length_m": [0.5, 1.0, 1.5], "f_hz": [9.0, 3.0, 1.5]}).to_csv(f, index=False)
    res = runner.invoke(app, ["diagnose", str(a), str(b), "--tip-mass-kg", "0.025484", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["n"] == len(df) and out["selected"] == ["shear"]
    _one_line_exit_2(runner.invoke(app, ["diagnose", str(a), str(f)]))


@needs_authors
def test_authors_file_plan_simulate_and_diagnose(tmp_path):
    """The real file's near-equal candidates: a plan within the limits, filled from a truth, decided by diagnose."""
    plan = tmp_path / "plan.csv"
    res = runner.invoke(app, ["design", str(AUTHORS), "--tip-mass-kg", "0.025484", "--n", "8", "--out", str(plan),
                              "--between", "shear,shoulder_compliance,length_offset", "--json",
                              "--plot", str(tmp_path / "figs")])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert [Path(p).name for p in out["plots"]] == ["design.png"] and Path(out["plots"][0]).stat().st_size > 0
    assert {r["name"] for r in out["rivals"]} == {"precurvature + shear", "precurvature + shoulder_compliance",
                                                  "precurvature + length_offset"}
    assert out["noise_m"] == pytest.approx(1.77e-3, rel=0.05)  # the best model's residual RMS, above 1 mm / √12
    assert out["expected_delta_bic"] > out["delta_bic_now"]
    assert len(out["expected_delta_bic_by_n"]) >= 8 and all(np.diff(out["expected_delta_bic_by_n"]) > -1e-9)
    df = read_plan(plan, limits_for(Robot.load()))
    assert len(df) == 8 and list(df.columns) == ["length_m", "load_n", "pitch_deg"]
    for p in out["points"]:  # no load bends the boom past the data's largest deflection/length (10.7 %)
        assert max(p["predicted_m"].values()) <= 0.1074 * p["length_m"] * 1.02
        # nor puts more root moment on it than the data's largest (20 N at 1.000 m), nor more than 2 × 20 N
        assert p["load_n"] * p["length_m"] <= 20.0 + 1e-9 and p["load_n"] <= 40.0
    assert out["limits"]["max_moment_nm"] == pytest.approx(20.0) and out["limits"]["max_load_n"] == 40.0
    # the default space: the robot's pitches 0, 45, 90° (the file is level); the posterior-averaged score
    assert out["limits"]["pitches_deg"] == [0.0, 45.0, 90.0] and "posterior" in out["criterion"]
    assert {p["pitch_deg"] for p in out["points"]} > {0.0}
    truth = tmp_path / "t.toml"
    truth.write_text('[static]\nbase = "gravity_bending"\nrho_kg_m = 0.188\nend_mass_kg = 0.025484\n'
                     '[static.effects.gravity_bending]\nEI = 114.46\n[static.effects.precurvature]\nkappa0 = 0.0126\n'
                     '[static.effects.shear]\nGA = 1911.0\n')
    results = tmp_path / "results.csv"
    res = runner.invoke(app, ["simulate", "deflection", str(truth), "--at", str(plan), "--out", str(results),
                              "--noise-mm", "1.77", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["n"] == 8
    res = runner.invoke(app, ["diagnose", str(AUTHORS), str(results), "--tip-mass-kg", "0.025484", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["n"] == 53 + 8


# ---- acceptance, sized for a loaded machine (the full count: bench/bench_design.py) -------------

def test_measuring_the_plan_finds_confounded_truths():
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from bench_design import AUTHORS as BENCH_AUTHORS, CASES, trial
    finally:
        sys.path.pop(0)
    if not BENCH_AUTHORS.is_file():
        pytest.skip("the authors' data folder is absent")
    from longreach.analysis.measurements import read_measurements

    conditions = read_measurements(BENCH_AUTHORS).frame[["length_m", "load_n", "pitch_deg"]]
    # 1 mm noise (the bench's default is the authors' 1.767 mm: there pitch 0 alone cannot always decide)
    rows = [trial(effect, seed, [12], conditions, noise_m=1.0e-3) for effect in CASES for seed in (0, 1)]
    planned = sum(r["planned"][12] for r in rows)
    randomly = sum(r["random"][12] for r in rows)
    assert planned >= len(rows) - 1, rows
    assert planned >= randomly, rows
