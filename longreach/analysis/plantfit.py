"""Identify the simulated plant from measured trials: fit-plant.

The plant's parameters (``drivers/sim/dynamics.py``: named effects, each parameter
with unit and bounds) are fitted by *simulating* the measured conditions and
comparing task errors, the way a user decides: residuals are, per condition,
``log(predicted point95 / measured point95)`` plus, with a smaller weight, the
log-ratios of two trajectory features that a clock-free measurement gives (the
corner-cut lag and the oscillation amplitude about the path, see ``gridcompare``).

* The simulation uses common random numbers (one run seed, a reduced number of
  repetitions per condition), so the objective is a deterministic function of the
  parameters and finite differences are meaningful.
* Each parameter is fitted on its bounds mapped to [0, 1]: one coordinate pass over a
  coarse grid (``scan`` points per parameter; corners excite modes whose ringing
  interferes, so the objective has local minima), then ``scipy.optimize.least_squares``
  (dogbox, forward differences of 5 % of the range: a simulated lap is not smooth at
  the scale of round-off).
* 95 % intervals from the local sensitivity: cov = s²·(JᵀJ)⁻¹ with s² = RSS/(n − k);
  a parameter the data do not constrain gets an interval reaching its bounds and a
  warning.
* Stepwise selection (``select_effects``): from a base set, each candidate effect's
  parameters are fitted with the rest held, ΔBIC = n·ln(RSS₁/RSS₀) + Δk·ln n; the
  best candidate with ΔBIC < −2 is added and everything refitted, until none helps.
* Cross-validation (``hold_out``): fit on every pitch but one, predict that pitch.
"""

from __future__ import annotations

import copy
import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError
from .gridcompare import (FEATURES, KEYS, GridData, compare_grids, condition_errors, grid_features, truth_laps,
                          monotone_agreement, simulate_conditions)

log = logging.getLogger(__name__)

# what fit-plant fits when nothing is named: the calibrated pieces of the hand-tuned plant
# and the mechanism the paper's discussion names for error growing with length
DEFAULT_PARAMS = ("base_disturbance.level_m_s2", "base_disturbance.vertical_gain", "blossoming.beta",
                  "camera_latency.latency_s", "shoulder_spring.compliance_rad_Nm")
CANDIDATES = {
    "shoulder_spring": ("shoulder_spring.compliance_rad_Nm", "shoulder_spring.zeta"),
    "shoulder_backlash": ("shoulder_backlash.play_rad",),
    "damping_length": ("damping_length.exponent",),
    "servo_lag": ("servo_lag.pitch_s", "servo_lag.boom_s"),
    "camera_latency": ("camera_latency.latency_s",),
    "vertical_destabilisation": ("vertical_destabilisation.stiffness_k", "vertical_destabilisation.damping_loss"),
}
FEATURE_WEIGHT = 0.3
FIT_FEATURES = ("lag_s", "osc_amp_m")
DIFF_STEP = 0.05


def _param(key: str):
    from ..drivers.sim.dynamics import get
    from . import plantfit_controller as ctl

    if ctl.is_controller(key):
        return ctl.param(key)
    name, _, pname = key.partition(".")
    if not pname:
        raise ConfigError(f"plant parameter '{key}' must be EFFECT.PARAM (e.g. shoulder_spring.compliance_rad_Nm)")
    return get(name).param(pname)


def current_values(truth, keys, spec=None) -> dict:
    from ..drivers.sim.dynamics import get
    from . import plantfit_controller as ctl

    out = {}
    for key in keys:
        if ctl.is_controller(key):
            out[key] = ctl.current(spec, key, truth)
            continue
        name, _, pname = key.partition(".")
        out[key] = get(name).values(truth.plant)[pname]
    return out


def with_values(truth, values: dict):
    """``truth`` with the plant values set (controller values, ``controller.*``, go to the spec)."""
    from ..drivers.sim.dynamics import set_params

    plant = {k: v for k, v in values.items() if not k.startswith("controller.")}
    return replace(truth, plant=set_params(truth.plant, plant)) if plant else truth


@dataclass
class Target:
    """What is fitted: the measured conditions' task errors and features."""

    data: GridData
    cells: pd.DataFrame  # KEYS, point95_m, + FIT_FEATURES

    @classmethod
    def from_data(cls, data: GridData) -> "Target":
        ce, _ = condition_errors(data)
        fe, _ = grid_features(data)
        base = ce[KEYS + ["point95_m", "spread_m", "n_trials"]]
        cells = base.merge(fe[KEYS + list(FIT_FEATURES)], on=KEYS, how="left") if len(fe) else \
            base.assign(**{f: np.nan for f in FIT_FEATURES})
        cells = cells[np.isfinite(cells["point95_m"]) & (cells["point95_m"] > 0)].reset_index(drop=True)
        if "board_wrist_deg" in data.trials:  # how each experiment's board faced the camera (import mapping)
            board = data.trials[KEYS + ["board_wrist_deg"]].drop_duplicates(subset=KEYS).copy()
            board[KEYS] = board[KEYS].astype(float)
            cells = cells.astype({k: float for k in KEYS}).merge(board, on=KEYS, how="left")
        if cells.empty:
            raise DataError(f"{data.source}: no condition with a task error to fit")
        return cls(data, cells)

    def boards(self) -> dict:
        """{pitch: [wrist deg ×3]} of the conditions whose board the import mapping named."""
        if "board_wrist_deg" not in self.cells:
            return {}
        out = {}
        for p, b in self.cells[["pitch_deg", "board_wrist_deg"]].drop_duplicates().itertuples(index=False):
            if isinstance(b, str) and b:
                out[float(p)] = [float(w) for w in b.split(",")]
        return out

    def drive_speeds(self) -> dict | None:
        """The speeds the measured laps really ran, per pitch and commanded speed (the median
        ``lap_speed_mm_s`` of the full laps an import measured), as ``[experiment.drive_speed_mm_s]``
        holds them; None when the trials carry no lap speeds (a simulated run) or a pitch lacks a speed."""
        t = self.data.trials
        if "lap_speed_mm_s" not in t:
            return None
        t = t[np.isfinite(pd.to_numeric(t["lap_speed_mm_s"], errors="coerce"))]
        commanded = sorted(float(v) for v in self.cells["speed_mm_s"].unique())
        table = {}
        for p in sorted(float(x) for x in self.cells["pitch_deg"].unique()):
            sub = t[np.isclose(t["pitch_deg"].astype(float), p)]
            med = sub.groupby(sub["speed_mm_s"].astype(float))["lap_speed_mm_s"].median()
            if not all(v in med.index for v in commanded):
                return None
            table[p] = [round(float(med[v]), 2) for v in commanded]
        ok = all(np.all(np.diff(v) > 0) for v in table.values()) and len(commanded) > 0
        return {"commanded": commanded, "pitch": table} if ok and table else None

    def driven(self, truth):
        """``truth`` driving each condition at the speed its measured laps ran (``drive_speeds``): the
        corners force the modes at the robot's rate, not at the commanded label's. Trials without lap speeds
        (a simulated run) ran at their commanded speeds: a table the truth carries is dropped."""
        d = self.drive_speeds()
        exp = {k: v for k, v in truth.experiment.items() if k != "drive_speed_mm_s"}
        if d is not None:
            exp["drive_speed_mm_s"] = d
        return truth if exp == truth.experiment else replace(truth, experiment=exp)

    def subset(self, pitches) -> "Target":
        keep = np.isin(self.cells["pitch_deg"].round(6), np.round(np.asarray(pitches, float), 6))
        tr = self.data.trials[np.isin(self.data.trials["pitch_deg"].astype(float).round(6),
                                      np.round(np.asarray(pitches, float), 6))]
        return Target(replace(self.data, trials=tr), self.cells[keep].reset_index(drop=True))


@dataclass
class Simulator:
    """Simulates a truth on a target's conditions (common random numbers) and scores it."""

    target: Target
    repetitions: int = 1
    seed: int = 0
    spec: object = None
    feature_weight: float = FEATURE_WEIGHT
    n_evals: int = 0

    def predict(self, truth, spec=None) -> pd.DataFrame:
        self.n_evals += 1
        spec = self.spec if spec is None else spec
        from ..drivers.sim.truth import load_truth
        truth = self.target.driven(load_truth(truth))
        sim = simulate_conditions(truth, self.target.cells, repetitions=self.repetitions, seed=self.seed,
                                  spec=spec, laps=truth_laps(truth, spec), drive=True)
        bad = sim.trials["status"].astype(str) == "failed"
        if bad.any():
            log.info("fit-plant: %d simulated trial(s) failed (%s)", int(bad.sum()),
                     "; ".join(sim.trials.loc[bad, "reason"].astype(str).unique()[:3]))
        if bad.all():  # every trial diverged: no task error at all, a large miss everywhere
            return self.target.cells[KEYS].assign(point95_m=np.nan, tube95_m=np.nan, **{f: np.nan for f in FEATURES})
        ce, _ = condition_errors(sim)
        fe, _ = grid_features(sim)
        out = ce[KEYS + ["point95_m", "tube95_m", "spread_m", "n_trials"]].merge(fe[KEYS + list(FEATURES)], on=KEYS,
                                                                                 how="left")
        return out

    def residuals(self, truth, spec=None) -> tuple[np.ndarray, pd.DataFrame]:
        pred = self.predict(truth, spec)
        m = self.target.cells.merge(pred, on=KEYS, suffixes=("_meas", "_pred"), how="left")
        r = [np.log(np.clip(m["point95_m_pred"].to_numpy(float), 1e-5, None) / m["point95_m_meas"].to_numpy(float))]
        for f in FIT_FEATURES:
            a, b = m[f"{f}_pred"].to_numpy(float), m[f"{f}_meas"].to_numpy(float)
            ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
            rf = np.zeros(len(m))
            rf[ok] = np.log(a[ok] / b[ok])
            r.append(self.feature_weight * rf)
        r = np.concatenate(r)
        r[~np.isfinite(r)] = 3.0  # a failed (diverged) condition: a large, finite miss
        return r, m


@dataclass
class PlantFit:
    """A fitted plant: values with 95 % intervals, the fit's statistics and its predictions."""

    truth: object
    values: dict
    ci95: dict
    start: dict
    n: int
    k: int
    rss: float
    cells: pd.DataFrame  # per condition: KEYS, meas/pred point95, ratio, log_ratio
    n_evals: int
    warnings: list = field(default_factory=list)
    steps: list = field(default_factory=list)  # stepwise selection log
    jac: np.ndarray | None = None  # d residual / d parameter value at the optimum (columns in ``values`` order)
    boards: dict = field(default_factory=dict)  # pitch → wrist (deg) of the fitted grid's boards ([experiment])
    spec: object = None  # the grid spec with fitted controller values (``controller.*``), else None
    laps: int | None = None  # continuous laps per trial of the spec the fit simulated ([experiment] laps)

    @property
    def bic(self) -> float:
        return self.n * math.log(max(self.rss, 1e-300) / self.n) + self.k * math.log(self.n)

    @property
    def effects(self) -> list:
        return sorted({k.partition(".")[0] for k in self.values})

    def summary(self) -> dict:
        c = self.cells
        lr = c["log_ratio"].to_numpy(float)
        return {"n_cells": int(len(c)), "within_25pct": int((np.abs(c["ratio"] - 1) <= 0.25).sum()),
                "within_35pct": int((np.abs(c["ratio"] - 1) <= 0.35).sum()),
                "log_ratio_rms": float(np.sqrt(np.mean(lr ** 2))),
                "monotone": monotone_agreement(c), "adequacy": adequacy(c)}

    def to_dict(self) -> dict:
        params = {}
        for key, v in self.values.items():
            p = _param(key)
            params[key] = {"value": v, "unit": p.unit, "ci95": list(self.ci95[key]), "start": self.start.get(key)}
        return {"params": params, "effects": self.effects, "n": self.n, "k": self.k, "rss": self.rss,
                "bic": self.bic, "n_simulations": self.n_evals, "summary": self.summary(),
                "warnings": self.warnings, "steps": self.steps, "conditions": self.cells.to_dict("records")}


def _cells(m: pd.DataFrame) -> pd.DataFrame:
    out = m[KEYS].copy()
    out["meas_point95_m"] = m["point95_m_meas"]
    out["pred_point95_m"] = m["point95_m_pred"]
    out["ratio"] = out["pred_point95_m"] / out["meas_point95_m"]
    out["log_ratio"] = np.log(out["ratio"])
    out["noise_log"] = _noise_log(m)
    return out


def _noise_log(m: pd.DataFrame) -> np.ndarray:
    """Per condition, the log-ratio's standard error from repetition alone: the trial-to-trial
    spread of the measured and the simulated task error over √(number of trials), relative."""
    out = np.zeros(len(m))
    for side in ("meas", "pred"):
        if f"spread_m_{side}" not in m:
            continue
        cv = m[f"spread_m_{side}"].to_numpy(float) / m[f"point95_m_{side}"].to_numpy(float)
        n = m[f"n_trials_{side}"].to_numpy(float)
        pooled = np.nanmedian(cv) if np.isfinite(cv).any() else 0.0   # one trial: the pooled spread
        cv = np.where(np.isfinite(cv), cv, pooled)
        out += cv ** 2 / np.clip(np.nan_to_num(n, nan=1.0), 1.0, None)
    return np.sqrt(out)


ADEQUATE_FACTOR = 2.0  # log-ratio RMS beyond this many times the repetition noise: the model misses something


def adequacy(cells: pd.DataFrame) -> dict:
    """Is what is left after the fit repetition noise? The fitted log-ratios against their standard
    errors (chi-square per cell) and the structure ``compare-grid`` names (trends along length,
    speed, pitch). A fit that leaves structure or misses by more than ``ADEQUATE_FACTOR`` × its
    noise is no confident answer: the model still lacks a mechanism."""
    from .gridcompare import findings as grid_findings

    lr = cells["log_ratio"].to_numpy(float)
    ok = np.isfinite(lr)
    noise = cells.get("noise_log", pd.Series(np.zeros(len(cells)))).to_numpy(float)
    rms = float(np.sqrt(np.mean(lr[ok] ** 2))) if ok.any() else math.inf
    noise_rms = float(np.sqrt(np.mean(noise[ok] ** 2))) if ok.any() else 0.0
    trends = [f for f in grid_findings(cells[ok].reset_index(drop=True)) if "(t = " in f] if ok.sum() >= 4 else []
    adequate = bool(ok.all() and rms <= ADEQUATE_FACTOR * max(noise_rms, 0.02) and not trends)
    if adequate:
        text = (f"adequate: the fitted log-ratio RMS {rms:.3f} is within {ADEQUATE_FACTOR:g}× the repetition "
                f"noise ({noise_rms:.3f})")
    else:
        why = [f"log-ratio RMS {rms:.3f} against a repetition noise of {noise_rms:.3f}"]
        if not ok.all():
            why.append(f"{int((~ok).sum())} condition(s) diverged")
        why += trends
        text = ("the model is still inadequate (a mechanism is missing or wrong; do not trust the fitted values "
                "as physics): " + "; ".join(why))
    return {"adequate": adequate, "log_ratio_rms": rms, "noise_log_rms": noise_rms, "statement": text}


def _coarse_scan(fun, x0, params, scan, scan_passes, scan_keys):
    """One coordinate pass per ``scan_passes`` over ``scan`` points of each (named) parameter
    on [0, 1]: a simulated lap responds to a mode's frequency with interference between
    corners, so the objective has local minima; this picks the basin."""
    x0 = x0.copy()
    for _ in range(max(0, int(scan_passes))):
        for i in range(len(x0)):
            if scan_keys is not None and params[i] not in scan_keys:
                continue  # only the named parameters get the coarse pass (the rest start near their fit)
            best = (float(fun(x0) @ fun(x0)), x0[i])
            for g in np.linspace(0.0, 1.0, int(scan)):
                xi = x0.copy()
                xi[i] = g
                c = float(fun(xi) @ fun(xi))
                if c < best[0]:
                    best = (c, g)
            x0[i] = best[1]
    return x0


def _intervals(J, rss, n, params, vals, lo, hi):
    """95 % intervals from the local sensitivity, cov = s²·(JᵀJ)⁻¹ (J: d residual / d value),
    clipped to the bounds; a parameter whose interval spans its bounds is named."""
    k = len(params)
    warnings, ci = [], {}
    try:
        cov = np.linalg.pinv(J.T @ J) * rss / max(n - k, 1)
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        sd = np.full(k, np.inf)
    for i, key in enumerate(params):
        a, b = vals[key] - 1.96 * sd[i], vals[key] + 1.96 * sd[i]
        ci[key] = (max(a, lo[i]), min(b, hi[i]))
        if not np.isfinite(sd[i]) or (a <= lo[i] and b >= hi[i]):
            warnings.append(f"{key}: not constrained by these data (its 95 % interval spans its bounds)")
    return ci, warnings


def fit_plant(target: Target, truth, params, repetitions: int = 1, seed: int = 0, spec=None,
              max_evals: int = 60, feature_weight: float = FEATURE_WEIGHT, fixed: dict | None = None,
              scan: int = 5, scan_passes: int = 1, scan_keys=None) -> PlantFit:
    """Least-squares fit of ``params`` ("effect.param") of ``truth`` to ``target``; see the module."""
    from scipy.optimize import least_squares

    from ..drivers.sim.dynamics import plausibility_warnings
    from ..drivers.sim.truth import load_truth
    from . import plantfit_controller as ctl

    truth = target.driven(load_truth(truth))   # the fitted truth keeps the measured laps' speeds
    if fixed:
        truth = with_values(truth, fixed)
    params = list(dict.fromkeys(params))
    if not params:
        raise ConfigError("fit-plant: no parameter to fit")
    specs = [_param(k) for k in params]
    lo = np.array([p.lower for p in specs])
    hi = np.array([p.upper for p in specs])
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise ConfigError("fit-plant: every fitted parameter needs finite bounds")
    start = current_values(truth, params, spec)
    has_ctl = any(ctl.is_controller(k) for k in params)
    x0 = np.clip((np.array([start[k] for k in params]) - lo) / (hi - lo), 0.0, 1.0)
    sim = Simulator(target, repetitions, seed, spec, feature_weight)
    cache: dict = {}

    def values_of(x):
        return {k: float(lo[i] + (hi[i] - lo[i]) * x[i]) for i, k in enumerate(params)}

    def fun(x):
        key = tuple(np.round(x, 12))
        if key not in cache:
            v = values_of(x)
            cache[key] = sim.residuals(with_values(truth, v), ctl.spec_with(spec, v) if has_ctl else None)
            log.info("fit-plant: eval %d, cost %.4f at %s", sim.n_evals, float(cache[key][0] @ cache[key][0]),
                     {k: f"{v:.4g}" for k, v in values_of(x).items()})
        return cache[key][0]

    def jac(x):
        # forward differences of a fixed share of each range (scipy's relative steps vanish at
        # a zero start, where an absent effect begins), stepping inward at an upper bound
        f0 = fun(x)
        J = np.empty((len(f0), len(x)))
        for i in range(len(x)):
            h = DIFF_STEP if x[i] + DIFF_STEP <= 1.0 else -DIFF_STEP
            xi = x.copy()
            xi[i] += h
            J[:, i] = (fun(xi) - f0) / h
        return J

    x0 = _coarse_scan(fun, x0, params, scan, scan_passes, scan_keys)
    res = least_squares(fun, x0, jac=jac, bounds=(0.0, 1.0), method="dogbox", max_nfev=max_evals, x_scale=1.0,
                        xtol=1e-3, ftol=1e-3)
    x = res.x
    fun(x)
    r, m = cache[tuple(np.round(x, 12))]
    n, k = len(r), len(params)
    rss = float(r @ r)
    vals = values_of(x)
    jac_values = res.jac * (hi - lo)[None, :] ** -1
    ci, warnings = _intervals(jac_values, rss, n, params, vals, lo, hi)
    warnings += plausibility_warnings({k: v for k, v in vals.items() if not ctl.is_controller(k)})
    warnings += ctl.plausibility_warnings(vals)
    fitted = with_values(truth, vals)
    cells = _cells(m)
    verdict = adequacy(cells)
    if not verdict["adequate"]:
        warnings.append(verdict["statement"])
    return PlantFit(fitted, vals, ci, start, n, k, rss, cells, sim.n_evals, warnings, jac=jac_values,
                    spec=ctl.spec_with(spec, vals) if has_ctl else None, boards=target.boards(),
                    laps=_spec_laps(spec, truth))


def _spec_laps(spec, truth) -> int:
    """Laps per trial the fit simulated: the spec's, or without one the truth's own (simulate_conditions)."""
    from ..experiments.grid import GridSpec

    if spec is None:
        return int(getattr(truth, "laps", None) or 1)
    gs = spec if isinstance(spec, GridSpec) else GridSpec.load(spec)
    return int(gs.path.get("laps", 1))


def predict(target: Target, truth, repetitions: int = 1, seed: int = 0, spec=None) -> pd.DataFrame:
    """Per condition: measured and predicted point95 of ``truth`` on ``target``'s conditions."""
    _, m = Simulator(target, repetitions, seed, spec).residuals(truth)
    return _cells(m)


def select_effects(target: Target, truth, base, candidates=None, repetitions: int = 1, seed: int = 0, spec=None,
                   max_evals: int = 40, max_steps: int = 2, **fit_options) -> PlantFit:
    """Forward stepwise selection by ΔBIC: base parameters, then the candidate effects that help; warns
    where the data do not decide (``plantfit_select``: near ties, confounded sensitivities and estimates)."""
    from . import plantfit_select as sel

    notes: list[str] = []
    cands = dict(CANDIDATES if candidates is None else candidates)
    fit = fit_plant(target, truth, base, repetitions, seed, spec, max_evals, **fit_options)
    steps = [{"step": 0, "effects": fit.effects, "bic": fit.bic, "rss": fit.rss, "k": fit.k}]
    chosen = list(base)
    for step in range(1, max_steps + 1):
        trials = []
        for name, keys in cands.items():
            new = [k for k in keys if k not in chosen]
            if not new:
                continue
            # the candidate's own parameters with the rest held at the current fit: cheap and honest about ΔBIC
            f = fit_plant(target, fit.truth, new, repetitions, seed, spec, max(2, max_evals // 3), **fit_options)
            dbic = fit.n * math.log(max(f.rss, 1e-300) / max(fit.rss, 1e-300)) + len(new) * math.log(fit.n)
            trials.append((dbic, name, new, f))
            log.info("fit-plant: candidate %s ΔBIC %.1f", name, dbic)
        if not trials:
            break
        trials.sort(key=lambda t: t[0])
        steps.append({"step": step, "candidates": {t[1]: t[0] for t in trials}})
        notes += sel.tie_warnings(step, [(t[0], t[1]) for t in trials])
        notes += sel.sensitivity_warnings(step, list(fit.values), fit.jac, [(t[1], t[2], t[3].jac) for t in trials])
        dbic, name, new, f = trials[0]
        if dbic >= -2.0:
            steps[-1]["added"] = None
            break
        steps[-1]["added"] = name
        chosen += new
        fit = fit_plant(target, f.truth, chosen, repetitions, seed, spec, max_evals, **dict(fit_options, scan_passes=0))
        steps[-1]["bic"] = fit.bic
    fit.steps = steps
    notes += sel.correlated_estimates(list(fit.values), fit.jac)
    fit.warnings += [w for w in dict.fromkeys(notes) if w not in fit.warnings]
    return fit


def hold_out(target: Target, truth, params, pitch: float, repetitions: int = 1, seed: int = 0, spec=None,
             max_evals: int = 60, **fit_options) -> tuple[PlantFit, pd.DataFrame]:
    """Fit on every pitch but ``pitch``; predict ``pitch`` with the fitted plant."""
    pitches = sorted(target.cells["pitch_deg"].unique())
    if not np.any(np.isclose(pitches, pitch)):
        raise DataError(f"hold-out pitch {pitch:g}° is not in the measured run (it has {pitches})")
    rest = [p for p in pitches if not np.isclose(p, pitch)]
    if not rest:
        raise DataError("cross-validation needs at least two pitches in the measured run")
    fit = fit_plant(target.subset(rest), truth, params, repetitions, seed, spec, max_evals, **fit_options)
    return fit, predict(target.subset([pitch]), fit.truth, repetitions, seed, fit.spec or spec)


def truth_table(fit: PlantFit, base_file=None, extra: dict | None = None) -> dict:
    """The truth file's content: the base truth's tables, [plant.effects] with the fitted values."""
    from ..drivers.sim.dynamics import get
    from ..io import load_toml

    data = copy.deepcopy(load_toml(base_file)) if base_file else {}
    plant = data.setdefault("plant", {})
    eff = plant.setdefault("effects", {})
    for key, v in fit.values.items():
        name, _, pname = key.partition(".")
        if name == "controller":   # a setting of the experiment: it travels with the truth (run-grid uses it
            # unless a spec's [controller] sets it) and goes to the grid spec's [controller] (save_truth)
            data.setdefault("experiment", {}).setdefault("controller", {})[pname] = float(v)
            continue
        eff.setdefault(name, {})[pname] = float(v)
        # a field the base file sets directly would fight the effect table: the fitted value wins
        fname, idx = get(name).fields[pname]
        if fname in plant and idx is None:
            del plant[fname]
    if fit.boards:   # the boards of the grid it was fitted on (pick-speed --truth builds the twin's map on them)
        data.setdefault("experiment", {})["boards"] = {f"{p:g}": list(w) for p, w in sorted(fit.boards.items())}
    if fit.laps and fit.laps > 1:   # its runs were that many continuous laps (a resonance builds up over them)
        data.setdefault("experiment", {})["laps"] = int(fit.laps)
    drive = getattr(fit.truth, "drive_speeds", None)
    data.get("experiment", {}).pop("drive_speed_mm_s", None)
    if drive:   # the speeds its grid's laps really ran (the corners' forcing rate): compare-grid, pick-speed
        data.setdefault("experiment", {})["drive_speed_mm_s"] = {
            "commanded": list(drive[0]), **{f"{p:g}": list(v) for p, v in sorted(drive[1].items())}}
    # how far its errors are off on the grid it was fitted on: pick-speed --truth's s* uncertainty
    data.setdefault("experiment", {})["log_ratio_rms"] = round(float(fit.summary()["log_ratio_rms"]), 4)
    return data


def save_truth(path, fit: PlantFit, base_file=None, data_file=None, note: str = "") -> None:
    """Write the fitted truth file and append a version to its history (``analysis/history``)."""
    from types import SimpleNamespace

    from ..io import save_toml
    from .history import append_history

    save_toml(path, truth_table(fit, base_file),
              header="longreach fit-plant: a truth file (the simulated plant fitted to measured trials); SI units\n"
                     f"fitted: {', '.join(fit.values)}; log-ratio RMS {fit.summary()['log_ratio_rms']:.3f}"
                     + "".join(f"\nwith the grid spec's [controller] {k.partition('.')[2]} = {v:.4g} (run-grid/"
                               f"compare-grid --spec)" for k, v in fit.values.items() if k.startswith("controller.")))
    model = SimpleNamespace(kind="plant", effects=fit.effects,
                            describe=lambda: {k: {"value": v} for k, v in fit.values.items()},
                            ci95={k: list(v) for k, v in fit.ci95.items()})
    res = SimpleNamespace(model=model, n=fit.n, k=fit.k, rms=fit.summary()["log_ratio_rms"], bic=fit.bic)
    append_history(path, res, data_file, command="fit-plant", note=note, rms_unit="log")
