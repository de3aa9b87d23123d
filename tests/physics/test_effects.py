"""The boom model: each effect against its SPEC §3 formula, TOML round trip, user effects."""

import textwrap

import numpy as np
import pytest

from longreach.errors import ConfigError
from longreach.physics import BoomModel, load_model_file, make_registry, save_model

L = np.array([0.3, 0.9, 1.7])
P = np.array([0.0, 2.0, 5.0])
TH = np.radians([0.0, 30.0, 60.0])
M, RHO, G, EI = 0.5, 0.188, 9.81, 90.0
F = M * G + P
W = RHO * G
C, S = np.cos(TH), np.sin(TH)


def base():
    return BoomModel(end_mass=M, rho=RHO, g=G, params={"gravity_bending": {"EI": EI}})


def base_terms(Lx=L, Fx=F):
    return C * (Fx * Lx**3 / 3 + W * Lx**4 / 8) / EI, C * (Fx * Lx**2 / 2 + W * Lx**3 / 6) / EI


def test_gravity_bending_is_paper_eq_6_7():
    d, p = base().deflection(L, P, TH)
    d0, p0 = base_terms()
    np.testing.assert_allclose(d, d0, rtol=1e-14)
    np.testing.assert_allclose(p, p0, rtol=1e-14)


@pytest.mark.parametrize("name,values,expected", [
    ("shoulder_compliance", {"k": 700.0},
     lambda: (lambda a: (base_terms()[0] + L * a, base_terms()[1] + a))(C * (F * L + W * L**2 / 2) / 700.0)),
    ("shear", {"GA": 5e3}, lambda: (base_terms()[0] + C * (F * L + W * L**2 / 2) / 5e3, base_terms()[1])),
    ("precurvature", {"kappa0": 0.01}, lambda: (base_terms()[0] + 0.01 * L**2 / 2, base_terms()[1] + 0.01 * L)),
    ("zero_offset", {"c0": 0.003}, lambda: (base_terms()[0] + 0.003, base_terms()[1])),
    ("length_offset", {"L0": 0.05}, lambda: base_terms(L - 0.05)),
    ("tip_mass_offset", {"dm": 0.1}, lambda: base_terms(L, F + 0.1 * G)),
    ("beam_column", {}, lambda: tuple(t / (1 - S * (F + W * L / 2) / (np.pi**2 * EI / (4 * L**2))) for t in base_terms())),
])
def test_static_effects_follow_spec(name, values, expected):
    d, p = base().with_effect(name, values).deflection(L, P, TH)
    d0, p0 = expected()
    np.testing.assert_allclose(d, d0, rtol=1e-12)
    np.testing.assert_allclose(p, p0, rtol=1e-12, atol=1e-15)


def test_vibration_model_cantilever_and_joint_compliance():
    # the cantilever is the exact Euler–Bernoulli mode; Rayleigh's estimate is an upper bound ≤ 1.5 % high
    v = BoomModel(kind="vibration", end_mass=0.2, rho=RHO, params={"cantilever": {"EI": EI}})
    wb2 = 3 * EI / ((0.2 + 33 / 140 * RHO * L) * L**3)
    ratio = v.frequency(L) / (np.sqrt(wb2) / (2 * np.pi))
    assert np.all(ratio < 1) and np.all(ratio > 1 / 1.015)
    bare = BoomModel(kind="vibration", end_mass=0.0, rho=RHO, params={"cantilever": {"EI": EI}})
    lam1 = 1.8751040687  # first root of 1 + cos λ cosh λ = 0
    np.testing.assert_allclose(bare.frequency(L), lam1**2 * np.sqrt(EI / (RHO * L**4)) / (2 * np.pi), rtol=1e-10)
    # a joint spring in series: Dunkerley's series formula is a lower bound, each part alone an upper one
    vj = v.with_effect("joint_compliance", {"k_j": 30.0})
    wj2 = 30.0 / (0.2 * L**2 + RHO * L**3 / 3)
    w = 2 * np.pi * vj.frequency(L)
    wb2_exact = (2 * np.pi * v.frequency(L)) ** 2
    assert np.all(w >= 1 / np.sqrt(1 / wb2_exact + 1 / wj2)) and np.all(w <= np.sqrt(np.minimum(wb2_exact, wj2)))
    assert np.all(vj.with_effect("hub_inertia", {"J_h": 0.05}).frequency(L) < vj.frequency(L))


def test_vibration_tip_mass_offset_is_a_heavier_end_mass():
    v = BoomModel(kind="vibration", end_mass=0.2, rho=RHO, params={"cantilever": {"EI": EI}})
    heavier = BoomModel(kind="vibration", end_mass=0.35, rho=RHO, params={"cantilever": {"EI": EI}})
    np.testing.assert_allclose(v.with_effect("tip_mass_offset", {"dm": 0.15}).frequency(L), heavier.frequency(L),
                               rtol=1e-12)


def test_toml_round_trip_keeps_other_tables(tmp_path):
    m = base().with_effect("shoulder_compliance", {"k": 1234.0}).with_effect("zero_offset", {"c0": 0.001})
    path = tmp_path / "cal.toml"
    save_model(path, m, extra={"plant": {"camera_latency_s": 0.05}})
    v = BoomModel(kind="vibration", params={"cantilever": {"EI": 88.0}, "joint_compliance": {"k_j": 40.0}})
    save_model(path, v)
    loaded = load_model_file(path)
    assert loaded["static"].params == m.params
    assert loaded["static"].effects == ["shoulder_compliance", "zero_offset"]
    assert loaded["vibration"].params == v.params
    assert loaded["raw"]["plant"]["camera_latency_s"] == 0.05


def test_user_effect_file_is_first_class(tmp_path):
    f = tmp_path / "mine.py"
    f.write_text(textwrap.dedent('''
        from longreach import effect

        @effect(params={"k_w": ("N*m/rad", 50.0, 0.0, 1e9)}, scale={"k_w": "inverse"})
        def wrist_sag(b, k_w):
            """The wrist joint tilts under the gripper's weight."""
            return b.c * b.F * 0.133**2 / k_w
    '''))
    reg = make_registry([str(f)])
    m = base().__class__(end_mass=M, registry=reg, params={"gravity_bending": {"EI": EI}}, effects_files=[str(f)])
    m = m.with_effect("wrist_sag", {"k_w": 20.0})
    d, _ = m.deflection(L, P, TH)
    np.testing.assert_allclose(d, base_terms()[0] + C * F * 0.133**2 / 20.0)
    assert reg.get("wrist_sag").param("k_w").unit == "N*m/rad"
    path = tmp_path / "cal.toml"
    save_model(path, m)
    # a calibration names its effects file but never runs it by itself (it may come from anyone)
    with pytest.raises(ConfigError, match=r"wrist_sag.*mine\.py.*--effects-file"):
        load_model_file(path)
    assert load_model_file(path, make_registry([str(f)]))["static"].get("wrist_sag", "k_w") == 20.0
    assert load_model_file(path, trust_effects=True)["static"].get("wrist_sag", "k_w") == 20.0


def test_bad_effects_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown static effect"):
        base().with_effect("nope")
    with pytest.raises(ConfigError, match="no parameter"):
        BoomModel(params={"gravity_bending": {"EI": 1.0, "X": 2.0}})
    bad = tmp_path / "bad.py"
    bad.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(ConfigError, match="failed to import"):
        make_registry([str(bad)])
    empty = tmp_path / "empty.py"
    empty.write_text("x = 1\n")
    with pytest.raises(ConfigError, match="defines no effect"):
        make_registry([str(empty)])
