"""Vibration plans: the lengths and tip masses whose first-mode frequencies best separate rival models.

The same criterion as for deflections (``analysis.design``), on frequency data: a condition
is a cantilever length and a tip mass, and its reading is the first bending mode's
frequency, in relative units (f/f_best: the fit weighs frequencies by their relative error,
so the noise σ is the best rival's relative residual RMS). Pitch and excitation are
conditions of the record, not of the frequency model (the first mode of a cantilever on its
root does not depend on the pitch): the plan carries them so the lab knows what to do
(``pitch_deg`` default 0, ``excitation`` default ``drop_impulse``, the authors' release
test), and they never change a prediction.

Limits: the robot's cantilever lengths (d3 range minus ``boom_length_offset_m``) and tip
masses from the data's (both its smallest and its largest; ``tip_masses_kg`` to add
others, e.g. a payload hung at the tip).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError, FitError
from ..physics.model import BoomModel
from .design_deflection import GRID_LENGTHS, robot_limits
from .design_rivals import Rival, planning_start
from .design_search import RivalPlan, criterion_name, plan_from_rivals, smallest_n
from .diagnose import DELTA_BIC
from .measurements import Measurements

log = logging.getLogger(__name__)

VIBRATION_PLAN_COLUMNS = ("length_m", "tip_mass_kg", "pitch_deg", "excitation")
EXCITATIONS = ("drop_impulse", "step_velocity")


@dataclass
class VibrationLimits:
    min_length_m: float
    max_length_m: float
    tip_masses_kg: tuple
    pitch_deg: float = 0.0
    excitation: str = "drop_impulse"

    def check(self) -> None:
        if not 0 < self.min_length_m < self.max_length_m:
            raise ConfigError(f"length limits {self.min_length_m:g}…{self.max_length_m:g} m are not a range")
        if not self.tip_masses_kg or any(not (math.isfinite(m) and m >= 0) for m in self.tip_masses_kg):
            raise ConfigError(f"--tip-masses-kg: tip masses must be ≥ 0 kg, not {list(self.tip_masses_kg)}")
        if self.excitation not in EXCITATIONS:
            raise ConfigError(f"--excitation '{self.excitation}': one of {', '.join(EXCITATIONS)}")

    def to_dict(self) -> dict:
        return {"min_length_m": self.min_length_m, "max_length_m": self.max_length_m,
                "tip_masses_kg": list(self.tip_masses_kg), "pitch_deg": self.pitch_deg, "excitation": self.excitation}


def vibration_limits_for(robot, data: Measurements, tip_masses_kg=None, pitch_deg: float = 0.0,
                         excitation: str = "drop_impulse") -> VibrationLimits:
    lo, hi, plo, phi = robot_limits(robot)
    if not plo - 1e-9 <= pitch_deg <= phi + 1e-9:
        raise ConfigError(f"--pitch-deg {pitch_deg:g} is outside the robot's pitch range {plo:g}…{phi:g}°")
    if tip_masses_kg is None:
        m = data.frame["tip_mass_kg"].to_numpy(float) if "tip_mass_kg" in data.frame else np.array([])
        m = m[np.isfinite(m)]
        tip_masses_kg = (float(m.min()), float(m.max())) if m.size else ()
    lim = VibrationLimits(lo, hi, tuple(sorted(set(float(x) for x in tip_masses_kg))), float(pitch_deg), excitation)
    if not lim.tip_masses_kg:
        raise ConfigError(f"{data.source}: no tip_mass_kg column; give the tip masses to plan at (--tip-masses-kg)")
    lim.check()
    return lim


@dataclass(kw_only=True)
class VibrationPlan(RivalPlan):
    points: pd.DataFrame  # the plan's columns + f_<i>_hz + expected_delta_bic
    sigma_rel: float

    @property
    def conditions(self) -> pd.DataFrame:
        return self.points[list(VIBRATION_PLAN_COLUMNS)].copy()

    def to_dict(self) -> dict:
        return {"kind": "vibration", "n": len(self.points), "noise_rel": self.sigma_rel,
                "rivals": [{"name": r.name, "effects": r.effects, "bic": r.bic,
                            "delta_bic": r.bic - self.rivals[0].bic} for r in self.rivals],
                **self.outcome_dict(len(self.points)),
                "points": [{"length_m": float(r.length_m), "tip_mass_kg": float(r.tip_mass_kg),
                            "predicted_hz": {rv.name: float(getattr(r, f"f_{i}_hz"))
                                             for i, rv in enumerate(self.rivals)},
                            "expected_delta_bic": float(r.expected_delta_bic)} for r in self.points.itertuples()]}


def plan_vibration(data: Measurements, start: BoomModel, n: int, limits: VibrationLimits,
                   between: list[str] | None = None, refit: bool = True, threshold: float = DELTA_BIC,
                   max_extra_length_m: float | None = None, rivals: list[Rival] | None = None,
                   posterior: bool = True) -> VibrationPlan:
    """The next ``n`` frequency records (length, tip mass) that best separate the rivals on ``data``."""
    if data.kind != "vibration":
        raise ConfigError(f"{data.source}: a vibration plan needs frequency measurements; these are {data.what} data")
    n, rivals, _ = planning_start(n, limits, data, start, between, threshold, max_extra_length_m, rivals)
    best = rivals[0].fit
    sigma = math.sqrt(best.rss / max(best.n - best.k, 1))  # relative: the fit weighs by 1/f
    if not sigma > 0:
        raise FitError("the data fit the best model exactly: no noise to plan against")
    lengths = np.unique(np.round(np.linspace(limits.min_length_m, limits.max_length_m, GRID_LENGTHS), 3))
    L, M = (a.ravel() for a in np.meshgrid(lengths, np.asarray(limits.tip_masses_kg), indexing="ij"))
    grid = pd.DataFrame({"length_m": L, "tip_mass_kg": M})
    with np.errstate(all="ignore"):
        f_ref = best.model.frequency(L, end_mass_kg=M)

    def predict(model):  # relative to the best rival, as the fit weighs frequencies
        with np.errstate(all="ignore"):
            return np.asarray(model.frequency(L, end_mass_kg=M), float) / f_ref

    if len(grid) < n:
        raise ConfigError(f"--n {n}: only {len(grid)} distinct admissible records on the planning grid")
    chosen, curve, _, now, preds, rivals, pairs = plan_from_rivals(data, rivals, grid, sigma, n, refit=refit,
                                                                   target=threshold, predict=predict,
                                                                   posterior=posterior)
    pts = grid.iloc[chosen[:n]].reset_index(drop=True)
    pts["pitch_deg"], pts["excitation"] = limits.pitch_deg, limits.excitation
    for i, p in enumerate(preds):
        pts[f"f_{i}_hz"] = np.asarray(p)[chosen[:n]] * f_ref[chosen[:n]]
    pts["expected_delta_bic"] = curve[:n]
    return VibrationPlan(points=pts, rivals=rivals, sigma_rel=sigma, limits=limits, curve=curve,
                         n_needed=smallest_n(curve, now, threshold), delta_bic_now=now, pair_curves=pairs,
                         target=threshold, criterion=criterion_name(refit, posterior))


def read_vibration_plan(path, limits: VibrationLimits | None = None) -> pd.DataFrame:
    """A vibration plan (``length_m``, optional ``tip_mass_kg``, ``pitch_deg``, ``excitation``), checked:
    not empty, finite, lengths within ``limits`` (or > 0), masses ≥ 0, no record twice."""
    from ..io import read_table

    path = Path(path)
    df = read_table(path)
    if "length_m" not in df:
        raise DataError(f"{path}: a vibration plan needs a 'length_m' column "
                        f"(columns: {', '.join(map(str, df.columns))})")
    if len(df) == 0:
        raise DataError(f"{path}: the plan has no rows")
    out = pd.DataFrame({c: pd.to_numeric(df[c], errors="coerce") for c in ("length_m", "tip_mass_kg") if c in df})
    for c in out:
        bad = np.flatnonzero(~np.isfinite(out[c].to_numpy(float)))
        if bad.size:
            raise DataError(f"{path}: row {bad[0] + 2}, column '{c}': not a finite number")
    lo, hi = (limits.min_length_m, limits.max_length_m) if limits is not None else (0.0, math.inf)
    bad = np.flatnonzero((out["length_m"] <= max(lo - 1e-9, 0)) | (out["length_m"] > hi + 1e-9))
    if bad.size:
        raise DataError(f"{path}: row {bad[0] + 2}, column 'length_m' = {out['length_m'].iloc[bad[0]]:g}: outside "
                        f"the robot's cantilever lengths {lo:g}…{hi:g} m")
    if "tip_mass_kg" in out and (out["tip_mass_kg"] < 0).any():
        i = int(np.flatnonzero(out["tip_mass_kg"] < 0)[0])
        raise DataError(f"{path}: row {i + 2}, column 'tip_mass_kg': a mass must be ≥ 0")
    dup = out.round(6).duplicated().to_numpy()
    if dup.any():
        raise DataError(f"{path}: row {int(np.flatnonzero(dup)[0]) + 2} repeats a record of an earlier row; "
                        "a plan lists each condition once")
    return out
