"""First bending mode of the boom: the Euler–Bernoulli eigenproblem, solved exactly.

The boom is a uniform Euler–Bernoulli beam (length L, bending stiffness EI, mass per
length ρ) carrying an end mass M at its tip. Its root is clamped to a hub of rotary
inertia J_h that turns against a torsional spring of compliance c = 1/k (the base
joint, the deployer): c = 0 is the rigid clamp. With W(x) the mode shape, β⁴ = ρω²/EI
and λ = βL the boundary conditions are

    W(0) = 0,   EI W''(0) = (k − J_h ω²) W'(0)      (hub: spring and inertia)
    EI W''(L) = 0,   EI W'''(L) = −M ω² W(L)         (free tip with the end mass)

and W = A cos βx + B sin βx + C cosh βx + D sinh βx gives a 3×3 determinant in λ
(A = −C from the first condition) whose first root is the fundamental. Two bounds
bracket that root and no other (so a bracketed root find cannot land on mode 2):

* above: ω₁ ≤ min(ω_b, ω_j), the clamped beam and the rigid beam on its spring —
  both are the system with a constraint added; and ω_b ≤ ω₂ by Rayleigh's
  interlacing theorem (one constraint, W'(0) = 0, separates the first two modes);
* below: the flexibility is the sum of the clamped beam's and the spring's, so by
  Weyl's inequality 1/ω₁² ≤ 1/ω_b² + 1/ω_j² (Dunkerley's series formula is a lower
  bound, with ω_j² = k / (J_h + M L² + ρL³/3)).

ω_b itself is the first root of the same determinant with c = 0, bracketed by the
Rayleigh estimate 3EI/((M + 33/140·ρL)L³) (an upper bound, at most 1.5 % high).
"""

from __future__ import annotations

import numpy as np

# below this ratio of the clamped beam's λ the bending is a ~λ⁴ correction to the rigid
# mode; the determinant loses digits to cancellation there and Dunkerley's formula is exact
# to within ~λ⁴·1e-3 (< 1e-10 here), so it is used instead
_LAMBDA_RIGID = 1e-2
_TOL = 2e-14
_MAX_ITER = 100


def _det(lam, s, mu, j):
    """The 3×3 characteristic determinant in λ (columns B, C, D; A = −C).

    s = c·EI/L (root compliance against the beam's), μ = M/(ρL), j = J_h/(ρL³).
    """
    sn, cs, sh, ch = np.sin(lam), np.cos(lam), np.sinh(lam), np.cosh(lam)
    ml = mu * lam
    q = 1.0 - s * j * lam**4
    # rows: hub moment balance, zero tip moment, tip shear = end-mass inertia
    a11, a12, a13 = -q, 2.0 * s * lam, -q
    a21, a22, a23 = -sn, cs + ch, sh
    a31, a32, a33 = -cs + ml * sn, sh - sn + ml * (ch - cs), ch + ml * sh
    return (a11 * (a22 * a33 - a23 * a32) - a12 * (a21 * a33 - a23 * a31) + a13 * (a21 * a32 - a22 * a31))


def _root(lo, hi, s, mu, j):
    """The root of the determinant in [lo, hi]: Newton's method, safeguarded by bisection.

    The determinant is analytic in λ, so its derivative is exact by a complex step
    (Im f(λ + ih)/h); from the middle of the (narrow) bracket Newton converges in a few steps.
    """
    lo, hi = np.array(lo, dtype=float, copy=True), np.array(hi, dtype=float, copy=True)
    flo = np.sign(_det(lo, s, mu, j))
    x = 0.5 * (lo + hi)
    h = 1e-30
    active = np.ones(x.shape, dtype=bool)  # converged elements are frozen: rounding noise must not move them
    for _ in range(_MAX_ITER):
        fz = _det(x + 1j * h, s, mu, j)
        f, df = fz.real, fz.imag / h
        same = np.sign(f) == flo  # the root is above x
        lo, hi = np.where(same & active, x, lo), np.where(~same & active, x, hi)
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.where(df != 0, f / df, 0.0)
        new = x - step
        # a step below the tolerance is the root (its sign is rounding noise: no bisection then)
        close = np.abs(step) <= _TOL * x
        new = np.where(close | ((new > lo) & (new < hi) & np.isfinite(new)), new, 0.5 * (lo + hi))
        new = np.where(active & (f != 0), new, x)  # an exact zero is the root
        active &= ~close & (np.abs(new - x) > _TOL * x)
        x = new
        if not active.any():
            break
    return x


def _clamped_ratio_table(n: int = 48):
    """Chebyshev coefficients of λ_b/λ_Rayleigh against t = 1/(1 + μ) ∈ [0, 1] (clamped, end mass).

    The ratio is analytic in t (1 at t = 0, the massless boom, where the static shape is
    exact; 0.9927 at t = 1, no end mass), so a short series is exact to rounding and saves
    a root find per model evaluation.
    """
    t = 0.5 + 0.5 * np.cos(np.pi * (np.arange(n) + 0.5) / n)
    mu = np.where(t > 0, (1.0 - t) / np.maximum(t, 1e-300), np.inf)
    lam_r = (3.0 / (mu + 33.0 / 140.0)) ** 0.25
    lam_b = _root(lam_r / 1.01, lam_r * (1 + 1e-12), 0.0, mu, 0.0)
    return np.polynomial.chebyshev.chebfit(2 * t - 1, lam_b / lam_r, n - 1)


_CLAMPED = None


def clamped_lambda(mu) -> np.ndarray:
    """λ = βL of the clamped boom's first mode with an end mass μ = M/(ρL) (1.8751 at μ = 0)."""
    global _CLAMPED
    if _CLAMPED is None:
        _CLAMPED = _clamped_ratio_table()
    mu = np.asarray(mu, dtype=float)
    t = 1.0 / (1.0 + mu)
    return (3.0 / (mu + 33.0 / 140.0)) ** 0.25 * np.polynomial.chebyshev.chebval(2 * t - 1, _CLAMPED)


def first_mode_omega(L, EI, rho, M, compliance=0.0, hub_inertia=0.0) -> np.ndarray:
    """ω₁ (rad/s) of the beam on a spring-and-inertia hub with an end mass, vectorised.

    ``L`` (m), ``EI`` (N·m², may be ∞: a rigid boom), ``rho`` (kg/m), ``M`` (kg),
    ``compliance`` = 1/k of the root spring (rad/(N·m), 0 = clamped), ``hub_inertia``
    J_h (kg·m²). All broadcast together.
    """
    L, EI, rho, M, c, J = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in
                                                (L, EI, rho, M, compliance, hub_inertia)))
    shape = L.shape
    L, EI, rho, M, c, J = (v.ravel() for v in (L, EI, rho, M, c, J))
    out = np.full(L.shape, np.nan)
    with np.errstate(divide="ignore"):
        u = np.where(EI == 0, np.inf, 1.0 / EI)  # bending compliance; ≤ 0 only while a fit explores
    # rigid-body inertia about the root, and the two constrained systems' frequencies
    I_root = J + M * L**2 + rho * L**3 / 3.0
    with np.errstate(divide="ignore", invalid="ignore"):
        w_b_rayleigh2 = 3.0 * EI / ((M + 33.0 / 140.0 * rho * L) * L**3)
        w_j2 = np.where(c > 0, 1.0 / (c * I_root), np.inf)
    valid = (L > 0) & (EI != 0) & (rho >= 0) & (M >= 0) & (J >= 0) & (M + rho > 0)
    valid &= np.isfinite(L) & np.isfinite(rho) & np.isfinite(M) & np.isfinite(J) & ~np.isnan(EI) & ~np.isnan(c)
    ok = valid & (c >= 0)
    flexible = ok & (u > 0) & (rho > 0)
    w_b2 = np.where(ok, w_b_rayleigh2, np.nan)  # replaced by the exact clamped value below
    if flexible.any():
        i = np.flatnonzero(flexible)
        mu = M[i] / (rho[i] * L[i])
        scale = np.sqrt(EI[i] / (rho[i] * L[i] ** 4))  # ω = λ²·scale
        w_b2[i] = (clamped_lambda(mu) ** 2 * scale) ** 2
    # ρ = 0 (a massless boom): the Rayleigh shape is the exact static one, so is ω_b
    with np.errstate(divide="ignore", invalid="ignore"):
        w_dunk = 1.0 / np.sqrt(1.0 / w_b2 + 1.0 / w_j2)
        # nearly rigid: 1/ω² = 1/ω_j² + u·T to first order in u = 1/EI, T = ∫M_b²dx / I_root with M_b
        # the bending moment of the rigid mode's inertia loads (exact first-order perturbation);
        # it also continues the model through u ≤ 0, where a fit of a compliance may wander
        T = L**5 * (M**2 / 3 + 11.0 / 60.0 * M * rho * L + 11.0 / 420.0 * (rho * L) ** 2) / I_root
        inv_w2_rigid = c * I_root + u * T
        w_rigid = 1.0 / np.sqrt(np.where(inv_w2_rigid > 0, inv_w2_rigid, np.nan))
    out[ok] = w_dunk[ok]
    spring = ok & (c > 0) & (rho >= 0)
    near_rigid = spring & ~flexible
    solve = flexible & (c > 0) & np.isfinite(w_j2)
    if solve.any():
        i = np.flatnonzero(solve)
        scale = np.sqrt(EI[i] / (rho[i] * L[i] ** 4))
        lam_hi = np.sqrt(np.minimum(np.sqrt(w_b2[i]), np.sqrt(w_j2[i])) / scale)
        lam_lo = np.sqrt(w_dunk[i] / scale)
        lam_b = np.sqrt(np.sqrt(w_b2[i]) / scale)
        exact = lam_hi > _LAMBDA_RIGID * lam_b
        if exact.any():
            k = i[exact]
            s = c[k] * EI[k] / L[k]
            mu = M[k] / (rho[k] * L[k])
            j = J[k] / (rho[k] * L[k] ** 3)
            lam = _root(lam_lo[exact] * (1 - 1e-12), lam_hi[exact] * (1 + 1e-12), s, mu, j)
            out[k] = lam**2 * scale[exact]
        near_rigid[i[~exact]] = True
    out[near_rigid] = w_rigid[near_rigid]
    # a negative root compliance (no spring is; a fit may explore it before pinning k_j at ∞):
    # continue the clamped root to first order in s, λ = λ_b − s·(∂D/∂s)/(∂D/∂λ), so that the
    # model and its slope are continuous through c = 0 (D is linear in s)
    neg = valid & (c < 0) & (u > 0) & (rho > 0)
    if neg.any():
        i = np.flatnonzero(neg)
        mu, j = M[i] / (rho[i] * L[i]), J[i] / (rho[i] * L[i] ** 3)
        scale = np.sqrt(EI[i] / (rho[i] * L[i] ** 4))
        lam_b = clamped_lambda(mu)
        d_lam = _det(lam_b + 1e-30j, 0.0, mu, j).imag / 1e-30
        d_s = _det(lam_b, 1.0, mu, j) - _det(lam_b, 0.0, mu, j)
        lam = lam_b - (c[i] * EI[i] / L[i]) * d_s / d_lam
        out[i] = np.where(lam > 0, lam**2 * scale, np.nan)
    return out.reshape(shape)
