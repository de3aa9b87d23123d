"""The start model and calibration models from plain arguments (the CLI's model options, as a library)."""

from __future__ import annotations

from pathlib import Path

import pytest

import longreach as lr
from longreach.errors import ConfigError
from longreach.modelbuild import as_model, model_from_file

ROOT = Path(__file__).resolve().parents[2]
TRUTH = ROOT / "experiments" / "hidden_shoulder.toml"  # [static] EI 107.554, precurvature, shoulder k = 300


def test_start_model_is_the_robot_files_boom():
    robot = lr.load_robot()
    m = lr.start_model("static")
    assert (m.kind, m.EI, m.rho, m.end_mass) == ("static", 91.246, 0.188, 0.5) == ("static", robot.EI_Nm2,
                                                                                     robot.rho_kg_m, robot.end_mass_kg)
    assert m.effects == []
    v = lr.start_model("vibration", effects="joint_compliance", tip_mass_kg=0.1, rho_kg_m=0.2)
    assert (v.kind, v.effects, v.end_mass, v.rho) == ("vibration", ["joint_compliance"], 0.1, 0.2)
    assert lr.start_model("poses").kind == "static"  # poses test the static model
    assert lr.start_model(effects=["shear", "precurvature"]).effects == ["shear", "precurvature"]


def test_model_from_a_calibration_file():
    m = model_from_file(TRUTH, "static", effects="shear", tip_mass_kg=0.025)
    assert m.params["gravity_bending"]["EI"] == pytest.approx(107.554)
    assert m.params["shoulder_compliance"]["k"] == pytest.approx(300.0)
    assert set(m.effects) == {"precurvature", "shoulder_compliance", "shear"} and m.end_mass == 0.025
    assert as_model(str(TRUTH), "static").params == model_from_file(TRUTH).params


def test_a_given_model_is_copied_not_changed():
    base = lr.start_model()
    m = as_model(base, "static", effects="shear", rho_kg_m=0.3)
    assert m.effects == ["shear"] and m.rho == 0.3
    assert base.effects == [] and base.rho == 0.188


def test_errors_name_the_file_or_kind(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        model_from_file(tmp_path / "none.toml")
    only_static = tmp_path / "static_only.toml"
    only_static.write_text(TRUTH.read_text().split("[vibration]")[0])
    with pytest.raises(ConfigError, match=r"no \[vibration\] model table"):
        model_from_file(only_static, "vibration")
    with pytest.raises(ConfigError, match="model kind 'thermal'"):
        lr.start_model("thermal")
