"""Acceptance of diagnose on data with hidden effects (known answers, simulated).

Every built-in static effect hidden alone (10 seeds each, 0.5 mm noise, the default
design of ``simulate``), every identifiable pair (5 seeds each) and a user-defined
effect: diagnose must select what was planted, reach an RMS within 20% of the noise,
and its 95% intervals must hold the true parameters. Parameter values are drawn per
seed from physical ranges (log-uniform, random sign where a sign is free), so the test
is not tuned to one value. Two pairs are not identifiable in principle and are tested
for the warning instead (see docs/explain.md): a negative length offset *is* a shoulder
spring to first order (and adds a shear-like term to second order).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from longreach.analysis.diagnose import diagnose
from longreach.analysis.measurements import measurements_from_frame
from longreach.analysis.simulate import simulate_deflection
from longreach.physics import BoomModel, make_registry

NOISE = 0.5e-3
EI, END_MASS, RHO = 91.246, 0.5, 0.188
ROOT = Path(__file__).resolve().parents[2]
WRIST = ROOT / "examples" / "effects" / "wrist_sag.py"

# effect: (parameter, low, high, random sign) — magnitudes of a few mm to a few cm at 2 m
RANGES = {
    "shoulder_compliance": ("k", 400.0, 800.0, False),
    "shear": ("GA", 1000.0, 4000.0, False),
    "precurvature": ("kappa0", 0.002, 0.008, True),
    "zero_offset": ("c0", 0.001, 0.004, True),
    "length_offset": ("L0", 0.02, 0.06, False),
    "tip_mass_offset": ("dm", 0.02, 0.08, True),
    "beam_column": None,
}
NOT_IDENTIFIABLE = [{"shoulder_compliance", "length_offset"}, {"shoulder_compliance", "shear"}]
PAIRS = [p for p in itertools.combinations(RANGES, 2) if set(p) not in NOT_IDENTIFIABLE]


def base(registry=None) -> BoomModel:
    kw = {"registry": registry} if registry is not None else {}
    return BoomModel("static", end_mass=END_MASS, rho=RHO, params={"gravity_bending": {"EI": EI}}, **kw)


def truth_for(effects, seed, registry=None, ranges=RANGES):
    rng = np.random.default_rng(1000 + seed)
    model, true = base(registry), {"gravity_bending.EI": EI}
    for e in effects:
        if ranges[e] is None:
            model = model.with_effect(e)
            continue
        p, lo, hi, signed = ranges[e]
        v = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        v = -v if signed and rng.random() < 0.5 else v
        model = model.with_effect(e, {p: v})
        true[f"{e}.{p}"] = v
    return model, true


def run(effects, seed, registry=None, ranges=RANGES):
    truth, true = truth_for(effects, seed, registry, ranges)
    data = measurements_from_frame(simulate_deflection(truth, noise_m=NOISE, seed=seed))
    return diagnose(data, base(registry), cv="none"), true


def covered(diag, true) -> list[bool]:
    out = []
    for key, value in true.items():
        lo, hi = diag.final.param(key).ci95
        out.append(lo <= value <= hi)
    return out


@pytest.fixture(scope="module")
def singles():
    return {e: [run((e,), s) for s in range(10)] for e in RANGES}


@pytest.mark.parametrize("effect", list(RANGES))
def test_each_builtin_effect_hidden_alone_is_selected_every_time(singles, effect):
    for diag, _ in singles[effect]:
        assert effect in diag.selected, (effect, diag.selected)
        assert 0.8 * NOISE <= diag.rms_after <= 1.2 * NOISE
        assert diag.rms_before > 1.3 * diag.rms_after  # the effect was really there to find


def test_single_effects_no_extras_and_intervals_hold_the_truth(singles):
    cases = [c for runs in singles.values() for c in runs]
    extras = sum(len(set(d.selected) - {e}) for e, runs in singles.items() for d, _ in runs)
    assert extras <= 0.05 * len(cases)
    hits = [ok for d, true in cases for ok in covered(d, true)]
    assert np.mean(hits) >= 0.90, np.mean(hits)


@pytest.fixture(scope="module")
def pairs():
    return {p: [run(p, s) for s in range(5)] for p in PAIRS}


def test_identifiable_pairs_both_selected_in_90_percent(pairs):
    found = [set(p) <= set(d.selected) for p, runs in pairs.items() for d, _ in runs]
    assert len(found) >= 90
    assert np.mean(found) >= 0.90, [(p, [d.selected for d, _ in runs]) for p, runs in pairs.items()]


def test_pairs_reach_the_noise_and_cover_the_truth(pairs):
    runs = [(p, d, t) for p, rs in pairs.items() for d, t in rs]
    for p, d, _ in runs:
        assert 0.8 * NOISE <= d.rms_after <= 1.2 * NOISE, (p, d.selected, d.rms_after)
    hits = [ok for p, d, t in runs if set(p) <= set(d.selected) for ok in covered(d, t)]
    assert np.mean(hits) >= 0.90, np.mean(hits)


def test_no_hidden_effect_selects_nothing():
    chosen = [run((), s)[0].selected for s in range(10)]
    assert sum(bool(c) for c in chosen) <= 1, chosen


def test_user_defined_effect_is_found_like_a_builtin():
    reg = make_registry([str(WRIST)])
    ranges = {"wrist_sag": ("k_w", 15.0, 60.0, False)}
    results = [run(("wrist_sag",), s, reg, ranges) for s in range(10)]
    hits = []
    for diag, true in results:
        assert diag.selected == ["wrist_sag"], diag.selected
        assert diag.ranking[0].effect == "wrist_sag"
        assert 0.8 * NOISE <= diag.rms_after <= 1.2 * NOISE
        hits += covered(diag, true)
    assert np.mean(hits) >= 0.90


def test_a_negative_length_offset_and_a_weak_shoulder_spring_are_one_effect_and_diagnose_says_so():
    """k = 2000 N·m/rad is L0 = −EI/k = −4.6 cm to first order: either may be chosen, with a warning."""
    truth = base().with_effect("shoulder_compliance", {"k": 2000.0})
    for seed in range(3):
        data = measurements_from_frame(simulate_deflection(truth, noise_m=NOISE, seed=seed))
        diag = diagnose(data, base(), cv="none")
        assert diag.selected in (["shoulder_compliance"], ["length_offset"])
        assert any("confounded" in w and "shoulder_compliance" in w and "length_offset" in w for w in diag.warnings)
        assert diag.rms_after <= 1.2 * NOISE


# ---- adequacy of the fits that found what was planted (issue 11) -----------------------------------

def _correct(singles, pairs):
    out = [d for e, runs in singles.items() for d, _ in runs if set(d.selected) == {e}]
    return out + [d for p, runs in pairs.items() for d, _ in runs if set(d.selected) == set(p)]


def test_correct_fits_are_judged_adequate_in_95_percent(singles, pairs):
    correct = _correct(singles, pairs)
    assert len(correct) >= 150
    adequate = [d.adequacy.adequate for d in correct]
    assert np.mean(adequate) >= 0.95, [(d.selected, d.adequacy.summary()) for d in correct if not d.adequacy.adequate]
    assert np.mean([d.verdict == "explained" for d in correct]) >= 0.95
    assert all(d.form is None for d in correct if d.adequacy.adequate)  # nothing to search for


def test_the_model_free_noise_is_the_noise_put_in(singles, pairs):
    # no repeats and no rounding in these data: the noise comes from neighbouring conditions
    sigmas = np.array([d.adequacy.noise for d in _correct(singles, pairs)])
    assert all(d.adequacy.noise_source == "model-free" for d in _correct(singles, pairs))
    assert np.median(sigmas) == pytest.approx(NOISE, rel=0.1)
    assert np.mean((sigmas > 0.7 * NOISE) & (sigmas < 1.3 * NOISE)) >= 0.9


def test_rounded_readings_take_the_noise_from_their_resolution():
    truth, _ = truth_for(("shear",), 0)
    data = measurements_from_frame(simulate_deflection(truth, noise_m=0.2e-3, seed=0, resolution_m=1e-3))
    diag = diagnose(data, base(), cv="none")
    assert diag.adequacy.noise_source == "resolution"
    assert diag.adequacy.noise == pytest.approx(1e-3 / np.sqrt(12))
