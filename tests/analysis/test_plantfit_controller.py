"""fit-plant fits the experiment's visual-servo feed-forward gain beside the plant.

Known answer: the "measured" trials are simulated with the grid spec's [controller]
feedforward = 0.6 (other noise: seed 7); fitted from the default spec (feed-forward 1.0,
the twin's simulations with seed 0), the gain comes back inside its interval, the tip's
corner-cut lag with it, and the fitted spec carries the value.
"""

import numpy as np
import pandas as pd
import pytest

from longreach.analysis import plantfit_controller as ctl
from longreach.analysis.gridcompare import simulate_conditions
from longreach.analysis.plantfit import Target, fit_plant, truth_table
from longreach.drivers.sim.truth import load_truth
from longreach.errors import ConfigError

TRUE_FF = 0.6
COND = pd.DataFrame([(0.0, 0.6, v) for v in (80.0,)], columns=["pitch_deg", "length_m", "speed_mm_s"])


def test_spec_with_sets_only_the_controller_table():
    gs = ctl.spec_with(None, {"controller.feedforward": 0.3, "shoulder_spring.zeta": 0.2})
    assert gs.controller["feedforward"] == 0.3
    assert ctl.current(gs, "controller.feedforward") == 0.3
    assert ctl.current(None, "controller.feedforward") == 1.0     # the paper's law: full feed-forward
    from longreach.control.task import ControlGains

    for key, (p, _, _) in ctl.PARAMS.items():   # the defaults are the controller's own
        assert p.default == getattr(ControlGains(), p.name), key
    with pytest.raises(ConfigError, match="cannot be fitted"):
        ctl.param("controller.boom_ki")


def test_fit_recovers_a_planted_feedforward_gain():
    measured = simulate_conditions(load_truth(None), COND, repetitions=1, seed=7,
                                   spec=ctl.spec_with(None, {"controller.feedforward": TRUE_FF}))
    target = Target.from_data(measured)
    fit = fit_plant(target, None, ["controller.feedforward"], repetitions=1, seed=0, max_evals=2, scan=4)
    ff = fit.values["controller.feedforward"]
    lo, hi = fit.ci95["controller.feedforward"]
    assert ff == pytest.approx(TRUE_FF, abs=0.12)
    assert lo <= TRUE_FF <= hi and hi - lo < 0.6
    assert fit.spec.controller["feedforward"] == pytest.approx(ff)
    # the truth file keeps plant effects only: the gain is a setting of the experiment, not of the plant
    assert "controller" not in truth_table(fit)["plant"]["effects"]
    assert truth_table(fit)["experiment"]["controller"]["feedforward"] == fit.values["controller.feedforward"]
    assert np.all(np.abs(fit.cells["log_ratio"]) < 0.2)


def test_cli_writes_the_fitted_controller_as_a_grid_spec(tmp_path):
    from pathlib import Path

    from typer.testing import CliRunner

    from longreach.cli import app
    from longreach.experiments.grid import GridSpec
    from longreach.io import load_toml

    root = Path(__file__).resolve().parents[2]
    text = (root / "experiments" / "grid_375.toml").read_text()
    text = text.replace("pitch_deg = [0, 45, 90]", "pitch_deg = [0]").replace(
        "length_m = [0.6, 0.9, 1.2, 1.5, 1.8]", "length_m = [0.6]").replace(
        "speed_mm_s = [17, 33, 50, 67, 80]", "speed_mm_s = [80]").replace("repetitions = 5", "repetitions = 1")
    measured_spec = tmp_path / "measured.toml"
    measured_spec.write_text(text.replace("[controller]", f"[controller]\nfeedforward = {TRUE_FF}"))
    run = tmp_path / "RUN"
    res = CliRunner().invoke(app, ["run-grid", "--spec", str(measured_spec), "--out", str(run), "--seed", "7", "--json"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "twin.toml"
    res = CliRunner().invoke(app, ["fit-plant", str(run), "--out", str(out), "--params", "controller.feedforward",
                                   "--max-iter", "1", "--scan", "1", "--json"])
    assert res.exit_code == 0, res.output
    grid = tmp_path / "twin_grid.toml"
    assert grid.is_file()
    ff = load_toml(grid)["controller"]["feedforward"]
    assert GridSpec.load(grid).controller["feedforward"] == ff and 0.0 <= ff <= 1.2
    load_truth(out)   # the truth file stays a plant-only truth the simulator takes


def test_a_truths_experiment_controller_travels_with_it(tmp_path):
    """A twin fitted with a feed-forward gain names it in [experiment]; every grid it runs uses it
    (bit-identical to a spec that sets it) unless the spec's [controller] sets that key itself."""
    f = tmp_path / "twin.toml"
    f.write_text("[experiment.controller]\nfeedforward = 0.6\n")
    twin = load_truth(f)
    assert twin.controller == {"feedforward": 0.6}
    assert ctl.current(None, "controller.feedforward", twin) == 0.6
    xyz = lambda d: d.samples[["x_m", "y_m", "z_m"]].to_numpy()   # noqa: E731
    named = simulate_conditions(twin, COND, repetitions=1)
    spec = simulate_conditions(None, COND, repetitions=1, spec=ctl.spec_with(None, {"controller.feedforward": 0.6}))
    plain = simulate_conditions(None, COND, repetitions=1)
    assert np.array_equal(xyz(named), xyz(spec)) and not np.array_equal(xyz(named), xyz(plain))
    full = simulate_conditions(twin, COND, repetitions=1, spec=ctl.spec_with(None, {"controller.feedforward": 1.0}))
    assert np.array_equal(xyz(full), xyz(plain))   # the spec's own setting wins
    for bad, words in (("[experiment]\nkp = 1.0\n", "only hold a controller"),
                       ("[experiment.controller]\nfeedforward = 'half'\n", "table of numbers")):
        f.write_text(bad)
        with pytest.raises(ConfigError, match=words):
            load_truth(f)
