"""fit-plant: a hidden dynamic effect (a shoulder spring) planted in the truth that generates
the "measured" trials is recovered; the command writes a truth file run-grid takes, with a
history; bad input is one line, exit 2, nothing written."""

import json
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.analysis.gridcompare import simulate_conditions
from longreach.analysis.plantfit import Target, fit_plant, hold_out, predict, with_values
from longreach.cli import app
from longreach.drivers.sim.truth import load_truth
from longreach.errors import DataError

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
HIDDEN_C = 0.01  # rad/(N·m): the planted shoulder compliance
COND = pd.DataFrame([(0.0, L, v) for L in (1.2, 1.8) for v in (50.0, 80.0)],
                    columns=["pitch_deg", "length_m", "speed_mm_s"])


@pytest.fixture(scope="module")
def hidden_target():
    hidden = with_values(load_truth(None), {"shoulder_spring.compliance_rad_Nm": HIDDEN_C})
    # the "robot": other noise (seed 7) than the twin's simulations (seed 0)
    return Target.from_data(simulate_conditions(hidden, COND, repetitions=2, seed=7))


def test_fit_plant_recovers_a_hidden_shoulder_spring(hidden_target):
    fit = fit_plant(hidden_target, None, ["shoulder_spring.compliance_rad_Nm"], repetitions=2, seed=0,
                    max_evals=6, scan=6)
    c = fit.values["shoulder_spring.compliance_rad_Nm"]
    assert c == pytest.approx(HIDDEN_C, rel=0.25)
    lo, hi = fit.ci95["shoulder_spring.compliance_rad_Nm"]
    assert lo < c < hi and hi - lo < HIDDEN_C   # a finite interval: the data constrain it
    # the twin's task error falls to within the run-to-run spread of the measurement
    assert fit.summary()["log_ratio_rms"] < 0.15
    assert fit.summary()["adequacy"]["adequate"], fit.summary()["adequacy"]   # the right model: no alarm
    before = predict(hidden_target, load_truth(None), repetitions=2, seed=0)   # the twin without the spring
    assert np.sqrt(np.mean(before["log_ratio"] ** 2)) > 1.5 * fit.summary()["log_ratio_rms"]
    # it under-predicts the long fast boom (×0.64). Since the default plant's mode sits at its measured
    # length, the spring raises the 1.8 m, 50 mm/s cell only ×1.14–1.18 (ratio 0.85–0.88 with common
    # seeds; 1.08 with this test's seeds 7 and 0): inside the noise, no evidence either way
    assert before.loc[(before["length_m"] == 1.8) & (before["speed_mm_s"] == 80.0), "ratio"].max() < 0.8


def test_hold_out_needs_the_pitch_and_another(hidden_target):
    with pytest.raises(DataError, match="hold-out pitch 45"):
        hold_out(hidden_target, None, ["shoulder_spring.compliance_rad_Nm"], 45.0)
    with pytest.raises(DataError, match="at least two pitches"):
        hold_out(hidden_target, None, ["shoulder_spring.compliance_rad_Nm"], 0.0)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fitplant")
    spec = tmp / "tiny.toml"
    text = (ROOT / "experiments" / "grid_375.toml").read_text()
    text = text.replace("pitch_deg = [0, 45, 90]", "pitch_deg = [0]").replace(
        "length_m = [0.6, 0.9, 1.2, 1.5, 1.8]", "length_m = [1.8]").replace(
        "speed_mm_s = [17, 33, 50, 67, 80]", "speed_mm_s = [67, 80]").replace("repetitions = 5", "repetitions = 1")
    spec.write_text(text)
    truth = tmp / "hidden.toml"
    truth.write_text(textwrap.dedent(f"""
        [plant.effects.shoulder_spring]
        compliance_rad_Nm = {HIDDEN_C}
    """))
    res = runner.invoke(app, ["run-grid", "--spec", str(spec), "--truth", str(truth), "--out", str(tmp / "RUN"),
                              "--seed", "3", "--json"])
    assert res.exit_code == 0, res.output
    return tmp, spec


def test_fit_plant_cli_writes_a_truth_file_and_history(tiny_run):
    tmp, spec = tiny_run
    out = tmp / "twin.toml"
    res = runner.invoke(app, ["fit-plant", str(tmp / "RUN"), "--out", str(out), "--spec", str(spec),
                              "--params", "shoulder_spring.compliance_rad_Nm", "--scan", "4", "--max-iter", "2",
                              "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout.strip().splitlines()[-1])
    p = d["params"]["shoulder_spring.compliance_rad_Nm"]
    assert p["unit"] == "rad/(N*m)" and 0 < p["value"] <= 0.03
    t = load_truth(out)   # what run-grid --truth reads
    assert t.plant.shoulder_compliance_rad_Nm == pytest.approx(p["value"])
    assert (tmp / "twin.history.parquet").is_file()
    hist = pd.read_parquet(tmp / "twin.history.parquet")
    assert hist["command"].tolist() == ["fit-plant"] and hist["kind"].tolist() == ["plant"]


def test_fit_plant_bad_input(tiny_run):
    tmp, spec = tiny_run
    out = tmp / "bad.toml"
    for args, text in ((["--params", "shoulder_sprung.c"], "unknown plant effect 'shoulder_sprung'"),
                       (["--params", "shoulder_spring"], "EFFECT.PARAM"),
                       (["--pitch-deg", "45"], "--pitch-deg 45"),
                       (["--reps", "0"], "--reps")):
        res = runner.invoke(app, ["fit-plant", str(tmp / "RUN"), "--out", str(out), "--spec", str(spec), *args])
        assert res.exit_code == 2, res.output
        assert text in res.output and len(res.output.strip().splitlines()) == 1
        assert not out.exists()
    res = runner.invoke(app, ["fit-plant", str(tmp / "nope"), "--out", str(out)])
    assert res.exit_code == 2 and "no such RUN" in res.output and not out.exists()


def test_fit_plant_cli_holds_out_a_pitch(tmp_path):
    spec = tmp_path / "two.toml"
    text = (ROOT / "experiments" / "grid_375.toml").read_text()
    text = text.replace("pitch_deg = [0, 45, 90]", "pitch_deg = [0, 90]").replace(
        "length_m = [0.6, 0.9, 1.2, 1.5, 1.8]", "length_m = [1.2]").replace(
        "speed_mm_s = [17, 33, 50, 67, 80]", "speed_mm_s = [80]").replace("repetitions = 5", "repetitions = 1")
    spec.write_text(text)
    res = runner.invoke(app, ["run-grid", "--spec", str(spec), "--out", str(tmp_path / "RUN"), "--json"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["fit-plant", str(tmp_path / "RUN"), "--out", str(tmp_path / "t.toml"), "--spec",
                              str(spec), "--params", "camera_latency.latency_s", "--hold-out-pitch", "90",
                              "--scan", "3", "--max-iter", "1", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout.strip().splitlines()[-1])
    h = d["held_out"]
    assert h["pitch_deg"] == 90 and h["n_cells"] == 1 and h["n_diverged"] == 0
    assert [c["pitch_deg"] for c in h["conditions"]] == [90.0]
    assert d["summary"]["n_cells"] == 1   # fitted on 0° alone
    assert np.isfinite(h["log_ratio_rms"])


def test_the_target_drives_the_fit_at_the_speeds_its_laps_ran_and_the_twin_keeps_them(tmp_path):
    """An import's laps carry the speed they really ran (lap_speed_mm_s): the target's table is their median
    per pitch and commanded speed (partial laps, NaN, left out); the fit's truth takes it (a table the start
    truth carried is replaced), a run without lap speeds (simulated: commanded speeds) drops it, and the
    written twin names it in [experiment.drive_speed_mm_s]."""
    from types import SimpleNamespace

    from longreach.analysis.gridcompare import GridData
    from longreach.analysis.plantfit import Target, truth_table
    from longreach.drivers.sim.truth import load_truth

    rows = [(0.0, 0.9, 40.0, v) for v in (41.0, 42.0, 46.0, np.nan)] + \
           [(0.0, 0.9, 80.0, v) for v in (80.0, 81.0, 82.0)] + \
           [(90.0, 0.9, 40.0, v) for v in (44.0, 44.0)] + [(90.0, 0.9, 80.0, v) for v in (91.0, 93.0)]
    trials = pd.DataFrame(rows, columns=["pitch_deg", "length_m", "speed_mm_s", "lap_speed_mm_s"])
    cells = trials[["pitch_deg", "length_m", "speed_mm_s"]].drop_duplicates().assign(point95_m=0.01)
    target = Target(GridData(trials, pd.DataFrame(), {}), cells.reset_index(drop=True))
    want = {"commanded": [40.0, 80.0], "pitch": {0.0: [42.0, 81.0], 90.0: [44.0, 92.0]}}
    assert target.drive_speeds() == want
    f = tmp_path / "start.toml"
    f.write_text('[experiment.drive_speed_mm_s]\ncommanded = [40.0, 80.0]\n"0" = [50.0, 90.0]\n')
    driven = target.driven(load_truth(f))
    assert driven.drive_speeds == ([40.0, 80.0], {0.0: [42.0, 81.0], 90.0: [44.0, 92.0]})
    simulated = Target(GridData(trials.drop(columns="lap_speed_mm_s"), pd.DataFrame(), {}), target.cells)
    assert simulated.drive_speeds() is None and simulated.driven(load_truth(f)).drive_speeds is None
    fit = SimpleNamespace(truth=driven, values={}, boards={}, laps=1, summary=lambda: {"log_ratio_rms": 0.1})
    assert truth_table(fit, f)["experiment"]["drive_speed_mm_s"] == {"commanded": [40.0, 80.0], "0": [42.0, 81.0],
                                                                     "90": [44.0, 92.0]}
    fit.truth = simulated.driven(load_truth(f))
    assert "drive_speed_mm_s" not in truth_table(fit, f)["experiment"]
