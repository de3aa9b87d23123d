"""The first bending mode against an independent finite-element eigen-solver and textbook roots."""

import numpy as np
import pytest
import scipy.linalg

from longreach.physics import BoomModel
from longreach.physics.modes import clamped_lambda, first_mode_omega


def fe_first_omega(L, EI, rho, M, k, J, n=40):
    """ω₁ of Hermite cubic beam elements + root spring k + hub inertia J + tip mass M (consistent mass)."""
    h = L / n
    ke = EI / h**3 * np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                               [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]])
    me = rho * h / 420 * np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                                   [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]])
    N = 2 * (n + 1)
    K, Mm = np.zeros((N, N)), np.zeros((N, N))
    for e in range(n):
        d = slice(2 * e, 2 * e + 4)
        K[d, d] += ke
        Mm[d, d] += me
    keep = np.arange(2, N)  # clamped: root displacement and rotation fixed
    if np.isfinite(k):
        K[1, 1] += k  # the root rotation turns the hub against the spring
        Mm[1, 1] += J
        keep = np.arange(1, N)
    Mm[-2, -2] += M
    # the largest eigenvalue of M x = (1/ω²) K x: accurate relative to itself, whereas the smallest ω² of
    # K x = ω² M x is only accurate relative to the stiffest element mode (~n⁴ larger)
    inv_w2 = scipy.linalg.eigh(Mm[np.ix_(keep, keep)], K[np.ix_(keep, keep)], eigvals_only=True,
                               subset_by_index=[len(keep) - 1, len(keep) - 1])
    return float(1 / np.sqrt(inv_w2[0]))


def test_textbook_roots():
    # clamped-free: 1 + cos λ cosh λ = 0 → 1.8751; with μ = M/(ρL) = 1: 1.2479 (Blevins, table 8-8)
    assert clamped_lambda(0.0) == pytest.approx(1.8751040687, rel=1e-10)
    assert clamped_lambda(1.0) == pytest.approx(1.24791741, rel=1e-7)
    # a massless boom with a tip mass: exactly 3EI/(ML³)
    assert first_mode_omega(1.3, 90.0, 1e-9, 0.5) == pytest.approx(np.sqrt(3 * 90 / (0.5 * 1.3**3)), rel=1e-6)
    # a rigid boom on its spring: k / (J + ML² + ρL³/3)
    w = first_mode_omega(1.3, np.inf, 0.188, 0.5, 1 / 40.0, 0.03)
    assert w == pytest.approx(np.sqrt(40 / (0.03 + 0.5 * 1.3**2 + 0.188 * 1.3**3 / 3)), rel=1e-12)


def test_matches_finite_elements_over_random_booms():
    rng = np.random.default_rng(11)
    worst_series = 0.0
    for _ in range(25):
        L, EI, rho = rng.uniform(0.1, 3.0), rng.uniform(20, 300), rng.uniform(0.05, 0.5)
        M, k, J = rng.uniform(0, 1.0), 10 ** rng.uniform(0.5, 3.5), rng.choice([0.0, rng.uniform(0, 0.3)])
        exact = first_mode_omega(L, EI, rho, M, 1 / k, J)
        fe = fe_first_omega(L, EI, rho, M, k, J)
        assert exact == pytest.approx(fe, rel=2e-6), (L, EI, rho, M, k, J)
        wb2 = 3 * EI / ((M + 33 / 140 * rho * L) * L**3)
        wj2 = k / (J + M * L**2 + rho * L**3 / 3)
        worst_series = max(worst_series, abs(1 / np.sqrt(1 / wb2 + 1 / wj2) / fe - 1))
    assert worst_series > 0.005  # the series formula it replaces is visibly off somewhere in this range


def test_vectorised_and_bracketed_never_mode_two():
    # near the hub's own resonance √(k/J) ≈ ω_b the first two modes veer close: still the first
    L = np.linspace(0.2, 2.5, 40)
    EI, rho, M = 90.0, 0.188, 0.3
    wb = first_mode_omega(L, EI, rho, M)
    J = 0.01
    k = J * wb**2  # tuned per length
    w = first_mode_omega(L, EI, rho, M, 1 / k, J)
    fe = np.array([fe_first_omega(l, EI, rho, M, kk, J, n=30) for l, kk in zip(L, k)])
    np.testing.assert_allclose(w, fe, rtol=2e-6)
    assert np.all(w < wb)


def test_model_effects_reach_the_eigenproblem():
    v = BoomModel(kind="vibration", end_mass=0.4, rho=0.188, params={"cantilever": {"EI": 110.0}})
    vh = v.with_effect("joint_compliance", {"k_j": 60.0}).with_effect("hub_inertia", {"J_h": 0.08})
    L = np.array([0.3, 1.0, 2.0])
    f = vh.frequency(L)
    fe = [fe_first_omega(l, 110.0, 0.188, 0.4, 60.0, 0.08) / (2 * np.pi) for l in L]
    np.testing.assert_allclose(f, fe, rtol=2e-6)
    # the hub inertia slows short booms most: their own inertia about the root is small
    ratio = f / v.with_effect("joint_compliance", {"k_j": 60.0}).frequency(L)
    assert ratio[0] < ratio[1] < ratio[2] < 1
