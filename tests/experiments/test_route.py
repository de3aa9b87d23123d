"""route: the paper's Table I on the simulated robot, and bad hooks files."""

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.experiments.error_map import ErrorMap
from longreach.experiments.routing import (capture_point, load_hooks, load_primitive, route, time_path)
from longreach.physics import Arm, BoomModel
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot

runner = CliRunner()
ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


def test_time_path_is_constant_speed():
    pts = np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0]], float)
    t, p = time_path(pts, 0.05, dt=0.01)
    assert t[-1] == pytest.approx(4.0, abs=0.011)
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / 0.01
    assert np.allclose(v[:-1], 0.05, atol=1e-9)


def test_paper_hooks_sit_at_table_one_configurations(giraf):
    robot = Robot.load()
    arm = FastArm(Arm(robot, BoomModel(end_mass=robot.end_mass_kg, params={"gravity_bending": {"EI": robot.EI_Nm2}})))
    hooks = load_hooks(ROOT / "experiments" / "hooks_paper.toml")
    prim = load_primitive(giraf / "cable_routing" / "CLIVE_TRAJ_SMOOTH.csv")
    emap = ErrorMap.from_table(pd.read_csv(ROOT / "experiments" / "giraf_published_errors.csv"))
    results, trials = route(hooks[:2], prim, emap, 0.015, arm,
                            backend_options={"tag_layout_m": __import__(
                                "longreach.experiments.routing", fromlist=["x"]).primitive_tag_layout(prim)})
    expected = [(35.0, 1.27, 56.9), (24.0, 1.78, 19.0)]
    for r, (p, d, s) in zip(results, expected):
        assert r.pitch_deg == pytest.approx(p, abs=0.05)
        assert r.length_m == pytest.approx(d, abs=0.002)
        assert r.speed_mm_s == pytest.approx(s, abs=0.5)
        # the paper's finding: every hook routed, the measured error below the predicted one
        assert r.success, r.reason
        assert r.measured_e_m < r.predicted_e_m
        assert r.capture_miss_m < 0.025
    assert all(len(t.samples) > 100 for t in trials)


def test_route_cli_json_and_outputs(giraf, tmp_path):
    hooks = tmp_path / "hooks.toml"
    text = open(ROOT / "experiments" / "hooks_paper.toml").read().split("[[hook]]")
    hooks.write_text(text[0] + "[[hook]]" + text[3])  # hook 3 only: the fastest
    res = runner.invoke(app, ["route", "--hooks", str(hooks), "--out", str(tmp_path / "run"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["hooks"][0]["hook"] == "3" and out["all_success"]
    assert out["hooks"][0]["speed_mm_s"] == pytest.approx(70.0, abs=0.5)
    assert (tmp_path / "run" / "trials.parquet").is_file()
    from longreach.experiments.trials import read_run

    trials, samples = read_run(tmp_path / "run")
    assert len(trials) == 1 and trials["status"].tolist() == ["ok"]
    assert len(samples) == trials["n_samples"].sum() > 100 and set(samples["trial_id"]) == set(trials["trial_id"])
    # its own RUN: refused without --overwrite (nothing touched), replaced with it
    again = ["route", "--hooks", str(hooks), "--out", str(tmp_path / "run"), "--json"]
    before = (tmp_path / "run" / "trials.parquet").read_bytes()
    res = runner.invoke(app, again)
    assert res.exit_code == 2 and "--overwrite" in res.stderr, res.output
    assert (tmp_path / "run" / "trials.parquet").read_bytes() == before
    res = runner.invoke(app, again + ["--overwrite", "--seed", "1"])
    assert res.exit_code == 0, res.output
    assert read_run(tmp_path / "run")[0]["seed"].tolist() == [1]


@pytest.mark.parametrize("content,needle", [
    ("x = 1\n", "no [[hook]] tables"),
    ("[[hook]]\nname = 'a'\n", "lacks"),
    ("[[hook]]\nposition_m = [9.0, 9.0, 9.0]\n", "out of reach"),
])
def test_bad_hooks_are_one_line_errors(giraf, tmp_path, content, needle):
    hooks = tmp_path / "hooks.toml"
    hooks.write_text(content)
    res = runner.invoke(app, ["route", "--hooks", str(hooks), "--out", str(tmp_path / "run")])
    assert res.exit_code == 2
    assert needle in res.output and "Traceback" not in res.output
    assert not (tmp_path / "run").exists()


def test_capture_point_is_nearest_to_tag():
    prim = np.array([[0.3, 0, -0.2], [0.05, 0.01, -0.1], [0.2, 0.1, -0.2]])
    assert np.allclose(capture_point(prim), prim[1])
