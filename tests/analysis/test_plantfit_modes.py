"""The simulated plant's modes from a ring-down (analysis/plantfit_modes.py), against closed forms.

The generator is physics, not the plant's code: the bending mode must ring at the truth's
vibration model f(L) (the cantilever formula the vibration fit gives) with the plant's ζ(L),
a shoulder or yaw spring on a rigid boom at √(1/(C·I))/2π with I = ρL³/3 + ML² (·cos²θ2 for yaw)."""

import math

import pytest

from longreach.analysis.plantfit_modes import mode_table, ringdown
from longreach.drivers.sim.truth import load_truth
from longreach.robot import Robot


def test_the_bending_mode_rings_at_the_vibration_model_with_the_plant_damping():
    robot = Robot.load(None)
    tr = load_truth(None)
    for d3 in (0.9, 1.8):
        rd = ringdown(tr, d3)   # the step test's pulse: pitch 0.2 → 0.45 rad
        L = d3 - robot.boom_length_offset_m
        w2 = (2 * math.pi * float(tr.vibration.frequency([L])[0])) ** 2
        # the plant's inverted-pendulum term at the final pitch: ω² − k·g·sinθ2/d3
        w2e = w2 - tr.plant.destab_stiffness * tr.static.g * math.sin(0.45) / d3
        assert rd.f_hz == pytest.approx(math.sqrt(w2e) / (2 * math.pi), rel=0.02)
        want_zeta = float(__import__("numpy").interp(L, tr.plant.zeta_length_m, tr.plant.zeta))
        assert rd.zeta == pytest.approx(want_zeta, rel=0.15)
        assert list(rd.parts) == ["bending"]   # no other mechanism in the default truth


def test_a_shoulder_spring_shows_as_its_own_softer_mode_and_a_yaw_spring_on_the_yaw_axis():
    C, d3 = 0.02, 1.5
    tr = load_truth(None).with_plant(shoulder_compliance_rad_Nm=C, shoulder_zeta=0.02,
                                     yaw_compliance_rad_Nm=C, yaw_zeta=0.02)
    rho, M = tr.static.rho, tr.static.end_mass
    want = math.sqrt(1 / (C * (rho * d3**3 / 3 + M * d3**2))) / (2 * math.pi)
    rd = ringdown(tr, d3, pitch_deg=0.0, pulse_s=0.1)   # a small pulse about the level boom
    f_s, z_s, _ = rd.parts["shoulder"]
    assert f_s == pytest.approx(want, rel=0.03) and z_s == pytest.approx(0.02, abs=0.01)
    assert rd.parts["bending"][0] > 1.3 * f_s   # the bending mode is the stiffer one here
    yaw = ringdown(tr, d3, pitch_deg=0.0, axis="yaw")
    assert yaw.parts["yaw_spring"][0] == pytest.approx(want, rel=0.03)
    assert yaw.f_hz == pytest.approx(want, rel=0.03)


def test_mode_table_uses_the_step_records_lengths():
    rows = mode_table(None, extensions_m=(0.5,))
    assert rows[0]["d3_m"] == pytest.approx(0.5 + 0.265 + Robot.load(None).boom_length_offset_m)
    with pytest.raises(ValueError, match="axis"):
        ringdown(None, 1.0, axis="roll")


def test_a_damping_table_measured_at_a_pitch_is_the_plants_damping_there():
    """zeta_ref_pitch_rad: the ζ table holds at that pitch (the step records ring at 0.45 rad), the
    damping loss toward vertical is relative to it; 0 (the default) leaves the table as it was."""
    import numpy as np

    zeta = (0.09, 0.09, 0.09, 0.09)
    base = load_truth(None).with_plant(zeta=zeta, destab_damping=0.5)
    plain = ringdown(base, 1.5)     # ends at 0.45 rad: ζ·(1 − 0.5·sin 0.45)
    assert plain.zeta == pytest.approx(0.09 * (1 - 0.5 * np.sin(0.45)), rel=0.12)
    held = ringdown(base.with_plant(zeta_ref_pitch_rad=0.45), 1.5)
    assert held.zeta == pytest.approx(0.09, rel=0.12) and held.zeta > 1.15 * plain.zeta
