"""Task tubes and the task error e (paper §VI-A).

A reference path is discretised into goal points g_i. Every trajectory point r_j is
assigned to its nearest goal point; the tube radius at g_i is the largest
‖r_j − g_i‖ over the points assigned to it (a goal point that no point chose gets
the distance to its nearest trajectory point, as the authors' code does). The tube
of a *condition* is taken over the union of its repetitions' points.

Two task errors are offered, and they are not the same number:

``point95``  95th percentile, over all trajectory points, of the distance to the
             nearest goal point. This is what the authors' code computes and what
             produced their published numbers (data README).
``tube95``   95th percentile of the tube radii (one per goal point): what the
             paper's text describes. It is larger, since each radius is a maximum.

Everything here works on arrays in metres; one KD-tree per reference path serves
all the trials that use it (scipy ``cKDTree``, queried on all cores).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from ..errors import DataError
from .defaults import DEFAULT_MIN_POINTS  # beside the CLI, which shows it

log = logging.getLogger(__name__)

METRICS = ("point95", "tube95")
METRIC_TEXT = {
    "point95": "95th percentile of point-to-nearest-reference distances (the authors' code; their published numbers)",
    "tube95": "95th percentile of task-tube radii (the paper's text)",
}
# A task error above this fraction of the reference path's size is not a tracking error:
# points that followed the path at all lie within a fraction of its size of it (the
# authors' 0.1 m square gives e of 3-30 mm). Above it the points follow something else:
# the wrong goal square, laps not found, another frame or unit.
SUSPECT_FRACTION = 0.5


# --------------------------------------------------------------------------- paths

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
    return pts


def path_size(reference: np.ndarray) -> float:
    """The size of a reference path (m): the longest side of its bounding box."""
    return float(np.ptp(np.asarray(reference, float), axis=0).max())


def suspect_text(rec: dict, size_m: float) -> str:
    return (f"condition pitch {rec['pitch_deg']:g}°, length {rec['length_m']:g} m, speed {rec['speed_mm_s']:g} mm/s: "
            f"e = {rec['e_m'] * 1000:.1f} mm is more than {SUSPECT_FRACTION:g}× the size of its reference path "
            f"'{rec['reference_id']}' ({size_m * 1000:.0f} mm): the points do not follow this reference (wrong goal "
            "path in the mapping, laps not found, another frame or unit?); this e is not a task error")


def load_reference(path) -> np.ndarray:
    """Read a goal file: CSV of x,y,z (m), with or without a header, or parquet."""
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: reference file not found")
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            df = pd.read_parquet(path)
            cols = [c for c in ("x_m", "y_m", "z_m") if c in df.columns]
            arr = df[cols].to_numpy(float) if len(cols) == 3 else df.to_numpy(float)
        else:
            if path.stat().st_size == 0:
                raise DataError(f"{path}: the reference file is empty (a goal path is N rows of x,y,z in metres)")
            import warnings

            with warnings.catch_warnings():  # genfromtxt warns on odd input; the checks below say what is wrong
                warnings.simplefilter("ignore")
                arr = np.genfromtxt(path, delimiter=",", dtype=float)
            if arr.ndim == 2 and len(arr) and np.isnan(arr[0]).all():
                arr = arr[1:]  # a header line
            if arr.ndim == 1:
                arr = arr.reshape(1, -1)
    except (ValueError, OSError) as exc:
        raise DataError(f"{path}: cannot be read as a reference path: {str(exc).splitlines()[0]}") from None
    return check_reference(arr, str(path))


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


# --------------------------------------------------------------------------- core

def nearest_reference(points: np.ndarray, reference: np.ndarray, workers: int = -1,
                      tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) and index of the nearest goal point for every point (batched)."""
    tree = tree or cKDTree(reference)
    d, i = tree.query(np.asarray(points, dtype=float), workers=workers)
    return d, np.asarray(i, dtype=np.int64)


def group_tubes(points: np.ndarray, dist: np.ndarray, idx: np.ndarray, groups: np.ndarray,
                n_groups: int, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tube radii per group (e.g. per trial) from nearest-reference assignments.

    Returns ``radii`` (G×N, m; goal points no point chose get the distance to the
    group's nearest point), ``counts`` (G×N, points assigned) and ``fallback`` (G×N,
    that nearest-point distance where it was needed, NaN elsewhere).
    """
    n_ref = len(reference)
    key = np.asarray(groups, dtype=np.int64) * n_ref + idx
    radii = np.full(n_groups * n_ref, -np.inf)
    np.maximum.at(radii, key, dist)
    counts = np.bincount(key, minlength=n_groups * n_ref).reshape(n_groups, n_ref)
    radii = radii.reshape(n_groups, n_ref)
    fallback = np.full((n_groups, n_ref), np.nan)
    empty_groups = np.flatnonzero(((counts == 0).any(axis=1)) & (counts.sum(axis=1) > 0))
    if len(empty_groups):
        order = np.argsort(groups, kind="stable")
        bounds = np.searchsorted(groups[order], np.arange(n_groups + 1))
        for g in empty_groups:
            pts = points[order[bounds[g]:bounds[g + 1]]]
            empty = np.flatnonzero(counts[g] == 0)
            if len(empty) * len(pts) > 2_000_000:
                fd, _ = cKDTree(pts).query(reference[empty])
            else:
                fd = np.sqrt(((reference[empty, None, :] - pts[None, :, :]) ** 2).sum(-1)).min(axis=1)
            fallback[g, empty] = fd
            radii[g, empty] = fd
    radii[np.isinf(radii)] = np.nan  # groups with no points at all
    return radii, counts, fallback


def merge_tubes(radii: np.ndarray, counts: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """The tube over the union of several groups' points (rows) from their tubes."""
    assigned = counts > 0
    r = np.where(assigned, radii, -np.inf).max(axis=0)
    fb = np.where(np.isnan(fallback), np.inf, fallback).min(axis=0)
    out = np.where(assigned.any(axis=0), r, fb)
    out[np.isinf(out)] = np.nan
    return out


def point95(dist: np.ndarray, overwrite: bool = False) -> float:
    """The authors' task error: 95th percentile of point-to-nearest-goal distances
    (numpy's default linear interpolation, as their code used)."""
    return float(np.percentile(dist, 95, overwrite_input=overwrite)) if len(dist) else float("nan")


def tube95(radii: np.ndarray) -> float:
    """The paper's text: 95th percentile of the tube radii."""
    r = np.asarray(radii, dtype=float)
    r = r[np.isfinite(r)]
    return float(np.percentile(r, 95)) if len(r) else float("nan")


def task_tube(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Tube radii (m) of one set of points around one reference path."""
    points = np.asarray(points, dtype=float)
    reference = check_reference(reference)
    d, i = nearest_reference(points, reference)
    radii, _, _ = group_tubes(points, d, i, np.zeros(len(points), np.int64), 1, reference)
    return radii[0]


def task_error(points: np.ndarray, reference: np.ndarray, metric: str = "point95") -> float:
    """Task error e (m) of one set of points around one reference path."""
    if metric not in METRICS:
        raise DataError(f"metric '{metric}' must be one of {', '.join(METRICS)}")
    if metric == "point95":
        d, _ = nearest_reference(points, check_reference(reference))
        return point95(d)
    return tube95(task_tube(points, reference))


# --------------------------------------------------------------------------- alignment

def fit_offset(points: np.ndarray, reference: np.ndarray, metric: str = "point95",
               max_points: int = 40_000) -> np.ndarray:
    """The in-plane translation of ``reference`` (3-vector, m) minimising the task
    error of ``points`` — the authors placed their goal squares by grid search.

    Nelder–Mead from no offset, on an evenly strided subset of at most
    ``max_points`` points; the offset lies in the reference's own plane.
    """
    points = np.asarray(points, dtype=float)
    if len(points) > max_points:
        points = points[:: int(np.ceil(len(points) / max_points))]
    _, u, v = path_frame(reference)
    tree = cKDTree(reference)

    def cost(ab):
        shifted = points - ab[0] * u - ab[1] * v
        if metric == "point95":
            d, _ = tree.query(shifted, workers=-1)
            return point95(d)
        d, i = tree.query(shifted, workers=-1)
        r, _, _ = group_tubes(shifted, d, i.astype(np.int64), np.zeros(len(points), np.int64), 1, reference)
        return tube95(r[0])

    step = 0.002
    res = minimize(cost, np.zeros(2), method="Nelder-Mead",
                   options={"xatol": 1e-5, "fatol": 1e-7, "initial_simplex": [[0, 0], [step, 0], [0, step]],
                            "maxiter": 400})
    return res.x[0] * u + res.x[1] * v


# --------------------------------------------------------------------------- a whole run

@dataclass
class TubeReport:
    """Per-condition and per-trial tubes and task errors of a run."""

    metric: str
    conditions: pd.DataFrame          # one row per condition
    trials: pd.DataFrame              # one row per trial
    condition_radii: list[np.ndarray] = field(default_factory=list)   # aligned with conditions
    trial_radii: list[np.ndarray] = field(default_factory=list)       # aligned with trials
    references: dict[str, np.ndarray] = field(default_factory=dict)   # reference_id → N×3
    warnings: list[str] = field(default_factory=list)

    def table(self) -> pd.DataFrame:
        """Both levels in one long table (the content of ``tubes.parquet``)."""
        rows = []
        for level, df, radii in (("condition", self.conditions, self.condition_radii),
                                 ("trial", self.trials, self.trial_radii)):
            for rec, r in zip(df.to_dict("records"), radii):
                ref = self.references[rec["reference_id"]]
                rec = {"level": level, **rec, "radii_m": np.asarray(r, float).tolist(),
                       "ref_x_m": ref[:, 0].tolist(), "ref_y_m": ref[:, 1].tolist(), "ref_z_m": ref[:, 2].tolist()}
                rows.append(rec)
        out = pd.DataFrame(rows)
        for col in ("trial_id", "status", "reason"):
            if col in out.columns:
                out[col] = out[col].fillna("").astype(str)
        return out


def _not_ground_truth(trials: pd.DataFrame, samples: pd.DataFrame, tcode: np.ndarray, keep: np.ndarray,
                      warnings: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Samples whose ``source`` is not their trial's declared ground truth (``sample_source``):
    (count per trial, mask of the samples to keep). Data without a ``source`` column (the
    authors' imported runs: all motion capture) keeps every sample."""
    counts = np.zeros(len(trials), np.int64)
    if "source" not in samples.columns or "sample_source" not in trials.columns:
        return counts, np.ones(len(tcode), bool)
    truth = trials["sample_source"].fillna("").astype(str).to_numpy()
    src = samples["source"].fillna("").astype(str).to_numpy()
    declared = np.append(truth, "")[tcode]  # tcode −1 (no listed trial) → ''
    foreign = keep & (declared != "") & (src != declared)
    counts = np.bincount(tcode[foreign], minlength=len(trials))
    if counts.sum():
        warnings.append(f"{int(counts.sum())} sample(s) not from their trial's ground truth dropped "
                        f"(in {int((counts > 0).sum())} trial(s), e.g. {trials['trial_id'].iloc[int(np.argmax(counts))]})")
    camera = (truth == "camera") & (trials["status"].astype(str) != "failed").to_numpy()
    if camera.any():
        warnings.append(f"{int(camera.sum())} trial(s) are scored on the camera's pose (no motion capture): "
                        f"the controller's own feedback, not an independent ground truth")
    return counts, ~foreign


def evaluate_run(trials: pd.DataFrame, samples: pd.DataFrame, references: dict[str, np.ndarray],
                 metric: str = "point95", min_points: int = DEFAULT_MIN_POINTS,
                 align: str = "none", workers: int = -1) -> TubeReport:
    """Tubes and task errors for every trial and every condition of a run.

    ``trials`` needs ``trial_id, pitch_deg, length_m, speed_mm_s, rep, status,
    reference_id``; ``samples`` needs ``trial_id, x_m, y_m, z_m`` (NaN rows are
    dropped and counted); ``references`` maps each reference_id to its goal points.
    ``align``: ``none``, ``fit`` (one in-plane offset per condition) or
    ``fit-reference`` (one per reference path, over all its conditions).
    """
    if metric not in METRICS:
        raise DataError(f"metric '{metric}' must be one of {', '.join(METRICS)}")
    if align not in ("none", "fit", "fit-reference"):
        raise DataError(f"align '{align}' must be none, fit or fit-reference")
    warnings: list[str] = []
    trials = trials.reset_index(drop=True).copy()
    usable = trials["status"].astype(str) != "failed"
    if (~usable).any():
        warnings.append(f"{int((~usable).sum())} failed trial(s) skipped")
    trials = trials[usable].reset_index(drop=True)
    if trials.empty:
        raise DataError("the run has no usable trials (all failed or none written)")
    for ref_id in trials["reference_id"].unique():
        if ref_id not in references:
            raise DataError(f"trials use reference '{ref_id}' but no such reference was given "
                            "(give --reference FILE or --square-m)")
        references[ref_id] = check_reference(references[ref_id], f"reference '{ref_id}'")

    # trial code per sample (−1: a sample of no listed trial); factorize is the fast path
    codes, uniques = pd.factorize(samples["trial_id"])
    position = {str(t): k for k, t in enumerate(trials["trial_id"].astype(str))}
    lookup = np.array([position.get(str(u), -1) for u in uniques] + [-1], dtype=np.int64)
    tcode = lookup[codes]
    xyz = samples[["x_m", "y_m", "z_m"]].to_numpy(float)
    keep = tcode >= 0
    finite = np.isfinite(xyz).all(axis=1)
    n_nan = np.bincount(tcode[keep & ~finite], minlength=len(trials))
    if n_nan.sum():
        warnings.append(f"{int(n_nan.sum())} sample(s) with NaN coordinates dropped "
                        f"(in {int((n_nan > 0).sum())} trial(s))")
    keep &= finite
    n_foreign = _not_ground_truth(trials, samples, tcode, keep, warnings)
    keep &= n_foreign[1]
    n_foreign = n_foreign[0]
    xyz, tcode = xyz[keep], tcode[keep]
    if len(tcode) and not np.all(tcode[1:] >= tcode[:-1]):   # samples not in trial order: sort them
        order = np.argsort(tcode, kind="stable")
        xyz, tcode = xyz[order], tcode[order]
    bounds = np.searchsorted(tcode, np.arange(len(trials) + 1))
    n_pts = np.diff(bounds)

    cond_keys = trials[["pitch_deg", "length_m", "speed_mm_s"]].round(9)
    cond_index = cond_keys.groupby(["pitch_deg", "length_m", "speed_mm_s"], sort=True).ngroup().to_numpy()
    n_cond = int(cond_index.max()) + 1

    # one in-plane offset per condition or per reference, applied to the points
    offsets = np.zeros((len(trials), 3))
    if align != "none":
        unit = cond_index if align == "fit" else pd.factorize(trials["reference_id"])[0]
        for u in np.unique(unit):
            rows = np.flatnonzero(unit == u)
            ref_ids = trials.loc[rows, "reference_id"].unique()
            if len(ref_ids) > 1:
                raise DataError(f"cannot align trials with different references together: {', '.join(ref_ids)}")
            pts = np.concatenate([xyz[bounds[r]:bounds[r + 1]] for r in rows])
            if len(pts) >= 3:
                off = fit_offset(pts, references[ref_ids[0]], metric)
                offsets[rows] = off
        shift = np.repeat(offsets, n_pts, axis=0)
        xyz = xyz - shift  # moving the points by −o is moving the reference by +o

    dist = np.empty(len(xyz))
    t_radii = np.full((len(trials), 0), np.nan)
    t_radii_list: list[np.ndarray | None] = [None] * len(trials)
    t_counts: list[np.ndarray | None] = [None] * len(trials)
    t_fallback: list[np.ndarray | None] = [None] * len(trials)
    for ref_id, rows_df in trials.groupby("reference_id", sort=False):
        rows = rows_df.index.to_numpy()
        ref = references[ref_id]
        if len(rows) == len(trials):
            sel = slice(None)          # one reference for the whole run: no copy
        else:
            sel = np.concatenate([np.arange(bounds[r], bounds[r + 1]) for r in rows])
        d, i = nearest_reference(xyz[sel], ref, workers=workers)
        dist[sel] = d
        local = np.repeat(np.arange(len(rows)), n_pts[rows])
        radii, counts, fallback = group_tubes(xyz[sel], d, i, local, len(rows), ref)
        for k, r in enumerate(rows):
            t_radii_list[r], t_counts[r], t_fallback[r] = radii[k], counts[k], fallback[k]
    del t_radii

    trial_rows = []
    for r, rec in enumerate(trials.to_dict("records")):
        d = dist[bounds[r]:bounds[r + 1]]
        reason = str(rec.get("reason", "") or "")
        enough = len(d) >= min_points
        if not enough:
            note = f"too few points for a per-trial metric ({len(d)} < {min_points})"
            reason = f"{reason}; {note}" if reason else note
        p95, t95 = (point95(d), tube95(t_radii_list[r])) if enough else (np.nan, np.nan)
        trial_rows.append({
            "trial_id": rec["trial_id"], "pitch_deg": rec["pitch_deg"], "length_m": rec["length_m"],
            "speed_mm_s": rec["speed_mm_s"], "rep": int(rec.get("rep", 0)), "status": rec["status"],
            "reason": reason, "reference_id": rec["reference_id"], "metric": metric,
            "e_m": p95 if metric == "point95" else t95, "point95_m": p95, "tube95_m": t95,
            "max_m": float(d.max()) if len(d) else np.nan, "n_points": int(len(d)),
            "n_nan_dropped": int(n_nan[r]), "n_not_ground_truth": int(n_foreign[r]), "n_trials": 1,
            "offset_x_m": offsets[r, 0], "offset_y_m": offsets[r, 1], "offset_z_m": offsets[r, 2],
        })
    trial_df = pd.DataFrame(trial_rows)
    few = trial_df[trial_df["n_points"] < min_points]
    if len(few):
        warnings.append(f"{len(few)} trial(s) have fewer than {min_points} points: no per-trial metric "
                        f"(their points still count in their condition), e.g. {few['trial_id'].iloc[0]}")

    cond_rows, cond_radii = [], []
    for c in range(n_cond):
        rows = np.flatnonzero(cond_index == c)
        first = trials.loc[rows[0]]
        ref_ids = trials.loc[rows, "reference_id"].unique()
        if len(ref_ids) > 1:
            raise DataError(f"condition pitch {first['pitch_deg']}°, length {first['length_m']} m, speed "
                            f"{first['speed_mm_s']} mm/s mixes references {', '.join(ref_ids)}; one tube needs one reference")
        d = np.concatenate([dist[bounds[r]:bounds[r + 1]] for r in rows])
        radii = merge_tubes(np.stack([t_radii_list[r] for r in rows]), np.stack([t_counts[r] for r in rows]),
                            np.stack([t_fallback[r] for r in rows]))
        full = trial_df.loc[rows]
        full = full[(full["status"] == "ok") & np.isfinite(full["e_m"])]
        ok = len(d) >= min_points
        p95, t95 = (point95(d, overwrite=len(rows) > 1), tube95(radii)) if ok else (np.nan, np.nan)
        if not ok:
            warnings.append(f"condition pitch {first['pitch_deg']:g}°, length {first['length_m']:g} m, speed "
                            f"{first['speed_mm_s']:g} mm/s has only {len(d)} points (< {min_points}): no task error")
        cond_rows.append({
            "trial_id": "", "pitch_deg": float(first["pitch_deg"]), "length_m": float(first["length_m"]),
            "speed_mm_s": float(first["speed_mm_s"]), "rep": -1, "status": "ok" if ok else "too_few_points",
            "reason": "" if ok else f"only {len(d)} points", "reference_id": ref_ids[0], "metric": metric,
            "e_m": p95 if metric == "point95" else t95, "point95_m": p95, "tube95_m": t95,
            "max_m": float(d.max()) if len(d) else np.nan, "n_points": int(len(d)),
            "n_nan_dropped": int(n_nan[rows].sum()), "n_not_ground_truth": int(n_foreign[rows].sum()),
            "n_trials": int(len(rows)),
            "n_full_trials": int(len(full)),
            # run-to-run spread: standard deviation of the full repetitions' e
            "spread_m": float(full["e_m"].std(ddof=1)) if len(full) >= 2 else np.nan,
            "offset_x_m": offsets[rows[0], 0], "offset_y_m": offsets[rows[0], 1], "offset_z_m": offsets[rows[0], 2],
        })
        cond_radii.append(radii)
    cond_df = pd.DataFrame(cond_rows)
    if not np.isfinite(cond_df["e_m"]).any():
        raise DataError(f"no condition has at least {min_points} points; nothing to report")
    sizes = {rid: path_size(references[rid]) for rid in trials["reference_id"].unique()}
    for df in (cond_df, trial_df):
        limit = df["reference_id"].map(sizes).to_numpy(float) * SUSPECT_FRACTION
        df["suspect"] = np.isfinite(df["e_m"].to_numpy(float)) & (df["e_m"].to_numpy(float) > limit)
    bad = cond_df[cond_df["suspect"]]
    for rec in bad.head(5).to_dict("records"):
        warnings.append(suspect_text(rec, sizes[rec["reference_id"]]))
    if len(bad) > 5:
        warnings.append(f"… and {len(bad) - 5} more condition(s) with a suspect e (the 'suspect' column)")
    for w in warnings:  # returned to the caller (the CLI prints them); logged for library users
        log.info(w)
    return TubeReport(metric=metric, conditions=cond_df, trials=trial_df, condition_radii=cond_radii,
                      trial_radii=[np.asarray(r) for r in t_radii_list], references=dict(references),
                      warnings=warnings)
