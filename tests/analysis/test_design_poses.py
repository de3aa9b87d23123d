"""Pose plans (issue 15): the poses that separate rival models on the whole robot, measured with
``measure-poses --plan`` on the sim backend, then decided by ``diagnose``; the load limits of a
plan (root moment, axial load) against hand-computed values."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.analysis.design import Limits, Rival, load_limit, plan_from_rivals
from longreach.analysis.design_poses import pose_grid, pose_predictor, read_pose_plan
from longreach.analysis.measurements import measurements_from_poses
from longreach.cli import app
from longreach.errors import DataError
from longreach.experiments.poses import joint_columns, pose_design, poses_from_frame, simulate_poses
from longreach.physics import BoomModel
from longreach.robot import Robot

runner = CliRunner()
ROBOT = Robot.load()

# the simulator's boom with a residual curvature and nothing else: at a single pitch its sag
# (κL²/2) looks like a shoulder spring's (∝ L³ at no load) on four lengths
TRUTH = """
[static]
base = "gravity_bending"
rho_kg_m = 0.188
end_mass_kg = 0.5
g_m_s2 = 9.81
[static.effects.gravity_bending]
EI = 91.246
[static.effects.precurvature]
kappa0 = 0.006
"""
OLD_DESIGN = """
[poses]
pitches_deg = [0]
lengths_m = [0.8, 1.4, 2.0, 2.6]
loads_n = [0]
wrists = 2
seed = 1
"""


def nominal() -> BoomModel:
    return BoomModel("static", params={"gravity_bending": {"EI": ROBOT.EI_Nm2}}, rho=ROBOT.rho_kg_m,
                     end_mass=ROBOT.end_mass_kg)


def invoke(args):
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def test_pose_plan_measured_on_the_sim_lets_diagnose_find_the_curved_boom(tmp_path):
    """Old poses at pitch 0 only: diagnose takes the pre-curvature for a shoulder spring. The plan
    (≤ 20 poses, other pitches) measured with measure-poses --plan on the sim backend decides."""
    truth, old, plan, new = (tmp_path / f for f in ("truth.toml", "old.csv", "plan.csv", "new.csv"))
    truth.write_text(TRUTH)
    (tmp_path / "old.toml").write_text(OLD_DESIGN)
    invoke(["simulate", "poses", truth, "--design", tmp_path / "old.toml", "--noise-mm", "0.5", "--seed", "1",
            "--out", old])
    cal = tmp_path / "cal.toml"
    before = json.loads(invoke(["diagnose", old, "--save", cal, "--json"]).stdout)
    assert before["selected"] != ["precurvature"], before["selected"]  # the old data are fooled
    d = json.loads(invoke(["design", old, "--between", "shoulder_compliance,precurvature", "--n", "12",
                           "--out", plan, "--history", cal, "--json"]).stdout)
    assert d["kind"] == "poses" and d["n"] == 12 and d["expected_delta_bic"] >= 10
    assert {r["name"] for r in d["rivals"]} == {"shoulder_compliance", "precurvature"}
    design = read_pose_plan(plan, ROBOT)  # the plan file passes its own reader's checks
    assert len(design) == 12 and len({round(p["pitch_deg"]) for p in d["points"]}) >= 3
    m = json.loads(invoke(["measure-poses", "--backend", "sim", "--truth", truth, "--plan", plan, "--out", new,
                           "--option", "disturbance_m_s2=0", "--settle-timeout-s", "60", "--json"]).stdout)
    assert m["n_ok"] >= 11, m["failed"]  # the 3 m boom pointing up rings long: a pose may not settle
    after = json.loads(invoke(["diagnose", old, new, "--save", cal, "--json"]).stdout)
    assert after["selected"] == ["precurvature"], after["selected"]
    # history shows the step: diagnose (fooled) → design (the plan) → diagnose on old + new (decided)
    h = json.loads(invoke(["history", cal, "--json"]).stdout)["versions"]
    assert [v["command"] for v in h] == ["diagnose", "design", "diagnose"]
    assert str(plan) in h[1]["note"] and h[2]["effects"] == ["precurvature"]
    assert f"v2 design: plan {plan}" in invoke(["history", cal]).stdout.replace("\n", "")


def _fixed(data, model, effects):
    keys = frozenset(f"{e}.{p}" for e, p in model.free_parameters())
    return Rival(effects, data.fit(model, fixed=keys))


def test_first_pose_is_where_a_shoulder_spring_moves_the_tip_most():
    """Fixed rivals base vs base + shoulder spring: the spring's tip shift L·cos θ2·(F L + w L²/2)/k
    is largest level (θ2 = 0), at the longest boom, under the largest load."""
    spring = nominal().with_effect("shoulder_compliance", {"k": 500.0})
    old = simulate_poses(ROBOT, spring, pose_design(ROBOT, pitches_deg=(30,), lengths_m=(1.0, 2.0), loads_n=(0,),
                                                    wrists=1), noise_mm=0.5)
    data = measurements_from_poses(poses_from_frame(old, ROBOT))
    rivals = [_fixed(data, nominal(), []), _fixed(data, spring, ["shoulder_compliance"])]
    limits = Limits(0.135, 2.745, 10.0, 10.0, pitches_deg=(-30.0, 0.0, 45.0, 75.0))  # no deflection cap
    grid = pose_grid(ROBOT, rivals[0].fit.model, limits)
    chosen, *_ = plan_from_rivals(data, rivals, grid, 0.5e-3, 1, refit=False,
                                  predict=pose_predictor(ROBOT, grid))
    q = grid.iloc[chosen[0]]
    assert q["theta2_rad"] == 0.0 and q["d3_m"] == pytest.approx(ROBOT.upper[2]) and q["load_n"] == 10.0


def test_load_limits_root_moment_and_axial_load():
    """The root moment F·L ≤ max_moment_nm; pointing up, sin θ2 (F + m_e g + w L/2) ≤ ½ π²EI/(4L²)."""
    model = nominal()
    lim = Limits(0.135, 2.745, 100.0, 10.0, pitches_deg=(0.0, 60.0), max_moment_nm=12.0)
    L = np.array([0.2, 0.6, 1.5])
    assert np.allclose(load_limit(model, L, 0.0, lim), [60.0, 20.0, 8.0])
    g, w = 9.81, ROBOT.rho_kg_m * 9.81
    axial = 0.5 * math.pi**2 * ROBOT.EI_Nm2 / (4 * 2.5**2) / math.sin(math.radians(60)) - 0.5 * g - w * 2.5 / 2
    assert 0 < axial < 100.0
    no_moment = Limits(0.135, 2.745, 100.0, 10.0, pitches_deg=(60.0,))
    assert load_limit(model, np.array([2.5]), 60.0, no_moment)[0] == pytest.approx(axial)
    assert load_limit(model, np.array([2.5]), -60.0, no_moment)[0] == 100.0  # pointing down: no axial limit


@pytest.mark.parametrize("rows, message", [
    ([], "no rows"),
    ([(0.0, 0.3, 1.0, 2.0), (0.0, 0.3, 1.0, 2.0)], "repeats the pose of row 1"),
    ([(0.0, 2.5, 1.0, 0.0)], "outside the robot's limits"),
    ([(0.0, 0.3, 1.0, -1.0)], "load must be ≥ 0"),
])
def test_bad_pose_plans_are_refused(tmp_path, rows, message):
    cols = joint_columns(ROBOT)
    df = pd.DataFrame([dict(zip(cols, (r[0], r[1], r[2], 0.0, 0.0, 0.0)), load_n=r[3]) for r in rows],
                      columns=cols + ["load_n"])
    path = tmp_path / "plan.csv"
    df.to_csv(path, index=False)
    with pytest.raises(DataError, match=message):
        read_pose_plan(path, ROBOT)
