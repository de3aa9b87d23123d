"""The robot description: kinematic table, limits and boom constants from TOML.

``Robot.load(path)`` reads a file like ``calibrations/giraf.toml``; nothing about the
robot is hard-coded anywhere else.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .io.schema import load_checked
from .resources import resource

DEFAULT_ROBOT_FILE = resource("calibrations/giraf.toml")  # shipped with the package


@dataclass(frozen=True)
class Robot:
    """Kinematics (MDH, radians/metres inside), joint limits and boom constants."""

    name: str
    joint_names: tuple[str, ...]
    prismatic: np.ndarray  # bool per joint
    a: np.ndarray
    alpha: np.ndarray
    d: np.ndarray
    theta: np.ndarray
    offsets: np.ndarray  # rad for R, m for P
    lower: np.ndarray  # user-facing joint values, SI
    upper: np.ndarray
    velocity: np.ndarray
    boom_length_offset_m: float
    rho_kg_m: float
    EI_Nm2: float
    end_mass_kg: float
    g: float = 9.81
    extra: dict = field(default_factory=dict)
    source: str = ""

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def boom_joint(self) -> int:
        return int(np.flatnonzero(self.prismatic)[0])

    def cantilever_length(self, d3):
        return np.asarray(d3, dtype=float) - self.boom_length_offset_m

    def check_limits(self, q) -> None:
        """Raise ConfigError if any configuration in ``q`` (…, n) is outside the limits."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        bad = (q < self.lower - 1e-12) | (q > self.upper + 1e-12)
        if bad.any():
            row, j = map(int, np.argwhere(bad)[0])
            unit = "m" if self.prismatic[j] else "deg"
            val = q[row, j] if self.prismatic[j] else np.degrees(q[row, j])
            lo = self.lower[j] if self.prismatic[j] else np.degrees(self.lower[j])
            hi = self.upper[j] if self.prismatic[j] else np.degrees(self.upper[j])
            raise ConfigError(
                f"joint {self.joint_names[j]} = {val:.4g} {unit} is outside its limits "
                f"[{lo:.4g}, {hi:.4g}] {unit} ({self.source or 'robot description'})"
            )

    def clip(self, q):
        return np.clip(q, self.lower, self.upper)

    def with_boom(self, **changes) -> "Robot":
        from dataclasses import replace

        return replace(self, **changes)

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> "Robot":
        path = Path(path) if path else DEFAULT_ROBOT_FILE
        data = load_checked(path, "robot")
        try:
            kin, lim, boom = data["kinematics"], data["limits"], data["boom"]
            types = [t.upper() for t in kin["types"]]
            n = len(types)
            prismatic = np.array([t == "P" for t in types])
            cols = {k: np.asarray(kin[k], dtype=float) for k in ("a_m", "alpha_deg", "d_m", "theta_deg", "offsets")}
            lims = {k: np.asarray(lim[k], dtype=float) for k in ("lower", "upper", "velocity")}
            for k, v in {**cols, **lims}.items():
                if v.shape != (n,):
                    raise ConfigError(f"{path}: '{k}' has {v.size} entries, the robot has {n} joints")
            if prismatic.sum() != 1:
                raise ConfigError(f"{path}: kinematics.types must have exactly one prismatic joint (the boom)")
            ang = np.where(prismatic, 1.0, np.pi / 180)
            rob = data.get("robot", {})
            return cls(
                name=rob.get("name", path.stem),
                joint_names=tuple(kin.get("joints", [f"q{i + 1}" for i in range(n)])),
                prismatic=prismatic,
                a=cols["a_m"],
                alpha=np.radians(cols["alpha_deg"]),
                d=cols["d_m"],
                theta=np.radians(cols["theta_deg"]),
                offsets=cols["offsets"] * ang,
                lower=lims["lower"] * ang,
                upper=lims["upper"] * ang,
                velocity=lims["velocity"] * ang,
                boom_length_offset_m=float(kin.get("boom_length_offset_m", 0.0)),
                rho_kg_m=float(boom["rho_kg_m"]),
                EI_Nm2=float(boom["EI_Nm2"]),
                end_mass_kg=float(boom["end_mass_kg"]),
                g=float(rob.get("g_m_s2", 9.81)),
                extra={k: v for k, v in data.items() if k not in ("robot", "kinematics", "limits", "boom")}
                | {"boom": boom},
                source=str(path),
            )
        except KeyError as exc:
            raise ConfigError(f"{path}: missing key {exc} in the robot description") from None
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{path}: {exc}") from None
