"""Plan files (the measurement schema's conditions, no values) and several data files as one set."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError
from .design_deflection import PLAN_COLUMNS, PLAN_UNITS, Limits, Plan
from .measurements import Measurements, measurements_from_frame, read_measurements

# ---- plan files -------------------------------------------------------------------------------

def write_plan(plan_or_frame, path: str | os.PathLike, overwrite: bool = False, provenance: dict | None = None) -> Path:
    """The plan's conditions as CSV/parquet, atomically; an existing file only with ``overwrite``."""
    from ..io.tables import write_table

    path = Path(path)
    if path.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise ConfigError(f"--out {path}: unknown plan format '{path.suffix}' (use .csv or .parquet)")
    if path.exists() and not overwrite:
        raise ConfigError(f"--out {path}: exists; pass --overwrite to replace it")
    if path.exists() and path.is_dir():
        raise ConfigError(f"--out {path}: is a folder")
    df = plan_or_frame.conditions if isinstance(plan_or_frame, Plan) else plan_or_frame[list(PLAN_COLUMNS)]
    return write_table(df, path, provenance, PLAN_UNITS)


def read_plan(path: str | os.PathLike, limits: Limits | None = None) -> pd.DataFrame:
    """A plan of deflection readings (``length_m``, optional ``load_n``, ``pitch_deg``/``pitch_rad``), checked:
    not empty, finite, lengths > 0, loads ≥ 0, no condition twice, within ``limits`` (lengths and pitches)."""
    from ..io import read_table

    path = Path(path)
    df = read_table(path)
    if "length_m" not in df:
        raise DataError(f"{path}: a plan needs a 'length_m' column (columns: {', '.join(map(str, df.columns))})")
    if "pitch_deg" not in df:
        df["pitch_deg"] = np.degrees(pd.to_numeric(df["pitch_rad"], errors="coerce")) if "pitch_rad" in df else 0.0
    if "load_n" not in df:
        df["load_n"] = 0.0
    if len(df) == 0:
        raise DataError(f"{path}: the plan has no rows")
    out = pd.DataFrame({c: pd.to_numeric(df[c], errors="coerce") for c in PLAN_COLUMNS})
    for c in PLAN_COLUMNS:
        bad = np.flatnonzero(~np.isfinite(out[c].to_numpy(float)))
        if bad.size:
            raise DataError(f"{path}: row {bad[0] + 2}, column '{c}': not a finite number")
    checks = [("length_m", out["length_m"] <= 0, "length must be positive"),
              ("load_n", out["load_n"] < 0, "load must be ≥ 0")]
    if limits is not None:
        checks += [("length_m", (out["length_m"] < limits.min_length_m - 1e-9)
                    | (out["length_m"] > limits.max_length_m + 1e-9),
                    f"outside the robot's cantilever lengths {limits.min_length_m:g}…{limits.max_length_m:g} m"),
                   ("pitch_deg", (out["pitch_deg"] < limits.min_pitch_deg - 1e-9)
                    | (out["pitch_deg"] > limits.max_pitch_deg + 1e-9),
                    f"outside the robot's pitch range {limits.min_pitch_deg:g}…{limits.max_pitch_deg:g}°")]
    for col, mask, why in checks:
        bad = np.flatnonzero(mask.to_numpy())
        if bad.size:
            raise DataError(f"{path}: row {bad[0] + 2}, column '{col}' = {out[col].iloc[bad[0]]:g}: {why}")
    key = out.round({"length_m": 6, "load_n": 6, "pitch_deg": 6})
    dup = key.duplicated(keep="first").to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        first = int(np.flatnonzero((key == key.iloc[i]).all(axis=1).to_numpy())[0])
        raise DataError(f"{path}: row {i + 2} repeats the condition of row {first + 2} "
                        f"({out['length_m'].iloc[i]:g} m, {out['load_n'].iloc[i]:g} N, {out['pitch_deg'].iloc[i]:g}°); "
                        "a plan lists each condition once")
    return out


# ---- several measurement files as one data set ----------------------------------------------

def read_measurement_files(paths, robot=None) -> Measurements:
    """Deflection, frequency or pose measurements from several files (e.g. the data and a plan's results) as one set."""
    paths = list(paths)
    if not paths:
        raise ConfigError("no measurement file given")
    first = read_measurements(paths[0], robot=robot)
    if len(paths) == 1:
        return first
    if first.kind == "poses":
        return _combined_poses(first, paths)
    frames = [first.frame]
    for p in paths[1:]:
        m = read_measurements(p, robot=robot)
        if m.kind != first.kind:
            raise DataError(f"{p}: {m.what} measurements cannot be combined with the {first.what} "
                            f"measurements of {paths[0]}")
        frames.append(m.frame)
    cols = set.intersection(*(set(f.columns) for f in frames))
    if first.kind == "static" and any("rotation_rad" in f for f in frames) and "rotation_rad" not in cols:
        raise DataError("tip rotations are in some files but not all: the files cannot be fitted together")
    keep = [c for c in frames[0].columns if c in cols]
    df = pd.concat([f[keep] for f in frames], ignore_index=True)
    return measurements_from_frame(df, first.kind, source=" + ".join(str(p) for p in paths))




def _combined_poses(first: Measurements, paths) -> Measurements:
    """Pose files of one robot as one set: the schema's columns, poses numbered again 0, 1, …"""
    from ..experiments.poses import XYZ, joint_columns, poses_from_frame
    from .measurements import measurements_from_poses

    robot = first.poses.robot
    keep = joint_columns(robot) + ["load_n"] + XYZ
    frames = [first.poses.frame[keep]]
    for p in paths[1:]:
        m = read_measurements(p, robot=robot)
        if m.kind != "poses":
            raise DataError(f"{p}: {m.what} measurements cannot be combined with the pose measurements of {paths[0]}")
        frames.append(m.poses.frame[keep])
    df = pd.concat(frames, ignore_index=True)
    df.insert(0, "pose_id", np.arange(len(df)))
    return measurements_from_poses(poses_from_frame(df, robot, " + ".join(str(p) for p in paths)))
