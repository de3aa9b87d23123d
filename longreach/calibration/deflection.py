"""Static deflection measurements and the EI (+ effects) calibration.

Measurements (SPEC §4): ``length_m`` (cantilever length), ``deflection_m``
(downward), optional ``load_n`` (added tip load, default 0), ``pitch_deg`` or
``pitch_rad`` (default 0), ``rotation_rad``. The authors' lab sheet
(``Boom Extension (mm)``, ``Applied Force (N)``, ``Deflection (mm)``) loads as it is.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError
from ..io import read_table, require_columns
from ..physics.model import BoomModel
from .fit import FitResult, fit_model


@dataclass
class DeflectionData:
    """Static measurements, SI, one row each."""

    frame: pd.DataFrame  # canonical columns incl. pitch_deg, load_n
    source: str

    @property
    def length_m(self) -> np.ndarray:
        return self.frame["length_m"].to_numpy(float)

    @property
    def load_n(self) -> np.ndarray:
        return self.frame["load_n"].to_numpy(float)

    @property
    def pitch_rad(self) -> np.ndarray:
        return np.radians(self.frame["pitch_deg"].to_numpy(float))

    @property
    def deflection_m(self) -> np.ndarray:
        return self.frame["deflection_m"].to_numpy(float)

    @property
    def rotation_rad(self) -> np.ndarray | None:
        return self.frame["rotation_rad"].to_numpy(float) if "rotation_rad" in self.frame else None

    def __len__(self) -> int:
        return len(self.frame)

    def subset(self, mask) -> "DeflectionData":
        return DeflectionData(self.frame[np.asarray(mask)].reset_index(drop=True), self.source)

    def predictor(self):
        """predict(model) → modelled measurements, shaped like ``targets()``."""
        L, P, p = self.length_m, self.load_n, self.pitch_rad
        rot = self.rotation_rad

        def predict(model: BoomModel) -> np.ndarray:
            delta, phi = model.deflection(L, P, p)
            return delta if rot is None else np.concatenate([delta, phi])

        return predict

    def targets(self) -> np.ndarray:
        rot = self.rotation_rad
        return self.deflection_m if rot is None else np.concatenate([self.deflection_m, rot])

    def sigma(self) -> np.ndarray | None:
        """Rotations are weighted as tip displacements over the median length (rad → m)."""
        rot = self.rotation_rad
        if rot is None:
            return None
        scale = float(np.median(self.length_m))
        return np.concatenate([np.ones(len(self)), np.full(len(self), 1.0 / scale)])


def read_deflection(path: str | os.PathLike) -> DeflectionData:
    path = Path(path)
    df = read_table(path)
    if "pitch_rad" in df and "pitch_deg" not in df:
        rad = pd.to_numeric(df["pitch_rad"], errors="coerce").to_numpy(float)
        big = np.flatnonzero(np.abs(rad) > np.pi)
        if big.size:  # 45 under pitch_rad is 2578°: a column of degrees
            i = int(big[0])
            raise DataError(f"{path}: column 'pitch_rad', row {i + 2}: {rad[i]:g} rad is more than half a turn; the "
                            "values look like degrees: name the column pitch_deg")
        df["pitch_deg"] = np.degrees(rad)
    df["pitch_deg"] = df["pitch_deg"] if "pitch_deg" in df else 0.0
    df["load_n"] = df["load_n"] if "load_n" in df else 0.0
    check_deflection_table(df, path, first_row=2)
    return DeflectionData(df.reset_index(drop=True), str(path))


def check_deflection_table(df: pd.DataFrame, source, first_row: int = 0) -> None:
    """The columns a deflection table needs, positive lengths and plausible magnitudes; a bad
    row is named counting from ``first_row`` (2: a CSV's line under its header; 0: a frame's row)."""
    need = {"length_m": "cantilever length", "deflection_m": "tip deflection, downward",
            "load_n": "added tip load", "pitch_deg": "pitch angle"}
    if "rotation_rad" in df:
        need["rotation_rad"] = "tip rotation"
    require_columns(df, source, need)
    if (df["length_m"] <= 0).any():
        row = int(np.flatnonzero(df["length_m"].to_numpy() <= 0)[0])
        raise DataError(f"{source}: column 'length_m', row {row + first_row}: length must be positive")
    check_magnitudes(df, source)


MAX_BOOM_M = 20.0  # no deployable boom of this kind is longer: a larger 'length_m' is in mm


def check_magnitudes(df: pd.DataFrame, path) -> None:
    """Values that do not fit their declared unit: a DataError naming the column and row.

    A length in mm under ``length_m`` or a deflection in mm under ``deflection_m`` fits
    without complaint and gives nonsense (an EI 'pinned at ∞'); a cantilever cannot
    deflect further than it is long, and a boom of 257 m is a boom of 257 mm.
    """
    L = pd.to_numeric(df["length_m"], errors="coerce").to_numpy(float)
    d = pd.to_numeric(df["deflection_m"], errors="coerce").to_numpy(float)
    big = np.flatnonzero(L > MAX_BOOM_M)
    if big.size:
        i = int(big[0])
        raise DataError(f"{path}: column 'length_m', row {i + 2}: {L[i]:g} m is longer than any boom "
                        f"({MAX_BOOM_M:g} m); the values look like mm: convert to metres or name the column length_mm")
    p = pd.to_numeric(df["pitch_deg"], errors="coerce").to_numpy(float)
    turn = np.flatnonzero(np.abs(p) > 180.0)
    if turn.size:  # a pitch is an angle of the boom from horizontal: ±180° holds every one
        i = int(turn[0])
        raise DataError(f"{path}: column 'pitch_deg', row {i + 2}: {p[i]:g}° is not a pitch angle (|θ2| ≤ 180°)")
    over = np.flatnonzero(np.abs(d) > L)
    if over.size:
        i = int(over[0])
        hint = "the values look like mm: convert to metres or name the column deflection_mm" \
            if np.nanmax(np.abs(d)) > 1.0 else "check the row"
        raise DataError(f"{path}: column 'deflection_m', row {i + 2}: a deflection of {d[i]:g} m is larger than "
                        f"the boom ({L[i]:g} m long); {hint}")


def fit_deflection(data: DeflectionData, model: BoomModel, fixed=frozenset(), start=None) -> FitResult:
    """Fit EI and the model's effects to static deflection data."""
    return fit_model(model, data.predictor(), data.targets(), sigma=data.sigma(), fixed=fixed, start=start)


def generalised_load(data: DeflectionData, model: BoomModel) -> np.ndarray:
    """Q = cos θ2 (F L³/3 + ρ g L⁴/8): the paper's Fig. 2B abscissa (δ = Q/EI for the base model)."""
    b = model.conditions(data.length_m, data.load_n, data.pitch_rad)
    return b.c * (b.F * b.L**3 / 3 + b.w * b.L**4 / 8)
