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
from dataclasses import replace

import numpy as np

from ..calibration.fit import FitResult
from ..errors import ConfigError, FitError
from ..physics.model import BoomModel
from .constraints import (
    ConstrainedFit, constrained_fit, effect_is_testable, effective_length_change, implausibilities, implausible,
)
from .defaults import CV_FOLDS, DELTA_BIC  # beside the CLI, which shows them
from .diagnosis import Candidate, Diagnosis, Step, pinned_keys
from .measurements import Measurements
from .diagnose_plots import plot_diagnosis
from .save import save_calibration
from .screening import confounded_text, find_swaps, fit_pairs

log = logging.getLogger(__name__)

# the names diagnose's users import from here (their homes: constraints, diagnosis, save, diagnose_plots)
__all__ = [
    "CV_FOLDS", "DELTA_BIC", "Candidate", "ConstrainedFit", "Diagnosis", "Step", "candidate_names",
    "constrained_fit", "cross_validated_rms", "diagnose", "effect_is_testable", "effective_length_change",
    "implausibilities", "implausible", "length_folds", "outlier_rows", "plot_diagnosis", "save_calibration",
]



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


MAX_ROUNDS = 4  # forward → prune → exchange rounds (each lowers BIC; a state is never revisited)


def _refit_intervals(data: Measurements, result: FitResult) -> FitResult:
    """``result`` again with ``data``'s intervals (the profile likelihood where parameters are
    confounded); the same optimum (pinned parameters held), else ``result`` unchanged."""
    try:
        again = data.fit(result.model, fixed=frozenset(pinned_keys(result)))
    except FitError:
        return result
    same = abs(again.rss - result.rss) <= 1e-6 * max(result.rss, 1e-300) and again.k == result.k
    return again if same else result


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
            step.pairs = fit_pairs(data, current, [c for c in tried if c.status in ("fitted", "implausible")],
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
        swaps = [t for t in find_swaps(self.data, self.current, movable, others, self.threshold) if t[0] < 0]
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
    data = _prepared(data, model, cv, robust, noise, max_extra_length_m)
    pool = candidate_names(model, candidates)
    fold_masks = length_folds(data.length_m, folds) if cv != "none" else []
    warnings: list[str] = []
    if cv != "none" and not fold_masks:
        warnings.append("cross-validation needs at least 3 distinct lengths; the CV RMS is not reported")
    # the search compares fits by BIC and CV and needs no intervals: linearised ones (cheap); the
    # chosen model is refitted below with the honest (profile where confounded) intervals
    sel = _Selection(replace(data, intervals="jacobian"), model, pool, threshold, fold_masks, cv)
    _search(sel, len(pool) if max_steps is None else max_steps, prune)
    final = _final_fit(data, sel)
    _path_warnings(data, sel, final, pool, threshold, warnings)
    diag = Diagnosis(data=data, steps=sel.steps, final=final, final_cv_rms=sel.steps[-1].cv_rms,
                     selected=list(sel.selected), removed=sel.removed, warnings=warnings, threshold=threshold,
                     robust=robust)
    if assess:
        _assess(diag, model, noise, candidates, threshold, folds, max_extra_length_m)
    return diag


def _prepared(data: Measurements, model: BoomModel, cv: str, robust: bool, noise, max_extra_length_m):
    """The data as the search sees them: checked against the model, robust loss, clamp allowance."""
    data.check_model(model)
    if robust:
        data = replace(data, loss="soft_l1", f_scale=_robust_scale(data, model, noise))
    if max_extra_length_m is not None:
        data = replace(data, max_extra_length_m=float(max_extra_length_m))
    if cv not in ("all", "selected", "none"):
        raise ConfigError(f"cv must be 'all', 'selected' or 'none', not '{cv}'")
    return data


def _search(sel: _Selection, limit: int, prune: bool) -> None:
    """Forward → prune → exchange rounds until nothing changes or a state comes back."""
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


def _final_fit(data: Measurements, sel: _Selection) -> FitResult:
    """The model reached, as the last step, refitted with the honest intervals."""
    final = sel.current
    if final is not sel.steps[-1].result:  # the path ended in a removal/exchange: show the model reached
        sel.steps.append(Step(len(sel.steps), final, sel.cv_of(final.model), []))
    honest = _refit_intervals(data, final)
    if honest is not final:
        sel.steps[-1] = replace(sel.steps[-1], result=honest)
        final = honest
    return final


def _path_warnings(data: Measurements, sel: _Selection, final: FitResult, pool: list[str],
                   threshold: float, warnings: list[str]) -> None:
    """Warnings on the chosen model and on the path that led to it, appended to ``warnings``."""
    steps = sel.steps
    warnings += sel.start_notes
    warnings += [text for eff, text in sel.notes if eff in sel.selected]
    warnings += sel.events
    others = [n for n in pool if n not in final.model.params]
    for cost, x, y, swap in find_swaps(data, final, [e for e in sel.selected], others, threshold):
        warnings.append(confounded_text(data, final, swap, x, y, cost, threshold))
    for w in final.warnings:
        if w not in warnings:
            warnings.append(w)
    for key in pinned_keys(final):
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
    elif data.kind == "static" and diag.selected:
        _rival_form(data, diag, noise, threshold)
    if data.kind == "static" and diag.selected:
        from .screening import design_rivals, rival_text

        try:
            diag.confounded = design_rivals(data, diag.start, final, diag.selected, threshold)
        except (FitError, ValueError, np.linalg.LinAlgError) as exc:
            log.info("design rivals failed: %s", exc)
        diag.warnings += [f"not the only answer on this design: {rival_text(d)}" for d in diag.confounded]
    if diag.robust:
        return
    # judged after the missing term when one was found: a structured residual is not an outlier
    diag.outliers = outlier_rows(data, final, residuals=diag.form.corrected_residuals
                                 if diag.form is not None and diag.form.found else None)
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


def _form_bic(fit: FitResult, form) -> float:
    n = form.corrected_residuals.size
    k = fit.k + len(form.chosen) + sum(c.term.family == "root_tanh" for c in form.chosen)
    return n * math.log(max(form.rms_after**2, 1e-300)) + k * math.log(n)


RIVAL_DELTA_BIC = 2.0  # "positive evidence" on the Kass–Raftery scale (DELTA_BIC's 10 is "very strong")


def _rival_form(data: Measurements, diag: Diagnosis, noise, threshold: float) -> None:
    """An adequate selection may still be stand-ins: several library effects that together mimic
    one term outside the library (a tilted camera, ∝ L, mimicked by a pre-curvature, an offset and
    a tip mass). The start model plus the form library's best term is one more rival model, and the
    selection is only the answer when it is the best of the models compared: the rival wins when its
    BIC is lower by ≥ 10 (``threshold``), or by ≥ 2 with fewer parameters (the same fit to the noise
    with fewer terms: BIC's own preference, beyond a tie such as a shoulder spring, which *is* the
    form library's root term)."""
    from .form import find_form

    try:
        form = find_form(data, diag.start, noise=noise)
    except (FitError, ValueError, np.linalg.LinAlgError) as exc:
        log.info("rival form search failed: %s", exc)
        return
    if not form.found:
        return
    r = data.residuals(diag.final.model)
    n = r.size
    bic_sel = n * math.log(max(float(r @ r) / n, 1e-300)) + diag.final.k * math.log(n)
    gain = bic_sel - _form_bic(diag.start, form)
    fewer = diag.start.k + len(form.chosen) < diag.final.k
    if gain >= threshold or (fewer and gain >= RIVAL_DELTA_BIC):
        diag.form, diag.rival_delta_bic = form, float(gain)


def _best_form(data: Measurements, diag: Diagnosis, noise):
    """The missing term from the start model's residual or the final one's, whichever explains more."""
    from .form import find_form

    best, best_bic, unfound = None, math.inf, None
    fits = [diag.start] + ([diag.final] if diag.final is not diag.start else [])
    for fit in fits:
        try:
            form = find_form(data, fit, noise=noise)
        except (FitError, ValueError, np.linalg.LinAlgError) as exc:
            log.info("form search on %s failed: %s", fit.model.effects, exc)
            continue
        bic = _form_bic(fit, form)
        if form.found and bic < best_bic:
            best, best_bic = form, bic
        elif not form.found:
            unfound = form  # no term fits: its shape statement, along the final model's residual
    return best if best is not None else unfound

