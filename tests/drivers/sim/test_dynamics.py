"""The plant's named dynamic effects: registry metadata, truth files, user effects, lockstep
bit-identity with every effect on, and what each mechanism does to the task error."""

import math
import textwrap

import numpy as np
import pandas as pd
import pytest

from longreach.analysis.gridcompare import condition_errors, simulate_conditions
from longreach.drivers.sim import dynamics
from longreach.drivers.sim.truth import PlantParams, load_truth
from longreach.errors import ConfigError


def test_every_builtin_effect_is_documented_with_units_bounds_and_plausibility():
    assert {"base_disturbance", "vertical_destabilisation", "blossoming", "camera_latency", "servo_lag",
            "shoulder_spring", "shoulder_backlash", "damping_length", "tracking_excitation",
            "blossoming_length"} <= set(dynamics.BUILTIN)
    plant = PlantParams()
    for name in dynamics.BUILTIN:
        eff = dynamics.get(name)
        assert eff.doc and "\n" not in eff.doc
        values = eff.values(plant)
        for p in eff.params:
            assert p.unit
            assert p.lower <= p.default <= p.upper
            lo, hi = eff.plausible[p.name]
            assert p.lower <= lo <= hi <= p.upper
            # the registry's default is what the default truth really has
            assert values[p.name] == pytest.approx(p.default)


def test_set_params_reaches_the_plant_fields_and_bad_names_are_errors():
    p = dynamics.set_params(PlantParams(), {"shoulder_spring.compliance_rad_Nm": 0.01, "servo_lag.pitch_s": 0.08,
                                            "blossoming.lag_s": 0.5})
    assert p.shoulder_compliance_rad_Nm == 0.01 and p.servo_tau_s[1] == 0.08 and p.blossom_tau_s == 0.5
    assert p.servo_tau_s[2] == PlantParams().servo_tau_s[2]
    with pytest.raises(ConfigError, match="unknown plant effect 'shoulder_sprung'"):
        dynamics.set_params(PlantParams(), {"shoulder_sprung.compliance_rad_Nm": 0.01})
    with pytest.raises(ConfigError, match="has no parameter 'k'"):
        dynamics.set_params(PlantParams(), {"shoulder_spring.k": 0.01})
    with pytest.raises(ConfigError, match="outside its bounds"):
        dynamics.set_params(PlantParams(), {"camera_latency.latency_s": -0.1})


def test_truth_file_effect_tables(tmp_path):
    f = tmp_path / "truth.toml"
    f.write_text(textwrap.dedent("""
        [plant]
        camera_latency_s = 0.09
        [plant.effects.shoulder_backlash]
        play_rad = 0.004
        preload = 1.0
        [plant.effects.damping_length]
        exponent = 0.5
    """))
    t = load_truth(f)
    assert t.plant.camera_latency_s == 0.09 and t.plant.pitch_play_rad == 0.004 and t.plant.play_preload == 1.0
    assert t.plant.zeta_length_exp == 0.5
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant.effects.shoulder_backlash]\nplay = 0.004\n")
    with pytest.raises(ConfigError, match=r"bad.toml.*shoulder_backlash.*no parameter 'play'"):
        load_truth(bad)


COND = pd.DataFrame([(0.0, 0.6, 80.0), (0.0, 1.8, 80.0), (90.0, 1.8, 80.0)],
                    columns=["pitch_deg", "length_m", "speed_mm_s"])


def user_effects_file(tmp_path):
    f = tmp_path / "ripple.py"
    f.write_text(textwrap.dedent('''
        import numpy as np
        from longreach.drivers.sim.dynamics import plant_effect

        @plant_effect(params={"a_m_s2": ("m/s^2", 0.5, 0.0, 5.0), "f_hz": ("Hz", 2.0, 0.1, 20.0)})
        def motor_ripple(c, a_m_s2, f_hz):
            """Cogging of the pitch motor: a tip acceleration at a fixed frequency, stronger on a long boom."""
            return a_m_s2 * np.sin(2 * np.pi * f_hz * c.t_s) * c.length_m
    '''))
    return f


def test_lockstep_batch_is_bit_identical_with_every_effect_on(tmp_path):
    dynamics.load_plant_effects_file(user_effects_file(tmp_path))
    f = tmp_path / "all.toml"
    f.write_text(textwrap.dedent("""
        [plant.effects.shoulder_spring]
        compliance_rad_Nm = 0.01
        [plant.effects.shoulder_backlash]
        play_rad = 0.003
        preload = 0.5
        [plant.effects.damping_length]
        exponent = 0.7
        [plant.effects.tracking_excitation]
        speed_gain_s_m = 20.0
        [plant.effects.blossoming_length]
        exponent = 1.5
        [plant.effects.motor_ripple]
        a_m_s2 = 0.3
        [plant.effects.yaw_spring]
        compliance_rad_Nm = 0.02
        zeta = 0.05
        [plant.effects.lateral_spring]
        compliance_rad_Nm = 0.015
        coupling = 0.5
    """))
    truth = load_truth(f)
    assert truth.user_effects == (("motor_ripple", {"a_m_s2": 0.3, "f_hz": 2.0}),)
    together = simulate_conditions(truth, COND, repetitions=1)       # one chunk of three trials
    alone = simulate_conditions(truth, COND.iloc[[1]], repetitions=1)
    tid = alone.trials["trial_id"].iloc[0]
    a = alone.samples[alone.samples["trial_id"] == tid][["x_m", "y_m", "z_m"]].to_numpy()
    b = together.samples[together.samples["trial_id"] == tid][["x_m", "y_m", "z_m"]].to_numpy()
    assert a.shape == b.shape and np.array_equal(a, b)
    plain = simulate_conditions(None, COND.iloc[[1]], repetitions=1)
    c = plain.samples[["x_m", "y_m", "z_m"]].to_numpy()
    assert c.shape == a.shape and not np.array_equal(a, c)   # the effects did act


def _e(truth, cond=COND):
    ce, _ = condition_errors(simulate_conditions(truth, cond, repetitions=1))
    return {(r.pitch_deg, r.length_m): r.point95_m for r in ce.itertuples()}


def test_a_compliant_shoulder_costs_the_long_boom_more_than_the_short():
    base = _e(None)
    soft = _e(load_truth(None).with_plant(shoulder_compliance_rad_Nm=0.01))
    # the shoulder mode's frequency falls with the boom's inertia: a long boom rings at the corners
    assert soft[(0.0, 1.8)] > 1.3 * base[(0.0, 1.8)]
    assert soft[(0.0, 0.6)] == pytest.approx(base[(0.0, 0.6)], rel=0.1)


def test_gravity_preloaded_backlash_opens_only_toward_vertical():
    cond = COND.iloc[[1, 2]]
    base = _e(None, cond)
    play = _e(load_truth(None).with_plant(pitch_play_rad=0.01, play_preload=1.0), cond)
    # horizontal: gravity closes the gap (all but the cos of the square's few degrees of pitch)
    assert play[(0.0, 1.8)] == pytest.approx(base[(0.0, 1.8)], rel=1e-3)
    assert play[(90.0, 1.8)] != pytest.approx(base[(90.0, 1.8)], rel=0.02)


def test_gravity_softens_the_shoulder_spring_toward_vertical_only():
    """The shoulder mode of the kernel against its closed form: ω² = (1/C − g·m1·sinθ2)/I."""
    from longreach.drivers.sim.plant import Plant
    from longreach.drivers.sim.robot import DEFAULT_Q
    from longreach.robot import Robot

    robot = Robot.load(None)
    C, L = 0.02, 1.8
    tr = load_truth(None).with_plant(shoulder_compliance_rad_Nm=C, shoulder_zeta=0.005, disturbance_m_s2=0.0)
    rho, M, g = tr.static.rho, tr.static.end_mass, tr.static.g
    inertia = rho * L**3 / 3 + M * L**2
    freqs = {}
    for pitch in (0.0, math.pi / 2):
        plant = Plant(robot, tr, batch=1)
        q = np.array(DEFAULT_Q, float)
        q[plant.pitch], q[plant.boom] = pitch, L
        plant.reset(q[None], np.eye(4)[None], [0])
        plant.eps[:] = 0.01   # a kick to the shoulder, then free ringing
        eps = []
        for _ in range(600):
            plant.step(np.zeros(robot.n_joints))
            eps.append(float(plant.eps[0]))
        eps = np.asarray(eps)
        zc = np.flatnonzero(np.diff(np.sign(eps)) != 0)
        freqs[pitch] = 1.0 / (2 * np.mean(np.diff(zc)) * plant.period_s)
    m1 = rho * L**2 / 2 + M * L
    want0 = math.sqrt(1 / (C * inertia)) / (2 * math.pi)
    want90 = math.sqrt((1 / C - g * m1) / inertia) / (2 * math.pi)
    assert freqs[0.0] == pytest.approx(want0, rel=0.03)
    assert freqs[math.pi / 2] == pytest.approx(want90, rel=0.03)
    assert freqs[math.pi / 2] < 0.9 * freqs[0.0]   # sqrt(1 − C·g·m1) = 0.88 here


def test_the_yaw_spring_rings_at_its_closed_form_on_a_level_boom_and_not_on_a_vertical_one():
    """The yaw axis's mode in the kernel against ω² = 1/(C·(ρL³/3 + ML²)·cos²θ2), the boom's
    inertia about the vertical axis (no gravity torque about it); the tip moves L·cosθ2·ε."""
    from longreach.drivers.sim.plant import Plant
    from longreach.drivers.sim.robot import DEFAULT_Q
    from longreach.robot import Robot

    robot = Robot.load(None)
    C, L = 0.02, 1.5
    tr = load_truth(None).with_plant(yaw_compliance_rad_Nm=C, yaw_zeta=0.005, disturbance_m_s2=0.0)
    rho, M = tr.static.rho, tr.static.end_mass
    out = {}
    for pitch_deg in (0.0, 45.0):
        c = math.cos(math.radians(pitch_deg))
        plant = Plant(robot, tr, batch=1)
        q = np.array(DEFAULT_Q, float)
        q[plant.pitch], q[plant.boom] = math.radians(pitch_deg), L
        plant.reset(q[None], np.eye(4)[None], [0])
        v = np.zeros(robot.n_joints)
        eps = []
        for i in range(700):
            v[plant.yaw] = 0.3 if i < 20 else 0.0   # a 0.2 s yaw pulse, then the motor holds
            plant.step(v)
            eps.append(float(plant.epsy[0]))
        eps = np.asarray(eps[100:])
        zc = np.flatnonzero(np.diff(np.sign(eps)) != 0)
        out[pitch_deg] = (1.0 / (2 * np.mean(np.diff(zc)) * plant.period_s), float(np.abs(eps).max()))
        want = math.sqrt(1 / (C * (rho * L**3 / 3 + M * L**2) * c * c)) / (2 * math.pi)
        assert out[pitch_deg][0] == pytest.approx(want, rel=0.03)
    assert out[45.0][0] == pytest.approx(out[0.0][0] * math.sqrt(2), rel=0.03)
    plant = Plant(robot, tr, batch=1)   # vertical: yaw turns the boom about its own axis
    q = np.array(DEFAULT_Q, float)
    q[plant.pitch], q[plant.boom] = math.pi / 2, L
    plant.reset(q[None], np.eye(4)[None], [0])
    v = np.zeros(robot.n_joints)
    v[plant.yaw] = 0.3
    for _ in range(50):
        plant.step(v)
    assert abs(plant.epsy[0]) < 1e-6 * out[0.0][1]


def _ringing(truth, boom_speed, ticks=300):
    """The bending mode's deflection (z) per tick with the spool running at ``boom_speed`` m/s."""
    from longreach.drivers.sim.plant import Plant
    from longreach.drivers.sim.robot import DEFAULT_Q
    from longreach.robot import Robot

    robot = Robot.load(None)
    plant = Plant(robot, truth, batch=1)
    plant.reset(np.array(DEFAULT_Q, float)[None], np.eye(4)[None], [5])
    v = np.zeros(robot.n_joints)
    v[plant.boom] = boom_speed
    z = []
    for _ in range(ticks):
        plant.step(v)
        z.append(float(plant.z[0]))
    return np.asarray(z)


def test_tracking_excitation_scales_the_disturbance_with_the_drives_speed():
    quiet = load_truth(None).with_plant(disturbance_m_s2=0.0)
    noisy = quiet.with_plant(disturbance_m_s2=0.2)
    excited = noisy.with_plant(disturbance_speed_gain=40.0)
    # at rest the drives make no extra ripple: bit-identical to the plain disturbance
    assert np.array_equal(_ringing(noisy, 0.0), _ringing(excited, 0.0))
    # running at 0.08 m/s the noise-driven part of the deflection grows by 1 + 40·0.08 = 4.2
    # (the mode is linear in its forcing; the deterministic part is the same in both runs; the
    # mode remembers the slower first ticks for a few seconds, hence the 8 %)
    det = _ringing(quiet, 0.08)
    a = _ringing(noisy, 0.08)[150:] - det[150:]
    b = _ringing(excited, 0.08)[150:] - det[150:]
    assert np.sqrt(np.mean(b ** 2)) / np.sqrt(np.mean(a ** 2)) == pytest.approx(4.2, rel=0.08)


def test_yaw_backlash_lets_the_motor_cross_its_gap_at_any_pitch():
    """Play in the yaw gear: the boom's yaw trails the motor's by half the play once the motor has
    turned one way, at 0° as at 60° (no gravity torque about the vertical axis closes it)."""
    from longreach.drivers.sim.plant import Plant
    from longreach.drivers.sim.robot import DEFAULT_Q
    from longreach.robot import Robot

    robot = Robot.load(None)
    play = 0.01
    tr = load_truth(None).with_plant(yaw_play_rad=play, disturbance_m_s2=0.0)
    for pitch in (0.0, math.radians(60)):
        plant = Plant(robot, tr, batch=1)
        q = np.array(DEFAULT_Q, float)
        q[plant.pitch] = pitch
        plant.reset(q[None], np.eye(4)[None], [0])
        v = np.zeros(robot.n_joints)
        v[plant.yaw] = 0.2
        for _ in range(20):
            plant.step(v)
        assert plant.poy[0] == pytest.approx(0.5 * play)
        v[plant.yaw] = -0.2
        for _ in range(20):
            plant.step(v)
        assert plant.poy[0] == pytest.approx(-0.5 * play)


def _lateral_ring(tr, pitch_deg, L, pulse=None, eps0=0.0, ticks=900):
    """Free ringing of the root across the pitch plane after a joint's pulse or from ε0: (f Hz, ε)."""
    from longreach.drivers.sim.plant import Plant
    from longreach.drivers.sim.robot import DEFAULT_Q
    from longreach.robot import Robot

    robot = Robot.load(None)
    plant = Plant(robot, tr, batch=1)
    q = np.array(DEFAULT_Q, float)
    q[plant.pitch], q[plant.boom] = math.radians(pitch_deg), L
    plant.reset(q[None], np.eye(4)[None], [0])
    plant.epsl[0] = eps0
    v = np.zeros(robot.n_joints)
    eps = []
    for i in range(ticks):
        if pulse is not None:
            v[pulse] = 0.3 if i < 20 else 0.0   # a 0.2 s pulse, then the motor holds
        plant.step(v)
        eps.append(float(plant.epsl[0]))
    eps = np.asarray(eps[100:])
    zc = np.flatnonzero(np.diff(np.sign(eps)) != 0)
    return 1.0 / (2 * np.mean(np.diff(zc)) * plant.period_s), eps


def test_the_lateral_root_spring_rings_at_its_closed_form_and_gravity_softens_it_toward_vertical():
    """The root across the pitch plane against ω² = (1/C − g(ρL²/2 + ML)·sinθ2)/(ρL³/3 + ML²): a
    rigid boom on a torsional spring, an inverted pendulum on it when vertical. Uncoupled, only the
    yaw motor drives it (×cosθ2: nothing on a vertical boom), never the pitch motor."""
    C, L = 0.015, 1.8
    tr = load_truth(None).with_plant(lateral_compliance_rad_Nm=C, lateral_zeta=0.005, disturbance_m_s2=0.0)
    rho, M, g = tr.static.rho, tr.static.end_mass, tr.static.g
    inertia = rho * L**3 / 3 + M * L**2
    m1 = g * (rho * L**2 / 2 + M * L)
    f = {}
    for pitch_deg in (0.0, 90.0):
        s = math.sin(math.radians(pitch_deg))
        f[pitch_deg], eps = _lateral_ring(tr, pitch_deg, L, eps0=0.01)
        want = math.sqrt((1 / C - m1 * s) / inertia) / (2 * math.pi)
        assert f[pitch_deg] == pytest.approx(want, rel=0.03)
    assert f[90.0] / f[0.0] == pytest.approx(math.sqrt(1 - C * m1), rel=0.02)   # 0.91: softer when vertical
    _, eps = _lateral_ring(tr, 90.0, L, pulse=1)
    assert np.abs(eps).max() == 0.0                    # uncoupled, a pitch pulse does not cross the plane
    _, eps = _lateral_ring(tr, 90.0, L, pulse=0)
    assert np.abs(eps).max() < 1e-12                   # nor a yaw pulse on a vertical boom (cos 90° = 6e-17)
    _, eps = _lateral_ring(tr, 0.0, L, pulse=0)
    assert np.abs(eps).max() > 1e-4                    # a yaw pulse does, on a level boom
    _, eps = _lateral_ring(tr.with_plant(lateral_coupling=0.5), 90.0, L, pulse=1)
    assert np.abs(eps).max() > 1e-4                    # coupled to the bending mode, the pitch pulse does


def test_the_lateral_rotation_moves_the_tip_along_the_pitch_axis_by_d3_times_eps():
    """The tip's displacement from ε: d3·sin ε along x̂3 (the pitch axis), nothing along the boom."""
    from longreach.drivers.sim.plant import Plant
    from longreach.drivers.sim.robot import DEFAULT_Q
    from longreach.kinematics.fk import fk, fk_frames
    from longreach.robot import Robot

    robot = Robot.load(None)
    tr = load_truth(None).with_plant(lateral_compliance_rad_Nm=0.015)
    plant = Plant(robot, tr, batch=1)
    for pitch_deg in (0.0, 90.0):
        q = np.array(DEFAULT_Q, float)
        q[plant.pitch], q[plant.boom] = math.radians(pitch_deg), 1.5
        plant.reset(q[None], np.eye(4)[None], [0])
        eps = 0.01
        state = np.zeros((1, 2, robot.n_joints + 3))
        state[0, :, : robot.n_joints] = q
        state[0, 1, robot.n_joints + 2] = eps
        T = plant._tip_poses(state)[0]
        dp = T[1, :3, 3] - T[0, :3, 3]
        F3 = fk_frames(robot, q)[robot.boom_joint]            # the boom's frame {3} at its end
        x3, y3, z3 = F3[:3, 0], F3[:3, 1], F3[:3, 2]
        d_tip = fk(robot, q)[:3, 3] - (F3[:3, 3] - 1.5 * z3)  # from the root (the shoulder) to the tip
        # the whole tip (wrist and gripper beyond the boom's end) turns about the root's axis ŷ3
        K = np.array([[0, -y3[2], y3[1]], [y3[2], 0, -y3[0]], [-y3[1], y3[0], 0]])
        R = np.eye(3) + math.sin(eps) * K + (1 - math.cos(eps)) * K @ K   # Rodrigues, written out here
        assert np.allclose(dp, R @ d_tip - d_tip, atol=1e-9)
        assert abs(dp @ x3) == pytest.approx(1.5 * eps, rel=0.1)
