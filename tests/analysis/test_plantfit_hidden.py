"""Hidden dynamic effects at the level of the task-error grid (reduced grid, one seed).

A planted mechanism that is NOT in the registry (a rattling wrist bracket at a fixed
frequency) must not end in a confident answer: the fit says the model is still inadequate.
(The recovery of a planted registry effect inside its interval is test_plantfit.py's.)"""

import textwrap

import pandas as pd

from longreach.analysis.gridcompare import simulate_conditions
from longreach.analysis.plantfit import Target, fit_plant
from longreach.drivers.sim import dynamics
from longreach.drivers.sim.truth import load_truth

RATTLE = textwrap.dedent('''
    import numpy as np
    from longreach.drivers.sim.dynamics import plant_effect

    # 4.9 Hz: the default plant's first mode at d3 = 0.6 m (free length 0.345 m), so the rattle rings the
    # short boom up, which no registry effect does (it was 3 Hz while that mode sat 0.265 m too long at 3.2 Hz;
    # at 3 Hz now the 0.6 m boom is off resonance and a higher disturbance level absorbs the rattle)
    @plant_effect(params={"a_m_s2": ("m/s^2", 3.0, 0.0, 10.0), "f_hz": ("Hz", 4.9, 0.5, 10.0)})
    def bracket_rattle(c, a_m_s2, f_hz):
        """A loose wrist bracket: a tip acceleration at a fixed frequency, whatever the boom does."""
        return a_m_s2 * np.sin(2 * np.pi * f_hz * c.t_s) * np.ones_like(c.length_m)
''')


def test_a_planted_effect_outside_the_registry_is_reported_inadequate(tmp_path):
    (tmp_path / "rattle.py").write_text(RATTLE)
    dynamics.load_plant_effects_file(tmp_path / "rattle.py")
    (tmp_path / "hidden.toml").write_text("[plant.effects.bracket_rattle]\na_m_s2 = 3.0\n")
    try:
        hidden = load_truth(tmp_path / "hidden.toml")
        cond = pd.DataFrame([(0.0, L, v) for L in (0.6, 1.8) for v in (33.0, 80.0)],
                            columns=["pitch_deg", "length_m", "speed_mm_s"])
        target = Target.from_data(simulate_conditions(hidden, cond, repetitions=2, seed=7))
        fit = fit_plant(target, None, ["base_disturbance.level_m_s2", "shoulder_spring.compliance_rad_Nm"],
                        repetitions=2, seed=0, max_evals=2, scan=3)
    finally:
        dynamics.REGISTRY.pop("bracket_rattle", None)
    verdict = fit.summary()["adequacy"]
    assert not verdict["adequate"], verdict
    assert verdict["log_ratio_rms"] > 2 * verdict["noise_log_rms"]
    assert any("still inadequate" in w for w in fit.warnings)


def test_a_planted_yaw_spring_is_recovered_on_a_flat_board():
    """The authors' 0° board lay flat (the square runs on yaw and boom, docs/sim.md Round 3): a yaw
    spring planted in a truth, "measured" on a flat board, is recovered inside its interval."""
    import numpy as np
    import pytest

    C = 0.02
    hidden = load_truth(None).with_plant(yaw_compliance_rad_Nm=C)
    cond = pd.DataFrame([(0.0, L, v, "0,-90,0") for L in (1.2, 1.8) for v in (50.0, 80.0)],
                        columns=["pitch_deg", "length_m", "speed_mm_s", "board_wrist_deg"])
    measured = simulate_conditions(hidden, cond, repetitions=3, seed=7)
    assert set(measured.trials["board_wrist_deg"]) == {"0,-90,0"}   # the run says how its board lay
    target = Target.from_data(measured)
    fit = fit_plant(target, None, ["yaw_spring.compliance_rad_Nm"], repetitions=3, seed=0, max_evals=6, scan=9)
    c = fit.values["yaw_spring.compliance_rad_Nm"]
    lo, hi = fit.ci95["yaw_spring.compliance_rad_Nm"]
    assert c == pytest.approx(C, rel=0.3) and lo < C < hi and hi - lo < 2 * C
    # on the pitch-plane board the same spring is invisible: the yaw axis does not move the square
    side = simulate_conditions(hidden, cond.drop(columns="board_wrist_deg").iloc[[3]], repetitions=1, seed=7)
    plain = simulate_conditions(None, cond.drop(columns="board_wrist_deg").iloc[[3]], repetitions=1, seed=7)
    a, b = side.samples[["x_m", "y_m"]].to_numpy(), plain.samples[["x_m", "y_m"]].to_numpy()
    assert np.abs(a - b).max() < 1e-3


def test_a_planted_lateral_root_spring_is_recovered_on_a_flat_board():
    """The boom's root across the pitch plane (``lateral_spring``, round 4), planted in a truth and
    "measured" on the authors' flat 0° board, where the square's yaw turns excite it: fit-plant
    recovers its compliance inside its interval (its closed-form ringing is tested in tests/drivers)."""
    import numpy as np

    C = 0.015
    hidden = load_truth(None).with_plant(lateral_compliance_rad_Nm=C)
    cond = pd.DataFrame([(0.0, L, v, "0,-90,0") for L in (1.2, 1.8) for v in (50.0, 80.0)],
                        columns=["pitch_deg", "length_m", "speed_mm_s", "board_wrist_deg"])
    target = Target.from_data(simulate_conditions(hidden, cond, repetitions=3, seed=7))
    fit = fit_plant(target, None, ["lateral_spring.compliance_rad_Nm"], repetitions=3, seed=0, max_evals=6, scan=9)
    c = fit.values["lateral_spring.compliance_rad_Nm"]
    lo, hi = fit.ci95["lateral_spring.compliance_rad_Nm"]
    assert np.isfinite(lo) and np.isfinite(hi) and hi - lo < C
    assert lo <= C <= hi, (c, lo, hi)
