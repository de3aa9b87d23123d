"""Least-squares fits of a boom model's parameters, returning a result object.

``fit_model(model, predict, y)`` fits every free parameter of ``model`` (the base's
EI and each effect's parameters) so that ``predict(model) ≈ y``. Stiffness-like
parameters (``scale="inverse"``) are fitted as compliances 1/x: most models are
then linear in the fitted numbers (the authors' EI fit is exactly linear), a new
effect can start from 'absent' (1/x = 0), and a stiffness whose compliance is
indistinguishable from zero gets an honest confidence interval reaching ∞.

Uncertainties: covariance s²(JᵀJ)⁻¹ at the optimum in the fitted space, Student-t
95% intervals mapped back through the scale; for a parameter nearly confounded with
another (|r| > PROFILE_CORR) the profile likelihood instead, at the threshold of the
joint region of that confounded group ({u: ΔRSS ≤ q·F(q, n−k)·s²}; for q = 1 and a linear
model the t-interval), and each parameter says which (``ci_method``). Warnings name confounded parameters
(|r| > 0.95), parameters at bounds or physically implausible, and uncertainties
that could not be estimated.
"""

from __future__ import annotations

import math
import warnings as _warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import optimize, stats

from ..errors import FitError
from ..physics.model import BoomModel

CORR_LIMIT = 0.95
PROFILE_CORR = 0.9  # above this correlation with another parameter the interval is profiled
PROFILE_FAR = 25.0  # the walk stops this many thresholds above the optimum: out of any valley of near-equivalent fits


@dataclass
class FitParam:
    """One fitted parameter (SI) with its 95% interval."""

    effect: str
    name: str
    unit: str
    value: float
    stderr: float
    ci95: tuple[float, float]
    scale: str = "linear"
    ci_method: str = "jacobian"  # or "profile": the profile likelihood, where the linearisation is unreliable

    @property
    def key(self) -> str:
        return f"{self.effect}.{self.name}"

    def as_dict(self) -> dict:
        return {"value": self.value, "ci95": list(self.ci95), "stderr": self.stderr, "unit": self.unit,
                "ci_method": self.ci_method}


@dataclass
class FitResult:
    """What a fit returns: the fitted model, parameters with CIs, residuals and scores."""

    model: BoomModel
    params: list[FitParam]
    residuals: np.ndarray  # measured − predicted, in the data's units
    predicted: np.ndarray
    n: int
    k: int
    rss: float
    corr: np.ndarray
    warnings: list[str] = field(default_factory=list)
    success: bool = True
    message: str = ""

    @property
    def rms(self) -> float:
        return float(np.sqrt(self.rss / self.n))

    @property
    def bic(self) -> float:
        return float(self.n * np.log(max(self.rss, 1e-300) / self.n) + self.k * np.log(self.n))

    @property
    def aic(self) -> float:
        return float(self.n * np.log(max(self.rss, 1e-300) / self.n) + 2 * self.k)

    def param(self, key: str) -> FitParam:
        for p in self.params:
            if p.key == key or (p.name == key and p.effect == self.model.base):
                return p
        raise KeyError(key)

    def effect_params(self) -> dict[str, dict[str, dict]]:
        out: dict[str, dict[str, dict]] = {}
        for p in self.params:
            out.setdefault(p.effect, {})[p.name] = p.as_dict()
        return out

    def report(self) -> str:
        lines = [f"n = {self.n}, parameters = {self.k}, RMS = {self.rms:.4g}, BIC = {self.bic:.1f}"]
        for p in self.params:
            lines.append(f"  {p.key:32s} {p.value:12.6g} {p.unit:10s} 95% CI [{p.ci95[0]:.6g}, {p.ci95[1]:.6g}]")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _to_fit(x: float, scale: str) -> float:
    if scale == "inverse":
        return 0.0 if not math.isfinite(x) else (1.0 / x if x != 0 else 0.0)
    return x


def _from_fit(u: float, scale: str) -> float:
    if scale == "inverse":
        return math.inf if u == 0 else 1.0 / u
    return u


def _interval(u: float, half: float, scale: str) -> tuple[float, float]:
    if not math.isfinite(half):
        return (-math.inf, math.inf) if scale == "linear" else (0.0, math.inf)
    lo, hi = u - half, u + half
    if scale == "linear":
        return lo, hi
    # x = 1/u: an interval of u that contains 0 means the stiffness may be infinite
    if lo > 0 or hi < 0:
        return 1.0 / hi, 1.0 / lo
    if hi > 0:
        return 1.0 / hi, math.inf
    return -math.inf, 1.0 / lo


def _interval_u(lo: float, hi: float, scale: str) -> tuple[float, float]:
    """A fitted-space interval [lo, hi] of u mapped to the parameter (1/u for a stiffness)."""
    if scale == "linear":
        return lo, hi
    if lo > 0 or hi < 0:
        return (1.0 / hi if hi != 0 else -math.inf), (1.0 / lo if lo != 0 else math.inf)
    if hi > 0:
        return 1.0 / hi, math.inf
    return -math.inf, (1.0 / lo if lo != 0 else math.inf)


def _profile_bounds(resid, best: np.ndarray, i: int, target: float, half: float) -> tuple[float, float]:
    """Profile-likelihood interval of u_i: the outermost u_i where min over the others of the RSS ≤ ``target``.

    Walks out from the optimum in steps growing from the linearised half-width, re-fitting the
    other parameters (warm-started) at each u_i. Two nearly equivalent effects leave a long
    valley with more than one minimum (a negative length offset is a shoulder spring to first
    order), so the walk goes on past a first crossing until the profile is far above the
    target, and the last crossing is refined with Brent's method; a side still below the
    target at 64 half-widths is open (±∞).
    """
    k = best.size
    others = [j for j in range(k) if j != i]

    def full(ui, v):
        u = np.empty(k)
        u[i] = ui
        u[others] = v
        return u

    def prof(ui, warm):
        if not others:
            r = resid(full(ui, warm))
            return float(r @ r), warm
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")
            sol = optimize.least_squares(lambda v: resid(full(ui, v)), warm, method="lm", x_scale="jac",
                                         xtol=1e-8, ftol=1e-10, max_nfev=100 * k)
        return float(2 * sol.cost), sol.x

    rss0 = float(resid(best) @ resid(best))
    far = rss0 + PROFILE_FAR * (target - rss0)
    step = half if math.isfinite(half) and half > 0 else max(abs(best[i]), 1e-9) * 0.1
    bounds = []
    for sign in (-1.0, 1.0):
        warm, warm_in = best[others], best[others]
        a_in, a_out = 0.0, None  # the last step inside the target, the first step outside after it
        for a in _PROFILE_STEPS:
            f, warm_new = prof(best[i] + sign * a * step, warm)
            warm = warm_new
            if f <= target:
                a_in, a_out, warm_in = a, None, warm_new
            elif a_out is None:
                a_out = a
            if f > far:
                break
        if a_out is None and a_in == _PROFILE_STEPS[-1]:
            bounds.append(sign * math.inf)
            continue
        a_out = a_out if a_out is not None else _PROFILE_STEPS[-1]
        try:
            root = optimize.brentq(lambda t: prof(best[i] + sign * t * step, warm_in)[0] - target,
                                   a_in, a_out, xtol=1e-2 * (a_out - a_in) + 1e-12, maxiter=30)
        except (ValueError, RuntimeError):
            root = a_out
        bounds.append(best[i] + sign * root * step)
    return bounds[0], bounds[1]


_PROFILE_STEPS = (1.0, 1.5, 2.5, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0)


def _confounded_groups(corr: np.ndarray, limit: float) -> list[int]:
    """For each parameter the size of its group: parameters linked by |r| > limit (connected components)."""
    k = corr.shape[0]
    group = list(range(k))

    def find(a):
        while group[a] != a:
            group[a] = group[group[a]]
            a = group[a]
        return a

    for a in range(k):
        for b in range(a + 1, k):
            if np.isfinite(corr[a, b]) and abs(corr[a, b]) > limit:
                group[find(a)] = find(b)
    roots = [find(a) for a in range(k)]
    return [roots.count(r) for r in roots]


def _central_jacobian(fun, u: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """∂fun/∂u by central differences (step ∝ ε^(1/3), relative to |u|, as scipy's '3-point')."""
    jac = np.empty((f0.size, u.size))
    h_base = np.finfo(float).eps ** (1 / 3)
    for i in range(u.size):
        h = h_base * max(1.0, abs(u[i]))
        up, dn = u.copy(), u.copy()
        up[i] += h
        dn[i] -= h
        jac[:, i] = (fun(up) - fun(dn)) / (up[i] - dn[i])
    return jac


def fit_model(model: BoomModel, predict: Callable[[BoomModel], np.ndarray], y, sigma=None,
              fixed: set[str] | frozenset = frozenset(), start: dict[str, float] | None = None,
              hints: dict[str, str] | None = None, loss: str = "linear", f_scale: float = 1.0,
              intervals: str = "auto") -> FitResult:
    """Fit the free parameters of ``model`` to measurements ``y``.

    ``predict(model)`` returns predictions shaped like ``y``; ``sigma`` (optional) weights
    residuals; ``fixed`` holds 'effect.param' keys not to fit; ``start`` overrides start values.
    ``loss``: 'linear' (least squares) or a robust loss of scipy's least_squares
    ('soft_l1', 'huber'; residuals beyond ``f_scale`` count linearly, so an outlier
    cannot drag the fit); the intervals then use the same linearisation at the robust optimum.
    ``intervals``: "auto" (the Jacobian's, or the profile likelihood for a parameter correlated
    above PROFILE_CORR with another), "jacobian" or "profile" (every parameter).
    """
    if intervals not in ("auto", "jacobian", "profile"):
        raise ValueError(f"intervals must be 'auto', 'jacobian' or 'profile', not {intervals!r}")
    y = np.asarray(y, dtype=float).ravel()
    w = np.ones_like(y) if sigma is None else 1.0 / np.broadcast_to(np.asarray(sigma, dtype=float), y.shape).ravel()
    free = [(e, p) for e, p in model.free_parameters() if f"{e}.{p}" not in fixed]
    n, k = y.size, len(free)
    if n <= k:
        raise FitError(f"{n} measurement(s) cannot fit {k} parameter(s) ({', '.join(f'{e}.{p}' for e, p in free)}); "
                       "add measurements or drop effects")
    metas = [model.effect(e).param(p) for e, p in free]
    scales = [m.scale for m in metas]
    work = model.copy()

    def apply(u):
        for (e, p), s, ui in zip(free, scales, u):
            work.params[e][p] = _from_fit(float(ui), s)

    def resid(u):
        apply(u)
        with np.errstate(all="ignore"):
            r = (np.asarray(predict(work), dtype=float).ravel() - y) * w
        return np.where(np.isfinite(r), r, 1e6)

    u0 = np.asarray([_to_fit((start or {}).get(f"{e}.{p}", model.params[e][p]), s)
                     for (e, p), s in zip(free, scales)], dtype=float)
    if k == 0:
        r, best, jac = resid(u0), u0, np.zeros((n, 0))
        success, message = True, "no free parameters"
    else:
        # second start: every effect 'absent' (compliance 0, offsets 0), the base as given
        alt = np.array([0.0 if (e != model.base) else ui for (e, p), ui in zip(free, u0)])
        best_sol = _least_squares(resid, [u0] if np.allclose(alt, u0) else [u0, alt], loss, f_scale, k)
        best = best_sol.x
        r = resid(best)
        jac = _central_jacobian(resid, best, r)
        success, message = bool(best_sol.success), str(best_sol.message)

    apply(best)
    fitted = work.copy()
    with np.errstate(all="ignore"):
        pred = np.asarray(predict(fitted), dtype=float).ravel()
    residuals = y - pred
    rss_w = float(np.sum(r**2))
    dof = n - k
    s2 = rss_w / dof if dof > 0 else math.nan
    cov, corr, notes = _covariance(jac, s2, k)
    # (a robust fit's profile would need the robust loss in every refit: it keeps the linearisation)
    profile = loss == "linear" and (intervals == "profile" or (intervals == "auto" and k > 1 and dof > 0))
    params = _fitted_params(free, metas, best, cov, corr, dof, s2, rss_w, resid, profile, intervals, fitted, notes)
    _confounded_notes(params, corr, hints or {}, model, notes)
    return FitResult(model=fitted, params=params, residuals=residuals, predicted=pred, n=n, k=k,
                     rss=float(np.sum((residuals * w) ** 2)) if sigma is not None else float(np.sum(residuals**2)),
                     corr=corr, warnings=notes, success=success, message=message)


def _least_squares(resid, starts, loss: str, f_scale: float, k: int):
    """The best of scipy's least squares from each start (Levenberg–Marquardt, or TRF for a robust loss)."""
    best_sol = None
    for cand in starts:
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")
            try:
                # forward differences while iterating (half the model evaluations of central
                # ones); the covariance uses a central-difference Jacobian at the optimum
                if loss == "linear":
                    sol = optimize.least_squares(resid, cand, method="lm", x_scale="jac", jac="2-point",
                                                 xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000 * (k + 1))
                else:  # Levenberg–Marquardt has no robust loss: trust-region reflective does
                    sol = optimize.least_squares(resid, cand, method="trf", x_scale="jac", jac="2-point",
                                                 loss=loss, f_scale=f_scale, xtol=1e-12, ftol=1e-12,
                                                 gtol=1e-12, max_nfev=2000 * (k + 1))
            except (ValueError, np.linalg.LinAlgError):
                continue
        if best_sol is None or sol.cost < best_sol.cost:
            best_sol = sol
    if best_sol is None:
        raise FitError("the least-squares fit failed from every start value")
    return best_sol


def _covariance(jac, s2: float, k: int):
    """(covariance, correlation, notes) of the fitted-space parameters from the Jacobian."""
    notes: list[str] = []
    cov = np.full((k, k), math.nan)
    if k:
        JtJ = jac.T @ jac
        try:
            if np.linalg.cond(JtJ) < 1e14:
                cov = np.linalg.inv(JtJ) * s2
            else:
                notes.append("uncertainties could not be estimated: the parameters are not identifiable from "
                             "this data (singular design); add measurements or drop effects")
        except np.linalg.LinAlgError:
            notes.append("uncertainties could not be estimated (singular Jacobian)")
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.sqrt(np.diag(cov)) if k else np.zeros(0)
        corr = cov / np.outer(d, d) if k else np.zeros((0, 0))
    return cov, corr, notes


def _fitted_params(free, metas, best, cov, corr, dof: int, s2: float, rss_w: float, resid, profile: bool,
                   intervals: str, fitted: BoomModel, notes: list[str]) -> list[FitParam]:
    """Each parameter's value and 95% interval (written into ``fitted.ci95``), implausible values noted.

    The linearised interval assumes the model is linear in u over the interval; where parameters
    trade off strongly (nearly confounded effects) the valley of the RSS is long and curved and
    the linearisation can miss the truth by many widths: the profile likelihood is used there.
    There the interval is the profile's at the threshold of the joint region of the q nearly
    confounded parameters (q·F(q, dof)·s², Scheffé's projection): which of them carries the
    effect is not separable, so each one's interval must hold for the whole group.
    """
    k = len(free)
    se = np.sqrt(np.clip(np.diag(cov), 0, None)) if k else np.zeros(0)
    tval = stats.t.ppf(0.975, dof) if dof > 0 else math.inf
    groups = _confounded_groups(corr, PROFILE_CORR) if k else []
    params = []
    for i, ((e, p), m) in enumerate(zip(free, metas)):
        s = m.scale
        value = _from_fit(float(best[i]), s)
        half = float(tval * se[i]) if np.isfinite(se[i]) else math.inf
        ci = _interval(float(best[i]), half, s)
        method = "jacobian"
        if profile and np.isfinite(s2) and (intervals == "profile" or groups[i] > 1):
            q = groups[i]
            target = rss_w + q * float(stats.f.ppf(0.95, q, dof)) * s2
            lo_u, hi_u = _profile_bounds(resid, best, i, target, half)
            ci, method = _interval_u(lo_u, hi_u, s), "profile"
        stderr = float(se[i] * value**2) if s == "inverse" and math.isfinite(value) else float(se[i])
        params.append(FitParam(e, p, m.unit, value, stderr, ci, s, method))
        fitted.ci95[f"{e}.{p}"] = list(ci)
        key = f"{e}.{p}"
        if value < m.plausible_min:
            notes.append(f"{key} = {value:.4g} {m.unit} is physically implausible (below {m.plausible_min:g}: "
                         f"{'negative stiffness' if s == 'inverse' else 'out of range'}); the effect probably "
                         "stands in for another one")
        elif value <= m.lower or value >= m.upper:
            notes.append(f"{key} = {value:.4g} {m.unit} sits at its bound [{m.lower:g}, {m.upper:g}]")
    return params


def _confounded_notes(params: list[FitParam], corr, hints: dict, model: BoomModel, notes: list[str]) -> None:
    """A note for each pair of parameters correlated beyond CORR_LIMIT, with the effect's hint."""
    k = len(params)
    for i in range(k):
        for j in range(i + 1, k):
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > CORR_LIMIT:
                a, b = params[i], params[j]
                hint = hints.get(b.effect) or model.effect(b.effect).hint or model.effect(a.effect).hint
                notes.append(f"{a.key} and {b.key} are confounded in this data design (r = {corr[i, j]:+.3f}): "
                             f"they trade off against each other{'; ' + hint if hint else ''}")
