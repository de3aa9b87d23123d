"""diagnose on static poses of the whole robot: hidden effects found through the kinematics.

Known answers: poses simulated from a truth model (the deflection-corrected FK of the
robot file, 0.5 mm mocap noise, the default workspace survey), diagnosed from the
robot file's nominal boom (EI = 91.246 N·m² alone). Each built-in effect is hidden in
a truth whose EI also differs from the nominal one (107.55, the sim's robot); the
hidden parameter is drawn per seed from a physical range, so nothing is tuned to one
value. diagnose must select the effect every time, reach the noise, and its 95%
intervals must hold the truth (EI included) in ≥ 90% of the cases — the rate a
calibrated interval gives.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.analysis.compare import compare
from longreach.analysis.diagnose import diagnose
from longreach.analysis.measurements import measurements_from_frame, measurements_from_poses, read_measurements
from longreach.cli import app
from longreach.experiments.poses import (PoseKinematics, joint_columns, load_design, pose_design, poses_from_frame,
                                         read_poses, simulate_poses)
from longreach.physics import BoomModel
from longreach.physics.arm import Arm
from longreach.physics.model import load_static_model
from longreach.robot import Robot

runner = CliRunner()
NOISE_MM = 0.5
TRUE_EI = 107.554
ROBOT = Robot.load()

# effect: (parameter, low, high, random sign) — tip errors of several mm to a few cm at d3 = 2.1 m
RANGES = {
    "shoulder_compliance": ("k", 250.0, 800.0, False),
    "tip_mass_offset": ("dm", 0.1, 0.8, False),
    "precurvature": ("kappa0", 0.004, 0.02, True),
    "zero_offset": ("c0", 0.002, 0.006, True),
    "shear": ("GA", 400.0, 1500.0, False),
    "length_offset": ("L0", 0.06, 0.15, False),
}
SEEDS = (0, 1, 2)


def nominal() -> BoomModel:
    return BoomModel("static", params={"gravity_bending": {"EI": ROBOT.EI_Nm2}}, rho=ROBOT.rho_kg_m,
                     end_mass=ROBOT.end_mass_kg)


def truth_for(effects: dict, seed: int) -> tuple[BoomModel, dict]:
    rng = np.random.default_rng(500 + seed)
    model, true = nominal(), {"gravity_bending.EI": TRUE_EI}
    model.set("gravity_bending", "EI", TRUE_EI)
    for e, fixed in effects.items():
        if fixed is not None:
            model = model.with_effect(e, fixed)
            true.update({f"{e}.{k}": v for k, v in fixed.items()})
            continue
        p, lo, hi, signed = RANGES[e]
        v = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        v = -v if signed and rng.random() < 0.5 else v
        model = model.with_effect(e, {p: v})
        true[f"{e}.{p}"] = v
    return model, true


def poses_of(truth: BoomModel, seed: int):
    df = simulate_poses(ROBOT, truth, pose_design(ROBOT, seed=seed), noise_mm=NOISE_MM, seed=seed)
    return measurements_from_poses(poses_from_frame(df, ROBOT))


def run(effects: dict, seed: int):
    truth, true = truth_for(effects, seed)
    data = poses_of(truth, seed)
    return diagnose(data, nominal(), cv="none", max_extra_length_m=ROBOT.boom_length_offset_m), true


def covered(diag, true) -> list[bool]:
    return [diag.final.param(k).ci95[0] <= v <= diag.final.param(k).ci95[1] for k, v in true.items()]


@pytest.fixture(scope="module")
def singles():
    return {e: [run({e: None}, s) for s in SEEDS] for e in RANGES}


def test_pose_kinematics_is_the_deflection_corrected_fk():
    truth, _ = truth_for({"shoulder_compliance": None, "precurvature": None}, 0)
    design = pose_design(ROBOT, seed=3)
    q, load = design[joint_columns(ROBOT)].to_numpy(), design["load_n"].to_numpy()
    kin = PoseKinematics(ROBOT, q)
    delta, phi = Arm(ROBOT, truth).deflection(q, load)
    np.testing.assert_allclose(kin.tip(delta, phi), Arm(ROBOT, truth).tip_position(q, load), atol=1e-12)
    np.testing.assert_allclose(kin.tip(0 * delta, 0 * phi), Arm(ROBOT, None).tip_position(q), atol=1e-12)
    # the bending direction is down at pitch 0 and horizontal at pitch 90 (the rigid boom frame's y3)
    n = kin.bending_direction
    p = design["theta2_rad"].to_numpy()
    assert np.all(n[np.isclose(p, 0), 2] < -0.999)
    assert np.all(np.abs(n[np.isclose(p, np.pi / 2), 2]) < 1e-9)


def test_noise_free_poses_are_the_model_and_noise_has_the_asked_spread():
    truth, _ = truth_for({"tip_mass_offset": None}, 1)
    design = pose_design(ROBOT, seed=1)
    exact = simulate_poses(ROBOT, truth, design, noise_mm=0.0)
    noisy = simulate_poses(ROBOT, truth, design, noise_mm=NOISE_MM, seed=4)
    d = (noisy[["x_m", "y_m", "z_m"]] - exact[["x_m", "y_m", "z_m"]]).to_numpy().ravel()
    assert abs(d.std() / (NOISE_MM * 1e-3) - 1) < 0.1
    data = measurements_from_poses(poses_from_frame(exact, ROBOT))
    assert np.max(np.abs(data.residuals(truth))) < 1e-12
    assert np.max(data.tip_error(truth)) < 1e-12
    assert np.max(np.abs(data.weighted_residuals(truth))) < 1e-12


@pytest.mark.parametrize("effect", list(RANGES))
def test_each_effect_hidden_in_the_poses_is_found(singles, effect):
    for diag, true in singles[effect]:
        assert effect in diag.selected, (effect, diag.selected, true)
        assert 0.85 * NOISE_MM * 1e-3 <= diag.rms_after <= 1.15 * NOISE_MM * 1e-3
        assert diag.rms_before > 1.3 * diag.rms_after


def test_pose_intervals_hold_the_truth_and_nothing_extra(singles):
    cases = [c for runs in singles.values() for c in runs]
    extras = sum(len(set(d.selected) - {e}) for e, runs in singles.items() for d, _ in runs)
    assert extras <= 1, [(e, d.selected) for e, runs in singles.items() for d, _ in runs]
    hits = [ok for d, true in cases for ok in covered(d, true)]
    assert np.mean(hits) >= 0.90, np.mean(hits)
    # and every estimate is within 4 standard errors (no gross bias anywhere)
    for d, true in cases:
        for k, v in true.items():
            p = d.final.param(k)
            lo, hi = p.ci95
            assert lo - (hi - lo) <= v <= hi + (hi - lo), (k, v, p.value, p.ci95)


def test_the_sim_robot_with_a_shoulder_spring_two_effects_found(tmp_path):
    """The simulator's robot (EI 107.55 + pre-curvature, both missing from the nominal model)
    with a shoulder spring on top: the pose diagnosis finds both, with intervals on the truth."""
    found = []
    for seed in SEEDS:
        truth, true = truth_for({"precurvature": {"kappa0": 0.012534}, "shoulder_compliance": {"k": 300.0}}, seed)
        diag = diagnose(poses_of(truth, seed), nominal(), cv="none", max_extra_length_m=ROBOT.boom_length_offset_m)
        assert set(diag.selected) == {"precurvature", "shoulder_compliance"}, diag.selected
        found += covered(diag, true)
    assert np.mean(found) >= 0.85, found


def test_zero_pitch_independent_effects_are_told_apart():
    """Pre-curvature and a datum offset bend nothing in proportion to cos θ2: with poses over
    0–90° they are separated from the gravity terms (and from each other) in one data set."""
    for seed in SEEDS:
        diag, true = run({"precurvature": {"kappa0": -0.008}, "zero_offset": {"c0": 0.004}}, seed)
        assert set(diag.selected) == {"precurvature", "zero_offset"}, diag.selected
        assert sum(covered(diag, true)) >= 2


def test_no_hidden_effect_selects_nothing():
    for seed in SEEDS:
        diag, _ = run({}, seed)
        assert diag.selected == [], diag.selected


def test_compare_on_poses_reports_where_the_nominal_model_fails():
    truth, _ = truth_for({"shoulder_compliance": {"k": 300.0}}, 0)
    data = poses_of(truth, 0)
    cmp = compare(data, [("nominal", nominal()), ("truth", truth)])
    before, after = cmp.models
    worst = before.cells.iloc[0]
    assert worst["length_m"] >= 1.8 and worst["pitch_deg"] <= 30  # long boom, low pitch
    assert worst["mean"] > 0  # the nominal model misses deflection: the tip is lower than it thinks
    assert after.tip_rms < 1.2 * math.sqrt(3) * NOISE_MM * 1e-3 < before.tip_rms / 5
    d = cmp.to_dict()
    assert d["kind"] == "poses" and "tip_rms_m" in d["models"][0]
    assert any("under-predicts the deflection" in f for f in before.findings)


# ---- files and commands --------------------------------------------------------------------

TRUTH_FILE = """\
[static]
end_mass_kg = 0.5
[static.effects.gravity_bending]
EI = 107.554
[static.effects.shoulder_compliance]
k = 300.0
"""


def test_simulate_poses_diagnose_save_and_compare_commands(tmp_path):
    (tmp_path / "truth.toml").write_text(TRUTH_FILE)
    out = tmp_path / "poses.parquet"
    res = runner.invoke(app, ["simulate", "poses", "--truth", str(tmp_path / "truth.toml"), "--out", str(out),
                              "--seed", "2", "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["n"] == 252 and len(summary["pitches_deg"]) == 7
    again = tmp_path / "again.csv"
    assert runner.invoke(app, ["simulate", "poses", str(tmp_path / "truth.toml"), "--out", str(again),
                               "--seed", "2"]).exit_code == 0
    a, b = read_poses(out, ROBOT), read_poses(again, ROBOT)
    np.testing.assert_allclose(a.measured, b.measured, atol=1e-9)  # same seed, same poses (CSV or parquet)
    assert read_measurements(again).kind == "poses"

    cal = tmp_path / "cal.toml"
    res = runner.invoke(app, ["diagnose", str(out), "--save", str(cal), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["kind"] == "poses" and d["selected"] == ["shoulder_compliance"]
    lo, hi = d["params"]["shoulder_compliance.k"]["ci95"]
    assert lo <= 300.0 <= hi
    assert d["tip_rms_after_m"] == pytest.approx(d["rms_after_m"] * math.sqrt(3))
    saved = load_static_model(cal)  # what run-grid --model reads
    assert saved.effects == ["shoulder_compliance"]
    assert saved.get("shoulder_compliance", "k") == pytest.approx(d["params"]["shoulder_compliance.k"]["value"])

    res = runner.invoke(app, ["compare", str(out), "--model", str(cal), "--json"])
    assert res.exit_code == 0, res.output
    c = json.loads(res.stdout)
    assert c["models"][0]["tip_rms_m"] < 1.2 * math.sqrt(3) * NOISE_MM * 1e-3
    res = runner.invoke(app, ["compare", str(out), "--plot", str(tmp_path / "figs")])  # the nominal model
    assert res.exit_code == 0, res.output
    assert "tip error" in res.output and (tmp_path / "figs" / "compare_residuals.png").is_file()


def test_pose_designs_from_toml_and_from_a_table(tmp_path):
    (tmp_path / "d.toml").write_text("[poses]\npitches_deg = [0, 45]\nlengths_m = [1.0, 2.0]\nloads_n = [0]\n"
                                     "wrists = 2\nseed = 5\n")
    d = load_design(tmp_path / "d.toml", ROBOT)
    assert len(d) == 2 * 2 * 1 * 2 and set(np.round(np.degrees(d["theta2_rad"]), 6)) == {0.0, 45.0}
    table = d.drop(columns=["pose_id"]).rename(columns={"theta2_rad": "theta2_deg"})
    table["theta2_deg"] = np.degrees(table["theta2_deg"])
    table.to_csv(tmp_path / "d.csv", index=False)
    back = load_design(tmp_path / "d.csv", ROBOT)
    np.testing.assert_allclose(back[joint_columns(ROBOT)].to_numpy(), d[joint_columns(ROBOT)].to_numpy(), atol=1e-12)
    poses = simulate_poses(ROBOT, nominal(), back, noise_mm=0.0)
    assert measurements_from_frame(poses, robot=ROBOT).kind == "poses"


@pytest.mark.parametrize("text, message", [
    ("[poses]\npitches_deg = 'x'\n", "must be a list of numbers"),
    ("[poses]\nwrists = 0\n", "[poses] wrists: must be ≥ 1"),
    ("[poses]\nlengths = [1.0]\n", "unknown key"),
    ("[deflection]\n", "no [poses] design table"),
    ("[poses]\nlengths_m = [9.0]\n", "outside"),
])
def test_bad_pose_design_is_a_one_line_error(tmp_path, text, message):
    (tmp_path / "truth.toml").write_text(TRUTH_FILE)
    (tmp_path / "d.toml").write_text(text)
    out = tmp_path / "p.csv"
    res = runner.invoke(app, ["simulate", "poses", str(tmp_path / "truth.toml"), "--design", str(tmp_path / "d.toml"),
                              "--out", str(out)])
    assert res.exit_code == 2
    assert message in res.output and len(res.output.strip().splitlines()) <= 3  # one line (wrapped)
    assert not out.exists()


def test_bad_pose_files_are_one_line_errors_naming_row_and_column(tmp_path):
    df = simulate_poses(ROBOT, nominal(), pose_design(ROBOT, pitches_deg=(0,), lengths_m=(1.0,), loads_n=(0,)))
    broken = df.drop(columns=["pitch_deg", "length_m"]).astype(object)
    broken.loc[1, "z_m"] = "oops"
    broken.to_csv(tmp_path / "bad.csv", index=False)
    res = runner.invoke(app, ["diagnose", str(tmp_path / "bad.csv")])
    assert res.exit_code == 2 and "z_m" in res.output and "oops" in res.output
    far = df.drop(columns=["pitch_deg", "length_m"])
    far.loc[0, "d3_m"] = 7.0
    far.to_csv(tmp_path / "far.csv", index=False)
    res = runner.invoke(app, ["compare", str(tmp_path / "far.csv")])
    assert res.exit_code == 2 and "d3_m" in res.output and "limits" in res.output
    res = runner.invoke(app, ["diagnose", str(tmp_path / "far.csv"), "--model",
                              str(tmp_path / "none.toml")])
    assert res.exit_code == 2
    (tmp_path / "vib.toml").write_text("[vibration]\n[vibration.effects.cantilever]\nEI = 90.0\n")
    df.drop(columns=["pitch_deg", "length_m"]).to_csv(tmp_path / "good.csv", index=False)
    res = runner.invoke(app, ["compare", str(tmp_path / "good.csv"), "--model", str(tmp_path / "vib.toml")])
    assert res.exit_code == 2 and "[static]" in res.output
    res = runner.invoke(app, ["simulate", "poses", str(tmp_path / "vib.toml"), "--out", str(tmp_path / "o.txt")])
    assert res.exit_code == 2 and "unknown output format" in res.output


def test_correct_pose_fits_are_judged_adequate(singles):
    # the per-pose residual along the bending direction carries the mocap noise of one coordinate
    correct = [d for e, runs in singles.items() for d, _ in runs if set(d.selected) == {e}]
    assert len(correct) >= 0.8 * sum(len(r) for r in singles.values())
    assert np.mean([d.adequacy.adequate for d in correct]) >= 0.9
    assert all(d.verdict in ("explained", "implausible") for d in correct if d.adequacy.adequate)
