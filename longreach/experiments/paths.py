"""Reference (goal) paths: squares, goal files, paths from a run's samples, and a path's frame.

A reference path is an ordered N×3 array of goal points in metres (the task frame).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import DataError

MAX_POSITION_M = 20.0  # no point a long-reach arm's tip reaches is this far: a larger coordinate is in mm


def square_path(side_m: float, center_m, plane: str = "xy", n_points: int = 200) -> np.ndarray:
    """An ordered closed square of side ``side_m`` centred on ``center_m``.

    Laid out like the authors' goal files: ``n_points`` evenly spaced points (step
    = perimeter / n), starting at the (−, −) corner of ``plane`` and running along
    +first axis, +second axis, −first, −second.
    """
    if plane not in ("xy", "xz", "yz"):
        raise DataError(f"square plane '{plane}' must be one of xy, xz, yz")
    if side_m <= 0 or n_points < 4 or n_points % 4:
        raise DataError(f"square: side must be > 0 and points a multiple of 4 (got {side_m}, {n_points})")
    center = np.asarray(center_m, dtype=float).reshape(3)
    k = n_points // 4
    t = np.arange(k) / k * side_m - side_m / 2
    h = np.full(k, side_m / 2)
    a = np.concatenate([t, h, -t, -h])
    b = np.concatenate([-h, t, h, -t])
    pts = np.zeros((n_points, 3))
    i, j = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}[plane]
    pts[:, i], pts[:, j] = a, b
    return pts + center


def check_reference(points, source: str = "reference") -> np.ndarray:
    """An ordered N×3 float array of goal points, or a DataError saying what is wrong."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise DataError(f"{source}: a reference path must be N rows of x,y,z in metres (N×3); got shape {pts.shape}")
    if len(pts) < 3:
        raise DataError(f"{source}: a reference path needs at least 3 points; got {len(pts)}")
    if not np.isfinite(pts).all():
        raise DataError(f"{source}: the reference has NaN/inf values (row {int(np.flatnonzero(~np.isfinite(pts).all(1))[0]) + 1})")
    far = np.flatnonzero(np.abs(pts).max(axis=1) > MAX_POSITION_M)
    if far.size:
        raise DataError(f"{source}: row {int(far[0]) + 1} of the reference lies {np.abs(pts[far[0]]).max():g} m from "
                        f"the task frame's origin (more than {MAX_POSITION_M:g} m); the values look like mm: "
                        "convert to metres")
    return pts


def path_size(reference: np.ndarray) -> float:
    """The size of a reference path (m): the longest side of its bounding box."""
    return float(np.ptp(np.asarray(reference, float), axis=0).max())


def load_reference(path) -> np.ndarray:
    """Read a goal file: CSV of x,y,z (m), with or without a header, or parquet."""
    from ..io.tables import PARQUET_SUFFIXES, data_file

    path = data_file(path, "reference file not found")
    try:
        if path.suffix.lower() in PARQUET_SUFFIXES:
            df = pd.read_parquet(path)
            cols = [c for c in ("x_m", "y_m", "z_m") if c in df.columns]
            if len(cols) != 3:  # any three columns are not a path: a deflection table would 'fit'
                raise DataError(f"{path}: a reference path needs columns x_m, y_m, z_m; it has "
                                f"{', '.join(map(str, df.columns))}")
            arr = df[cols].to_numpy(float)
        else:
            if path.stat().st_size == 0:
                raise DataError(f"{path}: the reference file is empty (a goal path is N rows of x,y,z in metres)")
            import warnings

            with warnings.catch_warnings():  # genfromtxt warns on odd input; the checks below say what is wrong
                warnings.simplefilter("ignore")
                arr = np.genfromtxt(path, delimiter=",", dtype=float)
            if arr.ndim == 2 and len(arr) and np.isnan(arr[0]).all():
                _check_header(path)
                arr = arr[1:]  # a header line
            if arr.ndim == 1:
                arr = arr.reshape(1, -1)
    except (ValueError, OSError) as exc:
        raise DataError(f"{path}: cannot be read as a reference path: {str(exc).splitlines()[0]}") from None
    return check_reference(arr, str(path))


REFERENCE_HEADERS = (("x", "y", "z"), ("x_m", "y_m", "z_m"))


def _check_header(path) -> None:
    """A goal file's header must name the coordinates in metres (x,y,z or x_m,y_m,z_m): a table
    of three other columns (length_m, load_n, deflection_m …) is not a path."""
    from ..io.tables import canonical_column

    with open(path, encoding="utf-8", errors="replace") as fh:
        header = [c.strip() for c in fh.readline().strip().split(",")]
    try:  # 'x (m)', 'X_m' … are the same names; 'x (mm)' is not metres
        names = tuple(name if factor == 1.0 else f"{name} (×{factor:g})"
                      for name, factor in (canonical_column(c, str(path)) for c in header))
    except DataError:
        names = tuple(header)
    if names not in REFERENCE_HEADERS:
        raise DataError(f"{path}: a reference path is N rows of x,y,z in metres; the header names "
                        f"{', '.join(header)} (give x,y,z or x_m,y_m,z_m, or no header)")


def path_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid and in-plane unit axes (u, v) of a path, v oriented so that the path
    runs counter-clockwise (increasing angle) in (u, v)."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    u, v = vt[0], vt[1]
    pu, pv = (points - c) @ u, (points - c) @ v
    area = 0.5 * np.sum(pu * np.roll(pv, -1) - np.roll(pu, -1) * pv)
    if area < 0:
        v = -v
    return c, u, v


def resample_path(pts: np.ndarray, n: int = 200) -> np.ndarray:
    """Goal points from a runner's commanded positions: n points evenly along the path.

    Unlike ``control.reference.densify`` (a planned polyline), repeated positions (a runner
    holding still) are dropped first, and the end point is never included (the commanded
    path of a lap returns to its start)."""
    if len(pts) < 3:
        raise DataError("a trial's reference columns hold fewer than 3 finite points")
    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
    pts = pts[keep]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    if s[-1] <= 0:
        raise DataError("a trial's reference columns do not move (a single point is not a path)")
    q = np.linspace(0, s[-1], n, endpoint=False)
    return np.stack([np.interp(q, s, pts[:, i]) for i in range(3)], axis=1)


def run_references(run, trials: pd.DataFrame, samples: pd.DataFrame, reference=None, square_m: float | None = None,
                   plane: str = "xy", center_m=None) -> tuple[pd.DataFrame, dict]:
    """The reference path of every trial of a run: (trials with ``reference_id`` set, {id: points}).

    In this order: one goal file for all (``reference``); a square of side ``square_m`` per
    pitch, centred on ``center_m`` or on that pitch's samples; else the run's stored
    references, and for trials without one the path of their samples' reference columns.
    """
    from . import trials as trials_io

    trials = trials.copy()
    if reference is not None:
        trials["reference_id"] = "given"
        return trials, {"given": load_reference(reference)}
    if square_m is not None:
        refs = {}
        for pitch in trials["pitch_deg"].unique():
            rid = f"square_pitch{pitch:g}"
            ids = trials.loc[trials["pitch_deg"] == pitch, "trial_id"]
            if center_m is None:
                pts = samples.loc[samples["trial_id"].isin(ids), ["x_m", "y_m", "z_m"]].to_numpy(float)
                c = np.nanmean(pts, axis=0)
            else:
                c = center_m
            refs[rid] = square_path(square_m, c, plane)
            trials.loc[trials["pitch_deg"] == pitch, "reference_id"] = rid
        return trials, refs
    refs = {}
    stored = set(trials_io.list_references(run))
    missing_ref = trials["reference_id"].astype(str) == ""
    for rid in trials.loc[~missing_ref, "reference_id"].unique():
        if rid not in stored:
            raise DataError(f"{run}: trials name reference '{rid}' but {run}/references/{rid}.parquet is missing")
        refs[rid] = trials_io.read_reference(run, rid)
    if missing_ref.any():
        refs.update(_sample_references(run, trials, samples, missing_ref, list(trials_io.REFERENCE_COLUMNS)))
    return trials, refs


def _sample_references(run, trials, samples, missing_ref, cols) -> dict:
    """For each condition without a reference: its first trial's reference columns, resampled."""
    if not all(c in samples.columns for c in cols):
        raise DataError(f"{run}: {int(missing_ref.sum())} trial(s) have no reference path (no reference_id, no "
                        "x_ref_m/y_ref_m/z_ref_m columns); give --reference FILE or --square-m SIDE")
    refs = {}
    keys = trials.loc[missing_ref, ["pitch_deg", "length_m", "speed_mm_s"]].drop_duplicates()
    for k in keys.itertuples(index=False):
        rows = missing_ref & (trials["pitch_deg"] == k.pitch_deg) & (trials["length_m"] == k.length_m) & \
            (trials["speed_mm_s"] == k.speed_mm_s)
        first = trials.loc[rows, "trial_id"].iloc[0]
        pts = samples.loc[samples["trial_id"] == first, cols].to_numpy(float)
        rid = f"samples_ref_{first}"
        refs[rid] = resample_path(pts[np.isfinite(pts).all(axis=1)])
        trials.loc[rows, "reference_id"] = rid
    return refs
