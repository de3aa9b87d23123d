"""Where does the dynamic model fail? A simulated grid held against a measured one.

``compare_grids(measured, model)`` takes two trial sets (``GridData``: the trials
table, the samples and the reference paths of a RUN, or of a truth simulated on the
measured run's conditions by ``simulate_conditions``) and gives, per condition
(pitch, length, speed): predicted and measured task error (point95 and tube95),
their ratio and log-ratio, the worst cells first, plain-language structure findings
along length, speed and pitch (the vocabulary of the static ``compare``), and
trajectory features measured the same way on both sides.

Trajectory features (per trial, averaged per condition; distances in m, times in s):

``lag_s``              the first-order lag that would cut the square's corners as much
                       as the tip does: corner cut / (0.51·v) (a lag τ at speed v
                       passes a 90° corner at 0.51·v·τ); geometry and speed only, so
                       it is computable without any clock
``corner_overshoot_m`` largest excursion outside the square within 15 mm of a corner
``osc_amp_m``          amplitude (√2·RMS) of the cross-track error after removing its
                       per-side trend: the oscillation about the path
``osc_freq_hz``        its dominant frequency (FFT peak in 0.3 … 8 Hz)
``err_axis_rms_m``     RMS error along the reference plane's first axis (task x: the
                       boom axis in the simulator and in the authors' set-up), and
``err_across_rms_m``   along its second axis (task y: the pitch direction)
``mean_offset_m``      norm of the mean error vector (a constant offset)

The frequency needs a clock. Runs with timestamps (simulated runs, raw NatNet logs)
use them; the authors' CONVERTED files have none, and the importer's ``t_s`` is the
assumed 120 Hz, so time is *inferred* from the lap: a full lap of perimeter P at the
condition's speed v lasts P/v, spread evenly over its samples (``time_basis`` says
which was used). A trial with fewer than ``MIN_FEATURE_POINTS`` samples gets no
features (counted in the warnings), never a made-up number.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from ..errors import DataError
from ..resources import resource
from ..experiments.tube import evaluate_run

log = logging.getLogger(__name__)

KEYS = ["pitch_deg", "length_m", "speed_mm_s"]
FEATURES = ("lag_s", "corner_overshoot_m", "osc_amp_m", "osc_freq_hz", "err_axis_rms_m", "err_across_rms_m",
            "mean_offset_m")
MIN_FEATURE_POINTS = 60
CORNER_CUT_PER_LAG = 0.5089  # min distance to a 90° corner of a first-order lag τ at speed v, in units of v·τ
DEFAULT_GRID = resource("experiments/grid_375.toml")  # shipped with the package
RATIO_TOL = 0.25  # "within ±25 %" in the acceptance; cells beyond it are named in the findings


@dataclass
class GridData:
    """A trial set: the trials table, its samples and reference paths (as a RUN holds them)."""

    trials: pd.DataFrame
    samples: pd.DataFrame
    references: dict
    source: str = ""
    time_basis: str = "timestamps"


def load_grid(run_dir) -> GridData:
    """A RUN directory (``import-trials`` or ``run-grid``) as ``GridData``."""
    from ..experiments import trials as trials_io

    trials, samples = trials_io.read_run(run_dir)
    refs = {rid: trials_io.read_reference(run_dir, rid) for rid in trials["reference_id"].astype(str).unique()
            if rid}
    if "reference_id" not in trials or (trials["reference_id"].astype(str) == "").any():
        raise DataError(f"{run_dir}: some trials name no reference path; compare-grid needs one per trial")
    basis = "timestamps"
    if "format" in trials and (trials["format"].astype(str) == "converted").any():
        basis = "inferred from lap length and speed (CONVERTED files carry no timestamps)"
    return GridData(trials, samples, refs, str(run_dir), basis)


# --------------------------------------------------------------------------- features

def _square_corners(reference: np.ndarray):
    """Corners (4, 2) of a square reference in its plane, its axes (2, 3), origin, half side."""
    c = reference.mean(axis=0)
    X = reference - c
    # the reference plane's axes: the task frame's own x and y when the square lies in it
    # (the authors' and the simulator's squares do); else the principal axes
    if np.ptp(X[:, 2]) < 1e-6:
        axes = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    else:
        _, _, vt = np.linalg.svd(X, full_matrices=False)
        axes = vt[:2]
    uv = X @ axes.T
    half = float(np.max(np.abs(uv)))
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    return corners, axes, c, half


def trial_features(points: np.ndarray, t_s: np.ndarray | None, reference: np.ndarray, speed_m_s: float) -> dict:
    """The features of one trial's tip trajectory (N×3, m) against its reference; see the module."""
    pts = np.asarray(points, float)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < MIN_FEATURE_POINTS:
        return {k: math.nan for k in FEATURES}
    corners, axes, c, half = _square_corners(reference)
    uv = (pts - c) @ axes.T
    d, idx = cKDTree(reference).query(pts)
    err = pts - reference[idx]
    e_uv = err @ axes.T
    # corner cut: how close the tip came to each corner (inside or out)
    cut = np.array([np.min(np.linalg.norm(uv - k, axis=1)) for k in corners])
    lag = float(np.mean(cut) / (CORNER_CUT_PER_LAG * speed_m_s)) if speed_m_s > 0 else math.nan
    outside = np.max(np.abs(uv), axis=1) - half
    near = np.min(np.linalg.norm(uv[:, None, :] - corners[None], axis=2), axis=1) < 0.015 + np.clip(outside, 0, None)
    over = float(np.max(np.clip(outside[near], 0, None))) if near.any() else 0.0
    # cross-track error: distance to the square's outline, signed (outside +)
    cross = outside
    if t_s is None or len(t_s) != len(pts):
        t = np.arange(len(pts)) * (4 * 2 * half / speed_m_s) / len(pts)
    else:
        t = np.asarray(t_s, float)[: len(pts)] - float(t_s[0])
    side = np.argmax(np.abs(uv), axis=1) * 2 + (np.take_along_axis(uv, np.argmax(np.abs(uv), axis=1)[:, None],
                                                                      1)[:, 0] > 0)
    resid = cross.copy()
    for s in np.unique(side):  # remove each side's linear trend: what is left oscillates
        m = side == s
        if m.sum() >= 3 and np.ptp(t[m]) > 0:
            A = np.stack([np.ones(m.sum()), t[m]], axis=1)
            resid[m] -= A @ np.linalg.lstsq(A, cross[m], rcond=None)[0]
        else:
            resid[m] -= cross[m].mean()
    amp = float(math.sqrt(2.0) * np.sqrt(np.mean(resid ** 2)))
    freq = math.nan
    dt = float(np.median(np.diff(t))) if len(t) > 2 else 0.0
    if dt > 0:
        tt = np.arange(t[0], t[-1], dt)
        r = np.interp(tt, t, resid)
        spec = np.abs(np.fft.rfft((r - r.mean()) * np.hanning(len(r)))) ** 2
        f = np.fft.rfftfreq(len(r), dt)
        band = (f >= 0.3) & (f <= 8.0)
        if band.any():
            freq = float(f[band][np.argmax(spec[band])])
    return {"lag_s": lag, "corner_overshoot_m": over, "osc_amp_m": amp, "osc_freq_hz": freq,
            "err_axis_rms_m": float(np.sqrt(np.mean(e_uv[:, 0] ** 2))),
            "err_across_rms_m": float(np.sqrt(np.mean(e_uv[:, 1] ** 2))),
            "mean_offset_m": float(np.linalg.norm(err.mean(axis=0)))}


def trial_feature_table(data: GridData) -> tuple[pd.DataFrame, int]:
    """One row per full-lap trial: the conditions and every trajectory feature; and how many
    full-lap trials were too short to have features (left out)."""
    tr = data.trials
    ok = tr["status"].astype(str) != "failed"
    if "lap_fraction" in tr:
        ok &= tr["lap_fraction"].fillna(1.0).astype(float) >= 0.95
    converted = set(tr.loc[tr["format"].astype(str) == "converted", "trial_id"]) if "format" in tr else set()
    groups = {tid: g for tid, g in data.samples.groupby("trial_id", sort=False)}
    rows, few = [], 0
    for rec in tr[ok].to_dict("records"):
        g = groups.get(rec["trial_id"])
        if g is None:
            continue
        ref = data.references[str(rec["reference_id"])]
        t = None if rec["trial_id"] in converted else g["t_s"].to_numpy(float)
        f = trial_features(g[["x_m", "y_m", "z_m"]].to_numpy(float), t, ref, float(rec["speed_mm_s"]) / 1000.0)
        if not np.isfinite(f["osc_amp_m"]):
            few += 1
            continue
        rows.append({k: float(rec[k]) for k in KEYS} | f)
    df = pd.DataFrame(rows, columns=KEYS + list(FEATURES))
    df[KEYS] = df[KEYS].astype(float).round(9)
    return df, few


def grid_features(data: GridData) -> tuple[pd.DataFrame, list[str]]:
    """Per-condition mean of the trial features (full laps only), and warnings."""
    df, few = trial_feature_table(data)
    warnings = []
    if few:
        warnings.append(f"{data.source or 'run'}: {few} trial(s) with fewer than {MIN_FEATURE_POINTS} samples have "
                        "no trajectory features (excluded)")
    if df.empty:
        return df, warnings
    return df.groupby(KEYS, as_index=False)[list(FEATURES)].mean(), warnings


def condition_errors(data: GridData) -> tuple[pd.DataFrame, list[str]]:
    """Per condition: point95_m, tube95_m, spread_m (trial-to-trial), n_trials."""
    rep = evaluate_run(data.trials, data.samples, dict(data.references), metric="point95")
    c = rep.conditions.copy()
    c[KEYS] = c[KEYS].astype(float).round(9)
    return c[KEYS + ["point95_m", "tube95_m", "spread_m", "n_trials"]], list(rep.warnings)


# --------------------------------------------------------------------------- the comparison

@dataclass
class GridComparison:
    """Predicted (model) against measured, per condition; findings; features of both."""

    cells: pd.DataFrame
    findings: list[str]
    warnings: list[str] = field(default_factory=list)
    measured_source: str = ""
    model_source: str = ""
    time_basis: dict = field(default_factory=dict)

    def summary(self) -> dict:
        c = self.cells
        lr = c["log_ratio"].to_numpy(float)
        return {"n_cells": int(len(c)), "within_25pct": int((np.abs(c["ratio"] - 1) <= RATIO_TOL).sum()),
                "within_35pct": int((np.abs(c["ratio"] - 1) <= 0.35).sum()),
                "log_ratio_rms": float(np.sqrt(np.mean(lr ** 2))) if len(lr) else math.nan,
                "median_ratio": float(np.median(c["ratio"])) if len(c) else math.nan,
                "monotone": monotone_agreement(c)}

    def to_dict(self) -> dict:
        return {"measured": self.measured_source, "model": self.model_source, "time_basis": self.time_basis,
                "summary": self.summary(), "findings": self.findings, "warnings": self.warnings,
                "conditions": self.cells.to_dict("records")}


def monotone_agreement(cells: pd.DataFrame, col: str = "pred_point95_m", ref: str = "meas_point95_m") -> dict:
    """Neighbouring pairs along length and speed where the measured error rises: in how many does
    the model's rise too (the acceptance's "increases wherever the measured grid does")."""
    out = {}
    for axis, other in (("length_m", "speed_mm_s"), ("speed_mm_s", "length_m")):
        n = agree = 0
        for (p, o), g in cells.groupby(["pitch_deg", other]):
            g = g.sort_values(axis)
            m, q = g[ref].to_numpy(float), g[col].to_numpy(float)
            for i in range(len(g) - 1):
                if m[i + 1] > m[i]:
                    n += 1
                    agree += int(q[i + 1] > q[i])
        out[axis] = {"pairs": n, "agree": agree}
    n = sum(v["pairs"] for v in out.values())
    agree = sum(v["agree"] for v in out.values())
    return {"pairs": n, "agree": agree, "fraction": agree / n if n else math.nan, "by_axis": out}


def _trend_finding(cells: pd.DataFrame, var: str) -> str | None:
    """A sentence when the log-ratio drifts along ``var`` (t ≥ 3 of a straight-line fit)."""
    x = cells[var].to_numpy(float)
    y = cells["log_ratio"].to_numpy(float)
    if np.ptp(x) == 0 or len(x) < 4:
        return None
    A = np.stack([np.ones_like(x), x], axis=1)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ coef
    se = math.sqrt(max(float(r @ r) / max(len(x) - 2, 1), 1e-30) / max(float(((x - x.mean()) ** 2).sum()), 1e-30))
    t = coef[1] / se
    if abs(t) < 3.0:
        return None
    lo, hi = coef[0] + coef[1] * x.min(), coef[0] + coef[1] * x.max()
    end, val = ("large", hi) if abs(hi) >= abs(lo) else ("small", lo)
    verb = "over-predicts" if val > 0 else "under-predicts"
    return (f"log(predicted/measured) {'rises' if coef[1] > 0 else 'falls'} with {var} (t = {t:+.1f}): the model "
            f"{verb} the task error at {end} {var} (×{math.exp(val):.2f} there)")


def findings(cells: pd.DataFrame) -> list[str]:
    out = []
    for var in KEYS:
        for p, g in ([(None, cells)] if var == "pitch_deg" else cells.groupby("pitch_deg")):
            s = _trend_finding(g, var)
            if s:
                out.append(s if p is None else f"at pitch {p:g}°, {s}")
    bad = cells[np.abs(cells["ratio"] - 1) > RATIO_TOL]
    for sign, word in ((-1, "under-predicts"), (1, "over-predicts")):
        b = bad[np.sign(bad["log_ratio"]) == sign]
        if len(b) == 0:
            continue
        long_ = b["length_m"] >= cells["length_m"].median()
        fast = b["speed_mm_s"] >= cells["speed_mm_s"].median()
        where = []
        for mask, text in ((long_ & fast, "long fast"), (long_ & ~fast, "long slow"), (~long_ & fast, "short fast"),
                           (~long_ & ~fast, "short slow")):
            if mask.sum():
                where.append(f"{int(mask.sum())} {text}")
        out.append(f"the model {word} by more than {RATIO_TOL:.0%} in {len(b)} of {len(cells)} cells "
                   f"({', '.join(where)}; worst: pitch {b.iloc[0]['pitch_deg']:g}°, {b.iloc[0]['length_m']:g} m, "
                   f"{b.iloc[0]['speed_mm_s']:g} mm/s, ×{b.iloc[0]['ratio']:.2f})")
    out += _split_findings(cells)
    for f, unit, scale in (("lag_s", "s", 1.0), ("osc_amp_m", "mm", 1000.0)):
        a, b = f"pred_{f}", f"meas_{f}"
        if a in cells and cells[[a, b]].notna().all(axis=1).sum() >= 4:
            pr, me = cells[a].median(), cells[b].median()
            if me > 0 and abs(math.log(max(pr, 1e-12) / me)) > math.log(1.3):
                out.append(f"median {f}: model {pr * scale:.3g} {unit}, measured {me * scale:.3g} {unit}")
    return out


def _split_findings(cells: pd.DataFrame) -> list[str]:
    """Per pitch, a sentence when measurement and model put their error on different task axes
    (median RMS along task x over along task y on opposite sides of 1, ×1.5 apart): either
    a mechanism acts in the wrong direction or the two frames are not the same."""
    need = ["meas_err_axis_rms_m", "meas_err_across_rms_m", "pred_err_axis_rms_m", "pred_err_across_rms_m"]
    if not set(need) <= set(cells.columns):
        return []
    out = []
    for p, g in cells.groupby("pitch_deg"):
        g = g.dropna(subset=need)
        if len(g) < 3:
            continue
        rm = float(np.median(g[need[0]] / g[need[1]]))
        rp = float(np.median(g[need[2]] / g[need[3]]))
        if (rm > 1) != (rp > 1) and abs(math.log(rm / rp)) > math.log(1.5):
            out.append(f"at pitch {p:g}° the measured error lies more along task {'x' if rm > 1 else 'y'} "
                       f"(x/y RMS ×{rm:.2f}), the model's more along task {'x' if rp > 1 else 'y'} (×{rp:.2f}): "
                       "a mechanism acts in the wrong direction, or the measured task frame is turned")
    return out


def compare_grids(measured: GridData, model: GridData) -> GridComparison:
    """Hold ``model`` (a simulated trial set) against ``measured``, condition by condition."""
    me, w1 = condition_errors(measured)
    pr, w2 = condition_errors(model)
    cells = me.merge(pr, on=KEYS, suffixes=("_meas", "_pred"))
    warnings = [f"measured: {w}" for w in w1] + [f"model: {w}" for w in w2]
    missing = len(me) - len(cells)
    if missing:
        warnings.append(f"{missing} measured condition(s) have no simulated counterpart (left out)")
    if cells.empty:
        raise DataError(f"{model.source or 'model'} shares no condition (pitch, length, speed) with "
                        f"{measured.source or 'the measured run'}")
    out = cells[KEYS].copy()
    for m in ("point95", "tube95"):
        out[f"meas_{m}_m"] = cells[f"{m}_m_meas"]
        out[f"pred_{m}_m"] = cells[f"{m}_m_pred"]
    out["meas_spread_m"] = cells["spread_m_meas"]
    out["ratio"] = out["pred_point95_m"] / out["meas_point95_m"]
    out["log_ratio"] = np.log(out["ratio"])
    out["tube95_ratio"] = out["pred_tube95_m"] / out["meas_tube95_m"]
    fm, w3 = grid_features(measured)
    fp, w4 = grid_features(model)
    warnings += w3 + w4
    if len(fm) and len(fp):
        out = out.merge(fm.rename(columns={f: f"meas_{f}" for f in FEATURES}), on=KEYS, how="left")
        out = out.merge(fp.rename(columns={f: f"pred_{f}" for f in FEATURES}), on=KEYS, how="left")
    out = out.reindex(out["log_ratio"].abs().sort_values(ascending=False).index).reset_index(drop=True)
    return GridComparison(out, findings(out), warnings, measured.source, model.source,
                          {"measured": measured.time_basis, "model": model.time_basis})


# --------------------------------------------------------------------------- a truth on the run's conditions

def truth_laps(truth, spec=None) -> int | None:
    """The laps a truth's own runs go round (``[experiment] laps``), where no spec says otherwise: what
    compare-grid, fit-plant and pick-speed --truth simulate it with, to compare it with the grid it was
    fitted on (None: the spec's ``[path] laps``)."""
    from ..drivers.sim.truth import load_truth

    return None if spec is not None else getattr(load_truth(truth), "laps", None)


def simulate_conditions(truth, conditions: pd.DataFrame, repetitions: int = 2, seed: int = 0, spec=None,
                        robot_file=None, model_file=None, laps: int | None = None,
                        drive: bool = False) -> GridData:
    """Simulate ``truth`` (file, ``Truth`` or None) on the (pitch, length, speed) rows of ``conditions``.

    In memory, serially, through the same runner chunks as ``run-grid`` (so the numbers are
    those ``run-grid --truth`` would write for these trials with this seed). Conditions with
    a ``board_wrist_deg`` ("a,b,c", from an import mapping's case: how that experiment's board
    faced the camera) are simulated with that wrist instead of the spec's ``[path] wrist_deg``.
    ``laps`` (e.g. ``truth_laps(truth, spec)``): continuous laps per trial instead of the spec's.
    ``drive``: a truth that names the speeds its grid's laps really ran (``[experiment.drive_speed_mm_s]``,
    written by fit-plant from the measured laps) drives each condition at that speed (``driven_speed``)
    and labels its trials with the commanded one (the driven speed in ``drive_speed_mm_s``): the
    corners then force the modes at the rate the robot's did (compare-grid, fit-plant, pick-speed --truth;
    design-grid's rival truths share the spec's commanded speeds, as they share its laps).
    """
    import copy

    from ..drivers.sim.truth import driven_speed, load_truth
    from ..experiments.grid import GridSpec, REFERENCE_ID, RunContext
    spec = GridSpec.load(DEFAULT_GRID) if spec is None else (GridSpec.load(spec) if not isinstance(spec, GridSpec)
                                                               else spec)
    tr = load_truth(truth)
    cols = KEYS + (["board_wrist_deg"] if "board_wrist_deg" in conditions else [])
    cond_all = conditions[cols].drop_duplicates(subset=KEYS)
    boards = cond_all["board_wrist_deg"].fillna("").astype(str) if "board_wrist_deg" in cond_all else \
        pd.Series("", index=cond_all.index)
    from .simcluster import run_chunks  # here, or on the Dask cluster fit-plant --scheduler opened

    drive = tr.drive_speeds if drive else None
    # with driven speeds, one grid per (board, pitch): each pitch's commanded speeds run at its own driven ones
    group = boards + ("|" + cond_all["pitch_deg"].astype(float).map("{:g}".format) if drive else "")
    rows, samples = [], []
    for key in sorted(group.unique()):
        board = key.partition("|")[0]
        cond = cond_all.loc[group == key, KEYS].astype(float)
        label = {}   # driven speed → commanded
        if drive:
            p = float(cond["pitch_deg"].iloc[0])
            driven = [round(driven_speed(drive, p, v), 6) for v in cond["speed_mm_s"]]
            label = dict(zip(driven, cond["speed_mm_s"]))
            cond = cond.assign(speed_mm_s=driven)
        raw = copy.deepcopy(spec.raw)
        if laps:   # e.g. a twin's runs: as many continuous laps as the grid it was fitted on
            raw.setdefault("path", {})["laps"] = int(laps)
        if board:
            raw.setdefault("path", {})["wrist_deg"] = [float(w) for w in board.split(",")]
        raw["grid"]["pitch_deg"] = sorted(cond["pitch_deg"].unique().tolist())
        raw["grid"]["length_m"] = sorted(cond["length_m"].unique().tolist())
        raw["grid"]["speed_mm_s"] = sorted(cond["speed_mm_s"].unique().tolist())
        raw["grid"]["repetitions"] = int(repetitions)
        gs = GridSpec.from_dict(raw, spec.source)
        want = {tuple(np.round(r, 9)) for r in cond.to_numpy(float)}
        todo = [t for t in gs.trials(seed)
                if (round(t.pitch_deg, 9), round(t.length_m, 9), round(t.speed_mm_s, 9)) in want]
        ctx = RunContext(spec=raw, spec_source=spec.source, backend="sim",
                         robot_file=str(robot_file) if robot_file else None,
                         model_file=str(model_file) if model_file else None, backend_options=(("truth", tr),))
        for done in run_chunks(ctx, gs.chunks(todo)):
            for row, s in done:
                if label:
                    row = {**row, "speed_mm_s": label[round(row["speed_mm_s"], 6)],
                           "drive_speed_mm_s": row["speed_mm_s"]}
                if board:
                    row = {**row, "board_wrist_deg": board}   # the run says how its board faced the camera
                rows.append(row)
                s = s[["t_s", "x_m", "y_m", "z_m"]].copy()
                s.insert(0, "trial_id", row["trial_id"])
                samples.append(s)
    trials = pd.DataFrame(rows)
    return GridData(trials, pd.concat(samples, ignore_index=True), {REFERENCE_ID: gs.reference_points()},
                    str(getattr(tr, "source", "") or "default truth"), "timestamps")


# --------------------------------------------------------------------------- figure

def plot_grid_comparison(cmp: GridComparison, out_dir, stem: str = "compare_grid") -> list:
    """Per pitch: measured, predicted (point95, mm) and the ratio map; one PNG each."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    from ..io import atomic_path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for p, g in cmp.cells.groupby("pitch_deg"):
        Ls, Ss = sorted(g["length_m"].unique()), sorted(g["speed_mm_s"].unique())
        grids = {k: np.full((len(Ls), len(Ss)), np.nan) for k in ("meas", "pred", "ratio")}
        for r in g.itertuples():
            i, j = Ls.index(r.length_m), Ss.index(r.speed_mm_s)
            grids["meas"][i, j] = r.meas_point95_m * 1000
            grids["pred"][i, j] = r.pred_point95_m * 1000
            grids["ratio"][i, j] = r.ratio
        fig, axs = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
        vmax = np.nanmax([grids["meas"], grids["pred"]])
        for ax, key, title in ((axs[0], "meas", "measured point95 (mm)"), (axs[1], "pred", "model point95 (mm)"),
                               (axs[2], "ratio", "model / measured")):
            if key == "ratio":
                lr = np.log(grids["ratio"])
                lim = max(float(np.nanmax(np.abs(lr))), 0.05)
                im = ax.imshow(lr, origin="lower", cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -lim, lim), aspect="auto")
                text = grids["ratio"]
                fmt = "×{:.2f}"
            else:
                im = ax.imshow(grids[key], origin="lower", cmap="viridis", vmin=0, vmax=vmax, aspect="auto")
                text = grids[key]
                fmt = "{:.1f}"
            for i in range(len(Ls)):
                for j in range(len(Ss)):
                    if np.isfinite(text[i, j]):
                        ax.text(j, i, fmt.format(text[i, j]), ha="center", va="center", fontsize=8,
                                color="k" if key == "ratio" else "w")
            ax.set_xticks(range(len(Ss)), [f"{s:g}" for s in Ss])
            ax.set_yticks(range(len(Ls)), [f"{L:g}" for L in Ls])
            ax.set_xlabel("speed (mm/s)")
            ax.set_ylabel("boom length (m)")
            ax.set_title(title)
            fig.colorbar(im, ax=ax, shrink=0.8)
        fig.suptitle(f"pitch {p:g}°: {cmp.model_source} against {cmp.measured_source}", fontsize=9)
        path = out_dir / f"{stem}_pitch{p:g}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
        plt.close(fig)
        paths.append(path)
    return paths
