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



# ---- rivals outside the library that this design cannot tell from the selection ---------------

CONFOUND_CORR = 0.9  # the rival's fitted contribution against the selection's (cosine): the same prediction
LOAD_FREE_R2 = 0.99  # an effect's contribution explained this well by one value per (length, pitch)


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(a @ b) / (na * nb) if na > 0 and nb > 0 else 0.0


def _bic(rss: float, n: int, k: int) -> float:
    return n * math.log(max(rss, 1e-300) / n) + k * math.log(n)


def _groups(data: Measurements, cols: list[str]) -> np.ndarray:
    fr = data.frame
    keys = np.column_stack([np.round(fr[c].to_numpy(float), 4) for c in cols if c in fr])
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    return inv.ravel()


def _rival_columns(data: Measurements) -> list[tuple[str, np.ndarray, str, str]]:
    """(name, columns, what it is, the measurement that separates it) of the rivals tried: a drift
    with the reading order (linear, quadratic) and an unloaded shape, one value per length."""
    n = len(data)
    order = np.arange(n, dtype=float) / max(n - 1, 1)
    out = [(f"drift{'' if p == 1 else ' (quadratic)'}", np.column_stack([order**i for i in range(1, p + 1)]),
            "a drift of the readings over the session (the rows' order is when they were read)",
            "read the same conditions again in a shuffled order, or repeat a few of them later in the session: "
            "a drift moves with the time of reading, the boom's physics does not") for p in (1, 2)]
    g = _groups(data, ["length_m", "pitch_deg"])
    levels = int(g.max()) + 1
    if 3 <= levels <= n // 2:
        L = np.unique(np.round(data.length_m, 4))
        step = float(np.min(np.diff(L))) if L.size > 1 else math.nan
        out.append(("unloaded shape per length", np.eye(levels)[g],
                    "a shape of the unloaded boom that changes from one length to the next (a straightness "
                    "error, seams, a local defect), any shape along the boom",
                    f"measure at lengths between these, spaced closer than the {step:.3g} m here: a shape along "
                    "the boom then shows from one length to the next, a smooth law does not"))
    return out


def design_rivals(data: Measurements, start: FitResult, final: FitResult, selected: list[str],
                  threshold: float) -> list[dict]:
    """Explanations outside the library that fit these data as well as the selection (the design cannot
    tell them apart), each with how it was measured and the measurement that would separate them.

    A rival column set X (a drift along the reading order, one unloaded offset per length) is fitted
    linearly with the start model's sensitivities; it ties with the selection when it is itself a very
    strong improvement on the start model with a constant offset (ΔBIC ≥ ``threshold``: a drift or a
    shape, not the offset both hold), its BIC is within ``threshold`` of the
    selection's, and its fitted contribution is the selection's (cosine ≥ CONFOUND_CORR). Separately,
    a selected effect whose contribution does not change with the load at a single pitch (one value per
    length explains it, R² ≥ LOAD_FREE_R2) is any load-independent action with that shape along the
    boom: an unloaded shape, a pull on the tip that does not depend on the payload (a cable, a hose),
    a camera effect; only another pitch (gravity turned relative to the boom) separates them."""
    from .adequacy import parameter_columns

    if data.kind != "static" or not selected:
        return []
    r0 = data.residuals(start.model)
    n = r0.size
    J = parameter_columns(data.predicted, start.model)
    s = data.predicted(final.model) - data.predicted(start.model)
    rf = data.residuals(final.model)
    bic_sel = _bic(float(rf @ rf), n, final.k)
    # a rival must earn its place beyond a constant offset (both rivals hold one: a drift from the first
    # reading, one offset per length), or it would "tie" with any zero offset
    M0 = np.column_stack([J, np.ones(n)]) if J.size else np.ones((n, 1))
    c0, *_ = np.linalg.lstsq(M0, r0, rcond=None)
    bic_start = _bic(float(np.sum((r0 - M0 @ c0) ** 2)), n, start.k + 1)
    chosen = ", ".join(selected)
    out = []
    best: dict = {}
    for name, X, what, how in _rival_columns(data):
        M = np.column_stack([J, X]) if J.size else X
        coef, *_ = np.linalg.lstsq(M, r0, rcond=None)
        q = M @ coef
        rss = float(np.sum((r0 - q) ** 2))
        k = start.k + np.linalg.matrix_rank(M) - (np.linalg.matrix_rank(J) if J.size else 0)
        bic = _bic(rss, n, k)
        corr = _cos(s, q)
        fam = name.split(" (")[0]
        if (bic_start - bic >= threshold and bic - bic_sel < threshold and corr >= CONFOUND_CORR
                and (fam not in best or bic < best[fam]["bic"])):
            best[fam] = {"effect": chosen, "rival": name, "what": what, "corr": corr, "bic": bic,
                         "delta_bic": float(bic - bic_sel), "discriminating_design": how}
    out += list(best.values())
    fr = data.frame
    pitches = np.round(fr["pitch_deg"].to_numpy(float), 3) if "pitch_deg" in fr else np.zeros(n)
    loads = np.round(fr["load_n"].to_numpy(float), 6) if "load_n" in fr else np.zeros(n)
    if np.unique(pitches).size == 1 and np.unique(loads).size >= 2:
        g = _groups(data, ["length_m"])
        for e in selected:
            c = data.predicted(final.model) - data.predicted(final.model.without_effect(e))
            if not np.all(np.isfinite(c)) or float(np.ptp(c)) <= 0:
                continue
            means = np.bincount(g, c) / np.bincount(g)
            r2 = 1.0 - float(np.sum((c - means[g]) ** 2)) / max(float(np.sum((c - c.mean()) ** 2)), 1e-300)
            if r2 >= LOAD_FREE_R2:
                out.append({"effect": e, "rival": "a load-independent action with the same shape along the boom",
                            "what": "an unloaded shape of the boom, a pull or moment on the tip that does not "
                                    "depend on the payload (a cable, a hose, a spring to the base), or a camera "
                                    "effect: at one pitch they give the same deflection at every load",
                            "corr": math.sqrt(max(r2, 0.0)), "bic": None, "delta_bic": 0.0,
                            "discriminating_design": "measure at another pitch: gravity turns relative to the boom, "
                                                     "so a body-fixed shape, a pull from the base and a camera "
                                                     "effect no longer agree"})
    for d in out:
        d.pop("bic", None)
    return out


def rival_text(d: dict) -> str:
    """One sentence: 'A, or equally B (indistinguishable on this design: corr 0.99); measure at …'."""
    db = d.get("delta_bic") or 0.0
    how = ("or equally" if abs(db) < 2 else f"or, with BIC lower by {-db:.0f}," if db < 0 else
           f"or, with BIC higher by only {db:.0f},")
    return (f"{d['effect']}, {how} {d['rival']}: {d['what']} (indistinguishable on this design: corr "
            f"{d['corr']:.2f}); to tell them apart: {d['discriminating_design']}")
