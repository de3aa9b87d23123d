"""The planner: refit-aware T-optimal expected ΔBIC, greedy over a grid (see ``analysis.design``).

Kind-agnostic: a grid point is one condition that yields r readings (a deflection: 1; a
pose: the tip's x, y, z), and ``predict(model)`` gives every rival's values there (G × r).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..errors import FitError
from ..physics.model import BoomModel
from .design_rivals import Rival
from .diagnose import DELTA_BIC
from .measurements import Measurements

TARGET_DELTA_BIC = DELTA_BIC
MAX_PLAN = 40  # the greedy sequence is run this far to find the N that reaches ΔBIC 10

# ---- the planner ---------------------------------------------------------------------------

def _with_values(model: BoomModel, free, u) -> BoomModel:
    m = model.copy()
    for (e, p, scale), ui in zip(free, u):
        m.params[e][p] = (math.inf if ui == 0 else 1.0 / ui) if scale == "inverse" else float(ui)
    return m


def _fitted_u(model: BoomModel, free) -> np.ndarray:
    out = []
    for e, p, scale in free:
        x = model.params[e][p]
        out.append((0.0 if not math.isfinite(x) or x == 0 else 1.0 / x) if scale == "inverse" else x)
    return np.asarray(out, dtype=float)


def _jacobian(model: BoomModel, free, predict) -> np.ndarray:
    """∂predict/∂u in the fitted space (compliance for stiffnesses), central differences."""
    u0 = _fitted_u(model, free)
    cols = []
    for i in range(u0.size):
        h = 1e-6 * max(abs(u0[i]), 1e-3)
        up, dn = u0.copy(), u0.copy()
        up[i] += h
        dn[i] -= h
        with np.errstate(all="ignore"):
            cols.append((predict(_with_values(model, free, up)) - predict(_with_values(model, free, dn))) / (2 * h))
    return np.column_stack(cols) if cols else np.zeros((np.asarray(predict(model)).size, 0))


@dataclass
class _Pair:
    truth: int
    refit: int
    d: np.ndarray  # (f_truth − f_refit)/σ on the grid, D × G × r (D draws of the truth's parameters, r readings)
    J: np.ndarray  # ∂f_refit/∂u / σ on the grid, G × r × p
    M: np.ndarray  # old data information of the refit rival
    rss_truth: float  # old RSS/σ²
    rss_refit: float
    dk: int  # k_refit − k_truth
    n_old: int  # readings in hand (rotations count)
    # per draw of the truth, e = (f_truth,draw − f_truth)/σ on the old data: ‖e‖², Jo_refitᵀe, and what the
    # refit rival cannot follow of e on the old data alone (evidence in hand at that draw, not a new reading's)
    s_old: np.ndarray | None = None
    b_old: np.ndarray | None = None
    base: np.ndarray | None = None

    def start(self, refit: bool):
        """The greedy state (S, b, A) before any new reading: with the refit, the truth's draws are what
        the old data would have shown too, so the refit rival starts from them; without, from nothing."""
        D, p = self.d.shape[0], self.J.shape[2]
        if refit and self.s_old is not None:
            return self.s_old.copy(), self.b_old.copy(), self.M.copy()
        return np.zeros(D), np.zeros((D, p)), self.M.copy()


def _pair_scores(pair: _Pair, state, n_after: int, refit: bool) -> np.ndarray:
    """Expected BIC(refit) − BIC(truth) after adding each grid point to the chosen ones, per draw (D × G)."""
    S, b, A = state  # S: D, b: D × p (one per draw of the truth), A: p × p (the refit rival's, shared)
    S1 = S[:, None] + (pair.d**2).sum(axis=2)
    if refit and pair.J.shape[2]:
        b1 = b[:, None, :] + np.einsum("grp,dgr->dgp", pair.J, pair.d)
        A1 = A[None, :, :] + np.einsum("grp,grq->gpq", pair.J, pair.J)
        ridge = 1e-12 * max(float(np.trace(A)), 1e-30) * np.eye(A.shape[0])
        x = np.linalg.solve((A1 + ridge)[None], b1[..., None])[..., 0]
        extra = S1 - np.einsum("dgp,dgp->dg", b1, x)
    else:
        extra = S1
    if refit and pair.base is not None:
        extra = extra - pair.base[:, None]
    extra = np.maximum(extra, 0.0)
    return _bic_gap(pair, extra, n_after)


def _bic_gap(pair: _Pair, extra, n_after: int):
    """BIC(refit) − BIC(truth) with n_after readings: each new one adds σ² of noise to both RSS."""
    m = n_after - pair.n_old
    rss_t = pair.rss_truth + m
    rss_r = pair.rss_refit + extra + m
    return n_after * np.log(rss_r / rss_t) + pair.dk * math.log(n_after)


def posterior_draws(model: BoomModel, free, M: np.ndarray) -> list[BoomModel]:
    """A few equally weighted draws of ``model``'s fitted parameters from their posterior, N(û, M⁻¹) in the
    fitted space (M: the data's information): the 2p symmetric sigma points û ± √(p λᵢ) vᵢ of the
    covariance's eigenpairs, whose mean and covariance are the posterior's exactly. A compliance (a
    stiffness's 1/k) is kept ≥ 0 (a draw past it is an infinitely stiff part). None fitted: the model."""
    p = len(free)
    if not p:
        return [model]
    u0 = _fitted_u(model, free)
    lam, vec = np.linalg.eigh(np.linalg.pinv(M))
    out = []
    for i in range(p):
        step = math.sqrt(p * max(float(lam[i]), 0.0)) * vec[:, i]
        for sign in (1.0, -1.0):
            u = u0 + sign * step
            u = np.array([max(x, 0.0) if scale == "inverse" else x for x, (_, _, scale) in zip(u, free)])
            out.append(_with_values(model, free, u))
    return out


def expected_extra_chi2(data: Measurements, truth: Rival, rival: Rival, conditions: pd.DataFrame, sigma: float,
                        refit: bool = True) -> float:
    """χ²_extra (in units of σ²) that ``rival`` pays on new readings at ``conditions`` if ``truth`` is true:
    dᵀ(I + J M⁻¹ Jᵀ)⁻¹d with the rival refitted (linearised), Σd² without (module docstring)."""
    L, P = conditions["length_m"].to_numpy(float), conditions["load_n"].to_numpy(float)
    T = np.radians(conditions["pitch_deg"].to_numpy(float))
    s_old = data.sigma()

    def on_new(model):
        return np.asarray(model.deflection(L, P, T)[0], dtype=float)

    def on_data(model):
        p = np.asarray(data.predictor()(model), dtype=float)
        return p if s_old is None else p / s_old

    d = (on_new(truth.fit.model) - on_new(rival.fit.model)) / sigma
    if not refit or not rival.free:
        return float(d @ d)
    J = _jacobian(rival.fit.model, rival.free, on_new) / sigma
    Jo = _jacobian(rival.fit.model, rival.free, on_data) / sigma
    A = Jo.T @ Jo + J.T @ J
    b = J.T @ d
    return float(d @ d - b @ np.linalg.solve(A, b))


def deflection_predictor(grid: pd.DataFrame):
    """predict(model) → the deflection (m) at each of ``grid``'s conditions (length_m, load_n, pitch_deg)."""
    L = grid["length_m"].to_numpy(float)
    P = grid["load_n"].to_numpy(float)
    T = np.radians(grid["pitch_deg"].to_numpy(float))

    def predict(model):
        return np.asarray(model.deflection(L, P, T)[0], dtype=float)

    return predict


def _distinct(rivals, preds, sigma):
    """Drop a rival that predicts what a better one predicts everywhere (beam-column at pitch 0 is
    the base): it is the same model here, and no reading can separate them."""
    keep = []
    for i in range(len(rivals)):
        if all(np.nanmax(np.abs(preds[i] - preds[j])) > 1e-3 * sigma for j in keep):
            keep.append(i)
    if len(keep) < 2:
        raise FitError("the rival models predict the same values everywhere within the limits: no reading "
                       "separates them (widen the limits, e.g. --pitch-deg 0,45,90)")
    return [rivals[i] for i in keep], [preds[i] for i in keep]


def _pairs(data: Measurements, rivals, preds, predict, sigma, ok, posterior: bool = True) -> list[_Pair]:
    """Every ordered pair (truth, refitted rival) with its differences and sensitivities on the grid; the
    differences at draws of the truth's parameters from their posterior (``posterior_draws``), or at its
    fitted values only (``posterior=False``)."""
    s_old = data.sigma()

    def on_data(model):
        p = np.asarray(data.predictor()(model), dtype=float)
        return p if s_old is None else p / s_old

    G = ok.size
    n_old = int(np.asarray(data.targets()).size)
    info, jac_old = [], []
    for r in rivals:
        Jo = _jacobian(r.fit.model, r.free, on_data) / sigma
        jac_old.append(Jo)
        info.append(Jo.T @ Jo)
    drawn, moved = [], []  # each rival's predictions at its draws (D × G × r) and how they move the old data's (D × n)
    for i, r in enumerate(rivals):
        center, at_fit = preds[i].reshape(G, -1), on_data(r.fit.model)
        models = posterior_draws(r.fit.model, r.free, info[i]) if posterior else [r.fit.model]
        rows, old = [], []
        for m in models:
            with np.errstate(all="ignore"):
                v = np.asarray(predict(m), dtype=float).reshape(G, -1)
                o = on_data(m)
            good = np.isfinite(v[ok]).all() and np.isfinite(o).all()
            rows.append(v if good else center)  # a draw the model cannot evaluate: the fit
            old.append((o - at_fit) / sigma if good else np.zeros_like(at_fit))
        drawn.append(np.stack(rows))
        moved.append(np.stack(old))
    pairs = []
    for a, ra in enumerate(rivals):
        for b, rb in enumerate(rivals):
            if a == b:
                continue
            J = _jacobian(rb.fit.model, rb.free, lambda m: predict(m).reshape(-1)) / sigma
            d = (drawn[a] - preds[b].reshape(G, -1)[None]) / sigma
            J = J.reshape(G, d.shape[2], J.shape[1])
            # Had the truth been a draw, the old data would have shown it too: the refit rival must follow
            # it there as well (min ‖e − Jo δ‖² + ‖d − J δ‖²), and what it cannot follow on the old data
            # alone is evidence in hand at that draw, not a new reading's — subtracted (``base``).
            e = moved[a]
            b_old = e @ jac_old[b] if jac_old[b].shape[1] else np.zeros((e.shape[0], 0))
            S_old = (e**2).sum(axis=1)
            if b_old.shape[1]:
                ridge = 1e-12 * max(float(np.trace(info[b])), 1e-30) * np.eye(info[b].shape[0])
                base = S_old - np.einsum("dp,dp->d", b_old, np.linalg.solve(info[b] + ridge, b_old.T).T)
            else:
                base = S_old
            pairs.append(_Pair(a, b, np.where(ok[None, :, None], d, 0.0), np.where(ok[:, None, None], J, 0.0),
                               info[b], ra.fit.rss / sigma**2, rb.fit.rss / sigma**2, rb.fit.k - ra.fit.k,
                               n_old, S_old, b_old, np.maximum(base, 0.0)))
    return pairs


def plan_from_rivals(data: Measurements, rivals: list[Rival], grid: pd.DataFrame, sigma: float, n: int,
                     refit: bool = True, n_max: int = MAX_PLAN, target: float = TARGET_DELTA_BIC, predict=None,
                     posterior: bool = True):
    """Greedy design over ``grid``: (chosen grid rows, worst-pair expected ΔBIC curve, hardest pairs,
    worst-pair ΔBIC now, each rival's grid predictions, the rivals planned against, per-pair curves).

    ``predict(model)`` gives a model's values at the grid's conditions (G, or G × r for r readings
    per condition); default: the deflection at (length_m, load_n, pitch_deg). ``posterior``: each
    pair's expected ΔBIC is the mean over draws of the truth's parameters from their posterior
    (``posterior_draws``), and a grid point's value the mean over draws of the capped sum; else the
    truth is taken at its fitted values."""
    if len(rivals) < 2:
        raise FitError("only one model explains these data within ΔBIC "
                       f"{target:g}: there is nothing to separate (name rivals with --between)")
    predict = predict or deflection_predictor(grid)
    preds = [predict(r.fit.model) for r in rivals]
    G = len(grid)
    ok = np.all([np.isfinite(p).reshape(G, -1).all(axis=1) for p in preds], axis=0)
    rivals, preds = _distinct(rivals, preds, sigma)
    pairs = _pairs(data, rivals, preds, predict, sigma, ok, posterior)
    r = pairs[0].d.shape[2]
    n_old = pairs[0].n_old
    states = [p.start(refit) for p in pairs]
    used = ~ok
    chosen, curve, hardest, by_pair = [], [], [], []
    for step in range(min(max(n, n_max), int((~used).sum()))):
        drawn = [_pair_scores(p, st, n_old + r * (step + 1), refit) for p, st in zip(pairs, states)]
        scores = np.stack([s.mean(axis=0) for s in drawn])  # expected ΔBIC per pair: the mean over draws
        worst = scores.min(axis=0)
        # Each pair counts until it reaches the target (a capped sum, a soft maximin): a pair that no
        # reading here can separate does not freeze the plan, the others are still worked on. Capped per
        # draw, then averaged: a reading that decides under most of the truth's plausible parameters
        # beats one that decides by a mile under a few.
        value = sum(np.minimum(s, target).mean(axis=0) for s in drawn) + 1e-6 * worst
        value[used] = -np.inf
        i = int(np.argmax(value))
        chosen.append(i)
        used[i] = True
        curve.append(float(worst[i]))
        by_pair.append(scores[:, i].copy())
        w = int(np.argmin(scores[:, i]))
        hardest.append((rivals[pairs[w].truth].name, rivals[pairs[w].refit].name))
        states = [(S + (p.d[:, i] ** 2).sum(axis=1), b + np.einsum("rp,dr->dp", p.J[i], p.d[:, i]),
                   A + p.J[i].T @ p.J[i]) for p, (S, b, A) in zip(pairs, states)]
    now = min(float(_bic_gap(p, 0.0, n_old)) for p in pairs)
    names = [(rivals[p.truth].name, rivals[p.refit].name) for p in pairs]
    return chosen, np.asarray(curve), hardest, now, preds, rivals, (names, np.asarray(by_pair))


def criterion_name(refit: bool, posterior: bool) -> str:
    """What a plan's score is, in words (the JSON's ``criterion``)."""
    return ("T-optimal, " + ("refit-aware " if refit else "") + "expected ΔBIC (worst pair"
            + (", averaged over the truth's parameter posterior" if posterior else ", at the fitted parameters")
            + ("" if refit else ", no refit") + ")")


def smallest_n(curve: np.ndarray, now: float, target: float = TARGET_DELTA_BIC) -> int | None:
    """The smallest N whose worst-pair expected ΔBIC reaches ``target`` (0: decided already; None: not in the run)."""
    reached = np.flatnonzero(np.asarray(curve) >= target)
    return 0 if now >= target else (int(reached[0]) + 1 if reached.size else None)


@dataclass(kw_only=True)
class RivalPlan:
    """What every kind of plan carries: the rivals planned against, the limits, and the worst-pair
    expected ΔBIC as points are added (``curve``), per ordered pair (``pair_curves``)."""

    rivals: list[Rival]
    limits: object
    curve: np.ndarray
    n_needed: int | None
    delta_bic_now: float
    pair_curves: tuple  # ([(truth, refitted rival)…], expected ΔBIC per step × pair)
    target: float = TARGET_DELTA_BIC
    criterion: str = "T-optimal, refit-aware expected ΔBIC (worst pair)"

    def outcome_dict(self, n: int) -> dict:
        """The JSON keys every plan shares: criterion, target, limits, ΔBIC now / after n / by N, pairs."""
        names, by_pair = self.pair_curves
        return {"criterion": self.criterion, "target_delta_bic": self.target,
                "limits": self.limits.to_dict(), "delta_bic_now": self.delta_bic_now,
                "expected_delta_bic": float(self.curve[n - 1]), "n_needed": self.n_needed,
                "expected_delta_bic_by_n": [float(v) for v in self.curve],
                "pairs": [{"truth": a, "rival_refitted": b, "expected_delta_bic": float(by_pair[n - 1, j])}
                          for j, (a, b) in enumerate(names)]}
