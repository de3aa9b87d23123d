"""Which physical effect is the model missing? Stepwise selection of effects by BIC.

At each step the current model plus each candidate effect is fitted (nonlinear
least squares, every parameter jointly with EI, from the current estimates), the
candidates are ranked by ΔBIC = BIC(current) − BIC(current + effect) (positive =
better), and the best is added while ΔBIC ≥ 10 ("very strong" evidence on the
Kass–Raftery scale: on pure noise a spurious effect almost never reaches it).
When no single effect passes, the most promising pairs are tried together (two
effects that each look like a change of EI alone, e.g. a heavier tip and a softer
shoulder, only show together). After the forward pass each selected effect must
still earn ΔBIC ≥ 10 given the others or it is removed again, and a selected
effect is exchanged for an unselected one when that lowers BIC.

Physics constrains every fit: a stiffness that comes out negative is pinned at its
bound ∞ (that compliance is negligible in these data) and the rest refitted; a
length effect may not leave a free length ≤ 0 or make the boom longer than the part
behind the clamp allows; a load effect may not make the end mass negative. A
candidate that fits only with such values is *implausible*: it is reported, never
selected (it stands in for some other effect).

Every step reports each candidate's ΔBIC, RMS, parameters with 95% CIs and the
cross-validated RMS with whole lengths held out (grouped K-fold: a model that only
interpolates between the lengths it saw does not look better than it is).

Warnings (plain words, with the measurement that would help):
- parameters correlated |r| > 0.95 in the selected model (from the fitter);
- a selected effect that another candidate replaces at a BIC cost < 10: the two are
  confounded in this design; how EI moves between them, their correlation fitted
  together and the measurements that separate them are named;
- implausible candidates that would have won, pinned parameters, parameters at bounds;
- uncertainties that could not be estimated (a singular design);
- candidates the data cannot test at all (beam-column with every pitch at 0);
- an added effect that does not lower the cross-validated error.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np

from typing import TYPE_CHECKING

from ..calibration.fit import FitResult
from ..errors import ConfigError, FitError
from ..physics.model import BoomModel
from .defaults import CV_FOLDS, DELTA_BIC  # beside the CLI, which shows them
from .measurements import Measurements

if TYPE_CHECKING:  # pragma: no cover
    from .adequacy import Adequacy
    from .form import MissingForm

log = logging.getLogger(__name__)


# ---- candidates ---------------------------------------------------------------------

def candidate_names(model: BoomModel, include: list[str] | None = None) -> list[str]:
    """Every effect of the model's kind in its registry that is not in the model (``include`` narrows)."""
    reg = model.registry
    pool = [n for n in reg.names(model.kind) if reg.get(n).stage != "base" and n not in model.params]
    if not include:
        return pool
    for name in include:
        reg.get(name, model.kind)  # unknown names: one-line error listing what exists
        if name in model.params:
            raise ConfigError(f"candidate '{name}' is already in the start model")
    return [n for n in include if n in pool]


def _perturbed(model: BoomModel, name: str) -> BoomModel:
    """The model with effect ``name`` at clearly non-default values (to see if the data feel it)."""
    eff = model.effect(name)
    values = {}
    for p in eff.params:
        d = model.params.get(name, {}).get(p.name, p.default)
        if p.scale == "inverse":
            values[p.name] = d / 2.0 if math.isfinite(d) and d != 0 else 1.0
        else:
            values[p.name] = d + (0.1 * abs(d) if d else 0.01)
    return model.with_effect(name, values)


def effect_is_testable(data: Measurements, model: BoomModel, name: str) -> bool:
    """False when effect ``name`` changes no prediction on these data (e.g. beam-column at pitch 0)."""
    with np.errstate(all="ignore"):
        ref = data.prediction_vector(model)
        scale = float(np.nanmax(np.abs(ref))) if ref.size else 1.0
        if data.kind == "poses":  # tip positions: the scale is the deflection, not the reach
            scale = float(np.nanmax(np.abs(data.predicted(model)))) if len(data) else 1.0
        tries = [model.with_effect(name), _perturbed(model, name)]
        preds = [data.prediction_vector(m) for m in tries]
    tol = 1e-9 * max(scale, 1e-12)
    diffs = [np.nanmax(np.abs(p - ref)) for p in preds] + [np.nanmax(np.abs(preds[0] - preds[1]))]
    return any(np.isfinite(d) and d > tol for d in diffs) or not all(np.isfinite(p).all() for p in preds)


def effective_length_change(data: Measurements, model: BoomModel) -> np.ndarray:
    """Free length after the model's length-stage effects minus the stated one, per measurement (m)."""
    L = data.free_length_m
    if data.model_kind == "static":
        b = model.conditions(L, data.frame["load_n"].to_numpy(float), np.radians(data.frame["pitch_deg"].to_numpy(float)))
    else:
        b = model.conditions(L)
    for name, values in model.params.items():
        eff = model.effect(name)
        if eff.stage == "length":
            b.L = np.asarray(eff(b, **values), dtype=float)
    return np.broadcast_to(b.L, L.shape) - L


def implausibilities(result: FitResult, data: Measurements | None = None) -> dict[str, str]:
    """{key: why} for fitted values that are physically implausible.

    A parameter below its plausible minimum (a negative stiffness); and, given the data,
    a length effect that leaves a free length ≤ 0, or makes one longer than the stated
    length plus the boom that lies behind the stated clamp (``data.max_extra_length_m``,
    the robot's ``boom_length_offset_m``): the boom cannot bend behind its pitch axis.
    """
    out = {}
    for p in result.params:
        meta = result.model.effect(p.effect).param(p.name)
        if p.value < meta.plausible_min:
            what = "negative stiffness" if meta.scale == "inverse" else f"below {meta.plausible_min:g}"
            out[p.key] = f"{p.key} = {p.value:.4g} {p.unit} ({what})"
    if data is not None:
        lengths = [e for e in result.model.params if result.model.effect(e).stage == "length"]
        if lengths:
            change = effective_length_change(data, result.model)
            L = data.free_length_m
            why = None
            if not np.all(np.isfinite(change)) or np.any(L + change <= 0):
                i = int(np.nanargmin(L + change)) if np.isfinite(change).any() else 0
                why = f"a free length ≤ 0 (at the stated {L[i]:.4g} m)"
            elif data.max_extra_length_m is not None and np.max(change) > data.max_extra_length_m + 1e-9:
                why = (f"free lengths {np.max(change):.3g} m longer than stated, but only {data.max_extra_length_m:g} m "
                       "of boom lies behind the stated clamp (the robot's boom_length_offset_m)")
            if why:
                for e in lengths:
                    out[e] = f"{e} gives {why}"
        masses = [e for e in result.model.params if result.model.effect(e).stage == "load"]
        if masses:
            tip = _end_load(data, result.model)
            if np.any(tip < 0):
                for e in masses:
                    out[e] = f"{e} gives a negative end mass (tip weight {float(np.min(tip)):.3g} N with no load)"
        # each effect's physically plausible range in terms of these data (analysis/plausibility.py)
        from .plausibility import implausible_selection

        for e, why in implausible_selection(data, result, selected=list(result.model.effects)).items():
            out.setdefault(e, why)
    return out


def _end_load(data: Measurements, model: BoomModel) -> np.ndarray:
    """The tip weight (static, N) or end mass × g (vibration) after load-stage effects, with no added load."""
    L = data.free_length_m
    b = model.conditions(L, 0.0, 0.0)
    for stage in ("length", "load"):
        for name, values in model.params.items():
            eff = model.effect(name)
            if eff.stage == stage:
                out = np.asarray(eff(b, **values), dtype=float)
                if stage == "length":
                    b.L = out
                elif data.model_kind == "static":
                    b.F = out
                else:
                    b.M = out
    value = b.F if data.model_kind == "static" else np.asarray(b.M) * model.g
    return np.broadcast_to(np.asarray(value, dtype=float), L.shape)


def implausible(result: FitResult, data: Measurements | None = None) -> list[str]:
    """Keys of implausible fitted values (see :func:`implausibilities`)."""
    return list(implausibilities(result, data))


def _pin_value(meta) -> float | None:
    """Where an implausible parameter is held: a stiffness at ∞ (zero compliance), else its minimum."""
    if meta.scale == "inverse" and meta.plausible_min <= 0:
        return math.inf
    return meta.plausible_min if math.isfinite(meta.plausible_min) else None


@dataclass
class ConstrainedFit:
    result: FitResult
    pinned: list[str] = field(default_factory=list)  # 'effect.param' held at a physical bound
    removed: list[str] = field(default_factory=list)  # effects dropped (stand-ins made implausible)
    bad: dict[str, str] = field(default_factory=dict)  # what is still implausible

    @property
    def ok(self) -> bool:
        return not self.bad


def constrained_fit(data: Measurements, model: BoomModel, removable=frozenset(), protect=frozenset()) -> ConstrainedFit:
    """Least squares with the physical constraints enforced one at a time.

    A value that comes out implausible is, in turn: for an effect in ``protect`` (the
    candidate being tried) left as it is and reported in ``bad``; for an effect in
    ``removable`` (an earlier stand-in) dropped; otherwise pinned at its bound (a
    negative stiffness at ∞: that compliance is negligible in these data) — then the
    rest is refitted. Pinned parameters are not counted as free in BIC.
    """
    res = data.fit(model)
    fixed: set[str] = set()
    out = ConstrainedFit(res)
    for _ in range(len(model.free_parameters()) + 2):
        bad = implausibilities(res, data)
        out.result, out.bad = res, bad
        if not bad:
            return out
        if any(k.split(".")[0] in protect for k in bad):
            return out
        work = None
        for key in bad:
            eff = key.split(".")[0]
            if eff in removable and eff in res.model.params:
                work = res.model.without_effect(eff)
                out.removed.append(eff)
                break
            if "." in key and key not in fixed:
                pin = _pin_value(res.model.effect(eff).param(key.split(".")[1]))
                if pin is not None:
                    work = res.model.copy()
                    work.set(eff, key.split(".")[1], pin)
                    fixed.add(key)
                    out.pinned.append(key)
                    break
        if work is None:
            return out
        res = data.fit(work, fixed=frozenset(k for k in fixed if k.split(".")[0] in work.params))
        for key in out.pinned:
            eff, par = key.split(".")
            if eff in res.model.params:
                res.model.ci95[key] = [res.model.get(eff, par)] * 2
    out.result, out.bad = res, implausibilities(res, data)
    return out


# ---- cross-validation with whole lengths held out ---------------------------------------

def length_folds(lengths: np.ndarray, k: int = CV_FOLDS, decimals: int = 4) -> list[np.ndarray]:
    """Test masks of a grouped K-fold: each distinct length is wholly in one fold.

    Lengths are sorted and dealt round-robin (fold = rank mod K), so every fold spans
    the range; K = min(k, number of lengths). Fewer than 3 lengths: no folds.
    """
    L = np.round(np.asarray(lengths, dtype=float), decimals)
    groups = np.unique(L)
    if groups.size < 3:
        return []
    k = min(k, groups.size)
    fold_of = {g: i % k for i, g in enumerate(groups)}
    idx = np.array([fold_of[v] for v in L])
    return [idx == f for f in range(k)]


def cross_validated_rms(data: Measurements, model: BoomModel, folds: list[np.ndarray]) -> float | None:
    """RMS of held-out residuals (fit units: m, or relative) with whole lengths held out."""
    if not folds:
        return None
    sq, n = 0.0, 0
    for test in folds:
        train = data.subset(~test)
        held = data.subset(test)
        try:
            fit = train.fit(model)
        except FitError:
            return None
        r = held.weighted_residuals(fit.model)
        if not np.all(np.isfinite(r)):
            return None
        sq += float(np.sum(r**2))
        n += r.size
    return math.sqrt(sq / n) if n else None


# ---- results -----------------------------------------------------------------------------

def _params_dict(result: FitResult) -> dict:
    """{effect: {param: {value, ci95, stderr, unit}}}, pinned parameters included (``pinned``: true)."""
    out = result.effect_params()
    for key in _pinned_keys(result):
        eff, par = key.split(".")
        v = result.model.get(eff, par)
        out.setdefault(eff, {})[par] = {"value": v, "ci95": [v, v], "stderr": 0.0,
                                        "unit": result.model.effect(eff).param(par).unit, "pinned": True}
    return out


@dataclass
class Candidate:
    """One candidate effect fitted on top of a step's model."""

    effect: str
    result: FitResult | None = None
    delta_bic: float = -math.inf
    cv_rms: float | None = None
    status: str = "fitted"  # fitted | implausible | untestable | failed
    note: str = ""
    replaces: list[str] = field(default_factory=list)  # earlier effects this one is swapped in for
    pinned: list[str] = field(default_factory=list)  # parameters held at a physical bound in this fit

    @property
    def rms(self) -> float:
        return self.result.rms if self.result is not None else math.nan

    @property
    def eligible(self) -> bool:
        return self.status == "fitted" and math.isfinite(self.delta_bic)

    def to_dict(self, unit: str) -> dict:
        return {
            "effect": self.effect, "delta_bic": self.delta_bic if math.isfinite(self.delta_bic) else None,
            f"rms_{unit}": self.rms if math.isfinite(self.rms) else None, f"cv_rms_{unit}": self.cv_rms,
            "params": _params_dict(self.result) if self.result is not None else {},
            "status": self.status, "note": self.note, "replaces": list(self.replaces),
            "pinned": list(self.pinned),
            "warnings": list(self.result.warnings) if self.result is not None else [],
        }


@dataclass
class Step:
    """The model at one step, every candidate tried on it, and what was added."""

    index: int
    result: FitResult
    cv_rms: float | None
    candidates: list[Candidate]
    added: str | None = None
    together_with: str | None = None  # added as a pair (neither alone reached the threshold)
    pairs: list[Candidate] = field(default_factory=list)  # pairs tried when no single effect passed

    @property
    def effects(self) -> list[str]:
        return self.result.model.effects

    def to_dict(self, unit: str) -> dict:
        return {"step": self.index, "effects": self.effects, f"rms_{unit}": self.result.rms,
                "bic": self.result.bic, f"cv_rms_{unit}": self.cv_rms, "added": self.added,
                "together_with": self.together_with,
                "pairs": [p.to_dict(unit) for p in self.pairs[:5]],
                "params": _params_dict(self.result),
                "candidates": [c.to_dict(unit) for c in self.candidates]}


@dataclass
class Diagnosis:
    """What ``diagnose`` found: the steps, the selected effects, the final fit, warnings."""

    data: Measurements
    steps: list[Step]
    final: FitResult
    final_cv_rms: float | None
    selected: list[str]
    removed: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    threshold: float = DELTA_BIC
    adequacy: "Adequacy | None" = None  # does the final model explain the data to the noise?
    implausible: dict[str, str] = field(default_factory=dict)  # selected effects outside their physical range
    form: "MissingForm | None" = None  # the missing term's scaling law, when the model is inadequate
    outliers: list[dict] = field(default_factory=list)  # {row, residual, studentised}
    robust: bool = False

    @property
    def verdict(self) -> str:
        """'explained' (adequate, plausible), 'inadequate' (still missing something) or 'implausible'."""
        if self.adequacy is not None and not self.adequacy.adequate:
            return "inadequate"
        return "implausible" if self.implausible else "explained"

    def verdict_text(self) -> str:
        """The verdict in one plain sentence."""
        chosen = ", ".join(self.selected) or "the start model"
        if self.verdict == "explained":
            return f"explained: {chosen} {self.adequacy.summary() if self.adequacy else ''}".strip()
        if self.verdict == "implausible":
            why = "; ".join(self.implausible.values())
            return (f"implausible: {chosen} fits, but {why}: it stands in for something else, not the answer")
        text = (f"inadequate — {self.adequacy.summary()}; {chosen} is the best the library offers, not the answer")
        if self.form is not None and self.form.found:
            text += f". The residual's form: {self.form.summary()}"
        return text

    @property
    def start(self) -> FitResult:
        return self.steps[0].result

    @property
    def rms_before(self) -> float:
        return self.start.rms

    @property
    def rms_after(self) -> float:
        return self.final.rms

    @property
    def ranking(self) -> list[Candidate]:
        """How much each candidate alone explains the start model's residuals (step 0), best first."""
        return self.steps[0].candidates

    @property
    def model(self) -> BoomModel:
        return self.final.model

    def to_dict(self) -> dict:
        u = self.data.unit
        out = {
            "data": self.data.source, "kind": self.data.kind, "unit": u, "n": self.final.n,
            "start_effects": self.start.model.effects,
            "rms_before": self.rms_before, "rms_after": self.rms_after,
            f"rms_before_{u}": self.rms_before, f"rms_after_{u}": self.rms_after,
            f"cv_rms_before_{u}": self.steps[0].cv_rms, f"cv_rms_after_{u}": self.final_cv_rms,
            "selected": list(self.selected), "removed": list(self.removed),
            "ranking": [c.to_dict(u) for c in self.ranking],
            "steps": [s.to_dict(u) for s in self.steps],
            "model": self.final.model.describe(),
            "params": {f"{e}.{k}": v for e, ps in _params_dict(self.final).items() for k, v in ps.items()},
            "bic_before": self.start.bic, "bic_after": self.final.bic,
            "threshold_delta_bic": self.threshold,
            "warnings": list(self.warnings),
            "verdict": self.verdict, "verdict_text": self.verdict_text(),
            "implausible": dict(self.implausible), "outliers": list(self.outliers), "robust": self.robust,
            "missing_term": self.form.to_dict() if self.form is not None else None,
        }
        if self.adequacy is not None:
            a = self.adequacy.to_dict()
            out.update({"adequate": a["adequate"], self.adequacy.noise_key: a[self.adequacy.noise_key],
                        "noise_source": a["noise_source"], "lack_of_fit": a["lack_of_fit"], "adequacy": a})
        if self.data.kind == "poses":  # the fit's RMS is over x, y, z: the 3-D tip error RMS is √3 of it
            out["tip_rms_before_m"] = self.rms_before * math.sqrt(3)
            out["tip_rms_after_m"] = self.rms_after * math.sqrt(3)
        return out


# ---- the selection -------------------------------------------------------------------

def _fit_candidate(data: Measurements, current: FitResult, name: str, folds, with_cv: bool,
                   replaceable: frozenset = frozenset()) -> Candidate:
    """Fit ``current`` + ``name`` under the physical constraints (see :func:`constrained_fit`):
    an earlier-selected effect (in ``replaceable``) that the candidate drives to nonsense is
    dropped (the candidate replaces it); a base stiffness driven negative is pinned at ∞."""
    cand = Candidate(name)
    model = current.model
    try:
        if not effect_is_testable(data, model, name):
            cand.status = "untestable"
            hint = model.effect(name).hint
            cand.note = f"changes no prediction on these measurements{'; ' + hint if hint else ''}"
            return cand
        fit = constrained_fit(data, model.with_effect(name), removable=replaceable, protect={name})
    except FitError as exc:
        cand.status, cand.note = "failed", str(exc)
        return cand
    res = fit.result
    cand.result, cand.delta_bic = res, current.bic - res.bic
    cand.replaces, cand.pinned = list(fit.removed), list(fit.pinned)
    notes = []
    if fit.removed:
        notes.append(f"replaces {', '.join(fit.removed)}")
    if fit.pinned:
        notes.append(f"{', '.join(fit.pinned)} pinned at the physical bound")
    if not fit.ok:
        cand.status = "implausible"
        notes.append(f"only with physically implausible {'; '.join(fit.bad.values())}: it stands in for another effect")
    elif not np.all(np.isfinite(res.residuals)):
        cand.status = "failed"
        notes.append("non-finite predictions at the optimum")
    cand.note = "; ".join(notes)
    if with_cv and cand.status == "fitted":
        cand.cv_rms = cross_validated_rms(data, res.model, folds)
    return cand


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


def _fit_pairs(data: Measurements, current: FitResult, singles: list[Candidate],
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
MAX_ROUNDS = 4  # forward → prune → exchange rounds (each lowers BIC; a state is never revisited)


def _swaps(data: Measurements, final: FitResult, selected: list[str], others: list[str],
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


def _confounded_text(data: Measurements, final: FitResult, swap: FitResult, x: str, y: str, cost: float,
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


def _refit_intervals(data: Measurements, result: FitResult) -> FitResult:
    """``result`` again with ``data``'s intervals (the profile likelihood where parameters are
    confounded); the same optimum (pinned parameters held), else ``result`` unchanged."""
    try:
        again = data.fit(result.model, fixed=frozenset(_pinned_keys(result)))
    except FitError:
        return result
    same = abs(again.rss - result.rss) <= 1e-6 * max(result.rss, 1e-300) and again.k == result.k
    return again if same else result


def _pinned_keys(result: FitResult) -> list[str]:
    """Model parameters held fixed in ``result`` (at a physical bound), not fitted."""
    free = {p.key for p in result.params}
    return [f"{e}.{p}" for e, p in result.model.free_parameters() if f"{e}.{p}" not in free]


class _Selection:
    """The state of one diagnose run: the current fit, the path of steps, the notes."""

    def __init__(self, data, start_model, pool, threshold, fold_masks, cv):
        self.data, self.pool, self.threshold = data, pool, threshold
        self.fold_masks, self.cv = fold_masks, cv
        self.fixed = set(start_model.effects)  # the user's start effects are never removed
        start = constrained_fit(data, start_model)
        self.current = start.result
        self.start_notes = [f"start model: {why}; pinned at its physical bound" for why in
                            (start.pinned and [", ".join(start.pinned)] or [])]
        self.start_notes += [f"start model: {why}" for why in start.bad.values()]
        self.steps: list[Step] = []
        self.selected: list[str] = []
        self.removed: list[str] = []
        self.notes: list[tuple[str, str]] = []  # (effect concerned, note): kept if it stays selected
        self.events: list[str] = []  # removals and exchanges, always reported

    def cv_of(self, model: BoomModel) -> float | None:
        return cross_validated_rms(self.data, model, self.fold_masks) if self.fold_masks else None

    def forward(self, limit: int) -> None:
        data, threshold = self.data, self.threshold
        while True:
            current = self.current
            tried = [_fit_candidate(data, current, n, self.fold_masks, self.cv == "all" and bool(self.fold_masks),
                                    frozenset(self.selected))
                     for n in self.pool if n not in current.model.params]
            tried.sort(key=lambda c: (c.eligible, c.delta_bic if math.isfinite(c.delta_bic) else -1e300),
                       reverse=True)
            step = Step(len(self.steps), current, self.cv_of(current.model), tried)
            self.steps.append(step)
            broken = {c.effect for c in tried if c.status == "failed" and "cannot be evaluated" in c.note}
            self.pool = [n for n in self.pool if n not in broken]  # a broken user effect is tried once
            eligible = [c for c in tried if c.eligible]
            if eligible and eligible[0].delta_bic >= threshold and len(self.selected) < limit:
                best = eligible[0]
                step.added = best.effect
                for old in best.replaces:
                    self._drop(old, f"{best.effect} replaced {old}: with {best.effect} in the model {old} fits "
                                    "only with a physically implausible value (it was a stand-in)")
                self.selected.append(best.effect)
                for c in tried:
                    if c.status == "implausible" and c.delta_bic > best.delta_bic:
                        self.notes.append((best.effect, f"{c.effect} would lower BIC by {c.delta_bic:.1f} but "
                                                        f"{c.note}; not selected"))
                log.info("step %d: + %s (ΔBIC %.1f, RMS %.4g)", step.index, best.effect, best.delta_bic, best.rms)
                self.current = best.result
                continue
            # No single effect earns its place. Two may still do so together when each alone
            # is masked by EI (a heavier tip and a softer shoulder both look like a lower EI;
            # together they do not): look one step further.
            if len(self.selected) + 2 > limit:
                return
            step.pairs = _fit_pairs(data, current, [c for c in tried if c.status in ("fitted", "implausible")],
                                    frozenset(self.selected))
            good = [p for p in step.pairs if p.eligible]
            if not good or good[0].delta_bic < threshold:
                return
            first, second = good[0].effect.split("+")
            step.added, step.together_with = first, second
            for old in good[0].replaces:
                self._drop(old, f"{first} and {second} replaced {old} (it was a stand-in)")
            self.selected += [first, second]
            log.info("step %d: + %s together (ΔBIC %.1f)", step.index, good[0].effect, good[0].delta_bic)
            self.current = good[0].result

    def _drop(self, name: str, why: str) -> None:
        self.selected.remove(name)
        self.removed.append(name)
        self.events.append(why)

    def prune(self) -> bool:
        """Remove selected effects that no longer earn ΔBIC ≥ threshold given the others."""
        changed = False
        while len(self.selected) > 1:
            losses = []
            for name in self.selected:
                try:
                    fit = constrained_fit(self.data, self.current.model.without_effect(name))
                except FitError:
                    continue
                if fit.ok:
                    losses.append((fit.result.bic - self.current.bic, name, fit.result))
            if not losses:
                break
            loss, name, res = min(losses, key=lambda t: t[0])
            if loss >= self.threshold:
                break
            others = ", ".join(e for e in res.model.effects) or "the base alone"
            self._drop(name, f"{name} was removed again: with {others} in the model it no longer earns "
                             f"ΔBIC ≥ {self.threshold:g} (ΔBIC {loss:.1f})")
            self.current, changed = res, True
        return changed

    def exchange(self) -> bool:
        """Swap a selected effect for an unselected one when that lowers BIC (a better local optimum)."""
        others = [n for n in self.pool if n not in self.current.model.params]
        movable = [e for e in self.selected if e not in self.fixed]
        swaps = [t for t in _swaps(self.data, self.current, movable, others, self.threshold) if t[0] < 0]
        if not swaps:
            return False
        cost, x, y, res = swaps[0]
        self._drop(x, f"{y} replaced {x}: the model with {y} instead fits better (BIC lower by {-cost:.1f})")
        self.selected.append(y)
        self.current = res
        return True


def diagnose(data: Measurements, model: BoomModel, candidates: list[str] | None = None,
             threshold: float = DELTA_BIC, folds: int = CV_FOLDS, cv: str = "all", prune: bool = True,
             max_steps: int | None = None, max_extra_length_m: float | None = None,
             noise: float | None = None, robust: bool = False, assess: bool = True) -> Diagnosis:
    """Forward-select effects for ``model`` on ``data`` (see module docstring).

    ``cv``: "all" (every candidate's cross-validated RMS), "selected" (only each step's
    model) or "none". ``candidates``: names to try (default: every effect not in the model).
    ``prune``: after the forward pass, remove effects made redundant and exchange an effect
    for a better one (stepwise selection); False = pure forward selection.
    ``max_extra_length_m``: how much boom lies behind the stated clamp (the robot's
    ``boom_length_offset_m``); a length effect may not lengthen the boom by more.
    ``noise``: the measurement noise σ (data units) when the data cannot tell it (no
    replicates, no visible resolution); ``robust``: a soft-L1 loss (outliers weigh less).
    ``assess``: judge the final model's adequacy, the plausibility of the selection, the
    form of a missing term, outliers (False: the selection alone, as before).
    """
    data.check_model(model)
    if robust:
        data = replace(data, loss="soft_l1", f_scale=_robust_scale(data, model, noise))
    if max_extra_length_m is not None:
        data = replace(data, max_extra_length_m=float(max_extra_length_m))
    if cv not in ("all", "selected", "none"):
        raise ConfigError(f"cv must be 'all', 'selected' or 'none', not '{cv}'")
    pool = candidate_names(model, candidates)
    fold_masks = length_folds(data.length_m, folds) if cv != "none" else []
    warnings: list[str] = []
    if cv != "none" and not fold_masks:
        warnings.append("cross-validation needs at least 3 distinct lengths; the CV RMS is not reported")

    # the search compares fits by BIC and CV and needs no intervals: linearised ones (cheap); the
    # chosen model is refitted below with the honest (profile where confounded) intervals
    sel = _Selection(replace(data, intervals="jacobian"), model, pool, threshold, fold_masks, cv)
    limit = len(pool) if max_steps is None else max_steps
    seen: set[frozenset] = set()
    for _ in range(MAX_ROUNDS):
        sel.forward(limit)
        if not prune:
            break
        changed = sel.prune()
        changed = sel.exchange() or changed
        state = frozenset(sel.current.model.effects)
        if not changed or state in seen:
            break
        seen.add(state)
    final = sel.current
    if final is not sel.steps[-1].result:  # the path ended in a removal/exchange: show the model reached
        sel.steps.append(Step(len(sel.steps), final, sel.cv_of(final.model), []))
    honest = _refit_intervals(data, final)
    if honest is not final:
        sel.steps[-1] = replace(sel.steps[-1], result=honest)
        final = honest
    steps = sel.steps
    final_cv = steps[-1].cv_rms

    # warnings on the chosen model and on the path that led to it
    warnings += sel.start_notes
    warnings += [text for eff, text in sel.notes if eff in sel.selected]
    warnings += sel.events
    others = [n for n in pool if n not in final.model.params]
    for cost, x, y, swap in _swaps(data, final, [e for e in sel.selected], others, threshold):
        warnings.append(_confounded_text(data, final, swap, x, y, cost, threshold))
    for w in final.warnings:
        if w not in warnings:
            warnings.append(w)
    for key in _pinned_keys(final):
        warnings.append(f"{key} is pinned at its physical bound ({final.model.get(*key.split('.')):g}): the free fit "
                        "wanted an impossible value, so that part of the model is negligible in these data")
    for prev, step in zip(steps, steps[1:]):
        if prev.added and prev.cv_rms is not None and step.cv_rms is not None and step.cv_rms > prev.cv_rms * 1.05:
            warnings.append(f"adding {prev.added} lowered the RMS ({prev.result.rms:.4g} → {step.result.rms:.4g}) "
                            f"but not the error on held-out lengths (CV {prev.cv_rms:.4g} → {step.cv_rms:.4g}): "
                            "it may only fit these lengths")
    for c in steps[0].candidates:
        if c.status == "untestable" and c.effect not in sel.selected:  # e.g. a hub inertia, testable once a spring is in
            warnings.append(f"{c.effect} cannot be tested on these data: it {c.note}")
        elif c.status == "failed":
            warnings.append(f"{c.effect} could not be fitted: {c.note}")
    diag = Diagnosis(data=data, steps=steps, final=final, final_cv_rms=final_cv, selected=list(sel.selected),
                     removed=sel.removed, warnings=warnings, threshold=threshold, robust=robust)
    if assess:
        _assess(diag, model, noise, candidates, threshold, folds, max_extra_length_m)
    return diag


def _robust_scale(data: Measurements, model: BoomModel, noise: float | None) -> float:
    """The soft-L1 scale: residuals beyond it count linearly (the noise, or the start fit's MAD)."""
    if noise:
        return float(noise)
    r = data.fit(model).residuals
    mad = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    return max(mad, 1e-9)


OUTLIER_T = 4.0  # |studentised residual| beyond which a measurement is named


def outlier_rows(data: Measurements, result: FitResult, scale: float | None = None,
                 residuals: np.ndarray | None = None) -> list[dict]:
    """Measurements whose studentised residual exceeds 4 (robust scale: the MAD, or ``scale``).

    ``residuals``: use these (e.g. after the missing term) instead of the fit's. More than
    10% of the rows beyond ±4 is structure, not outliers: nothing is named then.
    """
    from .adequacy import sensitivities

    r = data.residuals(result.model) if residuals is None else np.asarray(residuals, dtype=float)
    if r.size < 8:
        return []
    s = scale or 1.4826 * float(np.median(np.abs(r - np.median(r))))
    if not s > 0:
        return []
    J = sensitivities(data, result.model)
    try:
        h = np.einsum("ij,jk,ik->i", J, np.linalg.pinv(J.T @ J), J) if J.size else np.zeros(r.size)
    except np.linalg.LinAlgError:
        h = np.zeros(r.size)
    t = r / (s * np.sqrt(np.clip(1 - h, 1e-6, None)))
    rows = data.frame["_row"].to_numpy(int) if "_row" in data.frame else np.arange(r.size) + 2
    out = [{"row": int(rows[i]), "residual": float(r[i]), "studentised": float(t[i])}
           for i in np.flatnonzero(np.abs(t) > OUTLIER_T)]
    return out if len(out) <= max(2, 0.1 * r.size) else []


def _assess(diag: Diagnosis, start_model: BoomModel, noise, candidates, threshold, folds, max_extra) -> None:
    """Adequacy, plausibility, the missing term's form, outliers and duplicates (see the module docstring)."""
    from .adequacy import assess_fit
    from .plausibility import implausible_selection

    data, final = diag.data, diag.final
    diag.adequacy = a = assess_fit(data, final, noise)
    diag.implausible = implausible_selection(data, final, prior_EI=start_model.EI, selected=diag.selected)
    for g in a.duplicates:
        rows = ", ".join(str(i + 2) for i in g)
        diag.warnings.append(f"rows {rows} of {data.source} are identical in every column: a copied row, counted "
                             "once for the noise (not independent repeats); remove the copies")
    if not a.adequate and data.kind == "static":
        diag.form = _best_form(data, diag, noise)
    if diag.robust:
        return
    # judged after the missing term when one was found: a structured residual is not an outlier
    diag.outliers = outlier_rows(data, final, residuals=diag.form.corrected_residuals if diag.form else None)
    if diag.outliers:
        rows = ", ".join(f"{o['row']} ({o['studentised']:+.1f}σ)" for o in diag.outliers)
        text = (f"outliers in {data.source}: row(s) {rows} have studentised residuals beyond ±{OUTLIER_T:g}; "
                "check them, or refit with --robust (a soft-L1 loss)")
        try:
            rob = diagnose(data, start_model, candidates=candidates, threshold=threshold, folds=folds, cv="none",
                           max_extra_length_m=max_extra, noise=noise, robust=True, assess=False)
            if set(rob.selected) != set(diag.selected):
                text += (f"; a robust refit selects {', '.join(rob.selected) or 'nothing'} instead of "
                         f"{', '.join(diag.selected) or 'nothing'}: the outliers change which physics is named")
        except FitError:
            pass
        diag.warnings.append(text)


def _best_form(data: Measurements, diag: Diagnosis, noise):
    """The missing term from the start model's residual or the final one's, whichever explains more."""
    from .form import find_form

    best, best_bic = None, math.inf
    fits = [diag.start] + ([diag.final] if diag.final is not diag.start else [])
    for fit in fits:
        try:
            form = find_form(data, fit, noise=noise)
        except (FitError, ValueError, np.linalg.LinAlgError) as exc:
            log.info("form search on %s failed: %s", fit.model.effects, exc)
            continue
        n = form.corrected_residuals.size
        k = fit.k + len(form.chosen)
        bic = n * math.log(max(form.rms_after**2, 1e-300)) + k * math.log(n)
        if form.found and bic < best_bic:
            best, best_bic = form, bic
    return best


# ---- saving the result as a calibration -------------------------------------------------------

def save_calibration(diag: Diagnosis, path, data_path=None, command: str = "diagnose") -> dict:
    """Write the selected model into the calibration TOML ``path`` (its [static]/[vibration]
    table; other tables kept), note the fit in its [fit] table and append a history version.

    User effect files the model needs are stored relative to the calibration's folder, so
    the file works as ``run-grid --model`` / ``compare --model`` from anywhere. Returns
    {"saved", "history", "history_version"}.
    """
    import os
    from pathlib import Path

    from ..io import file_sha256, load_toml
    from ..physics.model import save_model
    from .history import append_history, history_path

    path = Path(path)
    final = diag.model.copy()
    needed = {final.effect(e).source for e in final.params}
    final.effects_files = [os.path.relpath(Path(f).resolve(), path.resolve().parent)
                           for f in final.effects_files if str(Path(f)) in needed or f in needed]
    old = load_toml(path) if path.is_file() else {}
    fit_table = dict(old.get("fit", {}))
    data = diag.data
    entry = {"command": command, f"rms_{data.unit}": diag.rms_after, "n": diag.final.n, "selected": diag.selected}
    if diag.adequacy is not None:  # a calibration that does not explain its data says so where it is kept
        entry["verdict"] = diag.verdict
        entry["adequate"] = bool(diag.adequacy.adequate)
    if data_path is not None:
        entry["data"] = str(data_path)
        if Path(data_path).is_file():
            entry["data_sha256"] = file_sha256(data_path)
    fit_table[data.kind] = entry
    save_model(path, final, extra={"fit": fit_table})
    hist = append_history(path, diag.final, data_path, command=command)
    return {"saved": str(path), "history": str(history_path(path)), "history_version": int(hist["version"].iloc[-1])}


# ---- figures -----------------------------------------------------------------------------

def plot_diagnosis(diag: Diagnosis, out_dir, stem: str = "diagnose") -> list:
    """The error falling step by step (RMS and CV RMS), the first ranking, residuals before/after."""
    from pathlib import Path

    from ..plotting import new_figure, save_figure
    from .compare import compare, plot_comparison

    out_dir = Path(out_dir)
    scale, unit = (1e3, "mm") if diag.data.unit == "m" else (100.0, "%")
    fig, axes = new_figure(ncols=2)
    ax = axes[0][0]
    labels = ["start"] + [f"+ {s.added}" + (f" + {s.together_with}" if s.together_with else "")
                          for s in diag.steps[:-1]]
    x = np.arange(len(diag.steps))
    ax.plot(x, [s.result.rms * scale for s in diag.steps], "o-", label="RMS (in sample)")
    cv = [s.cv_rms * scale if s.cv_rms is not None else np.nan for s in diag.steps]
    if np.isfinite(cv).any():
        ax.plot(x, cv, "s--", label="CV RMS (lengths held out)")
    ax.set_xticks(x, labels[: len(x)] if len(labels) >= len(x) else labels + [""] * (len(x) - len(labels)),
                  rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(f"RMS residual [{unit}]")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title(f"the error falling: {diag.rms_before * scale:.3g} → {diag.rms_after * scale:.3g} {unit}")
    ax = axes[0][1]
    ranked = [c for c in diag.ranking if math.isfinite(c.delta_bic)]
    colours = ["C2" if c.eligible and c.delta_bic >= diag.threshold else "C7" if c.eligible else "C3" for c in ranked]
    ax.barh([c.effect for c in ranked][::-1], [c.delta_bic for c in ranked][::-1], color=colours[::-1])
    ax.axvline(diag.threshold, color="k", lw=0.8, ls="--", label=f"ΔBIC = {diag.threshold:g}")
    ax.set_xlabel("ΔBIC against the start model (higher = explains more)")
    ax.set_title("each candidate alone (red: implausible)")
    ax.legend(fontsize=8)
    paths = [save_figure(fig, out_dir / f"{stem}_steps.png")]
    cmp = compare(diag.data, [("start", diag.start.model), ("selected", diag.model)])
    paths += plot_comparison(cmp, out_dir, stem=stem)
    return paths
