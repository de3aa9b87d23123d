"""Deflection plans: where a cantilever reading may go, the plan, random plans, the figure."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, FitError
from ..physics.model import BoomModel
from .design_rivals import Rival, noise_estimate, planning_start
from .design_search import TARGET_DELTA_BIC, criterion_name, plan_from_rivals, smallest_n
from .diagnose import DELTA_BIC
from .measurements import Measurements

log = logging.getLogger(__name__)

PLAN_COLUMNS = ("length_m", "load_n", "pitch_deg")
PLAN_UNITS = {"length_m": "m", "load_n": "N", "pitch_deg": "deg"}
GRID_LENGTHS = 45
GRID_LOAD_STEPS = 10  # loads at 0, 1/10 … 1 of the allowed load at each length
MAX_AXIAL_FRACTION = 0.5  # of the buckling load, at pitches where the boom points up
PITCH_LEVELS = 3  # default pitches: this many from level (0°) to vertical (90°), within the robot's θ2 range
LOAD_HEADROOM = 2.0  # default largest load: this × the data's largest (the root moment binds first above
#                      the length where the data's largest load reached its largest moment)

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
    max_moment_nm: float = math.inf  # tip load × length: the root moment the load puts on boom and shoulder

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
        if not (self.max_moment_nm > 0):
            raise ConfigError(f"--max-moment-nm must be > 0, not {self.max_moment_nm:g}")
        if not self.pitches_deg:
            raise ConfigError("no pitch to measure at (--pitch-deg)")
        for p in self.pitches_deg:
            if not self.min_pitch_deg - 1e-9 <= p <= self.max_pitch_deg + 1e-9:
                raise ConfigError(f"--pitch-deg {p:g} is outside the robot's pitch range "
                                  f"{self.min_pitch_deg:g}…{self.max_pitch_deg:g}°")

    def to_dict(self) -> dict:
        return {"min_length_m": self.min_length_m, "max_length_m": self.max_length_m, "max_load_n": self.max_load_n,
                "max_deflection_ratio": self.max_deflection_ratio, "pitches_deg": list(self.pitches_deg),
                "max_moment_nm": self.max_moment_nm if math.isfinite(self.max_moment_nm) else None}


def robot_limits(robot) -> tuple[float, float, float, float]:
    """(min L, max L, min pitch, max pitch) of ``robot``: its d3 range as cantilever lengths (m), θ2 (deg)."""
    j = robot.boom_joint
    pitch = 1  # θ2, the pitch joint (SPEC §2)
    return (float(robot.cantilever_length(robot.lower[j])), float(robot.cantilever_length(robot.upper[j])),
            float(np.degrees(robot.lower[pitch])), float(np.degrees(robot.upper[pitch])))


def default_pitches(robot, data: Measurements | None = None) -> tuple[float, ...]:
    """The pitches a plan may use unless told: ``PITCH_LEVELS`` from level to vertical (0, 45, 90°) where
    the robot's θ2 range reaches them, and the pitches the data were taken at. Pitch is what a level
    cantilever test lacks: gravity's terms scale with cos θ2, pre-curvature and the axial load's do not.
    A robot that cannot pitch (its θ2 range is one value) plans at the data's pitches, or 0."""
    _, _, plo, phi = robot_limits(robot)
    lo, hi = max(plo, 0.0), min(phi, 90.0)
    levels = set(np.round(np.linspace(lo, hi, PITCH_LEVELS), 6).tolist()) if hi > lo else set()
    if data is not None and len(data) and "pitch_deg" in data.frame:
        taken = data.frame["pitch_deg"].to_numpy(float)
        levels |= {round(float(p), 6) for p in np.unique(taken[np.isfinite(taken)])
                   if plo - 1e-9 <= p <= phi + 1e-9}
    return tuple(sorted(levels)) or (0.0,)


def plan_limits(robot) -> Limits:
    """The robot's lengths and pitches only (what a plan file is checked against)."""
    lo, hi, plo, phi = robot_limits(robot)
    return Limits(lo, hi, 0.0, 1.0, min_pitch_deg=plo, max_pitch_deg=phi)


def limits_for(robot, data: Measurements | None = None, min_length_m=None, max_length_m=None, max_load_n=None,
               max_deflection_ratio=None, pitches_deg=None, max_moment_nm=None) -> Limits:
    """The design space from the robot file and (for the load defaults) the data in hand."""
    lo, hi, plo, phi = robot_limits(robot)
    if data is not None and len(data):
        loads = data.frame["load_n"].to_numpy(float)
        ratio = data.measured / data.length_m
        data_load = float(np.nanmax(loads)) if np.isfinite(loads).any() else 0.0
        data_ratio = float(np.nanmax(np.abs(ratio))) if np.isfinite(ratio).any() else 0.0
        moment = loads * data.length_m
        data_moment = float(np.nanmax(moment)) if np.isfinite(moment).any() else 0.0
    else:
        data_load, data_ratio, data_moment = 0.0, 0.0, 0.0
    lim = Limits(min_length_m=lo if min_length_m is None else float(min_length_m),
                 max_length_m=hi if max_length_m is None else float(max_length_m),
                 # no load in the data: the simulator's default maximum (a 2 kg mass); else twice the
                 # data's largest (the root-moment limit below is what binds at all but short lengths)
                 max_load_n=(LOAD_HEADROOM * data_load if data_load > 0 else 20.0) if max_load_n is None
                 else float(max_load_n),
                 # the linear beam model holds to ~10 % of L; the data's own largest ratio, at least 2 %
                 max_deflection_ratio=max(data_ratio, 0.02) if max_deflection_ratio is None
                 else float(max_deflection_ratio),
                 pitches_deg=tuple(float(p) for p in pitches_deg) if pitches_deg else default_pitches(robot, data),
                 min_pitch_deg=plo, max_pitch_deg=phi,
                 # the root moment the data's loads already put on boom and shoulder (none: no limit)
                 max_moment_nm=(data_moment if data_moment > 0 else math.inf) if max_moment_nm is None
                 else float(max_moment_nm))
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
    F = np.clip(F, 0.0, np.minimum(limits.max_load_n, limits.max_moment_nm / L))
    # boom pointing up: the axial load P = sin θ2 (F + m_e g + w L/2) stays below MAX_AXIAL_FRACTION of the
    # buckling load π²EI/(4L²), where bending is still (nearly) linear in the load
    s = np.sin(th)
    with np.errstate(all="ignore"):
        Pcr = np.pi**2 * float(model.EI) / (4 * L**2)
        F_axial = np.where(s > 0, MAX_AXIAL_FRACTION * Pcr / np.where(s > 0, s, 1.0)
                           - model.end_mass * model.g - model.rho * model.g * L / 2, np.inf)
    F = np.minimum(F, F_axial)
    return np.where(np.isfinite(d0) & (d0 <= cap) & (F >= 0), F, np.nan)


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
    posterior: bool = True  # expected ΔBIC averaged over the truth's parameter posterior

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
            "criterion": criterion_name(self.refit, self.posterior),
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


def plan_deflection(data: Measurements, start: BoomModel, n: int, limits: Limits, between: list[str] | None = None,
                    refit: bool = True, threshold: float = DELTA_BIC, max_extra_length_m: float | None = None,
                    rivals: list[Rival] | None = None, selected: list[str] | None = None,
                    posterior: bool = True) -> Plan:
    """The next ``n`` deflection readings within ``limits`` that best separate the rivals (module docstring)."""
    n, rivals, found = planning_start(n, limits, data, start, between, threshold, max_extra_length_m, rivals)
    selected = found if found is not None else selected
    sigma, source = noise_estimate(data, rivals[0].fit)
    if not sigma > 0:
        raise FitError("the data fit the best model exactly: no noise to plan against")
    grid = candidate_grid(rivals[0].fit.model, limits)
    if len(grid) < n:
        raise ConfigError(f"--n {n}: only {len(grid)} distinct admissible conditions on the planning grid")
    chosen, curve, hardest, now, preds, rivals, pair_curves = plan_from_rivals(data, rivals, grid, sigma, n, refit=refit,
                                                                  target=threshold, posterior=posterior)
    pts = grid.iloc[chosen[:n]].reset_index(drop=True)
    for i, p in enumerate(preds):
        pts[f"pred_{i}_m"] = p[chosen[:n]]
    pts["expected_delta_bic"] = curve[:n]
    n_needed = smallest_n(curve, now, threshold)
    log.info("design: %d rivals, σ = %.3g m, worst-pair ΔBIC %.1f now → %.1f after %d points", len(rivals), sigma,
             now, curve[n - 1], n)
    return Plan(pts, rivals, list(selected or []), sigma, source, limits, curve, hardest, n_needed, now, len(grid),
                refit, threshold, pair_curves, posterior)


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

