"""fit-plant's stepwise selection says when the data do not decide between dynamic effects.

Known answers from the first-order physics of the task error, log e ≈ log e0 + Σ sensitivities:
a white base disturbance scales the error by the same factor in every cell (d log e / d level
constant), a compliant shoulder adds error growing with the tip's lever (∝ L²), less damping
matters where the corners ring, at speed (∝ v). On a grid of one length the disturbance and the spring move every
cell alike (confounded: the doc's 4-cell 0° grid where the level rose and absorbed a planted
spring); on 0.6…1.8 m they do not. The selection loop itself runs on a linear stand-in of the
simulator (``fit_plant`` replaced by exact least squares on these sensitivities), so the
ΔBIC of each step is known in closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from longreach.analysis import plantfit
from longreach.analysis.plantfit_select import (correlated_estimates, sensitivity_warnings, tie_warnings)


def _sensitivities(lengths, speeds):
    L, v = np.meshgrid(np.asarray(lengths, float), np.asarray(speeds, float), indexing="ij")
    L, v = L.ravel(), v.ravel()
    return {"base_disturbance.level_m_s2": np.ones_like(L),
            "shoulder_spring.compliance_rad_Nm": (L / 1.2) ** 2,
            "damping_length.exponent": v / 80.0 - 0.6}


def test_near_tie_is_named_only_among_passing_candidates():
    assert "nearly equally" in tie_warnings(1, [(-10.0, "shoulder_spring"), (-9.1, "shoulder_backlash")])[0]
    assert tie_warnings(1, [(-10.0, "shoulder_spring"), (-6.0, "shoulder_backlash")]) == []
    assert tie_warnings(1, [(-1.5, "shoulder_spring"), (-1.0, "shoulder_backlash")]) == []   # none added


def test_confounded_on_one_length_not_on_five():
    one = _sensitivities([1.8], [17, 33, 50, 67, 80])
    five = _sensitivities([0.6, 0.9, 1.2, 1.5, 1.8], [17, 33, 50, 67, 80])
    for sens, expect in ((one, True), (five, False)):
        fitted = np.c_[sens["base_disturbance.level_m_s2"]]
        cand = [("shoulder_spring", ["shoulder_spring.compliance_rad_Nm"],
                 np.c_[sens["shoulder_spring.compliance_rad_Nm"]])]
        w = sensitivity_warnings(1, ["base_disturbance.level_m_s2"], fitted, cand)
        assert bool(w) is expect, w
        both = np.c_[sens["base_disturbance.level_m_s2"], sens["shoulder_spring.compliance_rad_Nm"]]
        r = correlated_estimates(["base_disturbance.level_m_s2", "shoulder_spring.compliance_rad_Nm"],
                                 both + 1e-6 * np.random.default_rng(0).normal(size=both.shape))
        assert bool(r) is expect, r
    assert "confounded on this grid" in sensitivity_warnings(
        1, ["base_disturbance.level_m_s2"], np.c_[one["base_disturbance.level_m_s2"]],
        [("shoulder_spring", ["shoulder_spring.compliance_rad_Nm"], np.c_[one["shoulder_spring.compliance_rad_Nm"]])])[0]


class _Linear:
    """The task error's log-ratio, linear in the parameters: r = Σ_k S_k (θ_k − θ*_k) + noise."""

    def __init__(self, sens, true, noise=0.01, seed=0):
        self.sens, self.true = sens, true
        n = len(next(iter(sens.values())))
        self.noise = np.random.default_rng(seed).normal(0, noise, n)

    def residual(self, values):
        r = self.noise.copy()
        for k, S in self.sens.items():
            r += S * (values.get(k, 0.0) - self.true.get(k, 0.0))
        return r

    def fit_plant(self, target, truth, params, *args, **kwargs):
        held = dict(truth or {})
        A = np.c_[tuple(self.sens[k] for k in params)]
        x0 = {k: 0.0 for k in params}
        b = -self.residual({**held, **x0})
        theta = np.linalg.lstsq(A, b, rcond=None)[0]
        vals = {**held, **dict(zip(params, theta))}
        r = self.residual(vals)
        fitted = {k: vals[k] for k in params}
        return plantfit.PlantFit(vals, fitted, {k: (v, v) for k, v in fitted.items()}, x0, len(r), len(params),
                                 float(r @ r), pd.DataFrame(), 1, [], jac=A)


@pytest.mark.parametrize("lengths, confounded", [([1.8], True), ([0.6, 0.9, 1.2, 1.5, 1.8], False)])
def test_selection_warns_where_the_grid_cannot_separate(monkeypatch, lengths, confounded):
    sens = _sensitivities(lengths, [17, 33, 50, 67, 80])
    true = {"base_disturbance.level_m_s2": 0.0, "shoulder_spring.compliance_rad_Nm": 0.3}  # a planted spring
    lin = _Linear(sens, true)
    monkeypatch.setattr(plantfit, "fit_plant", lin.fit_plant)
    cands = {"shoulder_spring": ("shoulder_spring.compliance_rad_Nm",), "damping_length": ("damping_length.exponent",)}
    fit = plantfit.select_effects(None, {}, ["base_disturbance.level_m_s2"], cands, max_steps=1)
    text = " ".join(fit.warnings)
    if confounded:   # the level absorbs the spring: nothing to add, and the selection says why
        assert fit.steps[1]["added"] is None
        assert "shoulder_spring.compliance_rad_Nm and base_disturbance.level_m_s2 are confounded" in text
    else:            # five lengths: the spring is named, with no confounding alarm about it
        assert fit.steps[1]["added"] == "shoulder_spring"
        assert fit.steps[1]["candidates"]["shoulder_spring"] < -2.0
        assert "shoulder_spring" not in text
        assert fit.values["shoulder_spring.compliance_rad_Nm"] == pytest.approx(0.3, abs=0.02)


def test_a_near_tie_between_two_candidates_is_reported(monkeypatch):
    sens = _sensitivities([0.6, 0.9, 1.2, 1.5, 1.8], [17, 33, 50, 67, 80])
    # a backlash whose error grows with length almost exactly as the spring's does
    sens["shoulder_backlash.play_rad"] = sens["shoulder_spring.compliance_rad_Nm"] * (1 + 0.002 * np.arange(25))
    true = {"shoulder_spring.compliance_rad_Nm": 0.3}
    monkeypatch.setattr(plantfit, "fit_plant", _Linear(sens, true).fit_plant)
    cands = {"shoulder_spring": ("shoulder_spring.compliance_rad_Nm",),
             "shoulder_backlash": ("shoulder_backlash.play_rad",)}
    fit = plantfit.select_effects(None, {}, ["base_disturbance.level_m_s2"], cands, max_steps=1)
    d = fit.steps[1]["candidates"]
    assert max(d.values()) < -2.0 and abs(d["shoulder_spring"] - d["shoulder_backlash"]) < 2.0
    assert any("nearly equally" in w for w in fit.warnings), fit.warnings
    assert math.isfinite(fit.bic)
