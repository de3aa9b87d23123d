"""Does the model explain the data to the measurement noise? (adequacy of a fit)

A fit can win every BIC comparison and still leave a missing effect in its residuals:
BIC ranks the models it is shown, it does not say that any of them is right. This
module asks the question that ranking cannot: are the residuals of the final model
*noise*?

The noise is taken, in this order, from
1. **replicates** (pure error): repeated measurements at identical conditions give
   the noise without any model; the lack-of-fit F-test compares the residual variance
   between conditions with it. Exact duplicate rows (every column equal) are a copied
   row, not a repeat of the experiment: they are named and counted once.
2. **the data's resolution**: readings that all sit on a grid of q (whole millimetres
   in the authors' cantilever file) carry at least the quantisation noise q/√12.
3. **the user** (``noise``, e.g. ``--noise-mm``).
4. **the design itself** (model-free): second differences of the residuals between
   neighbouring conditions (the Gasser–Sroka–Jennen-Steinmetz pseudo-residuals, taken
   within blocks where the other variables are fixed) cancel any smooth structure to
   first order and leave the noise; the median of their squares (robust to a region
   where the structure is strong) estimates σ².

The residuals are then tested three ways:
- their size against the noise (an F-test of s² against σ²);
- structure along every recorded variable and the product of each pair (a quadratic
  in the variable, a bilinear term for a pair; regression F-tests, Bonferroni over
  all tests), which needs no noise estimate at all;
- a flexible model of the residuals (a quadratic response surface over all recorded
  variables, ridge-regularised) that predicts held-out residuals better than zero does.

``adequate`` is False when the residual is clearly larger than the noise (p < α and
more than 20% above it: a model cannot be asked to do better than the noise estimate
is known) or when structure remains. The result object names the source of the noise
and where the structure is, in words the summary can print.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats

log = logging.getLogger(__name__)

ORDER = "reading order"  # the rows' order in the file: when in the session each reading was taken
ORDER_COLLINEAR_R2 = 0.95  # an order this well predicted by the conditions cannot be told from them
ALPHA = 0.01  # family-wise level of every adequacy test
RATIO_TOLERANCE = 1.2  # a residual within 20% of the noise is the noise (the estimate is not better)
FLEX_GAIN = 0.25  # held-out MSE of the flexible residual model below 75% of zero's: structure
GRID_STEPS = (1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 1e-4)  # resolutions looked for (in the data's unit)

# how a variable's region is named in the summary: (name, high end, low end)
_WORDS = {
    "length_m": ("length", "long lengths", "short lengths"),
    "load_n": ("load", "high loads", "low loads"),
    "pitch_deg": ("pitch", "steep pitches", "shallow pitches"),
    "tip_mass_kg": ("tip mass", "heavy tip masses", "light tip masses"),
    ORDER: ("reading order", "late readings (a drift over the session)", "early readings"),
}


def _word(v: str) -> str:
    return _WORDS.get(v, (v,))[0]


@dataclass
class NoiseEstimate:
    """σ of one measurement (data units) and where it came from."""

    sigma: float
    source: str  # "replicates" | "resolution" | "user" | "model-free"
    dof: float  # degrees of freedom of the estimate (∞ when it is known)
    detail: str = ""


@dataclass
class Adequacy:
    """Whether a fit explains the data to the noise, and what is left if not."""

    adequate: bool
    noise: float
    noise_source: str
    noise_detail: str
    rms: float  # √(RSS/(n − k)): the residual scatter corrected for the fitted parameters
    ratio: float  # rms / noise
    statistic: float  # the variance-ratio F (or the lack-of-fit F with replicates)
    p_value: float
    structured: list[str] = field(default_factory=list)  # variables (or 'a×b') with structure left
    structure_p: dict[str, float] = field(default_factory=dict)
    flex_gain: float | None = None  # 1 − CV MSE(flexible model) / MSE(zero)
    where: str = ""  # "at long lengths" …
    duplicates: list[list[int]] = field(default_factory=list)  # groups of identical rows (0-based)
    replicate_groups: int = 0
    unit: str = "m"
    n: int = 0
    k: int = 0
    scatter: float | None = None  # the model-free σ, when the noise came from elsewhere (a cross-check)

    @property
    def noise_key(self) -> str:
        return "noise_rel" if self.unit == "rel" else "noise_m"

    def summary(self) -> str:
        """One plain sentence."""
        src = f"{self.noise_source}{': ' + self.noise_detail if self.noise_detail else ''}"
        noise = _fmt(self.noise, self.unit)
        if not math.isfinite(self.ratio):  # too few data to estimate the noise: only the structure speaks
            return (("no structure left along any recorded variable" if self.adequate else
                     f"still missing something: structured along {', '.join(self.structured) or 'the conditions'}")
                    + f" (the noise is unknown: {self.noise_detail}; give --noise-mm)")
        if self.adequate:
            return (f"explains the data to the noise: residual {self.ratio:.2f}× the noise ({noise}, from {src}), "
                    "no structure left along any recorded variable")
        parts = [f"residual {self.ratio:.1f}× the noise ({noise}, from {src})"]
        if self.structured:
            along = ", ".join(" × ".join(_word(x) for x in v.split("×")) for v in self.structured[:3])
            parts.append(f"structured along {along}{' ' + self.where if self.where else ''}")
        elif self.flex_gain is not None and self.flex_gain > FLEX_GAIN:
            parts.append(f"a smooth function of the conditions predicts {self.flex_gain:.0%} of held-out residuals")
        elif self.scatter is not None and math.isfinite(self.scatter) and self.rms > 1.5 * self.scatter:
            parts.append("no smooth structure along any recorded variable, yet neighbouring conditions scatter only "
                         f"{_fmt(self.scatter, self.unit)}: what is left changes from one condition to the next "
                         "(e.g. from one length to the next), not as a low-order function of them")
        else:
            parts.append("but no structure along any recorded variable: what is left looks like reading scatter "
                         f"larger than the {self.noise_source} suggests, not a missing smooth effect")
        return "still missing something: " + ", ".join(parts)

    def to_dict(self) -> dict:
        return {
            "adequate": bool(self.adequate), self.noise_key: self.noise, "noise_source": self.noise_source,
            "noise_detail": self.noise_detail, "rms_dof_corrected": self.rms, "ratio_to_noise": self.ratio,
            "lack_of_fit": {"statistic": self.statistic, "p_value": self.p_value, "variables": list(self.structured),
                            "structure_p": dict(self.structure_p), "flexible_cv_gain": self.flex_gain,
                            "where": self.where},
            "scatter_model_free": self.scatter,
            "duplicate_rows": [list(g) for g in self.duplicates], "replicate_groups": self.replicate_groups,
            "summary": self.summary(),
        }


def _fmt(x: float, unit: str) -> str:
    if not math.isfinite(x):
        return "–"
    return f"{x * 1e3:.3g} mm" if unit == "m" else f"{x * 100:.3g} %"


# ---- duplicates, replicates, resolution ----------------------------------------------------

def duplicate_groups(frame: pd.DataFrame, columns: list[str] | None = None) -> list[list[int]]:
    """Groups (0-based row positions) of rows identical in every one of ``columns`` (default: all)."""
    cols = list(columns or frame.columns)
    if not len(frame):
        return []
    keys = frame[cols].round(12).astype(str).agg("|".join, axis=1)
    groups = [list(map(int, idx)) for idx in pd.Series(range(len(frame))).groupby(keys.to_numpy()).apply(list)
              if len(idx) > 1]
    return sorted(groups)


def _design_keys(design: pd.DataFrame) -> np.ndarray:
    return design.round(9).astype(str).agg("|".join, axis=1).to_numpy() if design.shape[1] else np.zeros(len(design))


def grid_step(values: np.ndarray, steps=GRID_STEPS) -> float | None:
    """The coarsest step q of ``steps`` on which every finite value lies (to 1e-6 q), if any.

    Needs enough distinct values that lying on the grid is not a coincidence.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 8 or np.unique(v).size < 4:
        return None
    for q in steps:
        frac = np.abs(v / q - np.round(v / q))
        if np.all(frac < 1e-6) and np.ptp(v) >= 4 * q:
            return float(q)
    return None


def model_free_noise(residuals: np.ndarray, design: pd.DataFrame) -> NoiseEstimate | None:
    """σ from second differences of the residuals between neighbouring conditions (GSJS).

    For each variable with ≥ 3 levels, rows are grouped by the other variables and sorted
    along it; each consecutive triplet gives a pseudo-residual that is zero for any
    function linear in that variable. The ordering with the most triplets is used; σ²
    is the median of the squared pseudo-residuals over its normal-theory median 0.4549.
    """
    r = np.asarray(residuals, dtype=float)
    n = r.size
    best: tuple[int, np.ndarray] | None = None
    cols = [c for c in design.columns if design[c].nunique() > 1] if design.shape[1] else []
    orders = cols or [None]
    for v in orders:
        pseudo = []
        if v is None:
            blocks = [np.arange(n)]
            x_all = np.arange(n, dtype=float)
        else:
            others = [c for c in cols if c != v]
            keys = _design_keys(design[others]) if others else np.zeros(n)
            blocks = [np.flatnonzero(keys == k) for k in pd.unique(keys)]
            x_all = design[v].to_numpy(float)
        for idx in blocks:
            idx = idx[np.argsort(x_all[idx], kind="stable")]
            x, e = x_all[idx], r[idx]
            for i in range(1, idx.size - 1):
                x0, x1, x2 = x[i - 1], x[i], x[i + 1]
                if x2 - x0 <= 0:  # replicates: a triplet at one condition is pure error
                    a, b = 0.5, 0.5
                else:
                    a, b = (x2 - x1) / (x2 - x0), (x1 - x0) / (x2 - x0)
                c2 = a * a + b * b + 1.0
                pseudo.append((a * e[i - 1] + b * e[i + 1] - e[i]) / math.sqrt(c2))
        if pseudo and (best is None or len(pseudo) > best[0]):
            best = (len(pseudo), np.asarray(pseudo))
    if best is None or best[0] < 5:
        return None
    m, p = best
    sigma2 = float(np.median(p**2)) / 0.4549
    # a median of overlapping pseudo-residuals is worth fewer degrees of freedom than their count
    return NoiseEstimate(math.sqrt(sigma2), "model-free", max(2.0, 0.3 * m),
                         f"differences of neighbouring conditions, {m} triplets")


def estimate_noise(residuals: np.ndarray, design: pd.DataFrame, measured: np.ndarray | None = None,
                   noise: float | None = None, duplicates: list[list[int]] | None = None,
                   unit: str = "m") -> tuple[NoiseEstimate | None, dict]:
    """The noise estimate (in the order of the module docstring) and the replicate bookkeeping."""
    r = np.asarray(residuals, dtype=float)
    n = r.size
    dup_drop = {i for g in (duplicates or []) for i in g[1:]}
    keep = np.array([i not in dup_drop for i in range(n)])
    keys = _design_keys(design)
    info = {"groups": 0, "sspe": 0.0, "dof_pe": 0, "distinct": int(pd.unique(keys[keep]).size)}
    q = grid_step(measured) if measured is not None and unit == "m" else None
    floor = (q / math.sqrt(12.0)) if q else 0.0
    for k in pd.unique(keys[keep]):
        sel = r[keep & (keys == k)]
        if sel.size > 1:
            info["groups"] += 1
            info["sspe"] += float(np.sum((sel - sel.mean()) ** 2))
            info["dof_pe"] += sel.size - 1
    if info["dof_pe"] >= 3:
        s = math.sqrt(info["sspe"] / info["dof_pe"])
        detail = f"{info['groups']} repeated conditions, {info['dof_pe']} degrees of freedom"
        if s < floor:  # identical readings on a coarse grid are not zero noise
            s, detail = floor, detail + f"; at least the {q * 1e3:g} mm resolution's {floor * 1e3:.2g} mm"
        return NoiseEstimate(s, "replicates", float(info["dof_pe"]), detail), info
    if q:
        return NoiseEstimate(floor, "resolution", math.inf,
                             f"readings on a {q * 1e3:g} mm grid, quantisation q/√12"), info
    if noise is not None and noise > 0:
        return NoiseEstimate(float(noise), "user", math.inf, "given"), info
    return model_free_noise(r[keep], design[keep].reset_index(drop=True)), info


# ---- structure ---------------------------------------------------------------------------------

def _z(x: np.ndarray) -> np.ndarray:
    s = float(np.std(x))
    return (x - float(np.mean(x))) / s if s > 0 else np.zeros_like(x)


def _f_test(r: np.ndarray, X: np.ndarray, X0: np.ndarray | None = None) -> float:
    """p-value of 'r ~ X' against 'r ~ X0' (default: against 'r ~ 0'; a regression F-test)."""
    n = X.shape[0]
    coef, *_ = np.linalg.lstsq(X, r, rcond=None)
    rss1 = float(np.sum((r - X @ coef) ** 2))
    rank = int(np.linalg.matrix_rank(X))
    if X0 is not None and X0.size:
        c0, *_ = np.linalg.lstsq(X0, r, rcond=None)
        rss0, rank0 = float(np.sum((r - X0 @ c0) ** 2)), int(np.linalg.matrix_rank(X0))
    else:
        rss0, rank0 = float(np.sum(r**2)), 0
    df1, df2 = rank - rank0, n - rank
    if df1 <= 0 or df2 < 3:
        return 1.0
    if rss1 <= 0:
        return 0.0 if rss0 > 0 else 1.0
    F = ((rss0 - rss1) / df1) / (rss1 / df2)
    return float(stats.f.sf(max(F, 0.0), df1, df2))


def _scaled(x: np.ndarray) -> np.ndarray:
    """x/max|x| (a power of it stays in [−1, 1]); a variable that does not vary is 0."""
    m = float(np.max(np.abs(x))) if x.size else 0.0
    return x / m if m > 0 else np.zeros_like(x)


MONOMIAL_POWERS = (1, 2, 3, 4, 5)  # the physics of a boom scales as L…L⁵: a residual term does too


def structure_tests(residuals: np.ndarray, design: pd.DataFrame,
                    jacobian: np.ndarray | None = None) -> tuple[dict[str, float], int]:
    """{variable or 'a×b': p-value} of structure in the residuals along it (the smallest over its tests).

    Along one variable: a quadratic in it, and each power x^p (p ≤ 5: deflections grow as
    L…L⁵, so a missing term is concentrated at one end). Along a pair: the bilinear
    surface and each product x^p·y^q (p, q ≤ 4). Every test is a regression F-test with
    an intercept and, given the fit's ``jacobian`` (∂residual/∂parameter, one row per
    residual), with those sensitivities too: only the part of a shape that a refit of
    the model's own parameters cannot absorb counts (a score test for an omitted term).
    Returns the p-values and the number of tests (the Bonferroni divisor).
    """
    r = np.asarray(residuals, dtype=float)
    out, count = {}, 0
    cols = [c for c in design.columns if design[c].nunique() > 1]
    Z = {c: _z(design[c].to_numpy(float)) for c in cols}
    S = {c: _scaled(design[c].to_numpy(float)) for c in cols}
    one = np.ones(r.size)
    J = None
    if jacobian is not None and np.size(jacobian):
        J = np.asarray(jacobian, dtype=float)
        J = J[:, np.all(np.isfinite(J), axis=0)]
        one = np.column_stack([one, J])
    X0 = J
    for c in cols:
        z = Z[c]
        tests = [np.column_stack([one, z] + ([z**2] if design[c].nunique() > 2 else []))]
        tests += [np.column_stack([one, S[c] ** p]) for p in MONOMIAL_POWERS[1:]] if design[c].nunique() > 2 else []
        out[c] = min(_f_test(r, X, X0) for X in tests)
        count += len(tests)
    for a, b in itertools.combinations(cols, 2):
        tests = [np.column_stack([one, Z[a], Z[b], Z[a] * Z[b]])]
        tests += [np.column_stack([one, S[a] ** p * S[b] ** q]) for p in MONOMIAL_POWERS[:4] for q in MONOMIAL_POWERS[:4]]
        out[f"{a}×{b}"] = min(_f_test(r, X, X0) for X in tests)
        count += len(tests)
    return out, count


def order_separable(order: np.ndarray, design: pd.DataFrame) -> bool:
    """Whether the reading order is not (nearly) a smooth function of the conditions: R² of the
    order on the quadratic surface of the recorded variables below 0.95. A file read length by
    length, load by load has an order that *is* the design: a drift then cannot be told from physics."""
    o = np.asarray(order, dtype=float)
    if o.size < 12 or np.ptp(o) == 0:
        return False
    X = _surface(design) if design.shape[1] else np.ones((o.size, 1))
    coef, *_ = np.linalg.lstsq(X, o, rcond=None)
    res = o - X @ coef
    r2 = 1.0 - float(res @ res) / float(np.sum((o - o.mean()) ** 2))
    return r2 < ORDER_COLLINEAR_R2


def order_tests(residuals: np.ndarray, design: pd.DataFrame, order: np.ndarray,
                jacobian: np.ndarray | None = None) -> tuple[float, int]:
    """p-value of structure along the reading order beyond what the conditions explain.

    The null model holds one mean per condition when conditions were repeated (any function of
    the conditions, i.e. any missing *physical* term), else an intercept, the fit's sensitivities
    and the quadratic surface of the recorded variables; the alternative adds a drift
    (linear, quadratic in the order) or a step (a change between the first and second half of the
    session, e.g. a bumped camera). Residuals that are noise are exchangeable, so any fixed order
    gives a valid test. Returns (p, number of tests); (1, 0) when the order is not separable.
    """
    r = np.asarray(residuals, dtype=float)
    if not order_separable(order, design):
        return 1.0, 0
    o = _scaled(np.asarray(order, dtype=float) - float(np.min(order)))
    keys = _design_keys(design)
    cells = pd.unique(keys)
    if r.size - cells.size >= 5:
        # repeated conditions: one mean per condition absorbs ANY function of the conditions,
        # so only a change between repeats of one condition can count (a pure drift test)
        X0 = (keys[:, None] == cells[None, :]).astype(float)
    else:
        X0 = _surface(design) if design.shape[1] else np.ones((r.size, 1))
        if jacobian is not None and np.size(jacobian):
            J = np.asarray(jacobian, dtype=float)
            X0 = np.column_stack([X0, J[:, np.all(np.isfinite(J), axis=0)]])
    step = (o > np.median(o)).astype(float)
    tests = [np.column_stack([X0, o]), np.column_stack([X0, o, o**2]), np.column_stack([X0, step])]
    return min(_f_test(r, X, X0) for X in tests), len(tests)


def _surface(design: pd.DataFrame) -> np.ndarray:
    cols = [c for c in design.columns if design[c].nunique() > 1]
    Z = [_z(design[c].to_numpy(float)) for c in cols]
    terms = [np.ones(len(design))] + Z + [z**2 for z, c in zip(Z, cols) if design[c].nunique() > 2]
    terms += [a * b for a, b in itertools.combinations(Z, 2)]
    return np.column_stack(terms)


def flexible_cv_gain(residuals: np.ndarray, design: pd.DataFrame, folds: int = 5, ridge: float = 1e-2,
                     seed: int = 0) -> float | None:
    """1 − held-out MSE of a ridge quadratic surface of the residuals / MSE of predicting zero."""
    r = np.asarray(residuals, dtype=float)
    n = r.size
    if n < 12 or design.shape[1] == 0:
        return None
    X = _surface(design)
    if X.shape[1] >= n // 2:
        return None
    idx = np.random.default_rng(seed).permutation(n) % folds
    err = 0.0
    for f in range(folds):
        tr, te = idx != f, idx == f
        A = X[tr]
        coef = np.linalg.solve(A.T @ A + ridge * tr.sum() * np.eye(A.shape[1]), A.T @ r[tr])
        err += float(np.sum((r[te] - X[te] @ coef) ** 2))
    zero = float(np.sum(r**2))
    return 1.0 - err / zero if zero > 0 else 0.0


def _where(r: np.ndarray, design: pd.DataFrame, structured: list[str] | None = None) -> str:
    """Where the residual is concentrated: 'at long lengths' when one half of a variable holds it
    (the reading order is only named when it is itself structured)."""
    best = ("", 1.0)
    for c in design.columns:
        if c == ORDER and ORDER not in (structured or []):
            continue
        x = design[c].to_numpy(float)
        if np.unique(x).size < 3:
            continue
        med = float(np.median(x))
        hi, lo = r[x > med], r[x <= med]
        if hi.size < 3 or lo.size < 3:
            continue
        rh, rl = float(np.sqrt(np.mean(hi**2))), float(np.sqrt(np.mean(lo**2)))
        words = _WORDS.get(c, (c, f"high {c}", f"low {c}"))
        for ratio, text in ((rh / max(rl, 1e-300), words[1]), (rl / max(rh, 1e-300), words[2])):
            if ratio > max(2.0, best[1]):
                best = (f"at {text}", ratio)
    return best[0]


# ---- the assessment --------------------------------------------------------------------------

def assess(residuals, design: pd.DataFrame, n_params: int, measured=None, noise: float | None = None,
           unit: str = "m", duplicates: list[list[int]] | None = None, alpha: float = ALPHA,
           jacobian: np.ndarray | None = None, order: np.ndarray | None = None) -> Adequacy:
    """Is ``residuals`` (measured − model, one per row of ``design``) noise?

    ``design``: the recorded variables (length_m, load_n, pitch_deg, …), one row per
    residual; ``n_params``: parameters fitted; ``measured``: the raw readings (to find
    their resolution and copied rows); ``noise``: σ from the user (data units: m, or
    relative for frequencies, ``unit="rel"``); ``duplicates``: groups of identical rows
    (default: found from the design and the readings); ``jacobian``: ∂residual/∂parameter of the fit
    (n × k; see :func:`sensitivities`), which sharpens the structure tests; ``order``: when each
    reading was taken (its row in the file), tested for a drift the conditions do not explain.
    """
    r = np.asarray(residuals, dtype=float).ravel()
    design = design.reset_index(drop=True).astype(float)
    ok = np.isfinite(r)
    if not ok.all():
        r, design = r[ok], design[ok].reset_index(drop=True)
        measured = None if measured is None else np.asarray(measured, dtype=float)[ok]
        jacobian = None if jacobian is None else np.asarray(jacobian, dtype=float)[ok]
        order = None if order is None else np.asarray(order, dtype=float)[ok]
    n, k = r.size, int(n_params)
    if duplicates is None:  # a copied row repeats the reading too; without readings nothing can tell
        duplicates = [] if measured is None else duplicate_groups(design.assign(_y=np.asarray(measured, dtype=float)))
    est, info = estimate_noise(r, design, measured, noise, duplicates, unit)
    dof = max(n - k, 1)
    rss = float(np.sum(r**2))
    rms = math.sqrt(rss / dof)
    if est is None or not est.sigma > 0:
        # nothing to compare with: only the structure tests speak
        est = NoiseEstimate(math.nan, "none", 0.0, "no replicates, resolution, --noise or design neighbours")
    if est.source == "replicates" and info["distinct"] > k and est.sigma > 0:
        m = info["distinct"]
        sslf = max(rss - info["sspe"], 0.0)
        F = (sslf / max(m - k, 1)) / (est.sigma**2)
        p = float(stats.f.sf(F, max(m - k, 1), est.dof))
    elif math.isfinite(est.sigma):
        F = (rss / dof) / est.sigma**2
        p = float(stats.chi2.sf(F * dof, dof)) if math.isinf(est.dof) else float(stats.f.sf(F, dof, est.dof))
    else:
        F, p = math.nan, math.nan
    ratio = rms / est.sigma if math.isfinite(est.sigma) and est.sigma > 0 else math.nan
    sp, n_tests = structure_tests(r, design, jacobian)
    if order is not None:
        p_order, n_order = order_tests(r, design, order, jacobian)
        if n_order:
            sp[ORDER], n_tests = p_order, n_tests + n_order
    level = alpha / max(n_tests, 1)
    structured = [v for v, pv in sorted(sp.items(), key=lambda t: t[1]) if pv < level]
    gain = flexible_cv_gain(r, design)
    too_big = math.isfinite(p) and p < alpha and ratio > RATIO_TOLERANCE
    flex = gain is not None and gain > FLEX_GAIN
    adequate = not (too_big or structured or flex)
    where = _where(r, design if order is None else design.assign(**{ORDER: np.asarray(order, float)}),
                   structured) if structured else ""
    scatter = None
    if est.source != "model-free":
        mf = model_free_noise(r, design)
        scatter = mf.sigma if mf is not None else None
    log.info("adequacy: ratio %.2f (noise %s from %s), structure %s, flexible gain %s", ratio, est.sigma,
             est.source, structured, gain)
    return Adequacy(adequate=adequate, noise=est.sigma, noise_source=est.source, noise_detail=est.detail,
                    rms=rms, ratio=ratio, statistic=float(F), p_value=p, structured=structured,
                    structure_p=sp, flex_gain=gain, where=where, duplicates=duplicates,
                    replicate_groups=info["groups"], unit=unit, n=n, k=k, scatter=scatter)


def parameter_columns(f, model) -> np.ndarray:
    """∂f(model)/∂(fitted parameter) by forward differences (compliance for stiffnesses),
    one column per free parameter that gives a finite one."""
    base = f(model)
    cols = []
    for e, p in model.free_parameters():
        meta = model.effect(e).param(p)
        v = model.get(e, p)
        inv = meta.scale == "inverse"
        u = (1.0 / v if math.isfinite(v) and v != 0 else 0.0) if inv else v
        h = 1e-6 * max(abs(u), 1e-6 if inv else 1e-3)
        m2 = model.copy()
        m2.set(e, p, (1.0 / (u + h) if u + h != 0 else math.inf) if inv else u + h)
        with np.errstate(all="ignore"):
            col = (f(m2) - base) / h
        if np.all(np.isfinite(col)):
            cols.append(col)
    return np.column_stack(cols) if cols else np.zeros((len(base), 0))


def sensitivities(data, model) -> np.ndarray:
    """∂(residual per row)/∂(fitted parameter) of ``model`` on ``data`` (compliance for stiffnesses)."""
    base = data.residuals(model)
    J = parameter_columns(data.residuals, model)
    if getattr(data, "kind", "") == "vibration" and J.size:
        # relative residuals (f − f̂)/f: ∂r/∂θ = −(∂f̂/∂θ)/f carries each reading's own noise
        # through 1/f, and f̂ is homogeneous in its stiffnesses (f̂ ∝ √stiffness), so
        # 1 − r = f̂/f lies exactly in the span of [1, J]: a score test would "explain" pure
        # noise. The sensitivity of the relative error to the model, −(∂f̂/∂θ)/f̂, is smooth.
        with np.errstate(all="ignore"):
            J = J / (1.0 - base)[:, None]
    return J


def assess_fit(data, result, noise: float | None = None) -> Adequacy:
    """:func:`assess` for a ``FitResult`` on ``Measurements`` (static, vibration or poses):
    one residual per measurement (for poses: along the bending direction)."""
    design = data.frame[list(data.variables)].reset_index(drop=True)
    r = data.residuals(result.model)
    return assess(r, design, result.k, measured=data.measured, noise=noise, unit=data.unit,
                  jacobian=sensitivities(data, result.model), order=np.arange(len(design), dtype=float))


def assess_deflection_fit(deflection, result, noise: float | None = None) -> Adequacy:
    """:func:`assess_fit` for calibrate-ei's ``DeflectionData`` and its fit."""
    from .measurements import Measurements

    return assess_fit(Measurements("static", deflection.frame, deflection.source, deflection), result, noise)
