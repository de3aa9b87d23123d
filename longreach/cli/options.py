"""Option sets shared by several commands (the model options of calibrate-ei/diagnose)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, List, Optional

import typer

from .app import split_names

if TYPE_CHECKING:  # imported where used: `longreach --help` stays cheap
    from ..physics.model import BoomModel
    from ..robot import Robot

RobotOpt = typer.Option(None, "--robot", help="robot description TOML (default: calibrations/giraf.toml)")
EffectsOpt = typer.Option(None, "--effects", help="effects to add to the base, comma-separated (e.g. shoulder_compliance,shear)")
EffectsFileOpt = typer.Option(None, "--effects-file", help="Python file defining user effects with @longreach.effect (repeatable)")
TipMassOpt = typer.Option(None, "--tip-mass-kg", help="mass at the boom tip (default: the robot's end_mass_kg)")
RhoOpt = typer.Option(None, "--rho-kg-m", help="boom linear density (default: the robot's rho_kg_m)")
JsonOpt = typer.Option(False, "--json", help="print one JSON object instead of the summary")
OverwriteOpt = typer.Option(False, "--overwrite", help="replace an existing --out file")


TrustEffectsOpt = typer.Option(False, "--trust-effects", help="run the effects files (.py) that the model/truth "
                               "TOMLs name; without it a data file never runs code (use --effects-file FILE)")


def use_effects(effects_files: Optional[List[Path]], trust_effects: bool = False) -> None:
    """This command may run the effects files the user named (and, with --trust-effects, the
    files the TOMLs it reads name): every model loaded from here on sees them."""
    from ..physics.model import use_effects_files

    use_effects_files([str(f) for f in effects_files or []], trust_named=trust_effects)


def start_model(robot: Robot, kind: str, effects: Optional[str], effects_files: Optional[List[Path]],
                tip_mass_kg: Optional[float], rho_kg_m: Optional[float]) -> BoomModel:
    """The start model of ``kind`` (static or vibration) from the shared model options:
    the robot file's boom, the user's effect files, the named effects added."""
    from ..physics.model import BoomModel

    return BoomModel.from_robot(robot, kind, split_names(effects), [str(f) for f in effects_files or []],
                                end_mass_kg=tip_mass_kg, rho_kg_m=rho_kg_m)


def static_model(robot_file: Optional[Path], effects: Optional[str], effects_files: Optional[List[Path]],
                 tip_mass_kg: Optional[float], rho_kg_m: Optional[float]) -> tuple[Robot, BoomModel]:
    """The static start model from the shared model options (calibrate-ei, diagnose)."""
    from ..robot import Robot

    robot = Robot.load(robot_file)
    return robot, start_model(robot, "static", effects, effects_files, tip_mass_kg, rho_kg_m)
