"""The numbers a model or a grid falls back on when a file leaves them out: the default
robot file's (``calibrations/giraf.toml``), read once, and nowhere else typed in code.

Cheap on purpose (``tomllib`` only, no schema): the physics layer reads it at import, for
the base effects' default EI, and the command line must start fast.
"""

from __future__ import annotations

import tomllib
from functools import lru_cache
from pathlib import Path

from .resources import resource

DEFAULT_ROBOT_FILE = resource("calibrations/giraf.toml")  # shipped with the package (longreach.resources)


@lru_cache(maxsize=1)
def robot_defaults() -> dict[str, float]:
    """``EI_Nm2``, ``rho_kg_m``, ``end_mass_kg`` (the [boom] table), ``g_m_s2`` ([robot]) and
    ``standoff_m`` ([task]: the camera-to-board distance; the board lies at task z = −standoff)
    of the default robot file."""
    with open(DEFAULT_ROBOT_FILE, "rb") as fh:
        data = tomllib.load(fh)
    boom = data["boom"]
    return {"EI_Nm2": float(boom["EI_Nm2"]), "rho_kg_m": float(boom["rho_kg_m"]),
            "end_mass_kg": float(boom["end_mass_kg"]), "g_m_s2": float(data["robot"]["g_m_s2"]),
            "standoff_m": float(data["task"]["standoff_m"])}


def default(key: str) -> float:
    """One number of :func:`robot_defaults`."""
    return robot_defaults()[key]
