"""Files the toolkit ships: the paper's robot file and the shipped experiment specs.

In a source checkout they live at the top (``calibrations/``, ``experiments/``, where the
README's commands name them); this package links to them so a built wheel carries them
and an installed toolkit finds its defaults without a checkout.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from ..errors import ConfigError

KINDS = ("calibrations", "experiments")


def resource(relative: str) -> Path:
    """The shipped file ``relative`` (e.g. ``"experiments/grid_375.toml"``) as a path."""
    path = Path(str(files(__name__).joinpath(relative)))
    if not path.is_file():
        raise ConfigError(f"{relative}: not among the files longreach ships")
    return path


def shipped(kind: str) -> list[str]:
    """Names of the shipped files of one kind (``"experiments"``)."""
    folder = Path(str(files(__name__).joinpath(kind)))
    return sorted(p.name for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []


def resolve(path: Path, kind: str = "experiments") -> Path:
    """``path`` if it exists; else, for a bare name (``grid_375`` or ``grid_375.toml``), the
    shipped file of that name, so an installed toolkit runs its examples from any folder."""
    path = Path(path)
    if path.exists() or len(path.parts) != 1:
        return path
    for name in (path.name, path.name + ".toml"):
        candidate = Path(str(files(__name__).joinpath(kind, name)))
        if candidate.is_file():
            return candidate
    return path
