"""Results that are physically absurd are flagged, not reported as if they were numbers,
and inputs that silently gave wrong results before are refused: a task error larger than
the reference path itself (the wrong goal square), maps and speeds built on such errors,
a speed beyond the joints' limits, a negative EI, a NaN tip mass, a user's file."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.experiments.speed import path_speed_limit

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
X = ROOT / "experiments"


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def wrong_goal_mapping(tmp: Path, giraf: Path) -> Path:
    """giraf_grid.toml with the 0° files given the vertical (90°) goal square: the mistake
    of the issue (a case matched to the wrong files gives them the other day's goal)."""
    text = (X / "giraf_grid.toml").read_text()
    goals = giraf / "grid" / "goals"
    text = text.replace('"../../shared/data/giraf/grid/goals/0722_OPTIMAL_SQUARE.csv"',
                        json.dumps(str(goals / "0723_VERT_OPTIMAL_SQUARE.csv")))
    text = text.replace('"../../shared/data/giraf/grid/goals/0723_VERT_OPTIMAL_SQUARE.csv"',
                        json.dumps(str(goals / "0723_VERT_OPTIMAL_SQUARE.csv")))
    path = tmp / "wrong_goal.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def runs(giraf, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("silent")
    files = sorted((giraf / "grid" / "processed").glob("0722_length_24in_speed_[24]X_CONVERTED.csv"))
    files += sorted((giraf / "grid" / "processed").glob("0722_length_36in_speed_[24]X_CONVERTED.csv"))
    out = {}
    for name, mapping in (("right", X / "giraf_grid.toml"), ("wrong", wrong_goal_mapping(tmp, giraf))):
        res = invoke("import-trials", *files, "--mapping", mapping, "--out", tmp / name, "--no-split", "--json")
        assert res.exit_code == 0, res.output
        res = invoke("tube-report", tmp / name, "--json")
        assert res.exit_code == 0, res.output
        out[name] = (tmp / name, json.loads(res.stdout))
    return out


def test_true_goal_square_gives_mm_errors_and_no_flag(runs):
    _, rep = runs["right"]
    e = np.array([c["e_m"] for c in rep["conditions"]])
    assert np.all((e > 0.001) & (e < 0.02))          # the README's 3-6 mm at 24 and 36 in
    assert rep["n_suspect"] == 0 and not any(c["suspect"] for c in rep["conditions"])
    assert not any("not a task error" in w for w in rep["warnings"])


def test_wrong_goal_square_is_flagged_per_condition(runs):
    _, rep = runs["wrong"]
    e = np.array([c["e_m"] for c in rep["conditions"]])
    assert np.all(e > 0.05)                           # the points are nowhere near that square
    assert rep["n_suspect"] == len(rep["conditions"]) == 4
    assert all(c["suspect"] for c in rep["conditions"])
    flagged = [w for w in rep["warnings"] if "not a task error" in w]
    assert len(flagged) == 4
    for c in rep["conditions"]:                       # each warning names its condition
        assert any(f"length {c['length_m']:g} m, speed {c['speed_mm_s']:g} mm/s" in w for w in flagged)
    # the keys the JSON had before are all still there
    assert {"run", "out", "metric", "metric_description", "align", "conditions", "trials", "warnings",
            "plots"} <= set(rep)


def test_a_map_and_a_speed_from_flagged_conditions_are_flagged(runs):
    run, _ = runs["wrong"]
    res = invoke("build-map", run / "tubes.parquet", "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert any("4 condition(s)" in w and "not a task error" in w for w in summary["warnings"])
    res = invoke("pick-speed", "--map", run / "error_map.parquet", "--max-error-mm", "1000", "--pitch-deg", "0",
                 "--length-m", "0.7", "--json")
    pick = json.loads(res.stdout)
    assert any("not a task error" in w for w in pick["warnings"]) and "not a task error" in res.stderr
    run, _ = runs["right"]
    assert invoke("build-map", run / "tubes.parquet").exit_code == 0
    res = invoke("pick-speed", "--map", run / "error_map.parquet", "--max-error-mm", "50", "--pitch-deg", "0",
                 "--length-m", "0.7", "--json")
    pick = json.loads(res.stdout)
    # e stays far below 50 mm: s* is the fastest measured speed, and the JSON says the map stops there
    assert pick["limited_by"] == "grid" and pick["speed_mm_s"] == 33.0
    assert len(pick["warnings"]) == 1 and "fastest measured speed" in pick["warnings"][0]
    assert res.stderr == ""


def test_speed_limit_is_the_boom_joint_velocity_limit(robot_file):
    """The square at pitch 0 moves the tip along the boom on two sides: there d3 alone
    carries the motion, so the fastest task speed is d3's limit, 0.4 m/s (giraf.toml)."""
    from longreach.experiments.grid import GridSpec, Trial, controller_model, plans_for
    from longreach.physics.arm import Arm
    from longreach.physics.fastarm import FastArm
    from longreach.robot import Robot

    robot = Robot.load(robot_file)
    arm = FastArm(Arm(robot, controller_model(robot, None)))
    spec = GridSpec.from_dict({"grid": {"pitch_deg": [0.0], "length_m": [0.9], "speed_mm_s": [33.0],
                                        "repetitions": 1}, "path": {"laps": 1}}, "test")
    plan = plans_for(spec, arm, [Trial("t", 0.0, 0.9, 33.0, 0, 0)])[0]
    limit, joint = path_speed_limit(arm, plan.q_start, plan.task_frame, plan.path.points[0])
    assert robot.joint_names[joint] == "d3"
    assert 380 < limit < 430          # 400 mm/s, within the deflection's tilt of the boom axis
    from dataclasses import replace

    slow = replace(robot, velocity=robot.velocity * np.where(robot.prismatic, 0.5, 1.0))
    arm2 = FastArm(Arm(slow, controller_model(slow, None)))
    limit2, _ = path_speed_limit(arm2, plan.q_start, plan.task_frame, plan.path.points[0])
    assert limit2 == pytest.approx(limit / 2, rel=1e-6)   # halving the boom's limit halves the speed


def test_boom_test_below_the_limit_still_runs_and_moves():
    res = invoke("boom-test", "--speed-mm-s", "80", "--laps", "2", "--json")
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)
    assert m["status"] == "ok" and m["cmd_swing_m"] > 0.05     # the boom really travelled the square


def test_nan_tip_mass_is_refused_not_printed_as_a_result(giraf):
    data = giraf / "cantilever_deflection" / "deflection_test_040425.csv"
    res = invoke("calibrate-ei", data, "--tip-mass-kg", "nan", "--json")
    assert res.exit_code == 2 and res.stdout == "" and "--tip-mass-kg" in res.stderr
    # the test's end cap (0.025484 kg): the authors' EI of 91.246 N·m² (calibrations/giraf.toml)
    res = invoke("calibrate-ei", data, "--tip-mass-kg", "0.025484", "--json")
    assert res.exit_code == 0 and abs(json.loads(res.stdout)["EI_Nm2"] - 91.246) < 1.0


def test_overwrite_replaces_only_when_asked(tmp_path):
    truth = X / "hidden_shoulder.toml"
    out = tmp_path / "mine.csv"
    out.write_text("my own notes\n")
    res = invoke("simulate", "deflection", truth, "--out", out)
    assert res.exit_code == 2 and "--overwrite" in res.stderr and out.read_text() == "my own notes\n"
    res = invoke("simulate", "deflection", truth, "--out", out, "--overwrite", "--json")
    assert res.exit_code == 0, res.output
    assert len(pd.read_csv(out)) == json.loads(res.stdout)["n"] > 0


def test_default_output_of_the_toolkit_is_replaced_on_rerun(runs, tmp_path):
    """Re-running tube-report over a RUN replaces its own tubes.parquet (no --overwrite needed)."""
    import shutil

    run = tmp_path / "RUN"
    shutil.copytree(runs["right"][0], run)
    res = invoke("tube-report", run, "--metric", "tube95", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["metric"] == "tube95"
    res = invoke("tube-report", run, "--json")
    assert res.exit_code == 0 and json.loads(res.stdout)["metric"] == "point95"


def test_camera_save_into_a_robot_file_keeps_its_tables(robot_file, tmp_path):
    """calibrate-camera --save ROBOT.toml updates its [camera] table; before, the file was
    replaced by the [camera] table alone (the robot description lost)."""
    from longreach.calibration.camera import CameraCalibration, load_camera_calibration, save_camera_calibration
    from longreach.io import load_toml
    from longreach.robot import Robot

    path = tmp_path / "robot.toml"
    path.write_bytes(robot_file.read_bytes())
    K = np.array([[900.0, 0, 320], [0, 905.0, 240], [0, 0, 1]])
    save_camera_calibration(path, CameraCalibration(K=K, dist=np.zeros(5), image_size=(640, 480), rms_px=0.2))
    assert set(load_toml(robot_file)) <= set(load_toml(path))
    assert Robot.load(path).EI_Nm2 == Robot.load(robot_file).EI_Nm2
    assert np.allclose(load_camera_calibration(path).K, K)


def test_an_extrapolated_speed_pick_says_so(tmp_path):
    """The published grid (0.6-1.8 m): a hook at 2.0 m is extrapolated, one at 1.2 m is not."""
    hooks = tmp_path / "hooks.csv"
    hooks.write_text("hook,pitch_deg,length_m\ninside,45,1.2\nfar,45,2.0\n")
    res = invoke("pick-speed", "--map", X / "giraf_published_errors.csv", "--max-error-mm", "30", "--hooks", hooks,
                 "--extrapolate", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    flagged = [w for w in out["warnings"] if "outside the measured grid" in w]
    assert len(flagged) == 1 and "1 configuration(s)" in flagged[0] and "length 2 m" in flagged[0]
    res = invoke("pick-speed", "--map", X / "giraf_published_errors.csv", "--max-error-mm", "15", "--pitch-deg", "45",
                 "--length-m", "1.2", "--json")
    assert res.exit_code == 0 and not any("outside the measured grid" in w for w in json.loads(res.stdout)["warnings"])
