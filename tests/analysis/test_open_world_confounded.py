"""When the design cannot tell the selection from an explanation outside the library, diagnose says so.

The data come from examples/open_world_more.py (independent of longreach.physics). The three
cases docs/open_world.md listed as confidently wrong are confounded by the design, so no test can
pick the right answer; what is tested is that the selection is not presented as THE answer:

- a drift in a file read once in design order: the rows' order is then a function of length and
  load, and a drift along it fits as well as the physical effects selected for it;
- a cable pulling the tip at one pitch: its deflection does not change with the payload, any
  load-independent action with the same shape along the boom gives it; another pitch separates them
  (measured at three pitches the statement is not made);
- and the controls, effects planted in the library on a shuffled design: a load-dependent effect
  gets no rival, a pre-curvature only the one-pitch statement (true: at one pitch nothing tells a
  body-fixed curvature from a constant moment at the tip), never a drift.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from longreach.analysis.diagnose import diagnose
from longreach.analysis.measurements import measurements_from_frame
from longreach.physics import BoomModel

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples"))
import open_world_more as owm  # noqa: E402
from open_world import CAP_N, DESIGN, EI0, END_MASS, RHO, W  # noqa: E402


def base(EI=EI0) -> BoomModel:
    return BoomModel("static", end_mass=END_MASS, rho=RHO, params={"gravity_bending": {"EI": EI}})


def run(kind, seed, noise, design="authors", repeats=1):
    df, p = owm.dataset(kind, seed, noise, design, repeats)
    return diagnose(measurements_from_frame(df), base(EI=p.get("EI", EI0)), cv="none")


def rivals(d) -> set[str]:
    return {c["rival"].split(" (")[0] for c in d.confounded}


@pytest.mark.parametrize("seed,noise", [(1, 0.26e-3), (2, 0.33e-3)])
def test_a_drift_in_design_order_is_named_as_an_equal_rival(seed, noise):
    d = run("drift_sorted", seed, noise)
    assert d.selected, "a physical effect stands in for the drift"
    assert "drift" in rivals(d), d.verdict_text()
    c = next(c for c in d.confounded if c["rival"].startswith("drift"))
    assert c["corr"] >= 0.9
    js = d.to_dict()
    assert js["confounded_with"] and any("shuffled order" in t for t in js["discriminating_design"])
    if d.verdict == "explained":
        assert "not the only answer on this design" in d.verdict_text()
        assert "or equally" in d.verdict_text() or "BIC lower" in d.verdict_text()


@pytest.mark.parametrize("seed", [2, 3])
def test_a_cable_at_one_pitch_is_not_presented_as_a_precurvature_alone(seed):
    d = run("cable", seed, 0.3e-3)
    assert "precurvature" in d.selected
    c = [c for c in d.confounded if c["effect"] == "precurvature"]
    assert c and "load-independent" in c[0]["rival"] and c[0]["corr"] > 0.99
    assert "another pitch" in c[0]["discriminating_design"]
    assert "not the only answer" in " ".join(d.warnings)


def test_measured_at_three_pitches_the_one_pitch_statement_is_not_made():
    d = run("cable", 2, 0.3e-3, "rich", 1)
    assert not any("load-independent" in c["rival"] for c in d.confounded)


def _planted(effect: str, v: float) -> pd.DataFrame:
    fr = pd.concat([DESIGN] * 2, ignore_index=True).sample(frac=1.0, random_state=3).reset_index(drop=True)
    L = fr["length_m"].to_numpy(float)
    F = fr["load_n"].to_numpy(float) + CAP_N
    d = (F * L**3 / 3 + W * L**4 / 8) / EI0
    d += {"shoulder_compliance": L * (F * L + W * L**2 / 2) / v, "shear": (F * L + W * L**2 / 2) / v,
          "precurvature": v * L**2 / 2}[effect]
    fr["pitch_deg"] = 0.0
    fr["deflection_m"] = d + np.random.default_rng(4).normal(0, 0.5e-3, d.size)
    return fr


@pytest.mark.parametrize("effect,v", [("shoulder_compliance", 600.0), ("shear", 2000.0)])
def test_a_load_dependent_library_effect_gets_no_rival(effect, v):
    d = diagnose(measurements_from_frame(_planted(effect, v)), base(), cv="none")
    assert d.selected == [effect] and d.verdict == "explained"
    assert d.confounded == [], d.confounded
    assert d.to_dict()["discriminating_design"] == []


def test_a_planted_precurvature_gets_only_the_one_pitch_statement():
    d = diagnose(measurements_from_frame(_planted("precurvature", 0.005)), base(), cv="none")
    assert d.selected == ["precurvature"] and d.verdict == "explained"
    assert rivals(d) == {"a load-independent action with the same shape along the boom"}
