"""diagnose: the selection machinery, the authors' data (deflection and vibration), the command."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.analysis.diagnose import (constrained_fit, cross_validated_rms, diagnose, length_folds, effect_is_testable)
from longreach.analysis.measurements import measurements_from_frame, read_measurements
from longreach.analysis.simulate import DeflectionDesign, simulate_deflection, simulate_vibration
from longreach.cli import app
from longreach.physics import BoomModel, load_model_file
from longreach.robot import Robot

runner = CliRunner()
NOISE = 0.5e-3


def base(**kw):
    return BoomModel("static", end_mass=0.5, rho=0.188, params={"gravity_bending": {"EI": 91.246}}, **kw)


def authors_deflection(giraf):
    return giraf / "cantilever_deflection" / "deflection_test_040425.csv"


def authors_frequencies(giraf, tmp_path):
    """The authors' step-record frequencies as SPEC §4 data: free length = extension + 0.265 m."""
    raw = pd.read_csv(giraf / "resonance_step_velocity" / "frequency_data.csv")
    df = pd.DataFrame({"length_m": raw["Boom Length (m)"] + 0.265, "f_hz": raw["Sine Fit Freq (Hz)"]})
    path = tmp_path / "step_frequencies.csv"
    df.to_csv(path, index=False)
    return path


# ---- machinery ------------------------------------------------------------------------

def test_length_folds_hold_whole_lengths_out_and_cover_every_row():
    L = np.repeat([0.3, 0.6, 0.9, 1.2, 1.5, 1.8, 2.1], 4)
    folds = length_folds(L, 5)
    assert len(folds) == 5
    assert np.all(np.sum(folds, axis=0) == 1)  # every row in exactly one test fold
    for f in folds:
        assert set(np.round(L[f], 6)).isdisjoint(set(np.round(L[~f], 6)))
    assert length_folds([0.5, 0.5, 1.0], 5) == []  # fewer than 3 lengths: no CV


def test_cross_validated_rms_is_the_noise_for_the_true_model_and_larger_for_a_wrong_one():
    truth = base().with_effect("shear", {"GA": 1500.0})
    data = measurements_from_frame(simulate_deflection(truth, noise_m=NOISE, seed=4))
    folds = length_folds(data.length_m, 5)
    good = cross_validated_rms(data, base().with_effect("shear"), folds)
    bad = cross_validated_rms(data, base(), folds)
    assert good == pytest.approx(NOISE, rel=0.25)
    assert bad > 2 * good


def test_beam_column_is_untestable_at_zero_pitch():
    design = DeflectionDesign(pitches_deg=(0.0,))
    data = measurements_from_frame(simulate_deflection(base(), design, noise_m=NOISE))
    assert not effect_is_testable(data, base(), "beam_column")
    assert effect_is_testable(data, base(), "shear")
    diag = diagnose(data, base(), cv="none")
    assert any("beam_column cannot be tested" in w for w in diag.warnings)


def test_a_negative_stiffness_is_pinned_at_its_bound_not_reported():
    """Frequencies of a pure joint spring: the bending compliance wants to be negative."""
    truth = BoomModel("vibration", end_mass=0.5, params={"cantilever": {"EI": float("inf")},
                                                           "joint_compliance": {"k_j": 60.0}})
    df = simulate_vibration(truth, noise_rel=0.01, seed=1)
    df["f_hz"] *= (df["length_m"] / df["length_m"].min()) ** 0.05  # flatter than any spring can make it
    data = measurements_from_frame(df, "vibration")
    fit = constrained_fit(data, BoomModel("vibration", end_mass=0.5).with_effect("joint_compliance"))
    assert fit.ok and "cantilever.EI" in fit.pinned
    assert fit.result.model.EI == float("inf")
    assert fit.result.k == 1  # a pinned parameter is not counted in BIC


def test_report_has_every_step_with_candidates_cis_and_cv():
    truth = base().with_effect("precurvature", {"kappa0": 0.005}).with_effect("shear", {"GA": 2000.0})
    data = measurements_from_frame(simulate_deflection(truth, noise_m=NOISE, seed=2))
    diag = diagnose(data, base())
    out = diag.to_dict()
    assert set(diag.selected) == {"precurvature", "shear"}
    assert out["rms_before_m"] > 5 * out["rms_after_m"]
    assert len(out["steps"]) == 3 and out["steps"][-1]["added"] is None
    for step in out["steps"]:
        assert step["cv_rms_m"] is not None
        for c in step["candidates"]:
            assert {"effect", "delta_bic", "rms_m", "cv_rms_m", "params"} <= set(c)
            if c["status"] == "fitted":
                assert c["cv_rms_m"] > 0
                for eff, ps in c["params"].items():
                    for p in ps.values():
                        assert p["ci95"][0] <= p["value"] <= p["ci95"][1]
    # the CV error falls with the selection and ends near the noise
    cv = [s["cv_rms_m"] for s in out["steps"]]
    assert cv[0] > cv[1] > cv[2] and cv[2] < 1.3 * NOISE
    assert out["ranking"][0]["delta_bic"] >= out["ranking"][1]["delta_bic"]


# ---- the authors' data ----------------------------------------------------------------------

def test_authors_deflection_rms_falls_to_below_2_5_mm_with_a_confounding_warning(giraf):
    data = read_measurements(authors_deflection(giraf))
    start = BoomModel("static", end_mass=0.025484, rho=0.188)
    diag = diagnose(data, start)
    assert diag.rms_before == pytest.approx(6.349e-3, abs=2e-5)
    assert diag.rms_after <= 2.5e-3
    assert diag.selected[0] == "precurvature"  # the biggest single gain, ΔBIC 73
    assert diag.ranking[0].delta_bic == pytest.approx(72.8, abs=0.5)
    # the added stiffness and EI trade off: the warning names EI and both stiffness effects
    conf = [w for w in diag.warnings if "confounded" in w and "gravity_bending.EI" in w]
    assert any("shear" in w and "shoulder_compliance" in w for w in conf), diag.warnings
    # all at pitch 0: beam-column cannot be tested, and diagnose says so
    assert any(w.startswith("beam_column cannot be tested") for w in diag.warnings)
    assert diag.final_cv_rms < 0.5 * diag.steps[0].cv_rms


def test_authors_vibration_selects_joint_compliance_over_the_cantilever(giraf, tmp_path):
    data = read_measurements(authors_frequencies(giraf, tmp_path))
    assert data.kind == "vibration"
    behind = Robot.load().boom_length_offset_m  # 0.255 m of boom between the clamp and the pitch axis
    diag = diagnose(data, BoomModel("vibration", end_mass=0.5, rho=0.188), max_extra_length_m=behind)
    # the joint spring first (39% → 10%), then the hub it turns (the exact eigenproblem sees it): → 3%
    assert diag.selected == ["joint_compliance", "hub_inertia"]
    assert diag.rms_before > 0.35 and diag.steps[1].result.rms < 0.11 and diag.rms_after < 0.04
    assert 0.02 < diag.final.model.get("hub_inertia", "J_h") < 0.2  # kg·m²: a deployer of ~1 kg at ~0.25 m
    assert not any(w.startswith("hub_inertia cannot be tested") for w in diag.warnings)
    # a length offset fits better, but only by making the boom 0.52 m longer than stated:
    # it would have to bend behind the pitch axis
    lo = [c for c in diag.ranking if c.effect == "length_offset"][0]
    assert lo.status == "implausible" and "behind the stated clamp" in lo.note
    assert lo.delta_bic > diag.ranking[0].delta_bic
    # without that geometric limit the length offset is still not chosen: an offset of 0.52 m
    # is more than the plausible range of a clamp error (half the shortest length)
    free = diagnose(data, BoomModel("vibration", end_mass=0.5, rho=0.188), cv="none")
    assert free.selected == ["joint_compliance", "hub_inertia"]
    lo = [c for c in free.ranking if c.effect == "length_offset"][0]
    assert lo.status == "implausible" and "shortest length" in lo.note


def test_fit_vibration_then_diagnose_on_the_step_records(giraf, tmp_path):
    records = sorted((giraf / "resonance_step_velocity").glob("*_trial1.csv"))
    freq = tmp_path / "step.csv"
    res = runner.invoke(app, ["fit-vibration", *map(str, records), "--window", "full", "--length-offset-m", "0.265",
                              "--out", str(freq), "--json"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["diagnose", str(freq), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["selected"][0] == "joint_compliance"
    assert out["rms_after_rel"] < out["rms_before_rel"] / 3


# ---- the command ----------------------------------------------------------------------------

def sim_file(tmp_path, truth, name="d.csv", seed=0):
    df = simulate_deflection(truth, noise_m=NOISE, seed=seed)
    path = tmp_path / name
    df.to_csv(path, index=False)
    return path


def test_cli_json_keys_save_and_history(tmp_path):
    data = sim_file(tmp_path, base().with_effect("zero_offset", {"c0": 0.003}))
    cal = tmp_path / "cal.toml"
    res = runner.invoke(app, ["diagnose", str(data), "--save", str(cal), "--plot", str(tmp_path / "fig"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert {"rms_before_m", "rms_after_m", "selected", "ranking", "warnings", "steps"} <= set(out)
    assert out["selected"] == ["zero_offset"]
    assert {"effect", "delta_bic", "rms_m", "params"} <= set(out["ranking"][0])
    assert all("cv_rms_m" in s for s in out["steps"])
    model = load_model_file(cal)["static"]
    assert model.effects == ["zero_offset"]
    assert model.get("zero_offset", "c0") == pytest.approx(0.003, abs=3e-4)
    assert out["history_version"] == 1
    assert len(list((tmp_path / "fig").glob("*.png"))) == 3
    # calibrate-ei --save appends to the same history; history shows the fall
    res = runner.invoke(app, ["calibrate-ei", str(data), "--save", str(cal), "--json"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["history", str(cal), "--json"])
    assert res.exit_code == 0, res.output
    versions = json.loads(res.stdout)["versions"]
    assert [v["command"] for v in versions] == ["diagnose", "calibrate-ei"]
    assert versions[1]["rms"] > versions[0]["rms"]


def test_cli_user_effect_is_saved_with_its_file(tmp_path):
    from pathlib import Path

    wrist = Path(__file__).resolve().parents[2] / "examples" / "effects" / "wrist_sag.py"
    truth_toml = tmp_path / "truth.toml"
    truth_toml.write_text(f'[static]\nend_mass_kg = 0.5\neffects_files = ["{wrist}"]\n'
                          '[static.effects.gravity_bending]\nEI = 91.246\n[static.effects.wrist_sag]\nk_w = 25.0\n')
    data = tmp_path / "sim.csv"
    res = runner.invoke(app, ["simulate", "deflection", str(truth_toml), "--out", str(data), "--seed", "5",
                              "--trust-effects"])  # a data file runs no code unless asked
    assert res.exit_code == 0, res.output
    cal = tmp_path / "sub" / "cal.toml"
    res = runner.invoke(app, ["diagnose", str(data), "--effects-file", str(wrist), "--save", str(cal), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["selected"] == ["wrist_sag"]
    model = load_model_file(cal, trust_effects=True)["static"]  # its effect file, relative to the calibration
    assert model.get("wrist_sag", "k_w") == pytest.approx(25.0, rel=0.05)


def test_cli_starts_from_a_calibration(tmp_path):
    truth = base().with_effect("precurvature", {"kappa0": 0.004}).with_effect("shear", {"GA": 2500.0})
    data = sim_file(tmp_path, truth)
    cal = tmp_path / "start.toml"
    res = runner.invoke(app, ["calibrate-ei", str(data), "--effects", "precurvature", "--save", str(cal)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["diagnose", str(data), "--model", str(cal), "--json"])
    out = json.loads(res.stdout)
    assert out["start_effects"] == ["precurvature"] and out["selected"] == ["shear"]
    assert "precurvature" not in [r["effect"] for r in out["ranking"]]


@pytest.mark.parametrize("args,message", [
    (["--candidates", "no_such_effect"], "unknown static effect 'no_such_effect'"),
    (["--save", "cal.txt"], "a calibration is a .toml file"),
    (["--folds", "1"], "--folds must be"),
])
def test_cli_bad_options_one_line_exit_2_nothing_written(tmp_path, args, message):
    data = sim_file(tmp_path, base())
    args = [a if not a.endswith(".txt") else str(tmp_path / a) for a in args]
    res = runner.invoke(app, ["diagnose", str(data), *args])
    assert res.exit_code == 2
    assert message in res.output and "Traceback" not in res.output
    assert not list(tmp_path.glob("cal*"))


def test_cli_bad_data_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("length_m,height_m\n0.5,0.1\n")
    res = runner.invoke(app, ["diagnose", str(bad)])
    assert res.exit_code == 2 and "neither deflection measurements" in res.output
    cal = tmp_path / "v.toml"
    cal.write_text("[vibration]\n[vibration.effects.cantilever]\nEI = 90.0\n")
    data = sim_file(tmp_path, base())
    res = runner.invoke(app, ["diagnose", str(data), "--model", str(cal)])
    assert res.exit_code == 2 and "has no [static] model table" in res.output


def test_a_broken_user_effect_is_reported_not_a_traceback(tmp_path):
    (tmp_path / "broken.py").write_text('from longreach import effect\n\n@effect(params={"a": ("m", 0.001)})\n'
                                        'def broken(c, a):\n    """typo"""\n    return c.nonexistent * a\n')
    data = sim_file(tmp_path, base().with_effect("zero_offset", {"c0": 0.003}))
    res = runner.invoke(app, ["diagnose", str(data), "--effects-file", str(tmp_path / "broken.py"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["selected"] == ["zero_offset"]
    assert any(w.startswith("broken could not be fitted") and "AttributeError" in w for w in out["warnings"])
    res = runner.invoke(app, ["diagnose", str(data), "--effects-file", str(tmp_path / "broken.py"), "--effects", "broken"])
    assert res.exit_code == 2 and "cannot be evaluated" in res.output and "Traceback" not in res.output
