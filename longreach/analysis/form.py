"""The form of a missing term: a sparse search for the scaling law of a residual.

When no effect in the library explains the data (``adequacy``), the residual still
says how the missing physics scales. It is regressed on a library of terms built from
the measured quantities — tip force F (N), length L (m), weight per length w = ρg
(N/m), cos θ2, the fitted EI (N·m²) — each a physical mechanism, so each has a
reading, and each with the units of a deflection once its coefficient's unit (derived
by dimensional analysis and printed) is attached:

- **curvature laws** κ = (M/EI)·C·M^(a−1)·L^m, M(s) = cos θ2·(F s + w s²/2): the tip
  deflection is ∫ κ s ds, i.e. ∝ F^a·L^(a+2+m)/EI when the tip load dominates.
  (a, m) = (1, 1) is a bending stiffness that falls with the deployed length,
  (3, 0) a section that softens with moment (Brazier-like ovalisation);
- **root rotations** δ = L·θ(T), T = cos θ2·(F L + w L²/2) the root moment:
  θ ∝ T^a (a root spring, nonlinear for a > 1) or θb·tanh(T/T0) (play at the root
  taken up by the moment; T0 found by a 1-D search);
- **tip terms** δ ∝ F^a independent of L (a compliance at the gripper);
- **large deflection** δ ∝ δ₁³/L², δ₁ the linear beam's deflection: the elastica's
  shortening of the lever arms as the boom bends (the inextensible elastica under a tip
  load gives the coefficient −36/35 exactly to this order: a measured one near −1 *is*
  geometric nonlinearity, not a material softening);
- **frame terms** independent of the load: δ ∝ L (a rotation of the measurement frame or of
  the clamp: a tilted camera, a mount at an angle) and δ ∝ reading order (a drift over the
  session: temperature, creep, a settling mount; only where the order is not the design's).

When no term fits, the summary says so and describes the residual's shape along each
variable instead (:func:`residual_shape`): where it lives, whether it grows with the
load or not, how it changes from one length to the next.

Every term is fitted together with the start model's own sensitivities (the
Jacobian: EI and any start effects re-adjust, as they would in a refit), ranked by
ΔBIC against the start model, and its error on held-out lengths is measured; a second
term is added when it earns ΔBIC ≥ 10 and lowers the held-out error. The chosen terms
are written as a user effect (:func:`write_effect`) that diagnose then fits
like any other.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from math import comb
from pathlib import Path

import numpy as np
from scipy import optimize

from ..errors import ConfigError, FitError
from .diagnose import DELTA_BIC, length_folds

log = logging.getLogger(__name__)

_SUP = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def _pow(sym: str, e: int) -> str:
    return "" if e == 0 else sym if e == 1 else f"{sym}{str(e).translate(_SUP)}"


def _unit(n_exp: int, m_exp: int, extra: str = "") -> str:
    """A unit string 'N^a*m^b' (the toolkit's unit notation)."""
    parts = [p for p in ((f"N^{n_exp}" if n_exp not in (0, 1) else "N" if n_exp == 1 else ""),
                         (f"m^{m_exp}" if m_exp not in (0, 1) else "m" if m_exp == 1 else "")) if p]
    u = "*".join(parts) or "1"
    return f"{extra}*{u}" if extra and u != "1" else extra or u


@dataclass
class Term:
    """One candidate term: its family, exponents and what it means."""

    family: str  # curvature | root | root_tanh | tip | large_deflection | tilt | drift
    a: int = 1
    m: int = 0
    T0: float | None = None  # root_tanh: the moment at which the play is taken up (N·m)

    @property
    def key(self) -> str:
        return f"{self.family}(a={self.a}, m={self.m}{'' if self.T0 is None else f', T0={self.T0:.3g}'})"

    @property
    def scaling(self) -> str:
        """The scaling law in the tip-load-dominated limit, e.g. 'F³·L⁵/EI'."""
        if self.family == "curvature":
            return f"{_pow('F', self.a)}·{_pow('L', self.a + 2 + self.m)}/EI"
        if self.family == "root":
            return f"L·T{str(self.a).translate(_SUP) if self.a > 1 else ''} ({_pow('F', self.a)}·{_pow('L', self.a + 1)})"
        if self.family == "root_tanh":
            return "L·tanh(T/T0)"
        if self.family == "large_deflection":
            return "δ₁³/L² (F³·L⁷/EI³)"
        if self.family == "tilt":
            return "L (independent of load)"
        if self.family == "drift":
            return "reading order (independent of the conditions)"
        return _pow("F", self.a) or "1"

    @property
    def exponents(self) -> tuple[int, int] | None:
        """(exponent of F, exponent of L) of the scaling law; None for a saturating term."""
        if self.family == "curvature":
            return self.a, self.a + 2 + self.m
        if self.family == "root":
            return self.a, self.a + 1
        if self.family == "tip":
            return self.a, 0
        if self.family == "large_deflection":
            return 3, 7
        if self.family == "tilt":
            return 0, 1
        return None

    def reading(self, coef: float) -> str:
        up = coef > 0
        if self.family == "curvature":
            if self.a == 1:
                if self.m > 0:
                    return (f"a bending stiffness that {'falls' if up else 'rises'} with length "
                            f"(EI ∝ 1/(1 {'+' if up else '−'} c·{_pow('L', self.m)}))")
                return "a compliance concentrated at the root (a shoulder-like rotation)"
            if self.a == 2:
                return "curvature growing with the square of the moment (a section stiffer one way than the other)"
            return f"{'softening' if up else 'stiffening'} with moment (Brazier-like ovalisation of the section)"
        if self.family == "root":
            return ("a root spring " + ("" if self.a == 1 else f"that {'softens' if up else 'stiffens'} with moment"))
        if self.family == "root_tanh":
            return "∝ L, saturating in load: play at the root, taken up by the joint torque"
        if self.family == "large_deflection":
            return ("large deflection: the boom's lever arms shorten as it bends (geometric nonlinearity; the "
                    "library's beam theory is linear)" if not up else
                    "growing with the cube of the deflection (a softening the elastica does not give)")
        if self.family == "tilt":
            return ("a rotation of the measurement frame or of the clamp (a tilted camera, a mount at an angle): "
                    "δ grows as L and does not depend on load")
        if self.family == "drift":
            return "a drift over the session (temperature, creep, a settling mount or camera): a measurement effect"
        return "a compliance at the tip that does not grow with length (wrist, gripper, sensor mount)"

    def coef_unit(self) -> str:
        if self.family == "curvature":  # δ = C·t, t in N^(a−1)·m^(a+m)
            return _unit(1 - self.a, 1 - self.a - self.m)
        if self.family == "root":  # δ = C·L·T^a: C in rad/(N·m)^a
            return f"rad/(N*m)^{self.a}" if self.a > 1 else "rad/(N*m)"
        if self.family in ("root_tanh", "tilt"):
            return "rad"
        if self.family == "large_deflection":
            return "1"
        if self.family == "drift":
            return "m"
        return f"m/N^{self.a}" if self.a > 1 else "m/N"

    def values(self, L, F, w, c, EI, order=None) -> np.ndarray:
        """The term per measurement (``order``: when each was read, 0…1; only the drift uses it)."""
        L, F = np.asarray(L, float), np.asarray(F, float)
        if self.family == "large_deflection":
            d1 = c * (F * L**3 / 3 + w * L**4 / 8) / EI
            return d1**3 / L**2
        if self.family == "tilt":
            return L.copy()
        if self.family == "drift":
            return np.zeros_like(L) if order is None else np.asarray(order, float)
        if self.family == "curvature":
            a = self.a
            s = sum(comb(a, k) * F ** (a - k) * (w / 2) ** k * L ** (a + k + 2) / (a + k + 2) for k in range(a + 1))
            return c**a * L**self.m * s / EI
        T = c * (F * L + w * L**2 / 2)
        if self.family == "root":
            return L * T**self.a
        if self.family == "root_tanh":
            return L * np.tanh(T / self.T0)
        return c * F**self.a

    def meaning(self, coef: float) -> str:
        """The coefficient as a physical number, where the mechanism gives it one."""
        if self.family == "curvature" and self.a == 1 and self.m == 1 and coef > 0:
            return f"EI(L) ≈ EI/(1 + L/L*) with L* = 1/C = {1 / coef:.3g} m"
        if self.family == "curvature" and self.a == 3 and self.m == 0 and coef > 0:
            return f"κ = M/EI·(1 + (M/Mc)²) with Mc = 1/√C = {coef ** -0.5:.3g} N·m"
        if self.family == "root_tanh":
            return f"play θb = {coef:.3g} rad, taken up at a root moment T0 = {self.T0:.3g} N·m"
        if self.family == "large_deflection":
            return f"C = {coef:.3g}; the inextensible elastica gives −36/35 ≈ −1.03 under a tip load"
        if self.family == "tilt":
            return f"a frame rotated by {coef * 1e3:.3g} mrad"
        if self.family == "drift":
            return f"the readings drift by {coef * 1e3:.3g} mm from the first to the last"
        if self.family == "root" and self.a == 1 and coef > 0:
            return f"a root spring k = 1/C = {1 / coef:.3g} N·m/rad"
        return ""

    def code(self, coef_name: str) -> str:
        """The term as Python over the conditions ``b`` (for the written effect)."""
        def pw(sym, e):
            return "1" if e == 0 else sym if e == 1 else f"{sym}**{e}"

        if self.family == "curvature":
            a = self.a
            parts = []
            for k in range(a + 1):
                cf = comb(a, k) / (a + k + 2)
                factors = [f for f in (pw("b.F", a - k), pw("(b.w / 2)", k), pw("b.L", a + k + 2)) if f != "1"]
                parts.append(" * ".join([f"{cf:.10g}"] + factors))
            lm = "" if self.m == 0 else f" * {pw('b.L', self.m)}"
            return f"{coef_name} * {pw('b.c', a)}{lm} * ({' + '.join(parts)}) / b.EI"
        if self.family == "root":
            T = "(b.c * (b.F * b.L + b.w * b.L**2 / 2))"
            return f"{coef_name} * b.L * {pw(T, self.a)}"
        if self.family == "root_tanh":
            return f"{coef_name} * b.L * np.tanh(b.c * (b.F * b.L + b.w * b.L**2 / 2) / T0)"
        if self.family == "large_deflection":
            return f"{coef_name} * (b.c * (b.F * b.L**3 / 3 + b.w * b.L**4 / 8) / b.EI) ** 3 / b.L**2"
        if self.family == "tilt":
            return f"{coef_name} * b.L"
        if self.family == "drift":
            raise ConfigError("the missing term is a drift with reading order, a measurement effect and not the "
                              "boom's: correct the readings or measure again in a shuffled order")
        return f"{coef_name} * b.c * {pw('b.F', self.a)}"


def library() -> list[Term]:
    """The candidate terms (T0 of the saturating term is searched per dataset)."""
    terms = [Term("curvature", a, m) for a in (1, 2, 3) for m in (-1, 0, 1, 2) if (a, m) != (1, 0)]
    terms += [Term("root", a) for a in (1, 2, 3)]
    terms += [Term("tip", a) for a in (1, 2)]
    terms.append(Term("root_tanh", T0=1.0))
    terms += [Term("large_deflection"), Term("tilt"), Term("drift")]
    return terms


@dataclass
class TermScore:
    term: Term
    coef: float
    delta_bic: float
    rms: float
    cv_rms: float | None

    def to_dict(self) -> dict:
        return {"term": self.term.key, "scaling": self.term.scaling, "exponents": self.term.exponents,
                "coefficient": self.coef, "unit": self.term.coef_unit(), "T0_Nm": self.term.T0,
                "delta_bic": self.delta_bic, "rms_m": self.rms, "cv_rms_m": self.cv_rms,
                "reading": self.term.reading(self.coef), "meaning": self.term.meaning(self.coef)}


@dataclass
class MissingForm:
    """What the residual says about the missing term."""

    chosen: list[TermScore]
    ranking: list[TermScore]
    rms_before: float
    rms_after: float
    corrected_residuals: np.ndarray
    adequacy_after: object | None = None
    notes: list[str] = field(default_factory=list)
    shape: dict = field(default_factory=dict)  # the residual's shape along each variable (residual_shape)

    @property
    def found(self) -> bool:
        return bool(self.chosen)

    @property
    def scaling(self) -> str:
        return " + ".join(f"{'−' if s.coef < 0 else ''}{s.term.scaling}" for s in self.chosen)

    def summary(self) -> str:
        if not self.chosen:
            text = "no term of the form library explains the residual (ΔBIC < 10 for every one)"
            return text + (f"; its shape: {self.shape['text']}" if self.shape.get("text") else "")
        best = self.chosen[0]
        text = f"residual ∝ {best.term.scaling}: {best.term.reading(best.coef)}"
        if best.term.meaning(best.coef):
            text += f" [{best.term.meaning(best.coef)}]"
        for s in self.chosen[1:]:
            text += f"; + ∝ {s.term.scaling} ({s.term.reading(s.coef)})"
        text += f" (ΔBIC {best.delta_bic:+.0f}; RMS {self.rms_before * 1e3:.3g} → {self.rms_after * 1e3:.3g} mm)"
        a = self.adequacy_after
        if a is not None and not a.adequate:
            ratio = f"{a.ratio:.1f}× the noise" if math.isfinite(a.ratio) else "structure"
            text += (f"; with it {ratio} is left: the term is only part of the answer"
                     + (f"; what is left: {self.shape['text']}" if self.shape.get("text") else ""))
        return text

    def to_dict(self) -> dict:
        return {"found": self.found, "scaling": self.scaling if self.chosen else None, "summary": self.summary(),
                "terms": [s.to_dict() for s in self.chosen], "ranking": [s.to_dict() for s in self.ranking[:8]],
                "rms_before_m": self.rms_before, "rms_after_m": self.rms_after,
                "adequate_after": None if self.adequacy_after is None else bool(self.adequacy_after.adequate),
                "notes": list(self.notes), "shape": dict(self.shape)}


# ---- the search ------------------------------------------------------------------------------

def _conditions(data, model):
    """L, F, w, c per measurement after the model's length and load stages (what its base sees),
    EI, and the reading order 0…1 (None where the order is the design's: a drift cannot be told)."""
    from .adequacy import order_separable  # late: adequacy is independent of this module

    fr = data.frame
    b = model.staged_conditions(data.free_length_m, fr["load_n"].to_numpy(float),
                                np.radians(fr["pitch_deg"].to_numpy(float)))
    n = len(data)
    order = np.arange(n, dtype=float) / max(n - 1, 1)
    design = fr[list(data.variables)].reset_index(drop=True).astype(float)
    return (np.broadcast_to(b.L, (n,)), np.broadcast_to(b.F, (n,)), float(b.w),
            np.broadcast_to(b.c, (n,)), model.EI, order if order_separable(order, design) else None)


def _jacobian(data, model) -> np.ndarray:
    """∂(predicted deflection)/∂(fitted parameter) at the model (compliance for stiffnesses)."""
    from .adequacy import parameter_columns

    return parameter_columns(data.predicted, model)


def _ols(X: np.ndarray, r: np.ndarray):
    coef, *_ = np.linalg.lstsq(X, r, rcond=None)
    res = r - X @ coef
    return coef, float(res @ res)


def _bic(rss: float, n: int, k: int) -> float:
    return n * math.log(max(rss, 1e-300) / n) + k * math.log(n)


def _cv(X: np.ndarray, r: np.ndarray, folds) -> float | None:
    if not folds:
        return None
    sq = 0.0
    for test in folds:
        coef, _ = _ols(X[~test], r[~test])
        sq += float(np.sum((r[test] - X[test] @ coef) ** 2))
    return math.sqrt(sq / r.size)


def _score(term: Term, cond, J, r, base_bic, n, folds, extra=None) -> TermScore | None:
    t = term.values(*cond)
    if not np.all(np.isfinite(t)) or np.ptp(t) == 0:
        return None
    X = np.column_stack(([] if extra is None else [extra]) + [J, t]) if J.size or extra is not None \
        else t[:, None]
    coef, rss = _ols(X, r)
    k = X.shape[1] + (1 if term.family == "root_tanh" else 0)
    bic = _bic(rss, n, k)
    return TermScore(term, float(coef[-1]), base_bic - bic, math.sqrt(rss / n), _cv(X, r, folds))


def _best_tanh(cond, J, r, base_bic, n, folds, extra=None) -> TermScore | None:
    L, F, w, c, EI, _ = cond
    T = np.abs(c * (F * L + w * L**2 / 2))
    pos = T[T > 0]
    if pos.size < 3:
        return None
    lo, hi = math.log(float(pos.min()) / 3), math.log(float(pos.max()) * 3)

    def rss(logT0):
        s = _score(Term("root_tanh", T0=math.exp(logT0)), cond, J, r, base_bic, n, [], extra)
        return s.rms if s is not None else math.inf

    grid = np.linspace(lo, hi, 25)
    vals = [rss(g) for g in grid]
    i = int(np.argmin(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    opt = optimize.minimize_scalar(rss, bounds=(a, b), method="bounded", options={"xatol": 1e-3})
    return _score(Term("root_tanh", T0=float(math.exp(opt.x))), cond, J, r, base_bic, n, folds, extra)


def find_form(data, fit, max_terms: int = 2, threshold: float = DELTA_BIC, noise: float | None = None) -> MissingForm:
    """Search the residual of ``fit`` (a static deflection fit on ``data``) for the missing term."""
    if data.kind != "static":
        raise FitError("the search for a missing term's form works on static deflection data")
    model = fit.model
    r = data.residuals(model)
    n = r.size
    cond = _conditions(data, model)
    J = _jacobian(data, model)
    folds = length_folds(data.length_m)
    coef0, rss0 = _ols(J, r) if J.size else (None, float(r @ r))
    base_bic = _bic(rss0, n, J.shape[1])
    scores = []
    for term in library():
        s = _best_tanh(cond, J, r, base_bic, n, folds) if term.family == "root_tanh" else \
            _score(term, cond, J, r, base_bic, n, folds)
        if s is not None:
            scores.append(s)
    scores.sort(key=lambda s: -s.delta_bic)
    chosen = []
    notes = []
    if scores and scores[0].delta_bic >= threshold:
        chosen.append(scores[0])
    while chosen and len(chosen) < max_terms:
        extra = np.column_stack([c.term.values(*cond) for c in chosen])
        Xc = np.column_stack([J, extra]) if J.size else extra
        _, rss_c = _ols(Xc, r)
        bic_c = _bic(rss_c, n, Xc.shape[1] + sum(c.term.family == "root_tanh" for c in chosen))
        cv_c = _cv(Xc, r, folds)
        more = []
        for term in library():
            if any(term.key == c.term.key for c in chosen) or (term.family == "root_tanh" and
                                                              any(c.term.family == "root_tanh" for c in chosen)):
                continue
            s = _best_tanh(cond, Xc, r, bic_c, n, folds) if term.family == "root_tanh" else \
                _score(term, cond, Xc, r, bic_c, n, folds)
            if s is not None:
                more.append(s)
        more.sort(key=lambda s: -s.delta_bic)
        if not more or more[0].delta_bic < threshold or (cv_c is not None and more[0].cv_rms is not None
                                                         and more[0].cv_rms > 0.95 * cv_c):
            break
        chosen.append(more[0])
    # the coefficients of the chosen terms fitted together (they enter the written effect)
    if chosen:
        T = np.column_stack([c.term.values(*cond) for c in chosen])
        X = np.column_stack([J, T]) if J.size else T
        coef, rss = _ols(X, r)
        for c, v in zip(chosen, coef[-len(chosen):]):
            c.coef = float(v)
        corrected = r - X @ coef
    else:
        corrected = r - (J @ coef0 if coef0 is not None else 0.0)
    from .adequacy import assess  # late: adequacy is independent of this module

    design = data.frame[data.variables].reset_index(drop=True)
    after = assess(corrected, design, fit.k + len(chosen) + sum(c.term.family == "root_tanh" for c in chosen),
                   measured=data.measured, noise=noise) if chosen else None
    if chosen and len(scores) > 1:
        runner = next((s for s in scores[1:] if s.term.key != chosen[0].term.key), None)
        if runner is not None and chosen[0].delta_bic - runner.delta_bic < threshold:
            notes.append(f"{runner.term.scaling} explains the residual almost as well (ΔBIC {runner.delta_bic:+.0f} "
                         f"against {chosen[0].delta_bic:+.0f}): the design does not separate the two scalings")
    shape = {}
    if not chosen or not after.adequate:  # nothing fits, or the term leaves structure: describe what is left
        shape = residual_shape(corrected, design, cond[5], J)
    return MissingForm(chosen, scores, math.sqrt(float(r @ r) / n), math.sqrt(float(corrected @ corrected) / n),
                       corrected, after, notes, shape)


# ---- the shape of a residual no term fits ---------------------------------------------------

SHAPE_P = 0.01  # level of each shape test


def _anova_p(r: np.ndarray, X1: np.ndarray, X0: np.ndarray) -> float:
    from .adequacy import _f_test  # late: adequacy is independent of this module

    return _f_test(r, X1, X0)


def _factor(x: np.ndarray) -> np.ndarray:
    levels = np.unique(np.round(x, 9))
    return (np.round(x, 9)[:, None] == levels[None, :]).astype(float)


def residual_shape(r: np.ndarray, design, order: np.ndarray | None = None,
                   jacobian: np.ndarray | None = None) -> dict:
    """What a residual that no term fits looks like, in words and numbers (for the user who must
    write the missing physics): per recorded variable, whether it changes along it at all, and if
    so smoothly (a quadratic in it) or from one level to the next (one mean per level beats the
    quadratic: a shape along the boom such as seams or a local defect); whether it grows with the
    load at a given length or not (an unloaded shape or a measurement offset); along the reading
    order when that is not the design's. Each statement is an F-test at level 0.01, given the fit's
    ``jacobian`` (what a refit of the model's own parameters, e.g. EI, would absorb)."""
    r = np.asarray(r, dtype=float)
    n = r.size
    one = np.ones((n, 1))
    if jacobian is not None and np.size(jacobian):
        one = np.column_stack([one, jacobian])
    out: dict = {"along": {}}
    words = []
    for v in [c for c in design.columns if design[c].nunique() > 1]:
        x = design[v].to_numpy(float)
        z = (x - x.mean()) / (x.std() or 1.0)
        levels = np.unique(np.round(x, 9)).size
        quad = np.column_stack([one, z, z**2]) if levels > 2 else np.column_stack([one, z])
        fac = np.column_stack([_factor(x), one[:, 1:]])
        quad = np.column_stack([quad, one[:, 1:]])
        p_any = _anova_p(r, fac, one)
        p_step = _anova_p(r, fac, quad) if levels > 3 else 1.0
        means = {float(lv): float(np.mean(r[np.round(x, 9) == lv])) for lv in np.unique(np.round(x, 9))}
        out["along"][v] = {"p_any": p_any, "p_beyond_smooth": p_step, "mean_residual_per_level": means}
        name = {"length_m": "length", "load_n": "load", "pitch_deg": "pitch"}.get(v, v)
        if p_any >= SHAPE_P:
            continue
        m = np.array(list(means.values()))
        signs = int(np.sum(np.diff(np.sign(m[np.abs(m) > 0])) != 0))
        if p_step < SHAPE_P:
            words.append(f"it changes from one {name} to the next, not smoothly ({signs} sign changes over "
                         f"{levels} {name}s, one mean per {name} explains it, a quadratic does not): a shape along "
                         "the boom (seams, a local defect, a straightness error) or a condition-by-condition error")
        else:
            lo, hi = min(means), max(means)
            words.append(f"it varies smoothly along {name} ({means[lo] * 1e3:+.2g} mm at {lo:g} → "
                         f"{means[hi] * 1e3:+.2g} mm at {hi:g})")
    if "length_m" in design and "load_n" in design and design["load_n"].nunique() > 1:
        fl = _factor(design["length_m"].to_numpy(float))
        F = design["load_n"].to_numpy(float)
        f0 = np.column_stack([fl, one[:, 1:]])
        p_load = _anova_p(r, np.column_stack([f0, fl * F[:, None]]), f0)
        out["grows_with_load_p"] = p_load
        if p_load < SHAPE_P:
            words.append("at a given length it changes with the load (a compliance, not an offset)")
        elif out["along"].get("length_m", {}).get("p_any", 1.0) < SHAPE_P:
            words.append("at a given length it does not change with the load: an unloaded shape (straightness, "
                         "a pre-bend) or a measurement offset, not a stiffness")
    if order is not None:
        o = np.asarray(order, float)
        p_o = _anova_p(r, np.column_stack([one, o, o**2]), one)
        out["along"]["reading order"] = {"p_any": p_o}
        if p_o < SHAPE_P:
            words.append("it drifts with the reading order")
    out["text"] = "; ".join(words) if words else "no structure along any recorded variable (reading scatter)"
    return out


# ---- the written effect ------------------------------------------------------------------------

def effect_source(form: MissingForm, name: str = "missing_term") -> str:
    """Python source of a user effect with the chosen terms (the @effect decorator, units, docstring)."""
    if not form.chosen:
        raise ConfigError("no missing term was found, so there is no effect to write")
    if not name.isidentifier():
        raise ConfigError(f"effect name '{name}' is not a Python identifier")
    params, body = [], []
    tanh = None
    for i, s in enumerate(form.chosen):
        cn = f"C{i + 1}" if s.term.family != "root_tanh" else "theta_b"
        params.append(f'"{cn}": Param("{cn}", "{s.term.coef_unit()}", {s.coef:.6g}, '
                      f'doc="coefficient of {s.term.scaling}")')
        body.append(s.term.code(cn))
        if s.term.family == "root_tanh":
            tanh = s.term.T0
    if tanh is not None:
        params.append(f'"T0": Param("T0", "N*m", {tanh:.6g}, 1e-9, float("inf"), plausible_min=0.0, '
                      'doc="root moment that takes up the play")')
    args = ", ".join(p.split('"')[1] for p in params)
    best = form.chosen[0]
    readings = "; ".join(f"∝ {s.term.scaling}: {s.term.reading(s.coef)}" for s in form.chosen)
    meanings = [s.term.meaning(s.coef) for s in form.chosen if s.term.meaning(s.coef)]
    lines = [
        '"""A user effect written by longreach diagnose --write-effect: the missing term it found.',
        "",
        f"Scaling: δ {readings}.",
    ] + ([f"Read as: {'; '.join(meanings)}."] if meanings else []) + [
        "Found from the residual of the built-in model (ΔBIC "
        f"{best.delta_bic:+.0f}, RMS {form.rms_before * 1e3:.3g} → {form.rms_after * 1e3:.3g} mm). "
        "Refine the physics here;",
        "load it with --effects-file and diagnose fits it like a built-in effect.",
        '"""',
        "import numpy as np",
        "",
        "from longreach import Param, effect",
        "",
        "",
        "@effect(params={" + ",\n                 ".join(params) + "},",
        f'        hint="the scaling {form.scaling} needs lengths and loads spread widely to be told apart")',
        f"def {name}(b, {args}):",
        f'    """δ ∝ {best.term.scaling}: {best.term.reading(best.coef)}."""',
        f"    delta = {' + '.join(body)}",
        "    return delta, 0.0 * b.L  # the tip rotation of this term is not modelled",
        "",
    ]
    return "\n".join(lines)


def write_effect(form: MissingForm, path, name: str | None = None) -> Path:
    """Write :func:`effect_source` to ``path`` (a .py file; the effect is named after the file)."""
    path = Path(path)
    if path.suffix != ".py":
        raise ConfigError(f"--write-effect {path}: an effect file is a .py file")
    name = name or path.stem
    text = effect_source(form, name)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path
