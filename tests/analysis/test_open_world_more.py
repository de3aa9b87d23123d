"""diagnose on more hidden effects outside its library: known answers from the physics.

The data come from examples/open_world_more.py (a shooting elastica, solve_ivp curvature
integration and closed forms, independent of longreach.physics). Each case is a few seeds
at one noise level; the rates over many seeds and noise levels are in
bench/bench_open_world.py and docs/explain.md.

- a drift of the readings over the session (shuffled order, the design measured twice):
  flagged along the reading order, the missing form named a drift (its size right), and
  no boom effect written for it;
- a tilted camera (δ read along a rotated vertical, + L·sin α): not presented as explained
  even where pre-curvature + an offset + a tip mass mimic it to the noise; the form is the
  frame rotation and its angle is α; the written effect takes the error to the noise;
- the large-deflection elastica of a soft boom: its form is δ₁³/L² with the coefficient
  the elastica predicts (−36/35 under a tip load), and the written effect explains the data;
- a straightness error periodic along the boom (seams): no term of the form library fits,
  and the shape statement says what the residual is (length to length, not with load);
- a camera scale error is exactly an EI change: explained, with EI off by the scale;
- in-library effects on the same shuffled design are still selected and explained (the
  rival-term check does not take a real library effect for a stand-in).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from longreach.analysis.adequacy import ORDER, assess, order_separable
from longreach.analysis.diagnose import diagnose
from longreach.analysis.form import write_effect
from longreach.analysis.measurements import measurements_from_frame
from longreach.errors import ConfigError
from longreach.physics import BoomModel, make_registry

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples"))
import open_world_more as owm  # noqa: E402
from open_world import CAP_N, DESIGN, EI0, END_MASS, RHO, W  # noqa: E402


def base(registry=None, EI=EI0) -> BoomModel:
    kw = {"registry": registry} if registry is not None else {}
    return BoomModel("static", end_mass=END_MASS, rho=RHO, params={"gravity_bending": {"EI": EI}}, **kw)


def run(kind, seed, noise, design="authors", repeats=2, EI=EI0):
    df, p = owm.dataset(kind, seed, noise, design, repeats)
    data = measurements_from_frame(df)
    return data, diagnose(data, base(EI=EI), cv="none"), p


def refit_with_written(data, diag, tmp_path, EI=EI0):
    path = write_effect(diag.form, tmp_path / "missing_term.py")
    return diagnose(data, base(make_registry([str(path)]), EI=EI), cv="none")


@pytest.mark.parametrize("seed", [0, 1])
def test_a_drift_over_the_session_is_flagged_along_the_reading_order(seed):
    data, d, p = run("drift", seed, 0.3e-3)
    assert d.verdict == "inadequate"
    assert ORDER in d.adequacy.structured, d.adequacy.summary()
    t = d.form.chosen[0]
    assert t.term.family == "drift"
    assert t.coef == pytest.approx(p["d"], rel=0.3)  # the drift from the first reading to the last
    with pytest.raises(ConfigError, match="drift"):
        write_effect(d.form, Path("/nonexistent/never_written.py"))


def test_a_drift_in_a_file_read_in_design_order_once_cannot_be_told_from_physics():
    # one pass, length by length and load by load: the order is the design, no order test is made
    df, _ = owm.dataset("drift_sorted", 0, 0.3e-3, "authors", 1)
    design = df[["length_m", "load_n"]].astype(float)
    assert not order_separable(np.arange(len(df), dtype=float), design)
    # measured twice (the second pass later): the repeats separate it
    df2, _ = owm.dataset("drift_sorted", 0, 0.3e-3, "authors", 2)
    assert order_separable(np.arange(len(df2), dtype=float), df2[["length_m", "load_n"]].astype(float))


def test_the_order_test_does_not_fire_on_noise():
    rng = np.random.default_rng(5)
    design = pd.concat([DESIGN] * 2, ignore_index=True).sample(frac=1.0, random_state=1).reset_index(drop=True)
    hits = 0
    for _ in range(40):
        a = assess(rng.normal(0, 1e-3, len(design)), design, 1, order=np.arange(len(design), dtype=float))
        hits += ORDER in a.structured
    assert hits <= 2, hits


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_tilted_camera_is_named_and_not_presented_as_explained(seed, tmp_path):
    data, d, p = run("camera_tilt", seed, 0.5e-3)
    assert d.verdict == "inadequate", d.verdict_text()
    t = d.form.chosen[0]
    assert t.term.family == "tilt"
    assert t.coef == pytest.approx(p["alpha"], rel=0.15)
    after = refit_with_written(data, d, tmp_path)
    assert after.verdict == "explained", after.verdict_text()
    assert "missing_term" in after.selected


@pytest.mark.parametrize("seed,repeats", [(0, 1), (1, 2)])
def test_large_deflection_is_named_with_the_elastica_coefficient(seed, repeats, tmp_path):
    noise = 0.3e-3
    df, p = owm.dataset("elastica", seed, noise, "authors", repeats)
    data = measurements_from_frame(df)
    d = diagnose(data, base(EI=p["EI"]), cv="none")
    assert d.verdict == "inadequate"
    t = d.form.chosen[0]
    assert t.term.family == "large_deflection"
    assert -1.3 < t.coef < -0.8  # the inextensible elastica: −36/35 under a tip load
    after = refit_with_written(data, d, tmp_path, EI=p["EI"])
    assert after.verdict == "explained", after.verdict_text()
    assert after.final.param("gravity_bending.EI").value == pytest.approx(p["EI"], rel=0.03)


def test_the_elastica_generator_has_the_known_small_deflection_limits():
    # linear Euler–Bernoulli at a small load, and the −36/35·δ³/L² correction at a larger one
    L, EI = 1.0, 1.0
    for F, rel in ((1e-3, 1e-6), (0.1, 2e-3)):
        d = owm.drop(owm.elastica_tip(L, EI, 0.0, (0.0, -F), w=0.0), 0.0)
        lin = F * L**3 / (3 * EI)
        assert d == pytest.approx(lin - 36 / 35 * lin**3 / L**2, rel=rel)
    assert owm.eb_tip(1.5, 2.0) == pytest.approx((2.0 * 1.5**3 / 3 + W * 1.5**4 / 8) / EI0, rel=1e-8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_seams_no_term_fits_and_the_shape_is_stated(seed):
    data, d, _ = run("seams", seed, 0.5e-3, "rich", 1)
    assert d.verdict == "inadequate"
    assert not (d.form.found and d.form.adequacy_after is not None and d.form.adequacy_after.adequate)
    text = d.form.summary()
    assert "one length to the next" in text and "does not change with the load" in text, text
    assert "shape" in d.to_dict()["missing_term"]


def test_a_camera_scale_error_is_an_ei_change():
    data, d, p = run("camera_scale", 0, 0.3e-3)
    assert d.verdict == "explained"
    assert d.final.param("gravity_bending.EI").value == pytest.approx(EI0 / (1 + p["eps"]), rel=0.01)


IN_LIBRARY = {"shoulder_compliance": 600.0, "precurvature": 0.005, "zero_offset": 0.003, "tip_mass_offset": 0.05}


@pytest.mark.parametrize("effect", sorted(IN_LIBRARY))
def test_in_library_effects_are_not_taken_for_stand_ins(effect):
    v = IN_LIBRARY[effect]
    fr = pd.concat([DESIGN] * 2, ignore_index=True).sample(frac=1.0, random_state=3).reset_index(drop=True)
    L = fr["length_m"].to_numpy(float)
    F = fr["load_n"].to_numpy(float) + CAP_N + (v * 9.81 if effect == "tip_mass_offset" else 0.0)
    d = (F * L**3 / 3 + W * L**4 / 8) / EI0
    d += {"shoulder_compliance": L * (F * L + W * L**2 / 2) / v, "precurvature": v * L**2 / 2,
          "zero_offset": v + 0 * L}.get(effect, 0 * L)
    fr["pitch_deg"] = 0.0
    fr["deflection_m"] = d + np.random.default_rng(4).normal(0, 0.5e-3, d.size)
    diag = diagnose(measurements_from_frame(fr), base(), cv="none")
    assert set(diag.selected) == {effect}
    assert diag.verdict == "explained", diag.verdict_text()
    assert diag.rival_delta_bic is None


def test_cli_names_the_drift_and_writes_no_effect_for_it(tmp_path):
    from typer.testing import CliRunner

    from longreach.cli import app

    df, _ = owm.dataset("drift", 0, 0.3e-3, "authors", 2)
    csv = tmp_path / "drift.csv"
    df.to_csv(csv, index=False)
    eff = tmp_path / "drift_term.py"
    res = CliRunner().invoke(app, ["diagnose", str(csv), "--tip-mass-kg", str(END_MASS), "--rho-kg-m", str(RHO),
                                   "--write-effect", str(eff)])
    assert res.exit_code == 2, res.output
    assert "drift" in res.output and not eff.exists()
    assert len(res.output.strip().splitlines()) == 1
