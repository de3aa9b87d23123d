"""One start model from a robot file: its boom numbers, whatever effects are named."""

from pathlib import Path

import pytest

from longreach.cli.explain import _base_model
from longreach.physics.model import BoomModel
from longreach.robot import Robot

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def stiff_robot(tmp_path):
    text = (ROOT / "calibrations" / "giraf.toml").read_text()
    text = text.replace("EI_Nm2 = 91.246", "EI_Nm2 = 120.5").replace("rho_kg_m = 0.188", "rho_kg_m = 0.2")
    p = tmp_path / "stiff.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("kind, effects", [("static", "gravity_bending,shear"), ("vibration", "cantilever"),
                                           ("vibration", "cantilever,joint_compliance"), ("poses", None)])
def test_the_start_model_takes_its_boom_from_the_robot_file(stiff_robot, kind, effects):
    m = _base_model(kind, stiff_robot, effects, None, None, None)
    assert m.EI == 120.5 and m.rho == 0.2  # naming the base never resets EI to a default
    assert m.kind == ("vibration" if kind == "vibration" else "static")
    named = [e for e in (effects or "").split(",") if e and e != m.base]
    assert m.effects == named


def test_from_robot_options_override_mass_and_density(stiff_robot):
    m = BoomModel.from_robot(Robot.load(stiff_robot), "vibration", ["joint_compliance"], end_mass_kg=1.5,
                             rho_kg_m=0.3)
    assert (m.EI, m.end_mass, m.rho) == (120.5, 1.5, 0.3)
    assert m.effects == ["joint_compliance"]
