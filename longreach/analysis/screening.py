"""Linearised screens of the selection: pairs of effects that only show together, and swaps.

A Gauss-Newton step from the current fit scores every pair and every exchange cheaply;
only the promising ones are fitted in full.
"""

from __future__ import annotations

import math

import numpy as np

from ..calibration.fit import FitResult
from ..errors import FitError
from ..physics.model import BoomModel
from .constraints import constrained_fit
from .diagnosis import Candidate
from .measurements import Measurements

PAIRS_FITTED = 4  # pairs fitted in full after ranking all pairs by a linearised score


def _weighted_prediction(data: Measurements, model: BoomModel) -> np.ndarray:
    try:
        with np.errstate(all="ignore"):
            p = np.asarray(data.predictor()(model), dtype=float)
    except Exception as exc:  # a user's effect that cannot be evaluated
        raise FitError(f"{'+'.join(model.params)} cannot be evaluated: {type(exc).__name__}: {exc}") from None
    s = data.sigma()
    return p if s is None else p / s


def _columns(data: Measurements, model: BoomModel, effect: str, absent: bool) -> np.ndarray:
    """Sensitivities of the weighted predictions to ``effect``'s parameters, in the fitted space
    (compliance for stiffnesses), at the model's values or with the effect absent."""
    eff = model.effect(effect)
    if not eff.params:  # a parameter-free effect is a fixed change, not a direction
        return (_weighted_prediction(data, model.with_effect(effect))
                - _weighted_prediction(data, model.without_effect(effect)))[:, None]
    cols = []
    for p in eff.params:
        here = model.params.get(effect, eff.defaults())[p.name] if not absent else p.default
        u = (0.0 if absent else (1.0 / here if math.isfinite(here) and here != 0 else 0.0)) \
            if p.scale == "inverse" else here
        h = 1e-6 * max(abs(u), 1e-3)

        def at(v):
            x = (1.0 / v if v != 0 else math.inf) if p.scale == "inverse" else v
            return _weighted_prediction(data, model.with_effect(effect, {**model.params.get(effect, eff.defaults()),
                                                                         p.name: x}))

        with np.errstate(all="ignore"):
            cols.append((at(u + h) - at(u - h)) / (2 * h))
    return np.column_stack(cols)


def _rank_pairs(data: Measurements, current: FitResult, names: list[str]) -> list[tuple[float, str, str]]:
    """All pairs ranked by the BIC of a Gauss-Newton step from ``current`` (a score test: cheap)."""
    model = current.model
    r = data.weighted_residuals(model)
    n = r.size
    base = np.column_stack([_columns(data, model, e, absent=False) for e in model.params
                            if model.effect(e).params]) if model.free_parameters() else np.zeros((n, 0))
    k0 = base.shape[1]
    cols = {}
    for e in names:
        try:
            cols[e] = (_columns(data, model, e, absent=True), not model.effect(e).params)
        except (FitError, FloatingPointError, ValueError, ZeroDivisionError):
            continue
    ranked = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if a not in cols or b not in cols:
                continue
            target, A, k = r.copy(), [base], k0
            for e in (a, b):
                c, fixed = cols[e]
                if fixed:
                    target = target - c[:, 0]
                else:
                    A.append(c)
                    k += c.shape[1]
            M = np.column_stack(A)
            if not np.all(np.isfinite(M)) or not np.all(np.isfinite(target)):
                continue
            coef, *_ = np.linalg.lstsq(M, target, rcond=None)
            rss = float(np.sum((target - M @ coef) ** 2))
            ranked.append((n * math.log(max(rss, 1e-300) / n) + k * math.log(n), a, b))
    ranked.sort()
    return ranked


def fit_pairs(data: Measurements, current: FitResult, singles: list[Candidate],
               replaceable: frozenset = frozenset()) -> list[Candidate]:
    """The most promising pairs of candidates (linearised score), fitted together on ``current``."""
    out = []
    names = [c.effect for c in singles]  # ranked: the better single comes first in each pair
    for _, a, b in _rank_pairs(data, current, names)[:PAIRS_FITTED]:
        cand = Candidate(f"{a}+{b}")
        try:
            fit = constrained_fit(data, current.model.with_effect(a).with_effect(b), removable=replaceable,
                                  protect={a, b})
        except FitError as exc:
            cand.status, cand.note = "failed", str(exc)
            out.append(cand)
            continue
        cand.result, cand.delta_bic = fit.result, current.bic - fit.result.bic
        cand.replaces, cand.pinned = list(fit.removed), list(fit.pinned)
        if not fit.ok:
            cand.status = "implausible"
            cand.note = f"only with physically implausible {'; '.join(fit.bad.values())}"
        out.append(cand)
    out.sort(key=lambda c: (c.eligible, c.delta_bic if math.isfinite(c.delta_bic) else -1e300), reverse=True)
    return out




SWAP_SCREEN = 3.0  # swaps fitted in full when their linearised ΔBIC is within this × threshold


def find_swaps(data: Measurements, final: FitResult, selected: list[str], others: list[str],
           threshold: float) -> list[tuple[float, str, str, FitResult]]:
    """(BIC cost, x, y, fit) for each selected x that an unselected y can replace for < threshold.

    A linearised screen first (remove x's contribution, add y's sensitivities at 'absent'),
    then a full fit of the promising swaps only.
    """
    out = []
    model = final.model
    with np.errstate(all="ignore"):
        r = data.weighted_residuals(model)
    n = r.size
    for x in selected:
        reduced = model.without_effect(x)
        target = r + (_weighted_prediction(data, model) - _weighted_prediction(data, reduced))
        base = [_columns(data, reduced, e, absent=False) for e in reduced.params if reduced.effect(e).params]
        for y in others:
            try:
                cy = _columns(data, reduced, y, absent=True)
            except (FitError, FloatingPointError, ValueError, ZeroDivisionError):
                continue
            fixed = not reduced.effect(y).params
            t = target - cy[:, 0] if fixed else target
            M = np.column_stack(base + ([] if fixed else [cy]))
            if not (np.all(np.isfinite(M)) and np.all(np.isfinite(t))):
                continue
            coef, *_ = np.linalg.lstsq(M, t, rcond=None)
            rss = float(np.sum((t - M @ coef) ** 2))
            bic_lin = n * math.log(max(rss, 1e-300) / n) + M.shape[1] * math.log(n)
            if bic_lin - final.bic > SWAP_SCREEN * threshold:
                continue
            try:
                fit = constrained_fit(data, reduced.with_effect(y), protect={y})
            except FitError:
                continue
            cost = fit.result.bic - final.bic
            if cost < threshold and fit.ok:
                out.append((cost, x, y, fit.result))
    out.sort(key=lambda t: t[0])
    return out


def confounded_text(data: Measurements, final: FitResult, swap: FitResult, x: str, y: str, cost: float,
                     threshold: float) -> str:
    base = final.model.base
    text = (f"{x} and {y} explain these data almost equally well ({y} instead of {x} costs only ΔBIC {cost:.1f} "
            f"< {threshold:g}): they are confounded in this data design; {base}.EI = {final.model.EI:.4g} with "
            f"{x} but {swap.model.EI:.4g} with {y}")
    try:
        joint = data.fit(final.model.with_effect(y))
        strong = []
        for i in range(len(joint.params)):
            for j in range(i + 1, len(joint.params)):
                rr = joint.corr[i, j]
                a, b = joint.params[i], joint.params[j]
                if np.isfinite(rr) and abs(rr) > 0.9 and {a.effect, b.effect} & {x, y}:
                    strong.append(f"{a.key}~{b.key} r = {rr:+.3f}")
        if strong:
            text += f"; fitted together: {', '.join(strong)}"
    except FitError:
        pass
    hints = [h for h in (final.model.effect(x).hint, final.model.effect(y).hint) if h]
    return text + (f"; to separate them: {'; '.join(dict.fromkeys(hints))}" if hints else "")

