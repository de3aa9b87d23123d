"""The dynamic level in the open world: a plant effect outside the registry, fitted with the registry.

A dry (Coulomb) friction on the ringing tip, written as a user effect in an effects file (no
registry effect is a friction: every damping there is linear in the mode's rate), planted in a
truth and "measured" on a small grid (0° pitch, three lengths, two speeds, two trials each). The
twin fitted with registry parameters only must not be called adequate, and
``plantform.residual_form`` must say where the misfit lives: along the length (a friction of a
fixed deceleration stops the long boom's slow, large ringing, which the twin keeps: the twin
over-predicts there), with the short boom's cells matched. The control: the same statement on
a grid measured from the twin's own plant (another seed) names nothing.
"""

import textwrap

import numpy as np
import pandas as pd
import pytest

from longreach.analysis.gridcompare import simulate_conditions
from longreach.analysis.plantfit import Target, fit_plant
from longreach.analysis.plantform import residual_form
from longreach.drivers.sim import dynamics
from longreach.drivers.sim.truth import load_truth

FRICTION = textwrap.dedent('''
    import numpy as np
    from longreach.drivers.sim.dynamics import plant_effect

    @plant_effect(params={"a_m_s2": ("m/s^2", 0.0, 0.0, 5.0)})
    def dry_friction(c, a_m_s2):
        """Dry friction on the ringing tip: a constant deceleration against its motion."""
        return -a_m_s2 * np.tanh(c.zd_m_s / 1e-3)
''')
COND = pd.DataFrame([(0.0, L, v) for L in (0.6, 1.2, 1.8) for v in (33.0, 80.0)],
                    columns=["pitch_deg", "length_m", "speed_mm_s"])
PARAMS = ["base_disturbance.level_m_s2", "shoulder_spring.compliance_rad_Nm"]


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("friction")
    (tmp / "friction.py").write_text(FRICTION)
    dynamics.load_plant_effects_file(tmp / "friction.py")
    (tmp / "hidden.toml").write_text("[plant.effects.dry_friction]\na_m_s2 = 1.0\n")
    try:
        hidden = load_truth(tmp / "hidden.toml")
        measured = simulate_conditions(hidden, COND, repetitions=2, seed=7)
        fit = fit_plant(Target.from_data(measured), None, PARAMS, repetitions=2, seed=0, max_evals=2, scan=3)
        twin = simulate_conditions(fit.truth, COND, repetitions=2, seed=0)
        again = simulate_conditions(fit.truth, COND, repetitions=2, seed=1)
        yield measured, fit, twin, again
    finally:
        dynamics.REGISTRY.pop("dry_friction", None)


def test_a_friction_outside_the_registry_is_not_fitted_adequate(planted):
    _, fit, _, _ = planted
    verdict = fit.summary()["adequacy"]
    assert not verdict["adequate"], verdict
    assert any("still inadequate" in w for w in fit.warnings)


def test_the_residual_is_placed_along_the_length(planted):
    measured, _, twin, again = planted
    rf = residual_form(measured, twin, again)
    L = rf["trends"]["length_m"]
    assert L["significant"] and L["p_levels"] < 1e-3, rf["text"]
    lev = L["per_level"]
    # the twin over-predicts on the long boom (it rings there, the friction stops it), not on the short
    assert max(lev, key=lev.get) == 1.8 and lev[1.8] > 0.05 and abs(lev[0.6]) < 0.05, lev
    assert lev[1.8] - lev[0.6] > 3 * np.sqrt(2) * 0.02, lev   # beyond the statement's own noise floor
    assert "length_m" in rf["text"] and "lives along" in rf["text"]
    # and in the trajectory: the measured boom rings less than the twin (the friction takes the ringing out)
    ring = [f for f in ("osc_amp_m", "err_across_rms_m") if rf["features"][f]["significant"]]
    assert ring, rf["text"]
    assert all(rf["features"][f]["measured"] < rf["features"][f]["twin"] for f in ring)


def test_the_statement_names_nothing_on_the_twins_own_plant():
    """The control: "measured" from the default plant, the default plant as twin (other seeds)."""
    measured = simulate_conditions(None, COND, repetitions=2, seed=7)
    twin = simulate_conditions(None, COND, repetitions=2, seed=3)
    again = simulate_conditions(None, COND, repetitions=2, seed=4)
    rf = residual_form(measured, twin, again)
    assert not any(d["significant"] for d in rf["trends"].values()), rf["text"]
    assert not any(d["significant"] for d in rf["features"].values()), rf["text"]
    assert "no trend" in rf["text"] and "no trajectory feature" in rf["text"]
    assert np.isfinite([d["t"] for d in rf["trends"].values()]).all()


def test_compare_grid_states_where_the_misfit_lives(giraf, tmp_path):
    """compare-grid's JSON and text carry the statement; the authors' grid (part of it) against itself
    names nothing."""
    import json
    from pathlib import Path

    from typer.testing import CliRunner

    from longreach.cli import app

    runner = CliRunner()
    files = sorted(str(p) for p in (giraf / "grid" / "processed").glob("*.csv"))[:10]
    mapping = Path(__file__).resolve().parents[2] / "experiments" / "giraf_grid.toml"
    res = runner.invoke(app, ["import-trials", *files, "--mapping", str(mapping), "--out", str(tmp_path / "RUN")])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["compare-grid", str(tmp_path / "RUN"), "--model", str(tmp_path / "RUN"), "--json"])
    assert res.exit_code == 0, res.output
    rf = json.loads(res.stdout)["residual_form"]
    assert not any(d["significant"] for d in rf["trends"].values())
    assert not any(d["significant"] for d in rf["features"].values())
    res = runner.invoke(app, ["compare-grid", str(tmp_path / "RUN"), "--model", str(tmp_path / "RUN")])
    assert res.exit_code == 0 and "where the misfit lives" in res.output, res.output
