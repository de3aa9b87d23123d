"""Synthetic measurements from a truth model: data with a known (hidden) effect.

A *truth* is a boom model in the calibration TOML schema with whatever effects and
parameters the plant really has. A *design* says where to measure:

    [deflection]                 # static tip-deflection tests (these are the defaults)
    lengths_m = [0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0]
    load_fractions = [0.0, 0.333, 0.667, 1.0]   # of the safe load at each length, or:
    # loads_n = [0.0, 1.0, 2.5, 5.0]            # the same absolute loads at every length
    max_load_n = 20.0            # safe load: bends the nominal horizontal boom to
    max_deflection_ratio = 0.1   # 10 % of L, capped at 20 N
    pitches_deg = [0.0, 20.0, 40.0, 60.0]
    repeats = 1

    [vibration]                  # natural-frequency tests
    lengths_m = [0.3, 0.55, 0.8, 1.05, 1.3, 1.55, 1.8, 2.05]
    tip_mass_kg = []             # empty: the truth's end mass; several: every combination
    repeats = 3

or a measurement table whose condition columns are used as they are (e.g. the
authors' file: "simulate what they measured"). Every combination is measured
(``repeats`` times); noise is Gaussian, seeded, so one seed gives one file.

Why the default deflection design looks like this: every built-in effect must be
separable from EI and from every other effect. Bending grows as L³…L⁴, shoulder
sag as L², shear as L, pre-curvature as L² but without load or cos θ2, a sensor
offset not at all, an end-mass error only through the load term, a length offset
through ∂δ/∂L, and the beam-column factor only with sin θ2. So: eight lengths
from 0.25 to 2 m (L, L², L³ apart), four loads including zero (load-dependent vs
load-free terms) that are heavy at short lengths (shear shows under load where
bending is still small), four pitches 0–60° (cos θ2 vs not, and sin θ2). With one
pitch beam-column cannot be seen; with one length nothing but "a + b·F" is seen and
shear, shoulder sag and EI are one number. A negative length offset is a shoulder
spring to first order in any design (docs/explain.md, "what data can and cannot
tell apart").
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError
from ..io import read_table
from ..io.schema import load_checked
from ..io.tables import write_table
from ..physics.model import BoomModel

DEFAULT_LENGTHS_M = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)
DEFAULT_LOAD_FRACTIONS = (0.0, 1 / 3, 2 / 3, 1.0)
DEFAULT_MAX_LOAD_N = 20.0
DEFAULT_MAX_DEFLECTION_RATIO = 0.1
DEFAULT_PITCHES_DEG = (0.0, 20.0, 40.0, 60.0)
DEFAULT_VIBRATION_LENGTHS_M = (0.3, 0.55, 0.8, 1.05, 1.3, 1.55, 1.8, 2.05)

DEFLECTION_UNITS = {"length_m": "m", "load_n": "N", "pitch_deg": "deg", "deflection_m": "m", "rotation_rad": "rad"}
FREQUENCY_UNITS = {"length_m": "m", "f_hz": "Hz", "zeta": "1", "tip_mass_kg": "kg"}


@dataclass
class DeflectionDesign:
    """Where static deflections are measured: a grid (lengths × loads × pitches) or explicit rows.

    Loads are either absolute (``loads_n``, the same at every length) or, by default,
    fractions of a *safe load* per length (``load_fractions``): the load that bends the
    nominal horizontal boom to ``max_deflection_ratio``·L, capped at ``max_load_n`` —
    what an experimenter does (the authors hung 20 N at 0.26 m but 6 N at 2 m), and
    what separates shear (∝ L, seen under load at short lengths) from bending.
    """

    lengths_m: tuple = DEFAULT_LENGTHS_M
    loads_n: tuple | None = None
    pitches_deg: tuple = DEFAULT_PITCHES_DEG
    repeats: int = 1
    rows: pd.DataFrame | None = None  # explicit conditions (length_m, load_n, pitch_deg) instead of the grid
    load_fractions: tuple = DEFAULT_LOAD_FRACTIONS
    max_load_n: float = DEFAULT_MAX_LOAD_N
    max_deflection_ratio: float = DEFAULT_MAX_DEFLECTION_RATIO

    def safe_load(self, model: BoomModel, L: np.ndarray) -> np.ndarray:
        """Added load bending the nominal (base-only) horizontal boom to max_deflection_ratio·L."""
        L = np.asarray(L, dtype=float)
        w = model.rho * model.g
        P = 3 * (self.max_deflection_ratio * L * model.EI - w * L**4 / 8) / L**3 - model.end_mass * model.g
        return np.clip(P, 0.0, self.max_load_n)

    def conditions(self, model: BoomModel | None = None) -> pd.DataFrame:
        if self.rows is not None:
            base = self.rows[["length_m", "load_n", "pitch_deg"]].reset_index(drop=True)
        elif self.loads_n is not None:
            L, P, T = np.meshgrid(np.asarray(self.lengths_m, float), np.asarray(self.loads_n, float),
                                  np.asarray(self.pitches_deg, float), indexing="ij")
            base = pd.DataFrame({"length_m": L.ravel(), "load_n": P.ravel(), "pitch_deg": T.ravel()})
        else:
            model = model or BoomModel()
            L, Fr, T = np.meshgrid(np.asarray(self.lengths_m, float), np.asarray(self.load_fractions, float),
                                   np.asarray(self.pitches_deg, float), indexing="ij")
            P = np.floor(Fr * self.safe_load(model, L) * 1e3) / 1e3  # loads to 1 mN, rounded down (never above the safe load)
            base = pd.DataFrame({"length_m": L.ravel(), "load_n": P.ravel(), "pitch_deg": T.ravel()})
        return pd.concat([base] * self.repeats, ignore_index=True) if self.repeats > 1 else base


@dataclass
class VibrationDesign:
    """Where natural frequencies are measured: lengths (× tip masses), repeated."""

    lengths_m: tuple = DEFAULT_VIBRATION_LENGTHS_M
    tip_mass_kg: tuple = ()
    repeats: int = 3
    rows: pd.DataFrame | None = field(default=None)

    def conditions(self, end_mass: float) -> pd.DataFrame:
        if self.rows is not None:
            base = self.rows[["length_m"]].copy().reset_index(drop=True)
            base["tip_mass_kg"] = self.rows["tip_mass_kg"].to_numpy(float) if "tip_mass_kg" in self.rows else end_mass
        else:
            masses = np.asarray(self.tip_mass_kg or (end_mass,), float)
            L, M = np.meshgrid(np.asarray(self.lengths_m, float), masses, indexing="ij")
            base = pd.DataFrame({"length_m": L.ravel(), "tip_mass_kg": M.ravel()})
        return pd.concat([base] * self.repeats, ignore_index=True) if self.repeats > 1 else base


def _floats(section: dict, key: str, default, where: str) -> tuple:
    value = section.get(key, default)
    try:
        out = tuple(float(v) for v in (value if isinstance(value, (list, tuple)) else [value]))
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: '{key}' must be a list of numbers") from None
    return out


def _repeats(section: dict, where: str, default: int = 1) -> int:
    r = section.get("repeats", default)
    if not isinstance(r, int) or r < 1:
        raise ConfigError(f"{where}: 'repeats' must be a whole number ≥ 1, not {r!r}")
    return r


def load_design(path: str | os.PathLike | None, kind: str):
    """A design from a TOML file ([deflection]/[vibration]) or a table of conditions; None = defaults."""
    if path is None:
        return DeflectionDesign() if kind == "static" else VibrationDesign()
    path = Path(path)
    if path.suffix.lower() == ".toml":
        data = load_checked(path, "design")
        section_name = "deflection" if kind == "static" else "vibration"
        sec = data.get(section_name)
        if sec is None:
            raise ConfigError(f"{path}: has no [{section_name}] design table")
        where = f"{path} [{section_name}]"
        if kind == "static":
            design = DeflectionDesign(
                lengths_m=_floats(sec, "lengths_m", DEFAULT_LENGTHS_M, where),
                loads_n=_floats(sec, "loads_n", (), where) if "loads_n" in sec else None,
                pitches_deg=_floats(sec, "pitches_deg", DEFAULT_PITCHES_DEG, where), repeats=_repeats(sec, where),
                load_fractions=_floats(sec, "load_fractions", DEFAULT_LOAD_FRACTIONS, where),
                max_load_n=_floats(sec, "max_load_n", DEFAULT_MAX_LOAD_N, where)[0],
                max_deflection_ratio=_floats(sec, "max_deflection_ratio", DEFAULT_MAX_DEFLECTION_RATIO, where)[0])
            if any(L <= 0 for L in design.lengths_m):
                raise ConfigError(f"{where}: lengths must be positive")
        else:
            design = VibrationDesign(_floats(sec, "lengths_m", DEFAULT_VIBRATION_LENGTHS_M, where),
                                     _floats(sec, "tip_mass_kg", (), where), _repeats(sec, where, 3))
            if any(L <= 0 for L in design.lengths_m):
                raise ConfigError(f"{where}: lengths must be positive")
        return design
    df = read_table(path)
    if "length_m" not in df:
        raise DataError(f"{path}: a design table needs a 'length_m' column (the conditions to simulate)")
    if kind == "static":
        if "pitch_deg" not in df:
            df["pitch_deg"] = np.degrees(df["pitch_rad"]) if "pitch_rad" in df else 0.0
        if "load_n" not in df:
            df["load_n"] = 0.0
        return DeflectionDesign(rows=df)
    return VibrationDesign(rows=df, repeats=1)


def check_physical(model: BoomModel, source: str = "") -> None:
    """Refuse a model no boom can be: a parameter outside the bounds its effect declares
    (a negative EI bends the boom upward and 'simulates' nonsense), a non-finite value, a
    linear density ≤ 0 or a negative end mass. Names the table and the parameter."""
    where = f"{source}: " if source else ""
    table = f"[{model.kind}]"
    for eff, values in model.params.items():
        params = {p.name: p for p in model.effect(eff).params}
        for name, value in values.items():
            v = float(value)
            p = params.get(name)
            lo, hi = (p.lower, p.upper) if p is not None else (-np.inf, np.inf)
            unit = f" {p.unit}" if p is not None and p.unit else ""
            if np.isnan(v) or not (lo <= v <= hi):  # ∞ passes where the bound is ∞ (a rigid joint)
                raise ConfigError(f"{where}{table} effect {eff}: {name} = {v:g}{unit} is not physical "
                                  f"(allowed {lo:g} … {hi:g}{unit})")
    if not (np.isfinite(model.rho) and model.rho > 0):
        raise ConfigError(f"{where}{table} rho_kg_m = {model.rho:g}: a boom's linear density must be > 0 kg/m")
    if not (np.isfinite(model.end_mass) and model.end_mass >= 0):
        raise ConfigError(f"{where}{table} end_mass_kg = {model.end_mass:g}: a mass must be ≥ 0 kg")


def simulate_deflection(truth: BoomModel, design: DeflectionDesign | None = None, noise_m: float = 0.5e-3,
                        seed: int = 0, rotation_noise_rad: float | None = None,
                        resolution_m: float = 0.0, source: str = "") -> pd.DataFrame:
    """Static deflection measurements (SPEC §4 columns) of ``truth`` over ``design``, with noise.

    ``rotation_noise_rad`` given: a ``rotation_rad`` column is measured too.
    ``resolution_m`` > 0 rounds readings to that step (a ruler read in whole mm).
    """
    if truth.kind != "static":
        raise ConfigError("simulate deflection needs a [static] truth model")
    check_physical(truth, source)
    if noise_m < 0:
        raise ConfigError(f"noise must be ≥ 0, not {noise_m}")
    cond = (design or DeflectionDesign()).conditions(truth)
    if len(cond) == 0:
        raise ConfigError("the design has no measurements")
    rng = np.random.default_rng(seed)
    delta, phi = truth.deflection(cond["length_m"].to_numpy(), cond["load_n"].to_numpy(),
                                  np.radians(cond["pitch_deg"].to_numpy()))
    if not np.all(np.isfinite(delta)):
        raise ConfigError("the truth model gives non-finite deflections on this design "
                          "(beyond buckling? check the lengths, loads and pitches)")
    out = cond.copy()
    y = delta + rng.normal(0.0, noise_m, len(cond)) if noise_m > 0 else delta.copy()
    if resolution_m > 0:
        y = np.round(y / resolution_m) * resolution_m
    out["deflection_m"] = y
    if rotation_noise_rad is not None:
        out["rotation_rad"] = phi + (rng.normal(0.0, rotation_noise_rad, len(cond)) if rotation_noise_rad > 0 else 0)
    return out


def simulate_vibration(truth: BoomModel, design: VibrationDesign | None = None, noise_rel: float = 0.005,
                       noise_hz: float = 0.0, seed: int = 0, zeta: float | None = None,
                       source: str = "") -> pd.DataFrame:
    """Natural-frequency measurements (SPEC §4 frequency columns) of ``truth`` over ``design``.

    Noise: relative (``noise_rel``·f) plus absolute (``noise_hz``), Gaussian, seeded.
    """
    if truth.kind != "vibration":
        raise ConfigError("simulate vibration needs a [vibration] truth model")
    check_physical(truth, source)
    if noise_rel < 0 or noise_hz < 0:
        raise ConfigError("noise must be ≥ 0")
    cond = (design or VibrationDesign()).conditions(truth.end_mass)
    if len(cond) == 0:
        raise ConfigError("the design has no measurements")
    rng = np.random.default_rng(seed)
    f = truth.frequency(cond["length_m"].to_numpy(), end_mass_kg=cond["tip_mass_kg"].to_numpy())
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ConfigError("the truth model gives no real frequency on this design (check its parameters)")
    noise = rng.normal(0.0, 1.0, len(cond))
    out = cond.copy()
    out.insert(1, "f_hz", f * (1 + noise_rel * noise) + noise_hz * rng.normal(0.0, 1.0, len(cond)))
    out.insert(2, "zeta", np.nan if zeta is None else float(zeta))
    out["file"] = [f"simulated_{i:03d}" for i in range(len(cond))]
    return out


def write_measurements(df: pd.DataFrame, path: str | os.PathLike, provenance: dict | None = None) -> Path:
    """CSV or parquet (by suffix), atomically; parquet carries units and provenance."""
    path = Path(path)
    return write_table(df, path, provenance, {**DEFLECTION_UNITS, **FREQUENCY_UNITS})
