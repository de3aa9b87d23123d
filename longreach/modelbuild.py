"""Models and robots from plain arguments: the library side of the CLI's model options.

``start_model(kind, robot, effects=...)`` is what ``--robot/--effects/--effects-file/
--tip-mass-kg/--rho-kg-m`` build on the command line (``cli.options.start_model``,
``cli.explain._base_model``), and ``model_from_file`` what ``--model CAL.toml`` reads
(``cli.explain._model_from_file``), here without Typer so that scripts and notebooks
(``longreach.api``) build the same models.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Sequence

from .errors import ConfigError
from .physics.model import BoomModel, load_model_file, make_registry
from .robot import Robot

PathLike = str | os.PathLike


def load_robot(path: PathLike | Robot | None = None) -> Robot:
    """The robot description (default: the paper's robot, ``calibrations/giraf.toml``)."""
    if isinstance(path, Robot):
        return path
    return Robot.load(path)


def effect_names(effects: str | Iterable[str] | None) -> list[str]:
    """``"a, b"`` or ``["a", "b"]`` → ``["a", "b"]``; None → []."""
    if effects is None:
        return []
    if isinstance(effects, str):
        effects = effects.split(",")
    return [str(e).strip() for e in effects if str(e).strip()]


def model_kind(kind: str) -> str:
    """A data kind ('static', 'vibration', 'poses') → the kind of boom model it tests."""
    if kind in ("static", "poses", "deflection"):
        return "static"
    if kind in ("vibration", "frequency"):
        return "vibration"
    raise ConfigError(f"model kind '{kind}': must be 'static' or 'vibration' (or a data kind: 'poses')")


def start_model(kind: str = "static", robot: PathLike | Robot | None = None, effects: str | Iterable[str] = (),
                effects_files: Sequence[PathLike] = (), tip_mass_kg: float | None = None,
                rho_kg_m: float | None = None) -> BoomModel:
    """The start model of ``kind`` ('static' deflection or 'vibration' frequency model): the robot
    file's boom (EI N·m², ρ kg/m, end mass kg, g), the user's effect files, the named effects added
    at their defaults; ``tip_mass_kg``/``rho_kg_m`` replace the robot's values."""
    rob = load_robot(robot)
    return BoomModel.from_robot(rob, model_kind(kind), effect_names(effects), [str(f) for f in effects_files or ()],
                                end_mass_kg=tip_mass_kg, rho_kg_m=rho_kg_m)


def _adjusted(model: BoomModel, effects, tip_mass_kg: float | None, rho_kg_m: float | None) -> BoomModel:
    """``model`` with the tip mass / density replaced where given and the named effects it lacks added."""
    if tip_mass_kg is not None:
        model.end_mass = float(tip_mass_kg)
    if rho_kg_m is not None:
        model.rho = float(rho_kg_m)
    for name in effect_names(effects):
        if name not in model.params:
            model = model.with_effect(name)
    return model


def model_from_file(path: PathLike, kind: str = "static", effects: str | Iterable[str] = (),
                    effects_files: Sequence[PathLike] = (), tip_mass_kg: float | None = None,
                    rho_kg_m: float | None = None, what: str | None = None) -> BoomModel:
    """The ``[static]`` or ``[vibration]`` model of a calibration/truth TOML, with the named effects
    added (those it lacks) and the tip mass / density replaced where given (``what``: the data's
    kind, for the message when the file lacks the table)."""
    kind = model_kind(kind)
    files = [str(f) for f in effects_files or ()]
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file (the calibration)")
    model = load_model_file(path, make_registry(files))[kind]
    if model is None:
        what = what or ("deflection" if kind == "static" else "frequency")
        raise ConfigError(f"{path}: has no [{kind}] model table, which {what} data need")
    model.effects_files = list(dict.fromkeys(model.effects_files + files))
    return _adjusted(model, effects, tip_mass_kg, rho_kg_m)


def as_model(model: BoomModel | PathLike | None, kind: str, robot: PathLike | Robot | None = None,
             effects: str | Iterable[str] = (), effects_files: Sequence[PathLike] = (),
             tip_mass_kg: float | None = None, rho_kg_m: float | None = None) -> BoomModel:
    """A ``BoomModel`` as given, one read from a calibration file, or (None) the robot's start model."""
    if isinstance(model, BoomModel):
        return _adjusted(model.copy(), effects, tip_mass_kg, rho_kg_m)
    if model is not None:
        return model_from_file(model, kind, effects, effects_files, tip_mass_kg, rho_kg_m)
    return start_model(kind, robot, effects, effects_files, tip_mass_kg, rho_kg_m)
