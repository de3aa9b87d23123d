"""The rivals a plan separates, and the noise it plans against (see ``analysis.design``)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ..calibration.fit import FitResult
from ..errors import ConfigError, FitError
from ..physics.model import BoomModel
from .diagnose import DELTA_BIC, constrained_fit, diagnose
from .measurements import Measurements

log = logging.getLogger(__name__)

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
    if data.kind not in ("static", "poses", "vibration"):
        raise ConfigError(f"{data.source}: design plans deflection, frequency or pose measurements, not {data.what}")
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

def planning_start(n, limits, data: Measurements, start: BoomModel, between, threshold: float,
                   max_extra_length_m: float, rivals=None):
    """Every planner's first step: ``n`` a whole number ≥ 1, the limits checked, the rivals fitted
    (unless given) → ``(n, rivals, selected)`` (``selected`` None when the rivals were given)."""
    if n is None or int(n) != n or n <= 0:
        raise ConfigError(f"--n must be a whole number ≥ 1, not {n}")
    limits.check()
    selected = None
    if rivals is None:
        rivals, selected = rival_models(data, start, between, threshold, max_extra_length_m)
    return int(n), rivals, selected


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

