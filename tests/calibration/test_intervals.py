"""Honest 95% intervals: the linearised ones where they hold, the profile likelihood where effects are confounded."""

import math

import numpy as np
import pytest

from longreach.calibration.coverage import interval_coverage
from longreach.calibration.fit import fit_model
from longreach.physics import BoomModel


def test_profile_of_a_linear_model_is_the_t_interval():
    # δ = c·(F L³/3 + w L⁴/8)/EI + c0 is linear in (1/EI, c0): the profile and the Jacobian agree exactly
    rng = np.random.default_rng(3)
    truth = BoomModel("static", end_mass=0.5, rho=0.188, params={"gravity_bending": {"EI": 90.0}}).with_effect(
        "zero_offset", {"c0": 0.002})
    L = np.repeat(np.linspace(0.3, 2.0, 8), 3)
    y = truth.deflection(L)[0] + rng.normal(0, 5e-4, L.size)
    start = BoomModel("static", end_mass=0.5, rho=0.188).with_effect("zero_offset")
    jac = fit_model(start, lambda m: m.deflection(L)[0], y, intervals="jacobian")
    prof = fit_model(start, lambda m: m.deflection(L)[0], y, intervals="profile")
    for a, b in zip(jac.params, prof.params):
        assert a.ci_method == "jacobian" and b.ci_method == "profile"
        np.testing.assert_allclose(b.ci95, a.ci95, rtol=2e-3)


def test_confounded_pairs_get_profile_intervals_that_hold_the_truth():
    # 6 seeds × (2 nearly confounded pairs + 2 single effects): 60 intervals (bench/bench_intervals.py: ≥ 200 fits)
    cov = interval_coverage(range(100, 106))
    assert cov.fits == 24 and cov.total == 60
    assert 0.88 <= cov.rate <= 1.0, cov.misses
    hits, total = cov.by_case["shoulder_compliance + length_offset"]
    assert hits / total >= 0.8, cov.misses  # the Jacobian alone held 44 of 60 on seeds 0–19
    assert cov.by_method.get("profile", (0, 0))[1] >= 18  # every parameter of the confounded pairs


def test_a_stiffness_interval_may_reach_infinity():
    # a shoulder spring too stiff to see: its compliance is 0 within the noise, the interval is open above
    rng = np.random.default_rng(5)
    truth = BoomModel("static", end_mass=0.5, rho=0.188, params={"gravity_bending": {"EI": 90.0}})
    L = np.repeat(np.linspace(0.3, 2.0, 8), 3)
    load = np.tile([0.0, 2.0, 5.0], 8)
    y = truth.deflection(L, load)[0] + rng.normal(0, 5e-4, L.size)
    start = BoomModel("static", end_mass=0.5, rho=0.188).with_effect("shoulder_compliance")
    res = fit_model(start, lambda m: m.deflection(L, load)[0], y, intervals="profile")
    k = res.param("shoulder_compliance.k")
    assert k.ci95[1] == math.inf and k.ci_method == "profile"
    assert res.param("gravity_bending.EI").ci95[0] <= 90.0 <= res.param("gravity_bending.EI").ci95[1]
