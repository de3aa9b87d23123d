"""Vibration plans (issue 15): the lengths and tip masses whose first-mode frequencies separate
rival models; ``simulate vibration --at`` fills the plan, ``diagnose`` on old + new decides."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.analysis.design import Rival
from longreach.analysis.design_vibration import VibrationLimits, plan_vibration, read_vibration_plan
from longreach.analysis.measurements import measurements_from_frame
from longreach.analysis.simulate import VibrationDesign, simulate_vibration
from longreach.cli import app
from longreach.errors import DataError
from longreach.physics import BoomModel

runner = CliRunner()

# a joint spring at the root: on five lengths at one tip mass it looks like a length offset
TRUTH = """
[vibration]
base = "cantilever"
rho_kg_m = 0.188
end_mass_kg = 0.5
g_m_s2 = 9.81
[vibration.effects.cantilever]
EI = 91.246
[vibration.effects.joint_compliance]
k_j = 300.0
"""


def invoke(args):
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def test_vibration_plan_finds_the_joint_spring(tmp_path):
    """Old records (0.8–2.4 m, 0.5 kg): the data prefer a length offset. The plan goes to short
    booms (where the joint spring dominates the frequency) and the truth is then selected."""
    truth, old, plan, new = (tmp_path / f for f in ("truth.toml", "old.csv", "plan.csv", "new.csv"))
    truth.write_text(TRUTH)
    rows = pd.DataFrame({"length_m": np.tile([0.8, 1.2, 1.6, 2.0, 2.4], 2), "tip_mass_kg": 0.5})
    rows.to_csv(tmp_path / "old_design.csv", index=False)
    invoke(["simulate", "vibration", truth, "--design", tmp_path / "old_design.csv", "--out", old])
    d = json.loads(invoke(["design", old, "--between", "length_offset,joint_compliance", "--n", "8",
                           "--tip-masses-kg", "0.5,1.5", "--out", plan, "--json"]).stdout)
    assert d["kind"] == "vibration" and d["rivals"][0]["name"] == "length_offset"  # fooled today
    assert d["delta_bic_now"] < 0 and d["expected_delta_bic"] >= 10
    conditions = read_vibration_plan(plan)
    assert len(conditions) == 8 and conditions["length_m"].max() < 0.8  # short booms
    invoke(["simulate", "vibration", truth, "--at", plan, "--seed", "1", "--out", new])
    after = json.loads(invoke(["diagnose", old, new, "--json"]).stdout)
    assert after["selected"] == ["joint_compliance"], after["selected"]


def test_first_record_is_where_an_end_mass_error_shifts_the_frequency_most():
    """Fixed rivals, base vs base + 0.2 kg end mass: the relative shift ≈ dm / 2(M + 0.24 ρL)
    is largest on the shortest boom with the lightest tip."""
    base = BoomModel("vibration", end_mass=0.5, rho=0.188, params={"cantilever": {"EI": 91.246}})
    heavy = base.with_effect("tip_mass_offset", {"dm": 0.2})
    design = VibrationDesign(rows=pd.DataFrame({"length_m": [1.0, 2.0], "tip_mass_kg": [0.5, 0.5]}), repeats=2)
    data = measurements_from_frame(simulate_vibration(base, design, seed=3), "vibration")

    def fixed(model, effects):
        return Rival(effects, data.fit(model, fixed=frozenset(f"{e}.{p}" for e, p in model.free_parameters())))

    limits = VibrationLimits(0.135, 2.745, (0.5, 1.0, 2.0))
    rivals = [fixed(base, []), fixed(heavy, ["tip_mass_offset"])]
    plan = plan_vibration(data, base, 1, limits, refit=False, rivals=rivals)
    first = plan.points.iloc[0]
    assert first["length_m"] == pytest.approx(0.135) and first["tip_mass_kg"] == 0.5


@pytest.mark.parametrize("text, message", [
    ("length_m,tip_mass_kg\n", "no rows"),
    ("length_m,tip_mass_kg\n0.5,0.5\n0.5,0.5\n", "row 3 repeats"),
    ("length_m,tip_mass_kg\n0.5,-1\n", "≥ 0"),
    ("boom,tip_mass_kg\n0.5,0.5\n", "'length_m'"),
])
def test_bad_vibration_plans_are_refused(tmp_path, text, message):
    (tmp_path / "plan.csv").write_text(text)
    with pytest.raises(DataError, match=message):
        read_vibration_plan(tmp_path / "plan.csv")
