"""The slack law in the plant: the same law ``fit-blossoming`` fits, the hand-tuned law when its
new parameters are neutral, the slack's width with length (``slack_length``), and lockstep
batches bit-identical to single trials with all of it on."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pandas as pd
import pytest

from longreach.analysis.gridcompare import simulate_conditions
from longreach.calibration.blossoming import simulate_boom
from longreach.drivers.sim.plant import _slack_step, _spool_feed
from longreach.drivers.sim.truth import load_truth

LAW = {"beta": 0.5, "slack_m": 0.12, "lag_s": 0.55, "shape": 0.68, "gain": 1.03, "slip": 0.056}
COND = pd.DataFrame([(0.0, 0.9, 33.0), (0.0, 1.5, 80.0), (90.0, 1.2, 50.0)],
                    columns=["pitch_deg", "length_m", "speed_mm_s"])


def _plant_law(s, h, beta, slack_m, lag_s, shape, gain, slip, slack0):
    """The plant kernel's substep (plant_tick: slack, feed, lag), here in a Python loop."""
    sig, u, r = slack0 * slack_m, s[0], s[0]
    out = np.empty_like(s)
    out[0] = r
    for i in range(1, len(s)):
        ds = s[i] - s[i - 1]
        dsig = _slack_step(ds, sig, r, beta, 0.0, slack_m, shape, 0.0)
        sig += dsig
        u += _spool_feed(ds, dsig, gain, slip)
        r += (1.0 - math.exp(-h / lag_s)) * (u - r)
        out[i] = r
    return out


@pytest.mark.parametrize("law", [LAW, dict(LAW, shape=1.0, gain=1.0, slip=0.0), dict(LAW, shape=1.6, slip=0.2)])
def test_the_plant_steps_the_law_fit_blossoming_fits(law):
    h = 1 / 600
    t = np.arange(0, 40, h)
    s = 0.9 + 0.12 * np.sin(2 * np.pi * t / 11.5) + 0.02 * np.sin(2 * np.pi * t / 1.7)
    a = _plant_law(s, h, slack0=-0.3, **law)
    b = simulate_boom(t, s, slack0=-0.3, **law)
    assert np.max(np.abs(a - b)) < 1e-12


def test_the_slip_makes_the_boom_creep_back_and_the_gain_scales_its_travel():
    """Known answers of the feed: with no slack, a cycle out and back by A leaves the boom
    κ·g·A short, and a monotone stretch moves it g·(1 − κ)·A out."""
    t = np.linspace(0, 20, 12001)
    s = 1.0 + 0.25 * np.interp(t, [0, 10, 20], [0, 1, 0])
    r = simulate_boom(t, s, beta=0.0, slack_m=0.1, lag_s=1e-3, gain=0.9, slip=0.05)
    # the lag (1 ms) leaves the boom v·τ = 25 µm behind a moving spool
    assert r[6000] - r[0] == pytest.approx(0.9 * 0.95 * 0.25, abs=5e-5)
    assert r[-1] - r[0] == pytest.approx(-0.05 * 0.9 * 0.25, abs=5e-5)


@pytest.mark.parametrize("r, sig, ds", [(0.65, 0.01, 1e-4), (0.65, -0.02, -1e-4), (1.8, 0.1, -2e-4), (1.3, 0.05, 1e-4)])
def test_the_slack_width_scales_with_the_tape_paid_out(r, sig, ds):
    """slack_length: at a boom coordinate L the law is the plain one with σ_h·(L/1.3 m)^n."""
    n = 2.0
    scaled = 0.12 * (r / 1.3) ** n
    assert _slack_step(ds, sig, r, 0.5, 0.0, 0.12, 0.68, n) == pytest.approx(
        _slack_step(ds, sig, r, 0.5, 0.0, scaled, 0.68, 0.0), rel=1e-12)


def test_a_narrowing_slack_never_runs_the_boom_against_the_spool():
    """Winding in shrinks σ_h(L) below |σ|: the share into slack stays within the spool's motion."""
    for sig in (0.05, 0.2, -0.2):
        for ds in (1e-4, -1e-4):
            dsig = _slack_step(ds, sig, 0.6, 0.5, 0.0, 0.12, 0.68, 3.0)
            assert 0.0 <= dsig / ds <= 1.0 + 1e-12


def _truth(tmp_path, name, text):
    f = tmp_path / name
    f.write_text(textwrap.dedent(text))
    return load_truth(f)


def test_neutral_parameters_are_the_hand_tuned_law_bit_for_bit(tmp_path):
    neutral = _truth(tmp_path, "neutral.toml", """
        [plant.effects.slack_play]
        exponent = 1.0
        [plant.effects.spool_slip]
        gain = 1.0
        extension_slip = 0.0
    """)
    a = simulate_conditions(neutral, COND.iloc[[0]], repetitions=1).samples[["x_m", "y_m", "z_m"]].to_numpy()
    b = simulate_conditions(None, COND.iloc[[0]], repetitions=1).samples[["x_m", "y_m", "z_m"]].to_numpy()
    assert a.shape == b.shape and np.array_equal(a, b)


def test_lockstep_batch_is_bit_identical_with_the_fitted_law_on(tmp_path):
    truth = _truth(tmp_path, "law.toml", f"""
        [plant]
        blossom_beta = {LAW['beta']}
        blossom_slack_m = {LAW['slack_m']}
        blossom_tau_s = {LAW['lag_s']}
        [plant.effects.slack_play]
        exponent = {LAW['shape']}
        [plant.effects.spool_slip]
        gain = {LAW['gain']}
        extension_slip = {LAW['slip']}
        [plant.effects.slack_length]
        exponent = 2.0
    """)
    assert truth.plant.blossom_shape == LAW["shape"] and truth.plant.blossom_slip == LAW["slip"]
    together = simulate_conditions(truth, COND, repetitions=1)
    alone = simulate_conditions(truth, COND.iloc[[1]], repetitions=1)
    tid = alone.trials["trial_id"].iloc[0]
    a = alone.samples[alone.samples["trial_id"] == tid][["x_m", "y_m", "z_m"]].to_numpy()
    b = together.samples[together.samples["trial_id"] == tid][["x_m", "y_m", "z_m"]].to_numpy()
    assert a.shape == b.shape and np.array_equal(a, b)
    plain = simulate_conditions(None, COND.iloc[[1]], repetitions=1).samples[["x_m", "y_m", "z_m"]].to_numpy()
    assert not (plain.shape == a.shape and np.array_equal(plain, a))   # the law did act


@pytest.mark.parametrize("text, words", [
    ("[plant]\nblossom_slip = 1.0\n", "blossom_slip in [0, 1)"),
    ("[plant]\nblossom_shape = 0.0\n", "blossom_shape and blossom_gain must be > 0"),
    ("[plant.effects.spool_slip]\ngain = 3.0\n", "outside its bounds"),
])
def test_bad_law_parameters_are_refused(tmp_path, text, words):
    from longreach.errors import ConfigError

    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace(")", r"\)")):
        _truth(tmp_path, "bad.toml", text)
