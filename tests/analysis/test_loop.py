"""The loop end to end on a reduced grid: a hidden effect in the sim's robot, found from its
poses, and the task error falls where the effect matters.

Known answers: the truth files of docs/loop.md (the sim's robot + a shoulder spring of
300 N·m/rad, or + 0.5 kg at the tip), the nominal model of the robot file. The grid is
reduced to what the acceptance is about — the long boom at low pitch (0°, 1.8 m) where
the effect misplaces the tip by 5–6 cm, and the short boom and the vertical where it
does not — at two speeds, three repetitions, with the model-aware controller of
experiments/grid_375_fused.toml. Each loop runs the reduced grid twice (before, after).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from longreach.analysis.loop import Region, acceptance, run_loop, static_shift
from longreach.errors import ConfigError
from longreach.experiments.error_map import ErrorMap
from longreach.experiments.grid import GridSpec, controller_model
from longreach.physics.model import load_static_model
from longreach.robot import Robot

ROOT = Path(__file__).resolve().parents[2]
REDUCED = """\
[grid]
name = "loop_test"
pitch_deg = [0, 90]
length_m = [0.9, 1.8]
speed_mm_s = [17, 50]
repetitions = 3

[path]
size_m = 0.10
standoff_m = 0.278
wrist_deg = [90, 120, 0]

[controller]
fusion_tau_s = 0.5
vibration_damping = 1.0
"""
LOW_LONG = Region(max_pitch_deg=30.0, min_length_m=1.5)


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("loop") / "reduced.toml"
    p.write_text(REDUCED)
    return p


@pytest.fixture(scope="module")
def shoulder(spec_file, tmp_path_factory):
    return run_loop(ROOT / "experiments" / "hidden_shoulder.toml", spec_file, tmp_path_factory.mktemp("shoulder"),
                    region=LOW_LONG, plots=True)


@pytest.fixture(scope="module")
def end_mass(spec_file, tmp_path_factory):
    return run_loop(ROOT / "experiments" / "hidden_end_mass.toml", spec_file, tmp_path_factory.mktemp("mass"),
                    region=LOW_LONG)


def test_shoulder_spring_is_found_and_the_error_falls_where_it_matters(shoulder):
    d = shoulder.diagnosis
    assert set(d.selected) == {"precurvature", "shoulder_compliance"}  # the sim's pre-curvature too
    p = d.final.param("shoulder_compliance.k")  # one case: within ~4 standard errors (coverage itself is
    assert abs(p.value - 300.0) <= 2 * (p.ci95[1] - p.ci95[0])  # tested in test_diagnose_poses)
    acc = shoulder.acceptance
    assert acc["reduction_x"] >= 1.5, acc
    assert acc["n_worse_than_spread"] == 0, acc["worse_than_spread"]
    assert acc["passed"]
    # where the effect does not matter (short boom, vertical) the map stays where it was
    c = shoulder.comparison
    elsewhere = c[~LOW_LONG.mask(c)]
    assert np.all(elsewhere["ratio"] < 1.1), elsewhere


def test_end_mass_is_found_and_the_error_falls_where_it_matters(end_mass):
    d = end_mass.diagnosis
    assert "tip_mass_offset" in d.selected
    p = d.final.param("tip_mass_offset.dm")
    assert abs(p.value - 0.5) <= 2 * (p.ci95[1] - p.ci95[0])
    acc = end_mass.acceptance
    assert acc["reduction_x"] >= 1.5 and acc["n_worse_than_spread"] == 0, acc
    # the static error the diagnosed effect explains is largest at the long, level boom
    shift = end_mass.shift.set_index(["pitch_deg", "length_m"])["shift_m"]
    assert shift[(0.0, 1.8)] > 0.04 > 0.01 > shift[(0.0, 0.9)]


def test_every_step_leaves_its_file_as_the_commands_write_it(shoulder):
    out = shoulder.out
    before, after = ErrorMap.load(out / "before_map.parquet"), ErrorMap.load(out / "after_map.parquet")
    np.testing.assert_allclose(before.e_m, shoulder.before_map.e_m)
    np.testing.assert_allclose(after.e_m, shoulder.after_map.e_m)
    cal = load_static_model(shoulder.calibration)  # what run-grid --model reads
    assert set(cal.effects) == {"precurvature", "shoulder_compliance"}
    assert (out / "before" / "tubes.parquet").is_file() and (out / "after" / "tubes.parquet").is_file()
    assert (out / "poses.parquet").is_file() and (out / "corrected.history.parquet").is_file()
    table = pd.read_csv(out / "compare.csv")
    assert len(table) == 8 and {"e_before_m", "e_after_m", "ratio", "worse_than_spread"} <= set(table.columns)
    payload = json.loads(json.dumps(shoulder.to_dict()))  # JSON-able for the demo and --json
    assert payload["acceptance"]["passed"] and payload["diagnosis"]["selected"]
    assert all(Path(p).is_file() for p in payload["plots"]) and len(payload["plots"]) >= 3


def test_acceptance_known_answers():
    rows = []
    for p, L, s, b, a, sp in [(0, 1.8, 17, 0.020, 0.010, 0.001), (0, 1.8, 50, 0.030, 0.012, 0.002),
                              (0, 1.5, 17, 0.012, 0.009, 0.001), (90, 1.8, 17, 0.040, 0.0405, 0.001),
                              (0, 0.6, 17, 0.003, 0.0031, 0.0002)]:
        rows.append({"pitch_deg": p, "length_m": L, "speed_mm_s": s, "e_before_m": b, "e_after_m": a,
                     "ratio": a / b, "spread_m": sp, "worse_than_spread": (a - b) > sp})
    table = pd.DataFrame(rows)
    acc = acceptance(table, LOW_LONG)
    assert acc["n_region"] == 3
    assert acc["median_before_m"] == pytest.approx(0.020) and acc["median_after_m"] == pytest.approx(0.010)
    assert acc["reduction_x"] == pytest.approx(2.0) and acc["reduction_ok"]
    assert acc["n_worse_than_spread"] == 0 and acc["passed"]
    table.loc[4, ["e_after_m", "worse_than_spread"]] = [0.0035, True]  # 0.5 mm worse, spread 0.2 mm
    acc = acceptance(table, LOW_LONG)
    assert not acc["passed"] and acc["worse_than_spread"][0]["length_m"] == 0.6
    assert not acceptance(table, LOW_LONG, min_reduction=2.5)["reduction_ok"]
    with pytest.raises(ConfigError, match="where the effect matters"):
        acceptance(table, Region(max_pitch_deg=-10.0))


def test_static_shift_is_where_the_physics_says(spec_file):
    robot = Robot.load()
    nominal = controller_model(robot, None)
    spring = nominal.with_effect("shoulder_compliance", {"k": 300.0})
    sh = static_shift(robot, nominal, spring, GridSpec.load(spec_file)).set_index(["pitch_deg", "length_m"])["shift_m"]
    # shoulder sag: δ = L·c(FL + wL²/2)/k, plus the gripper's lever turning with α; zero when vertical
    L = 1.8 - robot.boom_length_offset_m
    alpha = (0.5 * 9.81 * L + 0.188 * 9.81 * L**2 / 2) / 300.0
    assert sh[(0.0, 1.8)] == pytest.approx(L * alpha, rel=0.25)
    assert sh[(90.0, 1.8)] < 1e-6 and sh[(0.0, 0.9)] < sh[(0.0, 1.8)] / 4


def test_loop_command_json_and_bad_input(tmp_path):
    from typer.testing import CliRunner

    from longreach.cli import app

    runner = CliRunner()
    spec = tmp_path / "tiny.toml"
    spec.write_text(REDUCED.replace("pitch_deg = [0, 90]", "pitch_deg = [0]").replace("speed_mm_s = [17, 50]",
                                                                                     "speed_mm_s = [17]")
                    .replace("repetitions = 3", "repetitions = 2"))
    out = tmp_path / "loop"
    res = runner.invoke(app, ["loop", "--truth", str(ROOT / "experiments" / "hidden_shoulder.toml"), "--spec",
                              str(spec), "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert "shoulder_compliance" in d["diagnosis"]["selected"] and d["acceptance"]["reduction_x"] >= 1.5
    assert (out / "after_map.parquet").is_file() and (out / "figures").is_dir()
    # again into the same folder: refused (one line, exit 2) unless --resume
    res = runner.invoke(app, ["loop", "--truth", str(ROOT / "experiments" / "hidden_shoulder.toml"), "--spec",
                              str(spec), "--out", str(out)])
    assert res.exit_code == 2 and "--resume" in res.output
    for args, message in [(["--truth", str(tmp_path / "none.toml")], "truth file not found"),
                          (["--truth", str(ROOT / "experiments" / "hidden_shoulder.toml"), "--spec",
                            str(tmp_path / "none.toml")], "grid spec not found")]:
        fresh = tmp_path / "fresh"
        res = runner.invoke(app, ["loop", *args, "--out", str(fresh)])
        assert res.exit_code == 2 and message in res.output, res.output
        assert not fresh.exists()  # nothing half-written


def test_run_to_run_spread_decides_what_is_worse():
    """A change smaller than the difference between two runs of the same model is not 'worse'."""
    from longreach.analysis.loop import with_run_spread
    from longreach.experiments.error_map import ErrorMap, compare_maps

    import numpy as np
    import pandas as pd

    grid = [(p, L, s) for p in (0.0, 45.0) for L in (0.9, 1.5) for s in (17.0, 50.0)]
    base = pd.DataFrame(grid, columns=["pitch_deg", "length_m", "speed_mm_s"])
    e = 0.01 + 0.001 * np.arange(len(base))
    before = ErrorMap.from_table(base.assign(e_m=e, spread_m=1e-5))
    after = ErrorMap.from_table(base.assign(e_m=e + np.where(np.arange(len(base)) == 3, 3e-4, -1e-3), spread_m=1e-5))
    plain = compare_maps(before, after)
    assert plain["worse_than_spread"].sum() == 1  # 0.3 mm worse, repetitions agree to 0.01 mm
    repeat_close = ErrorMap.from_table(base.assign(e_m=e + 1e-4))
    assert with_run_spread(plain, before, repeat_close)["worse_than_spread"].sum() == 1  # runs agree to 0.1 mm
    repeat_far = ErrorMap.from_table(base.assign(e_m=e + 5e-4))
    judged = with_run_spread(plain, before, repeat_far)
    assert judged["worse_than_spread"].sum() == 0  # a repeated run moves it by 0.5 mm
    assert np.allclose(judged["run_spread_m"], 5e-4)


def _table(after_factor):
    rows = [{"pitch_deg": 0, "length_m": L, "speed_mm_s": 17, "e_before_m": b, "e_after_m": b * after_factor,
             "ratio": after_factor, "spread_m": 0.001, "worse_than_spread": False}
            for L, b in ((1.5, 0.012), (1.8, 0.020), (0.6, 0.003))]
    return pd.DataFrame(rows)


def test_oracle_verdict_says_when_the_target_is_reachable():
    from longreach.analysis.loop import oracle_verdict

    corrected = acceptance(_table(1 / 1.3), LOW_LONG)  # the diagnosed model: 1.3×
    good_oracle = acceptance(_table(1 / 2.0), LOW_LONG)  # the true model: 2×
    v = oracle_verdict(corrected, good_oracle)
    assert v["reachable"] and v["oracle_reduction"] == pytest.approx(2.0)
    assert v["of_oracle"] == pytest.approx(0.65) and v["verdict"].startswith("reachable but not reached")
    weak_oracle = acceptance(_table(1 / 1.2), LOW_LONG)  # even the truth gets only 1.2× < 1.5×: unreachable
    v = oracle_verdict(corrected, weak_oracle)
    assert not v["reachable"] and v["verdict"].startswith("not reachable")
    v = oracle_verdict(acceptance(_table(1 / 1.9), LOW_LONG), good_oracle)
    assert v["reachable"] and v["verdict"].startswith("reached")


def test_the_loop_runs_the_oracle_and_it_bounds_the_correction(shoulder):
    acc = shoulder.acceptance
    assert (shoulder.out / "oracle").is_dir() and load_static_model(shoulder.out / "oracle.toml").effects
    # the true model does at least about as well as the diagnosed one, and reaches the target
    assert acc["reachable"] and acc["oracle_reduction"] >= 1.5
    assert acc["of_oracle"] > 0.7, acc["verdict"]
    d = shoulder.to_dict()
    assert d["oracle_reduction"] == acc["oracle_reduction"] and d["reachable"] is True


def test_two_workers_run_the_grids_side_by_side_with_the_same_results(spec_file, end_mass, tmp_path):
    # the repeat and the oracle grids on a process beside the others: every run's dataset and
    # the comparison are those of the one-process loop, to the bit
    from longreach.experiments import trials as trials_io

    two = run_loop(ROOT / "experiments" / "hidden_end_mass.toml", spec_file, tmp_path / "two", region=LOW_LONG,
                   workers=2)
    for run in ("before", "repeat", "after", "oracle"):
        for a, b in zip(trials_io.read_run(end_mass.out / run), trials_io.read_run(two.out / run)):
            key = ["trial_id", "t_s"] if "t_s" in a else ["trial_id"]
            assert a.sort_values(key).reset_index(drop=True).equals(b.sort_values(key).reset_index(drop=True)), run
    assert end_mass.comparison.equals(two.comparison)
    assert two.acceptance == end_mass.acceptance
    assert {"run-grid (nominal model, next seed)", "run-grid --model truth (the oracle)"} <= set(two.wall_s)
