"""One effect-stage pipeline (BoomModel.staged_conditions), robot numbers from the robot file,
the library pieces the CLI calls (reference paths, a comparison's numbers)."""

import ast
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from longreach.analysis.constraints import effective_length_change, implausibilities
from longreach.analysis.measurements import measurements_from_frame
from longreach.experiments.error_map import comparison_summary
from longreach.experiments.paths import resample_path, run_references, square_path
from longreach.physics import BoomModel
from longreach.robot import Robot
from longreach.robot_defaults import robot_defaults

ROOT = Path(__file__).resolve().parents[2]
M, RHO, G = 0.5, 0.188, 9.81


def test_static_stages_are_length_then_load_by_hand():
    m = BoomModel(end_mass=M, rho=RHO, g=G, params={"gravity_bending": {"EI": 90.0}})
    m = m.with_effect("length_offset", {"L0": 0.05}).with_effect("tip_mass_offset", {"dm": 0.1})
    L, load, pitch = np.array([0.5, 1.5]), np.array([0.0, 2.0]), np.radians([0.0, 30.0])
    b = m.staged_conditions(L, load, pitch)
    np.testing.assert_allclose(b.L, L - 0.05, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.F, (M + 0.1) * G + load, rtol=1e-15)
    only_length = m.staged_conditions(L, load, pitch, through="length")
    np.testing.assert_allclose(only_length.F, M * G + load, rtol=1e-15)  # the load stage has not run
    # the deflection is the base's formula on exactly these conditions (paper eq. 6)
    d, _ = m.deflection(L, load, pitch)
    Lb, Fb = L - 0.05, (M + 0.1) * G + load
    np.testing.assert_allclose(d, np.cos(pitch) * (Fb * Lb**3 / 3 + RHO * G * Lb**4 / 8) / 90.0, rtol=1e-12)


def test_vibration_end_mass_is_the_load_stage_force_over_g():
    m = BoomModel(kind="vibration", end_mass=M, rho=RHO, g=G).with_effect("tip_mass_offset", {"dm": 0.2})
    b = m.staged_conditions(np.array([1.0, 2.0]), end_mass_kg=np.array([0.5, 0.3]))
    np.testing.assert_allclose(b.M, [0.7, 0.5], rtol=1e-14)
    np.testing.assert_allclose(m.end_load(np.array([1.0])), [(M + 0.2) * G], rtol=1e-14)


def test_a_negative_end_mass_is_implausible_in_a_vibration_model_too():
    frame = pd.DataFrame({"length_m": [0.8, 1.2, 1.6, 2.0], "f_hz": [6.0, 3.5, 2.3, 1.6]})
    data = measurements_from_frame(frame, kind="vibration", source="synthetic")
    m = BoomModel(kind="vibration", end_mass=M, rho=RHO, g=G).with_effect("tip_mass_offset", {"dm": -0.8})
    assert (m.end_load(data.free_length_m) < 0).all()
    assert np.allclose(effective_length_change(data, m), 0.0)

    class Fit:  # what implausibilities reads of a fit result
        model, params = m, []

    assert "tip_mass_offset" in implausibilities(Fit(), data)


def test_robot_numbers_come_from_the_robot_file():
    with open(ROOT / "calibrations" / "giraf.toml", "rb") as fh:
        raw = tomllib.load(fh)
    d = robot_defaults()
    assert d["EI_Nm2"] == raw["boom"]["EI_Nm2"] and d["rho_kg_m"] == raw["boom"]["rho_kg_m"]
    assert d["end_mass_kg"] == raw["boom"]["end_mass_kg"] and d["g_m_s2"] == raw["robot"]["g_m_s2"]
    assert d["standoff_m"] == raw["task"]["standoff_m"]
    m = BoomModel()
    assert (m.EI, m.rho, m.end_mass, m.g) == (d["EI_Nm2"], d["rho_kg_m"], d["end_mass_kg"], d["g_m_s2"])
    r = Robot.load()
    s = BoomModel.from_robot(r)
    assert (s.EI, s.rho, s.end_mass, s.g) == (r.EI_Nm2, r.rho_kg_m, r.end_mass_kg, r.g)


def test_no_robot_number_is_typed_in_the_code():
    """91.246, 0.188 and 0.278 belong to calibrations/giraf.toml (docstrings may quote them)."""
    found = []
    for path in sorted((ROOT / "longreach").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, float) and node.value in (91.246, 0.188, 0.278):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.value}")
    assert not found, found


def test_run_references_square_per_pitch_and_resampled_commanded_path():
    sq = square_path(0.1, (0.0, 0.0, -0.278))
    trials = pd.DataFrame({"trial_id": ["a", "b"], "pitch_deg": [0.0, 90.0], "reference_id": ["", ""]})
    samples = pd.DataFrame({"trial_id": ["a"] * 200 + ["b"] * 200, "x_m": np.r_[sq[:, 0], sq[:, 0] + 1.0],
                            "y_m": np.r_[sq[:, 1], sq[:, 1]], "z_m": np.r_[sq[:, 2], sq[:, 2]]})
    t, refs = run_references("RUN", trials, samples, square_m=0.1)
    assert list(t["reference_id"]) == ["square_pitch0", "square_pitch90"]
    np.testing.assert_allclose(refs["square_pitch0"], sq, atol=1e-12)  # centred on that pitch's samples
    np.testing.assert_allclose(refs["square_pitch90"], sq + [1.0, 0.0, 0.0], atol=1e-12)
    assert trials["reference_id"].tolist() == ["", ""]  # the caller's table is not changed
    # a runner that holds still at a corner: the repeats are dropped, the points are evenly spaced
    path = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0]], float)
    pts = resample_path(path, n=8)
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), 0.5, atol=1e-12)
    with pytest.raises(Exception, match="do not move"):
        resample_path(np.zeros((5, 3)))


def test_comparison_summary_counts_and_medians():
    cmp = pd.DataFrame({"e_before_m": [0.010, 0.020, 0.030], "e_after_m": [0.005, 0.020, 0.040],
                        "worse_than_spread": [False, False, True]})
    cmp["ratio"] = cmp["e_after_m"] / cmp["e_before_m"]
    out = comparison_summary(cmp)
    assert out["median_before_m"] == 0.020 and out["median_after_m"] == 0.020 and out["reduction_x"] == 1.0
    assert (out["n_better"], out["n_worse"], out["n_worse_than_spread"]) == (1, 1, 1)
    assert out["median_ratio"] == 1.0
