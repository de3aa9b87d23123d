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

    @plant_effect(params={"a_m_s2": ("m/s^2", 3.0, 0.0, 10.0), "f_hz": ("Hz", 3.0, 0.5, 10.0)})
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
