"""Grid plans: the trial conditions (pitch, length, speed) that best separate rival dynamic models.

The dynamic model's rivals are plant truths (``fit-plant --out`` for each candidate effect
set; ``drivers/sim/dynamics.py``). Each is simulated on a coarse grid of conditions within
the robot's limits — ``levels`` values per axis, a reduced number of repetitions, one run
seed for every rival (common random numbers: the same trial ids get the same seeds, so a
mechanism that is absent at a condition predicts there bit for bit what its rival does).
The coarse grid is the design space; no surrogate is interpolated between its nodes.

Criterion: T-optimal (Atkinson & Fedorov 1975) on fit-plant's residual, log(point95): if
rival A is the truth, R new trials at x add ``R·(ln p95_A(x) − ln p95_B(x))²/σ²`` to B's χ²,
σ the trial-to-trial noise of ln point95 pooled over the repeated conditions of the run in
hand. The rivals are *not* refitted to the new trials (each simulation of a refit is a
lap per condition and parameter, too slow here): the score is optimistic where a rival's
parameters could absorb a difference, and is reported as the expected Δχ² (= ΔBIC between
rivals with as many fitted parameters). The predictions' own noise is taken off
(``2σ²/R_pred`` per condition, no credit for the common random numbers), and no single
condition counts for more than ``CAP_SHARE`` of the target, so no one lap can decide.
Conditions are chosen greedily, maximising Σ_pairs min(score, target) (a soft maximin).

The plan is a grid spec (the run's own ``[path]``/``[trial]``/``[controller]``, or the
shipped grid's) whose ``[grid] conditions`` lists the chosen rows: ``run-grid --spec PLAN``
runs exactly those, and ``fit-plant``/``compare-grid`` take the run.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError, FitError
from .design_search import TARGET_DELTA_BIC, RivalPlan, smallest_n
from .gridcompare import DEFAULT_GRID, KEYS, GridData

log = logging.getLogger(__name__)

CAP_SHARE = 1 / 3  # one condition counts for at most a third of the target: ≥ 3 conditions decide
LEVELS = 3


@dataclass
class GridLimits:
    """The design space: pitches, d3 lengths (the square's centre) and task speeds."""

    pitches_deg: tuple
    lengths_m: tuple
    speeds_mm_s: tuple

    def conditions(self) -> pd.DataFrame:
        rows = list(itertools.product(self.pitches_deg, self.lengths_m, self.speeds_mm_s))
        return pd.DataFrame(rows, columns=KEYS, dtype=float)

    def to_dict(self) -> dict:
        return {"pitches_deg": list(self.pitches_deg), "lengths_m": list(self.lengths_m),
                "speeds_mm_s": list(self.speeds_mm_s)}


def robot_grid_ranges(robot, size_m: float = 0.1) -> tuple[float, float, float, float]:
    """(min θ2, max θ2) in degrees and (min, max) d3 at the square's centre: d3 ± half the square's side
    (it spans the boom axis) within the d3 range."""
    j = robot.boom_joint
    return (float(np.degrees(robot.lower[1])), float(np.degrees(robot.upper[1])),
            float(robot.lower[j]) + size_m / 2, float(robot.upper[j]) - size_m / 2)


def check_grid_conditions(rows: pd.DataFrame, robot, size_m: float, where: str) -> None:
    """Pitches, lengths and speeds within the robot's limits (one line naming the first one outside)."""
    plo, phi, llo, lhi = robot_grid_ranges(robot, size_m)
    for key, lo, hi, unit in (("pitch_deg", plo, phi, "°"), ("length_m", llo, lhi, " m")):
        v = rows[key].to_numpy(float)
        bad = np.flatnonzero(~((v >= lo - 1e-9) & (v <= hi + 1e-9)))
        if bad.size:
            raise ConfigError(f"{where}: {key} {v[bad[0]]:g} is outside the robot's range {lo:g}…{hi:g}{unit} "
                              f"({robot.source or 'robot description'}; lengths: d3 ± half the square)")
    v = rows["speed_mm_s"].to_numpy(float)
    if not (np.isfinite(v) & (v > 0)).all():
        raise ConfigError(f"{where}: speed_mm_s must be > 0")


def _levels(lo: float, hi: float, levels: int, digits: int) -> tuple:
    return tuple(sorted({round(float(x), digits) for x in np.linspace(lo, hi, levels)}))


def grid_limits_for(robot, run: GridData | None = None, pitches_deg=None, lengths_m=None, speeds_mm_s=None,
                    levels: int = LEVELS, size_m: float = 0.1) -> GridLimits:
    """The coarse design grid: given values, else ``levels`` values over the robot's θ2 range (from 0°) and
    d3 range, and over the run's speeds (the shipped grid's 17–80 mm/s without a run)."""
    if levels < 2:
        raise ConfigError(f"--levels must be ≥ 2 (values per axis), not {levels}")
    plo, phi, llo, lhi = robot_grid_ranges(robot, size_m)
    speeds = run.trials["speed_mm_s"].astype(float) if run is not None and len(run.trials) else pd.Series([17., 80.])
    lim = GridLimits(
        tuple(sorted(set(map(float, pitches_deg)))) if pitches_deg else _levels(max(plo, 0.0), phi, levels, 1),
        tuple(sorted(set(map(float, lengths_m)))) if lengths_m else _levels(llo, lhi, levels, 3),
        tuple(sorted(set(map(float, speeds_mm_s)))) if speeds_mm_s else _levels(speeds.min(), speeds.max(), levels, 0))
    for opt, vals in (("--pitch-deg", lim.pitches_deg), ("--lengths-m", lim.lengths_m),
                      ("--speeds-mm-s", lim.speeds_mm_s)):
        if not all(math.isfinite(v) for v in vals):
            raise ConfigError(f"{opt}: give finite numbers")
    check_grid_conditions(lim.conditions(), robot, size_m, "design-grid")
    return lim


def run_noise(run: GridData) -> tuple[float, str]:
    """σ of ln point95 per trial: the pooled within-condition spread of the run's repeated conditions."""
    from ..experiments.tube import evaluate_run

    rep = evaluate_run(run.trials, run.samples, dict(run.references), metric="point95")
    t = rep.trials
    t = t[np.isfinite(t["point95_m"].astype(float)) & (t["point95_m"].astype(float) > 0)]
    x = np.log(t["point95_m"].astype(float))
    g = x.groupby([t[k].astype(float).round(9) for k in KEYS])
    dof = int((g.count() - 1).clip(lower=0).sum())
    if dof < 1:
        raise DataError(f"{run.source}: no condition was repeated, so the trial-to-trial noise is unknown; "
                        "give it (--noise-rel) or run repetitions ≥ 2")
    ss = float(((x - g.transform("mean")) ** 2).sum())
    return math.sqrt(ss / dof), f"pooled trial-to-trial spread of ln point95 ({dof} degrees of freedom)"


def simulated_log_errors(truth, conditions: pd.DataFrame, repetitions: int = 1, seed: int = 0,
                         spec=None) -> np.ndarray:
    """ln point95 of ``truth`` simulated at each condition (NaN where every trial failed)."""
    from .gridcompare import condition_errors, simulate_conditions

    sim = simulate_conditions(truth, conditions, repetitions=repetitions, seed=seed, spec=spec)
    ce, _ = condition_errors(sim)
    m = conditions[KEYS].astype(float).round(9).merge(ce, on=KEYS, how="left")
    with np.errstate(all="ignore"):
        return np.log(m["point95_m"].to_numpy(float))


@dataclass
class GridRival:
    name: str
    truth: object  # a truth file, a Truth, or None (the default truth)


@dataclass(kw_only=True)
class GridPlan(RivalPlan):
    points: pd.DataFrame  # KEYS, p95_<i>_m (each rival's predicted point95), expected_delta_bic
    sigma_log: float
    noise_source: str
    repetitions: int
    predict_repetitions: int
    n_grid: int

    @property
    def conditions(self) -> pd.DataFrame:
        return self.points[KEYS].copy()

    def to_dict(self) -> dict:
        n = len(self.points)
        return {"kind": "grid", "n": n, "noise_log": self.sigma_log, "noise_source": self.noise_source,
                "repetitions": self.repetitions, "predict_repetitions": self.predict_repetitions,
                "n_grid": self.n_grid, "rivals": [{"name": r.name, "truth": str(r.truth or "default truth")}
                                                  for r in self.rivals],
                **self.outcome_dict(n),
                "points": [{**{k: float(row[k]) for k in KEYS},
                            "predicted_point95_m": {r.name: float(row[f"p95_{i}_m"]) for i, r in enumerate(self.rivals)},
                            "expected_delta_bic": float(row["expected_delta_bic"])} for _, row in self.points.iterrows()]}


def _greedy(scores: np.ndarray, n_max: int, target: float):
    """Greedy soft maximin over pairs: scores P × G (each condition's contribution to each pair)."""
    capped = np.minimum(scores, CAP_SHARE * target)
    P, G = scores.shape
    total, robust = np.zeros(P), np.zeros(P)
    used = ~np.isfinite(scores).all(axis=0)
    chosen, curve, by_pair = [], [], []
    for _ in range(min(n_max, int((~used).sum()))):
        value = np.minimum(robust[:, None] + np.nan_to_num(capped), target).sum(axis=0) + 1e-9 * np.nan_to_num(
            scores).min(axis=0)
        value[used] = -np.inf
        i = int(np.argmax(value))
        chosen.append(i)
        used[i] = True
        total, robust = total + scores[:, i], robust + capped[:, i]
        curve.append(float(robust.min()))
        by_pair.append(total.copy())
    return chosen, np.asarray(curve), np.asarray(by_pair)


def plan_grid(rivals: list[GridRival], limits: GridLimits, n: int, sigma_log: float, noise_source: str = "",
              repetitions: int = 1, predict_repetitions: int = 1, seed: int = 0, spec=None, predict=None,
              target: float = TARGET_DELTA_BIC) -> GridPlan:
    """The next ``n`` grid conditions (each run ``repetitions`` times) that best separate ``rivals``.

    ``predict(truth, conditions)`` → ln point95 per condition (default: simulated, common random numbers)."""
    if len(rivals) < 2:
        raise ConfigError("--between: name at least two rival truth files to separate")
    if not (math.isfinite(sigma_log) and sigma_log > 0):
        raise FitError(f"the trial-to-trial noise must be > 0, not {sigma_log:g}")
    grid = limits.conditions()
    if not 1 <= n <= len(grid):
        raise ConfigError(f"--n {n}: the design grid has {len(grid)} conditions (give 1…{len(grid)}, or more "
                          "--levels)")
    predict = predict or (lambda truth, cond: simulated_log_errors(truth, cond, predict_repetitions, seed, spec))
    preds = [np.asarray(predict(r.truth, grid), float) for r in rivals]
    pairs = list(itertools.combinations(range(len(rivals)), 2))
    var = sigma_log ** 2 / repetitions  # of a new condition's ln point95
    bias = 2 * sigma_log ** 2 / predict_repetitions  # the predictions' own noise in a squared difference
    scores = np.stack([np.maximum((preds[a] - preds[b]) ** 2 - bias, 0.0) / var for a, b in pairs])
    chosen, curve, by_pair = _greedy(scores, len(grid), target)
    if len(chosen) < n:
        raise FitError(f"only {len(chosen)} conditions have a prediction from every rival (the others diverged)")
    pts = grid.iloc[chosen[:n]].reset_index(drop=True)
    for i, p in enumerate(preds):
        pts[f"p95_{i}_m"] = np.exp(p[chosen[:n]])
    pts["expected_delta_bic"] = by_pair[:n].min(axis=1)
    names = [(rivals[a].name, rivals[b].name) for a, b in pairs]
    log.info("design-grid: %d rivals, σ(ln p95) = %.3g, worst pair %.1f after %d conditions", len(rivals),
             sigma_log, curve[n - 1], n)
    return GridPlan(rivals=rivals, limits=limits, curve=curve, n_needed=smallest_n(curve, -math.inf, target),
                    delta_bic_now=None, pair_curves=(names, by_pair), target=target, points=pts,
                    sigma_log=sigma_log, noise_source=noise_source, repetitions=repetitions,
                    predict_repetitions=predict_repetitions, n_grid=len(grid),
                    criterion="T-optimal expected Δχ² of ln point95 (worst pair; rivals not refitted)")


def plan_spec(plan: GridPlan, base: dict | None = None, name: str = "design_grid") -> dict:
    """A grid spec running the plan's conditions (``[grid] conditions``) with ``base``'s path, trial and controller."""
    import copy

    from ..io import load_toml

    raw = copy.deepcopy(base) if base else load_toml(DEFAULT_GRID)
    c = plan.conditions
    raw["grid"] = {"name": name, **{k: sorted(set(c[k].astype(float).tolist())) for k in KEYS},
                   "repetitions": int(plan.repetitions), "conditions": c.astype(float).values.tolist()}
    return raw


def run_spec(run_dir) -> dict | None:
    """The grid spec a RUN recorded in its run.toml (None: an imported run, or none recorded)."""
    from ..io import load_toml

    path = Path(run_dir) / "run.toml"
    spec = load_toml(path).get("spec") if path.is_file() else None
    return spec if isinstance(spec, dict) and "grid" in spec else None
