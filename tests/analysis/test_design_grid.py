"""design-grid: the grid conditions that separate two dynamic rivals.

Known answer: the vertical destabilisation (gravity off the bending mode's stiffness,
k·g·sinθ2/d3, against ω² ∝ EI/(ρL⁴)) is absent at pitch 0 and, at 90°, matters most on the
longest boom (its share of ω² grows as L³): the plan's first condition must be 90° and the
longest d3, and at pitch 0 the two rivals (common random numbers) predict the same.
The plan is a grid spec run-grid reads; bad plans are one line, exit 2, nothing run."""

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from longreach.analysis.design_grid import GridLimits, GridRival, plan_grid
from longreach.analysis.plantfit import with_values
from longreach.cli import app
from longreach.drivers.sim.truth import load_truth
from longreach.errors import ConfigError
from longreach.experiments.gridspec import GridSpec
from longreach.io import load_toml, save_toml

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
OFF = {"vertical_destabilisation.stiffness_k": 0.0, "vertical_destabilisation.damping_loss": 0.0}


def test_the_plan_goes_where_gravity_separates_the_rivals():
    truth = load_truth(None)  # the default truth has the destabilisation (k = 3, damping loss 0.3)
    rivals = [GridRival("destab", truth), GridRival("no_destab", with_values(truth, OFF))]
    limits = GridLimits((0.0, 90.0), (0.6, 1.8), (80.0,))
    sigma = 0.05
    plan = plan_grid(rivals, limits, 2, sigma, repetitions=4)
    first = plan.points.iloc[0]
    assert (first["pitch_deg"], first["length_m"]) == (90.0, 1.8)
    pts = plan.points
    d = np.log(pts["p95_0_m"] / pts["p95_1_m"]).to_numpy()
    level = pts["pitch_deg"].to_numpy() == 0.0
    assert np.all(np.abs(d[level]) < 1e-3)   # absent at pitch 0 (the square moves θ2 by a hair only)
    assert abs(d[0]) > 0.05                   # and a real difference at 90°, 1.8 m
    # the score is R·(Δ² − 2σ²/R_pred)/σ², no condition over a third of the target
    expect = 4 * (d[0] ** 2 - 2 * sigma ** 2) / sigma ** 2
    assert pts["expected_delta_bic"].iloc[0] == pytest.approx(expect, rel=1e-6)
    assert plan.curve[0] == pytest.approx(min(expect, 10 / 3))


def test_a_bad_number_of_conditions_or_rivals_is_refused():
    limits = GridLimits((0.0,), (1.2,), (50.0,))
    with pytest.raises(ConfigError, match="--n 2: the design grid has 1"):
        plan_grid([GridRival("a", None), GridRival("b", None)], limits, 2, 0.1, predict=lambda t, c: np.zeros(len(c)))
    with pytest.raises(ConfigError, match="at least two"):
        plan_grid([GridRival("a", None)], limits, 1, 0.1, predict=lambda t, c: np.zeros(len(c)))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("designgrid")
    spec = tmp / "tiny.toml"
    raw = load_toml(ROOT / "experiments" / "grid_375.toml")
    raw["grid"].update(pitch_deg=[0], length_m=[1.2], speed_mm_s=[80], repetitions=2)
    save_toml(spec, raw)
    res = runner.invoke(app, ["run-grid", "--spec", str(spec), "--out", str(tmp / "RUN"), "--json"])
    assert res.exit_code == 0, res.output
    (tmp / "destab.toml").write_text("")  # the default truth
    (tmp / "no_destab.toml").write_text(textwrap.dedent("""
        [plant.effects.vertical_destabilisation]
        stiffness_k = 0.0
        damping_loss = 0.0
    """))
    return tmp


def test_design_grid_writes_a_plan_run_grid_runs(tiny):
    out = tiny / "plan.toml"
    between = f"{tiny / 'destab.toml'},{tiny / 'no_destab.toml'}"
    res = runner.invoke(app, ["design-grid", str(tiny / "RUN"), "--between", between, "--n", "2", "--out", str(out),
                              "--pitch-deg", "0,90", "--lengths-m", "1.8", "--speeds-mm-s", "80", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["points"][0]["pitch_deg"] == 90.0 and d["noise_log"] > 0
    gs = GridSpec.load(out)
    assert [(t.pitch_deg, t.length_m, t.speed_mm_s) for t in gs.trials(0) if t.rep == 0] == \
        [(p["pitch_deg"], p["length_m"], p["speed_mm_s"]) for p in sorted(d["points"], key=lambda p: p["pitch_deg"])]
    assert gs.repetitions == 2   # the run's own
    again = runner.invoke(app, ["design-grid", str(tiny / "RUN"), "--between", between, "--n", "1", "--out", str(out)])
    assert again.exit_code == 2 and "--overwrite" in again.stderr


@pytest.mark.parametrize("rows, message", [
    ([], "conditions is empty"),
    ([[90, 1.8, 80], [90, 1.8, 80]], "row 2 repeats row 1"),
    ([[120, 1.8, 80]], "outside its limits"),
    ([[0, 3.5, 80]], "outside its limits"),
    ([[0, 1.7, 80]], "length_m is not on the length_m axis"),
])
def test_run_grid_refuses_a_bad_plan(tmp_path, rows, message):
    raw = load_toml(ROOT / "experiments" / "grid_375.toml")
    axes = {k: sorted({r[i] for r in rows}) or [v] for i, (k, v) in enumerate(
        (("pitch_deg", 0), ("length_m", 1.8), ("speed_mm_s", 80)))}
    if "not on" in message:
        axes["length_m"] = [1.8]
    raw["grid"].update(**axes, repetitions=1, conditions=rows)
    plan = tmp_path / "plan.toml"
    save_toml(plan, raw)
    res = runner.invoke(app, ["run-grid", "--spec", str(plan), "--out", str(tmp_path / "RUN")])
    assert res.exit_code == 2, res.output
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "RUN").exists()


def test_design_grid_refuses_bad_options(tiny):
    run = str(tiny / "RUN")
    cases = [(["--between", str(tiny / "destab.toml")], "two or more"),
             (["--between", f"{tiny / 'destab.toml'},{tiny / 'nope.toml'}"], "nope.toml"),
             (["--between", f"{tiny / 'destab.toml'},{tiny / 'no_destab.toml'}", "--pitch-deg", "200"],
              "pitch_deg 200 is outside")]
    for extra, message in cases:
        res = runner.invoke(app, ["design-grid", run, "--n", "1", "--out", str(tiny / "bad.toml"), *extra])
        assert res.exit_code == 2, res.output
        assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1
        assert not (tiny / "bad.toml").exists()
