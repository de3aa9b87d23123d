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
all the trials that use it (scipy ``cKDTree``, queried on all cores, imported when first
needed: the path helpers re-exported here are imported by commands that never query).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..errors import DataError
from .defaults import DEFAULT_MIN_POINTS  # beside the CLI, which shows it
from .paths import check_reference, load_reference, path_frame, path_size, square_path  # noqa: F401 (re-exported)

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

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


# --------------------------------------------------------------------------- core

def suspect_text(rec: dict, size_m: float) -> str:
    return (f"condition pitch {rec['pitch_deg']:g}°, length {rec['length_m']:g} m, speed {rec['speed_mm_s']:g} mm/s: "
            f"e = {rec['e_m'] * 1000:.1f} mm is more than {SUSPECT_FRACTION:g}× the size of its reference path "
            f"'{rec['reference_id']}' ({size_m * 1000:.0f} mm): the points do not follow this reference (wrong goal "
            "path in the mapping, laps not found, another frame or unit?); this e is not a task error")


def _kdtree(points: np.ndarray, **build):
    from scipy.spatial import cKDTree  # here: 0.45 s of import that the path helpers' users do not need

    return cKDTree(points, **build)


def nearest_reference(points: np.ndarray, reference: np.ndarray, workers: int = -1,
                      tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) and index of the nearest goal point for every point (batched)."""
    tree = tree or _kdtree(reference)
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
        groups = np.asarray(groups)
        ordered = bool(np.all(groups[1:] >= groups[:-1]))  # a run's points come trial by trial
        order = None if ordered else np.argsort(groups, kind="stable")
        bounds = np.searchsorted(groups if ordered else groups[order], np.arange(n_groups + 1))
        for g in empty_groups:
            pts = points[bounds[g]:bounds[g + 1]] if ordered else points[order[bounds[g]:bounds[g + 1]]]
            empty = np.flatnonzero(counts[g] == 0)
            if len(empty) * len(pts) > 2_000:
                # (thousands of trials: no distance matrix each.) A quick tree of big leaves: built for
                # a few goal points, and its nearest distance is the exact minimum whatever its shape
                fd, _ = _kdtree(pts, leafsize=128, balanced_tree=False, compact_nodes=False).query(reference[empty])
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
    from scipy.optimize import minimize  # only here: a second of start-up for every other use

    points = np.asarray(points, dtype=float)
    if len(points) > max_points:
        points = points[:: int(np.ceil(len(points) / max_points))]
    _, u, v = path_frame(reference)
    tree = _kdtree(reference)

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
    src, declared = _source_codes(samples["source"], truth)
    declared = np.append(declared, -1)[tcode]  # tcode −1 (no listed trial) → none declared
    foreign = keep & (declared >= 0) & (src != declared)
    counts = np.bincount(tcode[foreign], minlength=len(trials))
    if counts.sum():
        warnings.append(f"{int(counts.sum())} sample(s) not from their trial's ground truth dropped "
                        f"(in {int((counts > 0).sum())} trial(s), e.g. {trials['trial_id'].iloc[int(np.argmax(counts))]})")
    camera = (truth == "camera") & (trials["status"].astype(str) != "failed").to_numpy()
    if camera.any():
        warnings.append(f"{int(camera.sum())} trial(s) are scored on the camera's pose (no motion capture): "
                        f"the controller's own feedback, not an independent ground truth")
    return counts, ~foreign


def _source_codes(source: pd.Series, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The samples' ``source`` and the trials' declared ground truth as integer codes of one
    table of names (a missing source is ''; a trial that declares '' gets −1, one that
    declares a name no sample has gets a code no sample has): no string per sample when
    ``source`` is a Categorical."""
    if isinstance(source.dtype, pd.CategoricalDtype):
        names = [str(c) for c in source.cat.categories] + [""]
        codes = source.cat.codes.to_numpy().astype(np.int64)
        codes[codes < 0] = len(names) - 1
    else:
        codes, uniq = pd.factorize(source.fillna("").astype(str).to_numpy())
        names = [str(u) for u in uniq]
    first: dict[str, int] = {}
    for k, n in enumerate(names):
        first.setdefault(n, k)
    canon = np.array([first[n] for n in names], dtype=np.int64)
    src = canon[codes] if len(codes) else codes
    declared = np.array([-1 if t == "" else first.get(t, len(names)) for t in truth], dtype=np.int64)
    return src, declared


def read_for_tubes(run, sample_references: bool | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A RUN's trials and only the samples columns the tubes need (``trial_id``, ``x_m``,
    ``y_m``, ``z_m``, ``source``; the reference columns too when a trial has no stored
    reference and ``sample_references`` is not False), ``trial_id`` as a Categorical."""
    from . import trials as trials_io

    trials, lay = trials_io.read_trials(run)
    cols = ["x_m", "y_m", "z_m", "source"]
    if sample_references is not False and (trials["reference_id"].astype(str) == "").any():
        cols += list(trials_io.REFERENCE_COLUMNS)
    return trials, trials_io.read_samples(trials, lay, cols, ids="category")


def evaluate_run(trials: pd.DataFrame, samples: pd.DataFrame, references: dict[str, np.ndarray],
                 metric: str = "point95", min_points: int = DEFAULT_MIN_POINTS,
                 align: str = "none", workers: int = -1, camera_truth: bool = False) -> TubeReport:
    """Tubes and task errors for every trial and every condition of a run.

    ``trials`` needs ``trial_id, pitch_deg, length_m, speed_mm_s, rep, status,
    reference_id``; ``samples`` needs ``trial_id, x_m, y_m, z_m`` (NaN rows are
    dropped and counted); ``references`` maps each reference_id to its goal points.
    ``align``: ``none``, ``fit`` (one in-plane offset per condition) or
    ``fit-reference`` (one per reference path, over all its conditions).
    A trial recorded on the camera's pose (``sample_source = camera``: a robot with no motion
    capture) has no independent ground truth — the camera is the controller's own feedback —
    and is not scored unless ``camera_truth`` says to score it as such.
    """
    if metric not in METRICS:
        raise DataError(f"metric '{metric}' must be one of {', '.join(METRICS)}")
    if align not in ("none", "fit", "fit-reference"):
        raise DataError(f"align '{align}' must be none, fit or fit-reference")
    warnings: list[str] = []
    trials = _usable_trials(trials, references, warnings, camera_truth)
    pts = _TrialPoints(trials, samples, warnings)
    cond_index = trials[["pitch_deg", "length_m", "speed_mm_s"]].round(9).groupby(
        ["pitch_deg", "length_m", "speed_mm_s"], sort=True).ngroup().to_numpy()
    offsets = _align(pts, trials, references, cond_index, align, metric)
    dist, tubes = _distances_and_tubes(pts, trials, references, workers)
    trial_df = _trial_table(trials, pts, dist, tubes, offsets, metric, min_points, warnings)
    cond_df, cond_radii = _condition_table(trials, pts, dist, tubes, offsets, cond_index, trial_df, metric,
                                           min_points, warnings)
    _flag_suspects(cond_df, trial_df, trials, references, min_points, warnings)
    for w in warnings:  # returned to the caller (the CLI prints them); logged for library users
        log.info(w)
    return TubeReport(metric=metric, conditions=cond_df, trials=trial_df, condition_radii=cond_radii,
                      trial_radii=[np.asarray(r) for r in tubes[0]], references=dict(references),
                      warnings=warnings)


def _usable_trials(trials: pd.DataFrame, references: dict, warnings: list[str],
                   camera_truth: bool = False) -> pd.DataFrame:
    """The trials that did not fail and have a ground truth to score (motion capture, or the
    camera's pose when ``camera_truth``), each with a known, checked reference path."""
    trials = trials.reset_index(drop=True).copy()
    usable = trials["status"].astype(str) != "failed"
    if (~usable).any():
        warnings.append(f"{int((~usable).sum())} failed trial(s) skipped")
    if "sample_source" in trials.columns and not camera_truth:
        camera = usable & (trials["sample_source"].fillna("").astype(str) == "camera")
        if camera.any() and camera.sum() == usable.sum():
            raise DataError(f"no trial has an independent ground truth: all {int(camera.sum())} were recorded on the "
                            "camera's pose (no motion capture), the controller's own feedback; tube-report "
                            "--camera-truth scores them on it anyway")
        if camera.any():
            warnings.append(f"{int(camera.sum())} trial(s) recorded on the camera's pose (no motion capture: the "
                            "controller's own feedback, not a ground truth) not scored; tube-report --camera-truth scores them")
        usable &= ~camera
    trials = trials[usable].reset_index(drop=True)
    if trials.empty:
        raise DataError("the run has no usable trials (all failed or none written)")
    for ref_id in trials["reference_id"].unique():
        if ref_id not in references:
            raise DataError(f"trials use reference '{ref_id}' but no such reference was given "
                            "(give --reference FILE or --square-m)")
        references[ref_id] = check_reference(references[ref_id], f"reference '{ref_id}'")
    return trials


class _TrialPoints:
    """The samples' points grouped by trial: ``xyz[bounds[r]:bounds[r + 1]]`` are trial r's."""

    def __init__(self, trials: pd.DataFrame, samples: pd.DataFrame, warnings: list[str]):
        # trial code per sample (−1: a sample of no listed trial); factorize is the fast path
        codes, uniques = pd.factorize(samples["trial_id"])
        position = {str(t): k for k, t in enumerate(trials["trial_id"].astype(str))}
        lookup = np.array([position.get(str(u), -1) for u in uniques] + [-1], dtype=np.int64)
        tcode = lookup[codes]
        xyz = samples[["x_m", "y_m", "z_m"]].to_numpy(float)
        keep = tcode >= 0
        finite = np.isfinite(xyz).all(axis=1)
        self.n_nan = np.bincount(tcode[keep & ~finite], minlength=len(trials))
        if self.n_nan.sum():
            warnings.append(f"{int(self.n_nan.sum())} sample(s) with NaN coordinates dropped "
                            f"(in {int((self.n_nan > 0).sum())} trial(s))")
        keep &= finite
        self.n_foreign, ground_truth = _not_ground_truth(trials, samples, tcode, keep, warnings)
        keep &= ground_truth
        if not keep.all():  # (every sample kept: no copy)
            xyz, tcode = xyz[keep], tcode[keep]
        if len(tcode) and not np.all(tcode[1:] >= tcode[:-1]):   # samples not in trial order: sort them
            order = np.argsort(tcode, kind="stable")
            xyz, tcode = xyz[order], tcode[order]
        self.xyz = xyz
        self.bounds = np.searchsorted(tcode, np.arange(len(trials) + 1))
        self.n_pts = np.diff(self.bounds)

    def of(self, rows) -> np.ndarray:
        return np.concatenate([self.xyz[self.bounds[r]:self.bounds[r + 1]] for r in rows])


def _align(pts: _TrialPoints, trials, references, cond_index, align: str, metric: str) -> np.ndarray:
    """One in-plane offset per condition or per reference (trials × 3), applied to the points."""
    offsets = np.zeros((len(trials), 3))
    if align == "none":
        return offsets
    unit = cond_index if align == "fit" else pd.factorize(trials["reference_id"])[0]
    for u in np.unique(unit):
        rows = np.flatnonzero(unit == u)
        ref_ids = trials.loc[rows, "reference_id"].unique()
        if len(ref_ids) > 1:
            raise DataError(f"cannot align trials with different references together: {', '.join(ref_ids)}")
        p = pts.of(rows)
        if len(p) >= 3:
            offsets[rows] = fit_offset(p, references[ref_ids[0]], metric)
    pts.xyz = pts.xyz - np.repeat(offsets, pts.n_pts, axis=0)  # moving the points by −o moves the reference by +o
    return offsets


def _distances_and_tubes(pts: _TrialPoints, trials, references, workers: int):
    """Each point's distance to its reference, and each trial's (radii, counts, fallback) tube."""
    dist = np.empty(len(pts.xyz))
    radii_of: list[np.ndarray | None] = [None] * len(trials)
    counts_of: list[np.ndarray | None] = [None] * len(trials)
    fallback_of: list[np.ndarray | None] = [None] * len(trials)
    for ref_id, rows_df in trials.groupby("reference_id", sort=False):
        rows = rows_df.index.to_numpy()
        ref = references[ref_id]
        if len(rows) == len(trials):
            sel = slice(None)          # one reference for the whole run: no copy
        else:
            sel = np.concatenate([np.arange(pts.bounds[r], pts.bounds[r + 1]) for r in rows])
        d, i = nearest_reference(pts.xyz[sel], ref, workers=workers)
        dist[sel] = d
        local = np.repeat(np.arange(len(rows)), pts.n_pts[rows])
        radii, counts, fallback = group_tubes(pts.xyz[sel], d, i, local, len(rows), ref)
        for k, r in enumerate(rows):
            radii_of[r], counts_of[r], fallback_of[r] = radii[k], counts[k], fallback[k]
    return dist, (radii_of, counts_of, fallback_of)


def _segment_p95(values: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``point95`` and the largest value of every segment ``values[bounds[g]:bounds[g + 1]]`` of
    finite values (NaN when empty): numpy's default (linear) percentile, the same number, from
    one partition per segment (``np.percentile``'s own machinery costs ~0.2 ms a call: 0.7 s
    over the 3,460 trials of the real data ×10)."""
    n_seg = len(bounds) - 1
    p95, top = np.full(n_seg, np.nan), np.full(n_seg, np.nan)
    for g in range(n_seg):
        a, b = int(bounds[g]), int(bounds[g + 1])
        n = b - a
        if n == 0:
            continue
        seg = values[a:b]
        virtual = (n - 1) * 0.95                   # numpy: (n − 1) · q, q = 95 / 100
        if n == 1:
            p95[g] = top[g] = seg[0]
            continue
        k = int(np.floor(virtual))
        part = np.partition(seg, (k, k + 1, n - 1))
        lo, hi, top[g] = part[k], part[k + 1], part[n - 1]
        gamma = virtual - k
        diff = hi - lo                             # numpy's _lerp
        p95[g] = hi - diff * (1 - gamma) if gamma >= 0.5 else lo + diff * gamma
    return p95, top


def _rows_p95(radii: list[np.ndarray]) -> np.ndarray:
    """``tube95`` of every one of ``radii`` (its finite radii)."""
    finite = [r[np.isfinite(r)] for r in radii]
    bounds = np.concatenate([[0], np.cumsum([len(r) for r in finite])]).astype(np.int64)
    return _segment_p95(np.concatenate(finite) if finite else np.empty(0), bounds)[0]


def _trial_table(trials, pts: _TrialPoints, dist, tubes, offsets, metric: str, min_points: int,
                 warnings: list[str]) -> pd.DataFrame:
    """One row per trial: its point95/tube95 (NaN with too few points) and its counts."""
    rows = []
    p95_all, max_all = _segment_p95(dist, pts.bounds)
    t95_all = _rows_p95(tubes[0])
    for r, rec in enumerate(trials.to_dict("records")):
        n = int(pts.n_pts[r])
        reason = str(rec.get("reason", "") or "")
        enough = n >= min_points
        if not enough:
            note = f"too few points for a per-trial metric ({n} < {min_points})"
            reason = f"{reason}; {note}" if reason else note
        p95, t95 = (float(p95_all[r]), float(t95_all[r])) if enough else (np.nan, np.nan)
        rows.append({
            "trial_id": rec["trial_id"], "pitch_deg": rec["pitch_deg"], "length_m": rec["length_m"],
            "speed_mm_s": rec["speed_mm_s"], "rep": int(rec.get("rep", 0)), "status": rec["status"],
            "reason": reason, "reference_id": rec["reference_id"], "metric": metric,
            "e_m": p95 if metric == "point95" else t95, "point95_m": p95, "tube95_m": t95,
            "max_m": float(max_all[r]) if n else np.nan, "n_points": n,
            "n_nan_dropped": int(pts.n_nan[r]), "n_not_ground_truth": int(pts.n_foreign[r]), "n_trials": 1,
            "offset_x_m": offsets[r, 0], "offset_y_m": offsets[r, 1], "offset_z_m": offsets[r, 2],
        })
    trial_df = pd.DataFrame(rows)
    few = trial_df[trial_df["n_points"] < min_points]
    if len(few):
        warnings.append(f"{len(few)} trial(s) have fewer than {min_points} points: no per-trial metric "
                        f"(their points still count in their condition), e.g. {few['trial_id'].iloc[0]}")
    return trial_df


def _condition_table(trials, pts: _TrialPoints, dist, tubes, offsets, cond_index, trial_df, metric: str,
                     min_points: int, warnings: list[str]):
    """One row per condition (all its repetitions' points in one tube) and the conditions' tube radii."""
    cond_rows, cond_radii = [], []
    cols = {c: trials[c].to_numpy() for c in ("pitch_deg", "length_m", "speed_mm_s")}
    ref_of = [str(r) for r in trials["reference_id"]]
    e_m = trial_df["e_m"].to_numpy(float)
    full_ok = (trial_df["status"].astype(str).to_numpy(object) == "ok") & np.isfinite(e_m)
    radii_all, counts_all, fallback_all = (np.stack(part) for part in tubes)
    members = np.argsort(cond_index, kind="stable")
    bounds = np.searchsorted(cond_index[members], np.arange(int(cond_index.max()) + 2))
    # every condition's points' distances one after the other (a percentile is blind to their order)
    d_cond = np.concatenate([dist[pts.bounds[r]:pts.bounds[r + 1]] for r in members]) if len(members) else dist
    p95_all, max_all = _segment_p95(d_cond, np.concatenate([[0], np.cumsum(pts.n_pts[members])])[bounds])
    for c in range(int(cond_index.max()) + 1):
        rows = members[bounds[c]:bounds[c + 1]]
        first = {k: v[rows[0]] for k, v in cols.items()}
        ref_ids = list(dict.fromkeys(ref_of[r] for r in rows))
        if len(ref_ids) > 1:
            raise DataError(f"condition pitch {first['pitch_deg']}°, length {first['length_m']} m, speed "
                            f"{first['speed_mm_s']} mm/s mixes references {', '.join(ref_ids)}; one tube needs one reference")
        n = int(pts.n_pts[rows].sum())
        radii = merge_tubes(radii_all[rows], counts_all[rows], fallback_all[rows])
        full = e_m[rows][full_ok[rows]]
        ok = n >= min_points
        p95, t95 = (float(p95_all[c]), tube95(radii)) if ok else (np.nan, np.nan)
        if not ok:
            warnings.append(f"condition pitch {first['pitch_deg']:g}°, length {first['length_m']:g} m, speed "
                            f"{first['speed_mm_s']:g} mm/s has only {n} points (< {min_points}): no task error")
        cond_rows.append({
            "trial_id": "", "pitch_deg": float(first["pitch_deg"]), "length_m": float(first["length_m"]),
            "speed_mm_s": float(first["speed_mm_s"]), "rep": -1, "status": "ok" if ok else "too_few_points",
            "reason": "" if ok else f"only {n} points", "reference_id": ref_ids[0], "metric": metric,
            "e_m": p95 if metric == "point95" else t95, "point95_m": p95, "tube95_m": t95,
            "max_m": float(max_all[c]) if n else np.nan, "n_points": n,
            "n_nan_dropped": int(pts.n_nan[rows].sum()), "n_not_ground_truth": int(pts.n_foreign[rows].sum()),
            "n_trials": int(len(rows)),
            "n_full_trials": int(len(full)),
            # run-to-run spread: standard deviation of the full repetitions' e (pandas' std, as before)
            "spread_m": float(pd.Series(full).std(ddof=1)) if len(full) >= 2 else np.nan,
            "offset_x_m": offsets[rows[0], 0], "offset_y_m": offsets[rows[0], 1], "offset_z_m": offsets[rows[0], 2],
        })
        cond_radii.append(radii)
    return pd.DataFrame(cond_rows), cond_radii


def _flag_suspects(cond_df, trial_df, trials, references, min_points: int, warnings: list[str]) -> None:
    """Mark (column ``suspect``) and name the errors larger than half their reference path."""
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
