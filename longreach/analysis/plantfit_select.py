"""What fit-plant's stepwise selection cannot decide: near ties and confounded dynamic effects.

``diagnose`` says when two static effects explain the deflections almost equally; the
plant's selection says the same of dynamic effects, from what the selection already
computed (no extra simulation):

* **near tie**: at a step, the effect added and a rival both pass (ΔBIC < −2) and differ by
  less than ``TIE_BIC`` (2): these data do not decide between them;
* **confounded sensitivities**: a candidate's residual sensitivity (a column of the Jacobian,
  d residual / d parameter, over every condition and feature) is nearly parallel to one of
  the fitted parameters' (|cos| ≥ ``CONFOUND_COS``): moving one parameter changes the grid
  the way moving the other does, so a fit with one absorbs the other (the disturbance level
  rising instead of a shoulder spring being added) — whichever the selection chose;
* **correlated estimates**: in the final fit, two parameters of different effects whose
  estimates correlate with |r| ≥ ``CONFOUND_R`` (from s²·(JᵀJ)⁻¹).
"""

from __future__ import annotations

import numpy as np

TIE_BIC = 2.0
CONFOUND_COS = 0.9
CONFOUND_R = 0.9
PASS_BIC = -2.0


def correlation(jac: np.ndarray) -> np.ndarray:
    """Correlation of the parameter estimates from the Jacobian (pseudo-inverse of JᵀJ)."""
    cov = np.linalg.pinv(jac.T @ jac)
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    return cov / np.outer(sd, sd)


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(a @ b / (na * nb)) if na > 0 and nb > 0 else 0.0


def tie_warnings(step: int, ranked: list[tuple[float, str]]) -> list[str]:
    """``ranked``: (ΔBIC, candidate) sorted, best first; a near tie among the passing ones."""
    if len(ranked) < 2 or ranked[0][0] >= PASS_BIC:
        return []
    (d0, a), (d1, b) = ranked[0], ranked[1]
    if d1 < PASS_BIC and d1 - d0 < TIE_BIC:
        return [f"step {step}: {a} and {b} explain the grid nearly equally (ΔBIC {d0:.1f} and {d1:.1f}, "
                f"{d1 - d0:.1f} apart < {TIE_BIC:g}): {a} was added, but these data do not decide between them"]
    return []


def sensitivity_warnings(step: int, fitted_keys: list[str], fitted_jac: np.ndarray | None,
                         candidates: list[tuple[str, list[str], np.ndarray | None]]) -> list[str]:
    """A candidate whose residual sensitivity is nearly parallel to a fitted parameter's."""
    out = []
    if fitted_jac is None:
        return out
    for name, keys, jac in candidates:
        if jac is None or jac.shape[0] != fitted_jac.shape[0]:
            continue
        for j, key in enumerate(keys):
            for i, fkey in enumerate(fitted_keys):
                if fkey.partition(".")[0] == name:
                    continue
                c = _cos(jac[:, j], fitted_jac[:, i])
                if abs(c) >= CONFOUND_COS:
                    out.append(f"step {step}: {key} and {fkey} are confounded on this grid (their residual "
                               f"sensitivities are parallel, cos = {c:+.3f}): a fit with {fkey} absorbs {name}, "
                               f"so not adding {name} (or adding it) is not evidence about it; a grid where they "
                               f"differ (other lengths, pitches or speeds) separates them")
    return out


def correlated_estimates(keys: list[str], jac: np.ndarray | None) -> list[str]:
    """Parameters of different effects whose estimates correlate strongly in the final fit."""
    if jac is None or len(keys) < 2:
        return []
    r = correlation(jac)
    out = []
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            if keys[i].partition(".")[0] != keys[j].partition(".")[0] and abs(r[i, j]) >= CONFOUND_R:
                out.append(f"{keys[i]} and {keys[j]} are strongly correlated in the fit (r = {r[i, j]:+.3f}): "
                           f"the grid fixes a combination of them, not each")
    return out
