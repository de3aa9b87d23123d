"""Measurements a boom model can be compared with: static deflections, natural frequencies
or static poses of the whole robot.

``compare`` and ``diagnose`` work on every kind through one small interface:
the conditions (``length_m``, ``load_n``, ``pitch_deg`` for deflections and poses;
``length_m``, ``tip_mass_kg`` for frequencies), the measured values, a
``predictor(model)`` and the residuals in the unit they are reported in:

- deflections (SPEC §4, ``read_deflection``): measured − model in metres;
- frequencies (SPEC §4, ``read_frequencies``): (measured − model)/measured, relative,
  because a 1 % error matters as much on a 5 Hz short boom as on a 1 Hz long one;
- poses (``experiments.poses``: joint readings + the mocap tip in the base frame):
  the fit works on the tip position error of the deflection-corrected kinematics
  (x, y, z of every pose, metres); the per-pose residual in the reports is that error
  along the bending direction (the rigid boom frame's ŷ3), measured − model, i.e. the
  deflection the model misses, as for deflections; ``tip_error`` is its magnitude.
  The model is a [static] one and ``length_m`` is the boom coordinate d3 (the free
  length is d3 − the robot's ``boom_length_offset_m``).

The kind is recognised from the columns (``deflection_m``, ``f_hz``, or every joint
of the robot + ``x_m, y_m, z_m``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING
from pathlib import Path

import numpy as np
import pandas as pd

from ..calibration.deflection import DeflectionData, read_deflection
from ..calibration.fit import FitResult, fit_model
from ..errors import DataError, FitError, LongreachError
from ..io import read_table
from ..physics.model import BoomModel

if TYPE_CHECKING:  # pragma: no cover
    from ..experiments.poses import PoseData

STATIC_VARIABLES = ["length_m", "load_n", "pitch_deg"]
VIBRATION_VARIABLES = ["length_m", "tip_mass_kg"]
POSE_VARIABLES = ["length_m", "load_n", "pitch_deg"]
KINDS = ("static", "vibration", "poses")
_FREQUENCY_ALIASES = ("f_hz", "sine_fit_freq_hz", "frequency_hz", "natural_frequency_hz", "fn_hz")


@dataclass
class Measurements:
    """Deflection, frequency or pose measurements with the conditions they were taken at."""

    kind: str  # "static" (deflections), "vibration" (frequencies) or "poses" (robot tip positions)
    frame: pd.DataFrame
    source: str
    deflection: DeflectionData | None = None  # the static reader's object, when kind == "static"
    # The set-up's geometry: at most this much boom lies between the stated clamp and the
    # pitch axis (the robot's boom_length_offset_m), so a free length cannot exceed the
    # stated one by more. None = unknown (no limit).
    max_extra_length_m: float | None = None
    poses: "PoseData | None" = None  # the pose reader's object, when kind == "poses"
    loss: str = "linear"  # least-squares loss: 'soft_l1' for a robust fit (outliers weigh less)
    f_scale: float = 1.0  # the residual size beyond which a robust loss counts linearly (data units)
    # how fit() computes intervals (calibration.fit_model): a subset is a cross-validation fold,
    # whose fit only predicts the held-out part, so it skips the profile likelihood's refits
    intervals: str = "auto"

    # -- what the tables and plots use ---------------------------------------------------
    @property
    def model_kind(self) -> str:
        """The kind of boom model these data test: 'static' (deflections, poses) or 'vibration'."""
        return "vibration" if self.kind == "vibration" else "static"

    @property
    def what(self) -> str:
        """'deflection', 'frequency' or 'pose' (for messages)."""
        return {"static": "deflection", "vibration": "frequency", "poses": "pose"}[self.kind]

    @property
    def unit(self) -> str:
        """Unit of residuals: 'm' (deflection, poses) or 'rel' (relative frequency error)."""
        return "rel" if self.kind == "vibration" else "m"

    @property
    def target_name(self) -> str:
        return "f_hz" if self.kind == "vibration" else "deflection_m"

    @property
    def variables(self) -> list[str]:
        """Condition columns present in the data (varying or not)."""
        names = {"static": STATIC_VARIABLES, "vibration": VIBRATION_VARIABLES, "poses": POSE_VARIABLES}[self.kind]
        return [v for v in names if v in self.frame and np.isfinite(self.frame[v].to_numpy(float)).any()]

    @property
    def varying(self) -> list[str]:
        return [v for v in self.variables if self.frame[v].nunique() > 1]

    @property
    def length_m(self) -> np.ndarray:
        """The length condition: the free length (deflections, frequencies) or d3 (poses)."""
        return self.frame["length_m"].to_numpy(float)

    @property
    def free_length_m(self) -> np.ndarray:
        """The cantilever (free) length the boom model sees at each measurement."""
        return self.poses.free_length_m if self.kind == "poses" else self.length_m

    @property
    def measured(self) -> np.ndarray:
        if self.kind == "poses":
            return self.poses.measured_deflection()
        return self.frame[self.target_name].to_numpy(float)

    def __len__(self) -> int:
        return len(self.frame)

    def subset(self, mask) -> "Measurements":
        mask = np.asarray(mask, dtype=bool)
        frame = self.frame[mask].reset_index(drop=True)
        return Measurements(self.kind, frame, self.source,
                            self.deflection.subset(mask) if self.deflection is not None else None,
                            self.max_extra_length_m, self.poses.subset(mask) if self.poses is not None else None,
                            self.loss, self.f_scale, intervals="jacobian")

    # -- what the fitter uses --------------------------------------------------------------
    def predictor(self):
        if self.kind == "static":
            return self.deflection.predictor()
        if self.kind == "poses":
            return self.poses.predictor()
        L = self.length_m
        tip = self.frame["tip_mass_kg"].to_numpy(float) if "tip_mass_kg" in self.frame else np.full(len(L), np.nan)
        known = np.isfinite(tip)

        def predict(model: BoomModel) -> np.ndarray:
            mass = np.where(known, tip, model.end_mass)
            return model.frequency(L, end_mass_kg=mass)

        return predict

    def targets(self) -> np.ndarray:
        if self.kind == "poses":
            return self.poses.targets()
        return self.deflection.targets() if self.kind == "static" else self.measured

    def sigma(self) -> np.ndarray | None:
        """Weights of the fit: rotations as displacements (static), relative errors (frequencies),
        none for poses (every coordinate in metres)."""
        if self.kind == "poses":
            return None
        return self.deflection.sigma() if self.kind == "static" else self.measured

    def fit(self, model: BoomModel, start: dict | None = None, fixed=frozenset()) -> FitResult:
        self.check_model(model)
        try:
            return fit_model(model, self.predictor(), self.targets(), sigma=self.sigma(), fixed=fixed, start=start,
                             loss=self.loss, f_scale=self.f_scale, intervals=self.intervals)
        except LongreachError:
            raise
        except Exception as exc:  # a user's effect that cannot be evaluated: say which model, in one line
            raise FitError(_broken(model, exc)) from None

    def check_model(self, model: BoomModel) -> None:
        if model.kind != self.model_kind:
            want = "a [static] deflection model" if self.model_kind == "static" else "a [vibration] frequency model"
            raise DataError(f"{self.source}: {self.what} data needs {want}, not a {model.kind} one")

    # -- residuals in report units -------------------------------------------------------
    def predicted(self, model: BoomModel) -> np.ndarray:
        """The model's value of each measurement (deflection m or frequency Hz; for poses the
        deflection along the bending direction), one per row."""
        self.check_model(model)
        try:
            with np.errstate(all="ignore"):
                if self.kind == "poses":
                    return self.poses.predicted_deflection(model)
                return np.asarray(self.predictor()(model), dtype=float)[: len(self)]
        except LongreachError:
            raise
        except Exception as exc:
            raise FitError(_broken(model, exc)) from None

    def residuals(self, model: BoomModel) -> np.ndarray:
        """measured − model (m), or (measured − model)/measured for frequencies."""
        return self.residuals_from(self.predicted(model))

    def residuals_from(self, predicted: np.ndarray) -> np.ndarray:
        pred = np.asarray(predicted, dtype=float)[: len(self)]
        r = self.measured - pred
        return r / self.measured if self.kind == "vibration" else r

    def prediction_vector(self, model: BoomModel) -> np.ndarray:
        """Everything the fit compares (``predictor`` output), errors from a user effect as FitError."""
        self.check_model(model)
        try:
            with np.errstate(all="ignore"):
                return np.asarray(self.predictor()(model), dtype=float)
        except LongreachError:
            raise
        except Exception as exc:
            raise FitError(_broken(model, exc)) from None

    def tip_error(self, model: BoomModel) -> np.ndarray | None:
        """Poses: |measured − model| tip position error per pose (m); None for other kinds."""
        return self.poses.tip_error(model) if self.kind == "poses" else None

    def weighted_residuals(self, model: BoomModel) -> np.ndarray:
        """All fitted residuals in one unit (rotations included, as displacements)."""
        with np.errstate(all="ignore"):
            r = self.targets() - np.asarray(self.predictor()(model), dtype=float)
        s = self.sigma()
        return r if s is None else r / s


def _broken(model: BoomModel, exc: Exception) -> str:
    users = sorted({f"{e} ({model.effect(e).source})" for e in model.params if model.effect(e).source != "built-in"})
    where = f"; check the user effect(s) {', '.join(users)}" if users else ""
    return f"the model {'+'.join(model.params)} cannot be evaluated: {type(exc).__name__}: {exc}{where}"


def _frequency_frame(path: Path) -> pd.DataFrame:
    try:  # the fit-vibration area's reader (SPEC §4 frequency files)
        from ..calibration.vibration import read_frequencies
    except ImportError:  # pragma: no cover - that module ships with the toolkit
        read_frequencies = None
    if read_frequencies is not None:
        return read_frequencies(path)
    df = read_table(path)
    for alias in _FREQUENCY_ALIASES:
        if alias in df:
            return df.rename(columns={alias: "f_hz"})
    raise DataError(f"{path}: no frequency column 'f_hz'")


def read_measurements(path: str | os.PathLike, kind: str | None = None, robot=None) -> Measurements:
    """Read deflection, frequency or pose measurements; ``kind`` None = recognise from the columns.

    ``robot`` (a ``Robot``; default the robot description ``calibrations/giraf.toml``)
    names the joint columns of pose measurements and gives their kinematics.
    """
    from ..experiments.poses import is_pose_table, read_poses
    from ..robot import Robot

    path = Path(path)
    if kind is None:
        cols = set(read_table(path).columns)
        if "deflection_m" in cols:
            kind = "static"
        elif cols & set(_FREQUENCY_ALIASES):
            kind = "vibration"
        else:
            robot = robot if robot is not None else Robot.load()
            if is_pose_table(cols, robot):
                kind = "poses"
            else:
                joints = ", ".join(f"{n}_{'m' if p else 'rad'}" for n, p in zip(robot.joint_names, robot.prismatic))
                raise DataError(f"{path}: neither deflection measurements (a 'deflection_m' column), frequency "
                                f"measurements (an 'f_hz' column) nor pose measurements (joint columns {joints} "
                                f"and x_m, y_m, z_m); columns present: {', '.join(sorted(cols))}")
    if kind == "static":
        d = read_deflection(path)
        return Measurements("static", d.frame, str(path), d)
    if kind == "vibration":
        return Measurements("vibration", _frequency_frame(path), str(path))
    if kind == "poses":
        robot = robot if robot is not None else Robot.load()
        p = read_poses(path, robot)
        return Measurements("poses", p.frame, str(path), poses=p, max_extra_length_m=robot.boom_length_offset_m)
    raise DataError(f"{path}: unknown measurement kind '{kind}' (static, vibration or poses)")


def measurements_from_poses(poses) -> Measurements:
    """Pose measurements from a ``PoseData`` (e.g. ``poses_from_frame(simulate_poses(...), robot)``)."""
    return Measurements("poses", poses.frame, poses.source, poses=poses,
                        max_extra_length_m=poses.robot.boom_length_offset_m)


def canonical_frame(frame: pd.DataFrame, source: str = "<table>") -> pd.DataFrame:
    """An in-memory table with its headers brought to canonical names and SI, as ``read_table`` does
    for a file: the authors' lab sheet (``Boom Extension (mm)``, ``Deflection (mm)``…) reads as
    ``length_m``, ``deflection_m``…; an unknown unit is a DataError naming the column."""
    from ..io.tables import canonical_column

    df = frame.copy().reset_index(drop=True)
    renamed: dict = {}
    for col in df.columns:
        name, factor = canonical_column(col, source)
        if name in renamed.values():
            raise DataError(f"{source}: column '{col}' duplicates another column's quantity '{name}'")
        renamed[col] = name
        if factor != 1.0:
            values = pd.to_numeric(df[col], errors="coerce")
            bad = values.isna() & df[col].notna()
            if bad.any():
                row = int(np.flatnonzero(bad.to_numpy())[0])
                raise DataError(f"{source}: column '{col}', row {row}: '{df[col].iloc[row]}' is not a number")
            df[col] = values * factor
    return df.rename(columns=renamed)


def frame_kind(df: pd.DataFrame, source: str = "<table>") -> str:
    """The kind of measurements a canonical table holds, from its columns; a DataError naming the
    columns each kind needs when none fits (never a KeyError)."""
    cols = set(map(str, df.columns))
    if "deflection_m" in cols:
        return "static"
    if cols & set(_FREQUENCY_ALIASES):
        return "vibration"
    if {"x_m", "y_m", "z_m"} <= cols:
        return "poses"
    raise DataError(f"{source}: neither deflection measurements (columns length_m, deflection_m), frequency "
                    f"measurements (length_m, f_hz) nor pose measurements (joint columns and x_m, y_m, z_m); "
                    f"columns present: {', '.join(map(str, df.columns)) or 'none'}")


def _static_frame(df: pd.DataFrame, source: str) -> pd.DataFrame:
    """The deflection reader's checks (``calibration.deflection.read_deflection``) on a table."""
    from ..calibration.deflection import check_deflection_table

    if "pitch_deg" not in df and "pitch_rad" in df:
        df["pitch_deg"] = np.degrees(pd.to_numeric(df["pitch_rad"], errors="coerce").to_numpy(float))
    for col, default in (("load_n", 0.0), ("pitch_deg", 0.0)):
        if col not in df:
            df[col] = default
    check_deflection_table(df, source)
    return df


def measurements_from_frame(frame: pd.DataFrame, kind: str | None = None, source: str = "<table>",
                            robot=None) -> Measurements:
    """Measurements from an in-memory table: canonical columns (e.g. ``simulate`` output) or lab-sheet
    headers with units in parentheses (the authors' ``Boom Extension (mm)``…, converted to SI);
    ``kind`` None = recognised from the columns; pose tables need (or default) the ``robot``.
    A table of no known kind, or missing a column its kind needs, is a DataError naming the columns."""
    if not isinstance(frame, pd.DataFrame):
        raise DataError(f"{source}: measurements must be a pandas DataFrame, not {type(frame).__name__}")
    df = canonical_frame(frame, source)
    if kind is not None and kind not in KINDS:
        raise DataError(f"{source}: unknown measurement kind '{kind}' (static, vibration or poses)")
    kind = kind or frame_kind(df, source)
    if kind == "poses":
        from ..experiments.poses import poses_from_frame
        from ..robot import Robot

        return measurements_from_poses(poses_from_frame(df, robot if robot is not None else Robot.load(), source))
    if kind == "static":
        df = _static_frame(df, source)
        return Measurements("static", df, source, DeflectionData(df, source))
    for alias in _FREQUENCY_ALIASES:
        if alias in df and "f_hz" not in df:
            df = df.rename(columns={alias: "f_hz"})
    from ..io import require_columns

    require_columns(df, source, {"length_m": "boom length", "f_hz": "natural frequency"})
    if "tip_mass_kg" not in df:
        df["tip_mass_kg"] = np.nan
    return Measurements("vibration", df, source)
