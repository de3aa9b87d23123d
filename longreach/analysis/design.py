"""Which measurement next: plan the deflection readings that separate rival models.

When ``diagnose`` finds several effect sets that explain the data almost equally well
(within ΔBIC 10), more of the same readings will not decide between them: the rivals
were fitted to agree there. This module proposes *where* to measure next.

Rivals: the model ``diagnose`` selects and every model that swaps one of its effects
for another candidate, fitted under the same physical constraints, kept when plausible
and within ΔBIC 10 of the best (or the effects the user names with ``between``).

Criterion: T-optimal design for model discrimination (Atkinson & Fedorov 1975), with
the expected ΔBIC as the score. If rival A is true, a new reading at x is
f_A(x) + noise, and rival B, refitted to old + new data, misses it by what its
parameters cannot absorb. Linearised about B's current fit (Jacobian J on the new
points, information M = J_oldᵀJ_old/σ² of the old data), B's extra squared error is

    χ²_extra = min_δ δᵀMδ + ‖d − Jδ‖² = dᵀ(I + J M⁻¹ Jᵀ)⁻¹ d,   d = (f_A − f_B)/σ

(refit-aware: a difference that B's EI or offset can soak up earns nothing; without
the refit this is the plain Σ(f_A − f_B)²/σ²). The expected BIC of B minus that of A
on the augmented data follows from the residual sums (n log RSS_B/RSS_A + Δk log n),
so the data already in hand count too. Either rival may be the truth, so every ordered
pair is scored; points are added greedily to maximise the sum over pairs of
min(ΔBIC, 10) — a soft maximin: a pair counts until it is decided, and a pair that no
reading within the limits can separate does not freeze the plan. The reported figure
is the worst pair's. Each grid point is used once (a plan repeats no condition). The first N of the greedy sequence is the plan for N, so
the smallest N whose worst-pair expected ΔBIC reaches 10 is read off the same run.

Noise σ: the best rival's residual RMS (n − k degrees of freedom), floored at the
data's reading resolution's rounding noise (step/√12: whole-mm readings are never
better than 0.29 mm).

Limits (where the plan may go): cantilever lengths from the robot's d3 range minus
the part the deployer swallows (``boom_length_offset_m``), pitches as asked (0 by
default, within the robot's pitch range), loads from 0 to a maximum (default: the
largest load in the data), and at each length no more load than bends the boom (by
the best rival) to the largest deflection/length ratio the data reached: linear beam
theory holds there, and it is a load the experimenter already dared.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..calibration.fit import FitResult
from ..errors import ConfigError, DataError, FitError
from ..physics.model import BoomModel
from .diagnose import DELTA_BIC, constrained_fit, diagnose
from .measurements import Measurements, measurements_from_frame, read_measurements

log = logging.getLogger(__name__)

PLAN_COLUMNS = ("length_m", "load_n", "pitch_deg")
PLAN_UNITS = {"length_m": "m", "load_n": "N", "pitch_deg": "deg"}
TARGET_DELTA_BIC = DELTA_BIC
GRID_LENGTHS = 45
GRID_LOAD_STEPS = 10  # loads at 0, 1/10 … 1 of the allowed load at each length
MAX_PLAN = 40  # the greedy sequence is run this far to find the N that reaches ΔBIC 10


# ---- where the plan may go ----------------------------------------------------------------

@dataclass
class Limits:
    """The design space: cantilever lengths (m), loads (N), pitches (deg) and the deflection cap."""

    min_length_m: float
    max_length_m: float
    max_load_n: float
    max_deflection_ratio: float
    pitches_deg: tuple = (0.0,)
    min_pitch_deg: float = -90.0
    max_pitch_deg: float = 90.0

    def check(self) -> None:
        if not (math.isfinite(self.min_length_m) and math.isfinite(self.max_length_m)) or self.min_length_m <= 0:
            raise ConfigError(f"lengths must be positive and finite (min {self.min_length_m:g} m)")
        if self.min_length_m >= self.max_length_m:
            raise ConfigError(f"length limits inverted: --min-length-m {self.min_length_m:g} ≥ "
                              f"--max-length-m {self.max_length_m:g}")
        if not math.isfinite(self.max_load_n) or self.max_load_n < 0:
            raise ConfigError(f"--max-load-n must be ≥ 0, not {self.max_load_n:g}")
        if not math.isfinite(self.max_deflection_ratio) or self.max_deflection_ratio <= 0:
            raise ConfigError(f"--max-deflection-ratio must be > 0, not {self.max_deflection_ratio:g}")
        if not self.pitches_deg:
            raise ConfigError("no pitch to measure at (--pitch-deg)")
        for p in self.pitches_deg:
            if not self.min_pitch_deg - 1e-9 <= p <= self.max_pitch_deg + 1e-9:
                raise ConfigError(f"--pitch-deg {p:g} is outside the robot's pitch range "
                                  f"{self.min_pitch_deg:g}…{self.max_pitch_deg:g}°")

    def to_dict(self) -> dict:
        return {"min_length_m": self.min_length_m, "max_length_m": self.max_length_m, "max_load_n": self.max_load_n,
                "max_deflection_ratio": self.max_deflection_ratio, "pitches_deg": list(self.pitches_deg)}


def robot_limits(robot) -> tuple[float, float, float, float]:
    """(min L, max L, min pitch, max pitch) of ``robot``: its d3 range as cantilever lengths (m), θ2 (deg)."""
    j = robot.boom_joint
    pitch = 1  # θ2, the pitch joint (SPEC §2)
    return (float(robot.cantilever_length(robot.lower[j])), float(robot.cantilever_length(robot.upper[j])),
            float(np.degrees(robot.lower[pitch])), float(np.degrees(robot.upper[pitch])))


def plan_limits(robot) -> Limits:
    """The robot's lengths and pitches only (what a plan file is checked against)."""
    lo, hi, plo, phi = robot_limits(robot)
    return Limits(lo, hi, 0.0, 1.0, min_pitch_deg=plo, max_pitch_deg=phi)


def limits_for(robot, data: Measurements | None = None, min_length_m=None, max_length_m=None, max_load_n=None,
               max_deflection_ratio=None, pitches_deg=None) -> Limits:
    """The design space from the robot file and (for the load defaults) the data in hand."""
    lo, hi, plo, phi = robot_limits(robot)
    if data is not None and len(data):
        loads = data.frame["load_n"].to_numpy(float)
        ratio = data.measured / data.length_m
        data_load = float(np.nanmax(loads)) if np.isfinite(loads).any() else 0.0
        data_ratio = float(np.nanmax(np.abs(ratio))) if np.isfinite(ratio).any() else 0.0
    else:
        data_load, data_ratio = 0.0, 0.0
    lim = Limits(min_length_m=lo if min_length_m is None else float(min_length_m),
                 max_length_m=hi if max_length_m is None else float(max_length_m),
                 # no load in the data: the simulator's default maximum (a 2 kg mass)
                 max_load_n=(data_load if data_load > 0 else 20.0) if max_load_n is None else float(max_load_n),
                 # the linear beam model holds to ~10 % of L; the data's own largest ratio, at least 2 %
                 max_deflection_ratio=max(data_ratio, 0.02) if max_deflection_ratio is None
                 else float(max_deflection_ratio),
                 pitches_deg=tuple(float(p) for p in (pitches_deg if pitches_deg else (0.0,))),
                 min_pitch_deg=plo, max_pitch_deg=phi)
    if min_length_m is not None and not lo - 1e-9 <= lim.min_length_m <= hi + 1e-9:
        raise ConfigError(f"--min-length-m {lim.min_length_m:g} is outside the robot's cantilever lengths "
                          f"{lo:g}…{hi:g} m (its d3 range minus boom_length_offset_m)")
    if max_length_m is not None and not lo - 1e-9 <= lim.max_length_m <= hi + 1e-9:
        raise ConfigError(f"--max-length-m {lim.max_length_m:g} is outside the robot's cantilever lengths "
                          f"{lo:g}…{hi:g} m (its d3 range minus boom_length_offset_m)")
    lim.check()
    return lim


def load_limit(model: BoomModel, L, pitch_deg, limits: Limits) -> np.ndarray:
    """The largest load (N) at each (L, pitch) keeping ``model``'s deflection ≤ ratio·L; NaN where
    the boom's own weight already exceeds it. The deflection is affine in the load (pitch 0)."""
    L = np.asarray(L, dtype=float)
    th = np.radians(np.broadcast_to(np.asarray(pitch_deg, dtype=float), L.shape))
    cap = limits.max_deflection_ratio * L
    with np.errstate(all="ignore"):
        d0 = np.abs(model.deflection(L, 0.0, th)[0])
        d1 = np.abs(model.deflection(L, limits.max_load_n, th)[0]) if limits.max_load_n > 0 else d0
        slope = (d1 - d0) / limits.max_load_n if limits.max_load_n > 0 else np.zeros_like(L)
        F = np.where(slope > 0, (cap - d0) / np.where(slope > 0, slope, 1.0), limits.max_load_n)
    F = np.clip(F, 0.0, limits.max_load_n)
    return np.where(np.isfinite(d0) & (d0 <= cap), F, np.nan)


def candidate_grid(model: BoomModel, limits: Limits, n_lengths: int = GRID_LENGTHS,
                   n_loads: int = GRID_LOAD_STEPS) -> pd.DataFrame:
    """Conditions the planner chooses from: lengths (1 mm) × load fractions of the allowed load (0.01 N) × pitches."""
    lengths = np.unique(np.round(np.linspace(limits.min_length_m, limits.max_length_m, n_lengths), 3))
    lengths = lengths[(lengths >= limits.min_length_m - 1e-12) & (lengths <= limits.max_length_m + 1e-12)]
    rows = []
    for p in limits.pitches_deg:
        Fmax = load_limit(model, lengths, p, limits)
        for L, F in zip(lengths, Fmax):
            if not np.isfinite(F):
                continue
            loads = np.unique(np.floor(np.linspace(0.0, F, n_loads + 1) * 100) / 100)
            rows += [(L, P, p) for P in loads]
    if not rows:
        raise ConfigError("no admissible condition: every length bends past the deflection cap with no load "
                          "(raise --max-deflection-ratio)")
    return pd.DataFrame(rows, columns=list(PLAN_COLUMNS))


# ---- the rivals ---------------------------------------------------------------------------

@dataclass
class Rival:
    """One candidate model fitted to the data in hand."""

    effects: list[str]
    fit: FitResult

    @property
    def name(self) -> str:
        return " + ".join(self.effects) or "base only"

    @property
    def bic(self) -> float:
        return self.fit.bic

    @property
    def free(self) -> list[tuple[str, str, str]]:
        """(effect, param, scale) of the fitted (not pinned) parameters."""
        return [(p.effect, p.name, p.scale) for p in self.fit.params]


def rival_models(data: Measurements, start: BoomModel, between: list[str] | None = None,
                 threshold: float = DELTA_BIC, max_extra_length_m: float | None = None) -> tuple[list[Rival], list[str]]:
    """The rivals (best first) and the effects ``diagnose`` selected on ``data``."""
    if data.kind != "static":
        raise ConfigError(f"{data.source}: design plans deflection measurements; these are {data.what} data")
    reg = start.registry
    if between is not None:
        if len(between) < 2:
            raise ConfigError("--between needs at least two effects to separate (e.g. shear,shoulder_compliance)")
        for name in between:
            reg.get(name, start.kind)  # an unknown name: one line listing what exists
            if reg.get(name).stage == "base":
                raise ConfigError(f"--between: '{name}' is the base model, not an effect")
            if name in start.params:
                raise ConfigError(f"--between: '{name}' is already in the start model")
        if len(set(between)) < len(between):
            raise ConfigError("--between names an effect twice")
    diag = diagnose(data, start, cv="none", max_extra_length_m=max_extra_length_m)
    if max_extra_length_m is not None:
        data = diag.data
    selected = list(diag.selected)
    fixed = [e for e in start.effects]
    if between is not None:
        core = [e for e in selected if e not in between]
        sets = [core + [b] for b in between]
    else:
        pool = [n for n in reg.names(start.kind) if reg.get(n).stage != "base" and n not in start.params]
        sets = [selected]
        movable = [e for e in selected if e not in fixed]
        for x in movable:
            for y in pool:
                if y not in selected:
                    sets.append([e for e in selected if e != x] + [y])
        if not selected:  # the base is best: its rivals are the single effects that come close
            sets += [[y] for y in pool]
    rivals, seen = [], set()
    base = diag.start.model
    for s in sets:
        key = frozenset(s)
        if key in seen:
            continue
        seen.add(key)
        model = base
        for e in s:
            model = model.with_effect(e) if e not in model.params else model
        try:
            fit = constrained_fit(data, model, protect=set(s))
        except FitError as exc:
            log.info("rival %s not fitted: %s", "+".join(s), exc)
            continue
        if not fit.ok and between is None:
            continue
        rivals.append(Rival([e for e in fit.result.model.effects if e not in fixed], fit.result))
    if not rivals:
        raise FitError("no rival model could be fitted to these data")
    rivals.sort(key=lambda r: r.bic)
    if between is None:
        best = rivals[0].bic
        rivals = [r for r in rivals if r.bic - best < threshold]
    return rivals, selected


# ---- noise -----------------------------------------------------------------------------------

def reading_resolution(values) -> float:
    """The step readings were taken in (1, 2 or 5 × 10ⁿ m, down to 10 µm; e.g. whole mm), 0 if none fits."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 3 or not np.any(v):
        return 0.0
    for exp in range(-2, -6, -1):
        for mant in (5.0, 2.0, 1.0):
            step = mant * 10.0**exp
            k = v / step
            if np.allclose(k, np.round(k), rtol=0, atol=1e-6):
                return step
    return 0.0


def noise_estimate(data: Measurements, fit: FitResult) -> tuple[float, str]:
    """σ of one deflection reading (m) and where it comes from."""
    dof = max(fit.n - fit.k, 1)
    rms = math.sqrt(fit.rss / dof)
    res = reading_resolution(data.measured)
    floor = res / math.sqrt(12.0)  # rounding to a step of res is a uniform error of σ = res/√12
    if floor > rms:
        return floor, f"reading resolution {res * 1e3:g} mm (σ = step/√12), above the residual RMS"
    return rms, f"residual RMS of the best rival ({fit.n - fit.k} degrees of freedom)"


# ---- the planner ---------------------------------------------------------------------------

def _with_values(model: BoomModel, free, u) -> BoomModel:
    m = model.copy()
    for (e, p, scale), ui in zip(free, u):
        m.params[e][p] = (math.inf if ui == 0 else 1.0 / ui) if scale == "inverse" else float(ui)
    return m


def _fitted_u(model: BoomModel, free) -> np.ndarray:
    out = []
    for e, p, scale in free:
        x = model.params[e][p]
        out.append((0.0 if not math.isfinite(x) or x == 0 else 1.0 / x) if scale == "inverse" else x)
    return np.asarray(out, dtype=float)


def _jacobian(model: BoomModel, free, predict) -> np.ndarray:
    """∂predict/∂u in the fitted space (compliance for stiffnesses), central differences."""
    u0 = _fitted_u(model, free)
    cols = []
    for i in range(u0.size):
        h = 1e-6 * max(abs(u0[i]), 1e-3)
        up, dn = u0.copy(), u0.copy()
        up[i] += h
        dn[i] -= h
        with np.errstate(all="ignore"):
            cols.append((predict(_with_values(model, free, up)) - predict(_with_values(model, free, dn))) / (2 * h))
    return np.column_stack(cols) if cols else np.zeros((np.asarray(predict(model)).size, 0))


@dataclass
class _Pair:
    truth: int
    refit: int
    d: np.ndarray  # (f_truth − f_refit)/σ on the grid
    J: np.ndarray  # ∂f_refit/∂u / σ on the grid
    M: np.ndarray  # old data information of the refit rival
    rss_truth: float  # old RSS/σ²
    rss_refit: float
    dk: int  # k_refit − k_truth
    n_old: int  # readings in hand (rotations count)


def _pair_scores(pair: _Pair, state, n_after: int, refit: bool) -> np.ndarray:
    """Expected BIC(refit) − BIC(truth) after adding each grid point to the chosen ones."""
    S, b, A = state
    S1 = S + pair.d**2
    if refit and pair.J.shape[1]:
        b1 = b[None, :] + pair.J * pair.d[:, None]
        A1 = A[None, :, :] + pair.J[:, :, None] * pair.J[:, None, :]
        ridge = 1e-12 * max(float(np.trace(A)), 1e-30) * np.eye(A.shape[0])
        x = np.linalg.solve(A1 + ridge, b1[:, :, None])[:, :, 0]
        extra = S1 - np.einsum("ij,ij->i", b1, x)
    else:
        extra = S1
    extra = np.maximum(extra, 0.0)
    return _bic_gap(pair, extra, n_after)


def _bic_gap(pair: _Pair, extra, n_after: int):
    """BIC(refit) − BIC(truth) with n_after readings: each new one adds σ² of noise to both RSS."""
    m = n_after - pair.n_old
    rss_t = pair.rss_truth + m
    rss_r = pair.rss_refit + extra + m
    return n_after * np.log(rss_r / rss_t) + pair.dk * math.log(n_after)


def expected_extra_chi2(data: Measurements, truth: Rival, rival: Rival, conditions: pd.DataFrame, sigma: float,
                        refit: bool = True) -> float:
    """χ²_extra (in units of σ²) that ``rival`` pays on new readings at ``conditions`` if ``truth`` is true:
    dᵀ(I + J M⁻¹ Jᵀ)⁻¹d with the rival refitted (linearised), Σd² without (module docstring)."""
    L, P = conditions["length_m"].to_numpy(float), conditions["load_n"].to_numpy(float)
    T = np.radians(conditions["pitch_deg"].to_numpy(float))
    s_old = data.sigma()

    def on_new(model):
        return np.asarray(model.deflection(L, P, T)[0], dtype=float)

    def on_data(model):
        p = np.asarray(data.predictor()(model), dtype=float)
        return p if s_old is None else p / s_old

    d = (on_new(truth.fit.model) - on_new(rival.fit.model)) / sigma
    if not refit or not rival.free:
        return float(d @ d)
    J = _jacobian(rival.fit.model, rival.free, on_new) / sigma
    Jo = _jacobian(rival.fit.model, rival.free, on_data) / sigma
    A = Jo.T @ Jo + J.T @ J
    b = J.T @ d
    return float(d @ d - b @ np.linalg.solve(A, b))


@dataclass
class Plan:
    """The proposed readings, each rival's prediction there, and the expected ΔBIC as they are added."""

    points: pd.DataFrame  # length_m, load_n, pitch_deg, pred_<i>_m …, expected_delta_bic
    rivals: list[Rival]
    selected: list[str]
    sigma_m: float
    noise_source: str
    limits: Limits
    curve: np.ndarray  # worst-pair expected ΔBIC after 1 … MAX_PLAN points
    worst_pair: list[tuple[str, str]]  # the hardest ordered pair (truth, refitted rival) after k points
    n_needed: int | None
    delta_bic_now: float
    n_grid: int
    refit: bool = True
    target: float = TARGET_DELTA_BIC
    pair_curves: tuple = ((), None)  # ([(truth, refitted rival)…], expected ΔBIC per step × pair)

    @property
    def conditions(self) -> pd.DataFrame:
        return self.points[list(PLAN_COLUMNS)].copy()

    def to_dict(self) -> dict:
        n = len(self.points)
        return {
            "n": n, "selected": list(self.selected),
            "rivals": [{"name": r.name, "effects": r.effects, "bic": r.bic, "delta_bic": r.bic - self.rivals[0].bic,
                        "rms_m": r.fit.rms, "params": r.fit.effect_params()} for r in self.rivals],
            "noise_m": self.sigma_m, "noise_source": self.noise_source, "limits": self.limits.to_dict(),
            "criterion": "T-optimal, refit-aware expected ΔBIC (worst pair)" if self.refit
            else "T-optimal expected ΔBIC (worst pair, no refit)",
            "target_delta_bic": self.target,
            "delta_bic_now": self.delta_bic_now,
            "expected_delta_bic": float(self.curve[n - 1]) if n else self.delta_bic_now,
            "n_needed": self.n_needed,
            "expected_delta_bic_by_n": [float(v) for v in self.curve],
            "hardest_pair": list(self.worst_pair[n - 1]) if n else None,
            "pairs": [{"truth": a, "rival_refitted": b, "expected_delta_bic": float(self.pair_curves[1][n - 1, j])}
                      for j, (a, b) in enumerate(self.pair_curves[0])] if n else [],
            "n_grid": self.n_grid,
            "points": [{**{c: float(row[c]) for c in PLAN_COLUMNS},
                        "predicted_m": {r.name: float(row[f"pred_{i}_m"]) for i, r in enumerate(self.rivals)},
                        "expected_delta_bic": float(row["expected_delta_bic"])}
                       for _, row in self.points.iterrows()],
        }


def plan_from_rivals(data: Measurements, rivals: list[Rival], grid: pd.DataFrame, sigma: float, n: int,
                     refit: bool = True, n_max: int = MAX_PLAN, target: float = TARGET_DELTA_BIC):
    """Greedy design over ``grid``: (chosen grid rows, worst-pair expected ΔBIC curve, hardest pairs,
    worst-pair ΔBIC now, each rival's grid predictions, the rivals planned against)."""
    if len(rivals) < 2:
        raise FitError("only one model explains these data within ΔBIC "
                       f"{target:g}: there is nothing to separate (name rivals with --between)")
    L = grid["length_m"].to_numpy(float)
    P = grid["load_n"].to_numpy(float)
    T = np.radians(grid["pitch_deg"].to_numpy(float))
    s_old = data.sigma()

    def on_grid(model):
        return np.asarray(model.deflection(L, P, T)[0], dtype=float)

    def on_data(model):
        p = np.asarray(data.predictor()(model), dtype=float)
        return p if s_old is None else p / s_old

    preds = [on_grid(r.fit.model) for r in rivals]
    ok = np.all([np.isfinite(p) for p in preds], axis=0)
    # A rival that predicts what a better one predicts everywhere (beam-column at pitch 0 is the
    # base) is the same model here: no reading can separate them, so it is not planned against.
    keep = []
    for i in range(len(rivals)):
        if all(np.nanmax(np.abs(preds[i] - preds[j])) > 1e-3 * sigma for j in keep):
            keep.append(i)
    rivals, preds = [rivals[i] for i in keep], [preds[i] for i in keep]
    if len(rivals) < 2:
        raise FitError("the rival models predict the same deflections everywhere within the limits: no reading "
                       "separates them (widen the limits, e.g. --pitch-deg 0,45,90)")
    n_old = int(np.asarray(data.targets()).size)
    pairs = []
    for a, ra in enumerate(rivals):
        for b, rb in enumerate(rivals):
            if a == b:
                continue
            J = _jacobian(rb.fit.model, rb.free, on_grid) / sigma
            Jo = _jacobian(rb.fit.model, rb.free, on_data) / sigma
            pr = _Pair(a, b, np.where(ok, (preds[a] - preds[b]) / sigma, 0.0), np.where(ok[:, None], J, 0.0),
                       Jo.T @ Jo, ra.fit.rss / sigma**2, rb.fit.rss / sigma**2, rb.fit.k - ra.fit.k, n_old)
            pairs.append(pr)
    states = [(0.0, np.zeros(p.J.shape[1]), p.M.copy()) for p in pairs]
    used = ~ok
    chosen, curve, hardest, by_pair = [], [], [], []
    steps = min(max(n, n_max), int((~used).sum()))
    for step in range(steps):
        scores = np.stack([_pair_scores(p, st, n_old + step + 1, refit) for p, st in zip(pairs, states)])
        worst = scores.min(axis=0)
        # Each pair counts until it reaches the target (a capped sum, a soft maximin): a pair that no
        # reading here can separate does not freeze the plan, the others are still worked on.
        value = np.minimum(scores, target).sum(axis=0) + 1e-6 * worst
        value[used] = -np.inf
        i = int(np.argmax(value))
        chosen.append(i)
        used[i] = True
        curve.append(float(worst[i]))
        by_pair.append(scores[:, i].copy())
        w = int(np.argmin(scores[:, i]))
        hardest.append((rivals[pairs[w].truth].name, rivals[pairs[w].refit].name))
        states = [(S + p.d[i] ** 2, b + p.J[i] * p.d[i], A + np.outer(p.J[i], p.J[i]))
                  for p, (S, b, A) in zip(pairs, states)]
    now = min(float(_bic_gap(p, 0.0, n_old)) for p in pairs)
    names = [(rivals[p.truth].name, rivals[p.refit].name) for p in pairs]
    return chosen, np.asarray(curve), hardest, now, preds, rivals, (names, np.asarray(by_pair))


def plan_deflection(data: Measurements, start: BoomModel, n: int, limits: Limits, between: list[str] | None = None,
                    refit: bool = True, threshold: float = DELTA_BIC, max_extra_length_m: float | None = None,
                    rivals: list[Rival] | None = None, selected: list[str] | None = None) -> Plan:
    """The next ``n`` deflection readings within ``limits`` that best separate the rivals (module docstring)."""
    if n is None or int(n) != n or n <= 0:
        raise ConfigError(f"--n must be a whole number ≥ 1, not {n}")
    n = int(n)
    limits.check()
    if rivals is None:
        rivals, selected = rival_models(data, start, between, threshold, max_extra_length_m)
    sigma, source = noise_estimate(data, rivals[0].fit)
    if not sigma > 0:
        raise FitError("the data fit the best model exactly: no noise to plan against")
    grid = candidate_grid(rivals[0].fit.model, limits)
    if len(grid) < n:
        raise ConfigError(f"--n {n}: only {len(grid)} distinct admissible conditions on the planning grid")
    chosen, curve, hardest, now, preds, rivals, pair_curves = plan_from_rivals(data, rivals, grid, sigma, n, refit=refit,
                                                                  target=threshold)
    pts = grid.iloc[chosen[:n]].reset_index(drop=True)
    for i, p in enumerate(preds):
        pts[f"pred_{i}_m"] = p[chosen[:n]]
    pts["expected_delta_bic"] = curve[:n]
    reached = np.flatnonzero(curve >= threshold)
    n_needed = 0 if now >= threshold else (int(reached[0]) + 1 if reached.size else None)
    log.info("design: %d rivals, σ = %.3g m, worst-pair ΔBIC %.1f now → %.1f after %d points", len(rivals), sigma,
             now, curve[n - 1], n)
    return Plan(pts, rivals, list(selected or []), sigma, source, limits, curve, hardest, n_needed, now, len(grid),
                refit, threshold, pair_curves)


def random_plan(model: BoomModel, limits: Limits, n: int, seed: int = 0) -> pd.DataFrame:
    """``n`` conditions drawn uniformly within the limits (length, then load up to the allowed one)."""
    rng = np.random.default_rng(seed)
    rows = []
    while len(rows) < n:
        L = round(float(rng.uniform(limits.min_length_m, limits.max_length_m)), 3)
        p = float(rng.choice(limits.pitches_deg))
        F = float(load_limit(model, np.array([L]), p, limits)[0])
        if np.isfinite(F):
            rows.append((L, math.floor(float(rng.uniform(0.0, F)) * 100) / 100, p))
    return pd.DataFrame(rows, columns=list(PLAN_COLUMNS))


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
    """Deflection or frequency measurements from several files (e.g. the data and a plan's results) as one set."""
    paths = list(paths)
    if not paths:
        raise ConfigError("no measurement file given")
    first = read_measurements(paths[0], robot=robot)
    if len(paths) == 1:
        return first
    if first.kind == "poses":
        raise ConfigError(f"{paths[0]}: several pose files cannot be combined yet; give one")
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


# ---- the figure ---------------------------------------------------------------------------------

def plot_plan(plan: Plan, out_dir, stem: str = "design") -> list:
    """Left: each rival's deflection minus the best rival's over length, with no load and with the
    largest allowed load (pitch = the first planned pitch), the planned readings marked. Right: the
    worst-pair expected ΔBIC as readings are added."""
    from ..plotting import new_figure, save_figure

    out_dir = Path(out_dir)
    best = plan.rivals[0].fit.model
    pitch = float(plan.limits.pitches_deg[0])
    L = np.linspace(plan.limits.min_length_m, plan.limits.max_length_m, 200)
    Fmax = np.nan_to_num(load_limit(best, L, pitch, plan.limits))
    fig, axes = new_figure(ncols=2)
    ax = axes[0][0]
    th = math.radians(pitch)
    for i, r in enumerate(plan.rivals[1:], start=1):
        for F, ls, what in ((0.0, "--", "no load"), (Fmax, "-", "largest load")):
            diff = r.fit.model.deflection(L, F, th)[0] - best.deflection(L, F, th)[0]
            ax.plot(L, diff * 1e3, ls, color=f"C{i}", label=f"{r.name} ({what})")
    pts = plan.points
    for i, r in enumerate(plan.rivals[1:], start=1):
        ax.plot(pts["length_m"], (pts[f"pred_{i}_m"] - pts["pred_0_m"]) * 1e3, "o", color=f"C{i}", ms=5)
    ax.axhline(plan.sigma_m * 1e3, color="k", lw=0.6, ls=":", label=f"±σ = {plan.sigma_m * 1e3:.2f} mm")
    ax.axhline(-plan.sigma_m * 1e3, color="k", lw=0.6, ls=":")
    ax.set_xlabel("cantilever length L [m]")
    ax.set_ylabel(f"rival − {plan.rivals[0].name} [mm]")
    ax.set_title(f"where the rivals differ (pitch {pitch:g}°; dots: the plan)", fontsize=9)
    ax.legend(fontsize=6)
    ax = axes[0][1]
    n = np.arange(1, len(plan.curve) + 1)
    ax.plot(n, plan.curve, "o-", ms=3)
    ax.axhline(plan.target, color="k", lw=0.8, ls="--", label=f"ΔBIC = {plan.target:g}")
    ax.axvline(len(plan.points), color="C3", lw=0.8, label=f"the plan: {len(plan.points)} readings")
    ax.set_xlabel("readings added (greedy order)")
    ax.set_ylabel("expected ΔBIC, worst pair")
    ax.legend(fontsize=8)
    return [save_figure(fig, out_dir / f"{stem}.png")]
