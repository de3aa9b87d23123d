"""The simulated plant against the physics it claims (known answers from the truth models)."""

from __future__ import annotations

import numpy as np
import pytest

from longreach.drivers import open_robot
from longreach.drivers.sim import SimRobot, board_in_front, load_truth
from longreach.kinematics.rotation import inv_pose as inv_h
from longreach.errors import ConfigError, HardwareError
from longreach.kinematics import fk
from longreach.physics import Arm, BoomModel
from longreach.robot import Robot

QUIET = dict(camera_position_noise_m=[0, 0, 0], camera_rotation_noise_rad=0.0, mocap_noise_m=0.0,
             tag_placement_m=0.0, disturbance_m_s2=0.0, camera_occlusion_p=0.0)
Q0 = np.array([0.0, 0.0, 1.2, np.pi / 2, 2 * np.pi / 3, 0.0])


@pytest.fixture(scope="module")
def robot():
    return Robot.load()


def _mocap(d, ticks, cmd=None):
    ts, xs = [], []
    for k in range(ticks):
        d.command_velocity(np.zeros(6) if cmd is None else cmd(k))
        d.wait_tick()
        s = d.read_sensors()
        if s.mocap_m is not None:
            ts.append(np.atleast_1d(s.mocap_t_s))
            xs.append(np.asarray(s.mocap_m).reshape(-1, 3))
    return np.concatenate(ts), np.concatenate(xs)


def test_static_tip_is_the_truth_models_deflection(robot):
    truth = load_truth()
    with SimRobot(robot, q_start=Q0, **QUIET) as d:
        _, x = _mocap(d, 20)
        T_bt = d.plant.T_bt[0]
    expected = inv_h(T_bt) @ Arm(robot, truth.static).fk(Q0)
    rigid = inv_h(T_bt) @ fk(robot, Q0)
    assert np.allclose(x[-1], expected[:3, 3], atol=2e-5)
    # and the deflection is the truth's (tens of mm at 1.2 m), not nothing
    assert np.linalg.norm(expected[:3, 3] - rigid[:3, 3]) > 0.02


def test_mocap_at_120_hz_and_camera_at_30_hz_with_latency(robot):
    with SimRobot(robot, q_start=Q0, camera_latency_s=0.05) as d:
        t_m, _ = _mocap(d, 100)
        assert np.allclose(np.diff(t_m), 1 / 120, atol=1e-9)
        frames = []
        for _ in range(100):
            d.command_velocity(np.zeros(6))
            now = d.wait_tick()
            s = d.read_sensors()
            if s.tag_poses:
                frames.append((now, s.tag_t_s))
    capture = np.array([f[1] for f in frames])
    arrival = np.array([f[0] for f in frames])
    assert np.allclose(np.diff(capture), 1 / 30, atol=1e-9)
    assert np.all(arrival - capture >= 0.05 - 1e-9) and np.all(arrival - capture < 0.05 + 0.01 + 1e-9)


def test_first_mode_rings_at_the_vibration_models_frequency(robot):
    truth = load_truth()
    L = robot.cantilever_length(Q0[2])
    f_expected = float(truth.vibration.frequency(L))
    zeta_expected = float(np.interp(L, truth.plant.zeta_length_m, truth.plant.zeta))
    with SimRobot(robot, q_start=Q0, **QUIET) as d:
        _mocap(d, 1)
        # a short pitch pulse, then free ring-down
        t, x = _mocap(d, 700, lambda k: np.array([0, 0.3 if k < 10 else 0.0, 0, 0, 0, 0]))
    y = x[:, 1][t > 0.6]
    tt = t[t > 0.6]
    y = y - y[-200:].mean()
    up = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    f = (len(up) - 1) / (tt[up[-1]] - tt[up[0]])
    assert f == pytest.approx(f_expected, rel=0.03)
    peaks = [np.abs(y[a:b]).max() for a, b in zip(up[:-1], up[1:])]
    delta = np.log(peaks[0] / peaks[3]) / 3
    zeta = delta / np.sqrt(4 * np.pi**2 + delta**2)
    assert zeta == pytest.approx(zeta_expected, rel=0.25)


def test_blossoming_boom_moves_less_and_later_than_the_spool(robot):
    def cycle(k):  # spool out and back at 0.1 m/s, 2 s each way, twice
        return np.array([0, 0, 0.1 if (k // 200) % 2 == 0 else -0.1, 0, 0, 0])

    spool, real = {}, {}
    for beta in (0.5, 0.0):
        with SimRobot(robot, q_start=Q0, blossom_beta=beta, **QUIET) as d:
            s, r = [], []
            for k in range(800):
                d.command_velocity(cycle(k))
                d.wait_tick()
                s.append(d.read_state().q[2])
                r.append(d.real_boom_m)
        spool[beta], real[beta] = np.array(s), np.array(r)
    # second cycle (the slack is in its steady loop by then)
    sl = slice(400, 800)
    ratio = np.ptp(real[0.5][sl]) / np.ptp(spool[0.5][sl])
    assert 0.2 < ratio < 0.7
    assert np.ptp(real[0.0][sl]) / np.ptp(spool[0.0][sl]) == pytest.approx(1.0, abs=0.06)
    # hysteresis at reversal: right after the spool turns, the boom barely moves
    k = 600
    assert abs(real[0.5][k + 80] - real[0.5][k]) < 0.3 * abs(spool[0.5][k + 80] - spool[0.5][k])
    assert abs(real[0.0][k + 80] - real[0.0][k]) > 0.6 * abs(spool[0.0][k + 80] - spool[0.0][k])


def test_batch_members_are_the_same_robot_as_alone(robot):
    """Lockstep batching changes nothing for a trial: same seed, same numbers."""
    qs = np.stack([Q0, Q0 + [0, 0.2, -0.3, 0, 0, 0], Q0 + [0, 0.5, 0.4, 0, 0, 0]])
    seeds = [11, 22, 33]

    def drive(d, n=150):
        out = []
        for k in range(n):
            v = np.array([0.0, 0.2 * np.sin(k / 20), 0.05, 0, 0, 0])
            d.command_velocity(v if np.ndim(d.read_state().q) == 1 else np.tile(v, (3, 1)))
            d.wait_tick()
            s = d.read_sensors()
            out.append((np.asarray(d.read_state().q), s.mocap_m, {k_: v_.copy() for k_, v_ in s.tag_poses.items()}))
        return out

    with SimRobot(robot, batch=3) as db:
        db.prepare_trial(q_start=qs, task_frame=board_in_front(robot, qs), seed=np.array(seeds))
        many = drive(db)
    for b in range(3):
        with SimRobot(robot) as d1:
            d1.prepare_trial(q_start=qs[b], task_frame=board_in_front(robot, qs[b])[0], seed=seeds[b])
            one = drive(d1)
        for (qb, mb, tb), (q1, m1, t1) in zip(many, one):
            assert np.array_equal(qb[b], q1)
            assert (mb is None) == (m1 is None)
            if mb is not None:
                assert np.array_equal(mb[b], m1)
            for tag, pose in t1.items():
                assert np.array_equal(tb[tag][b], pose)


def test_same_seed_same_numbers_other_seed_other_noise(robot):
    runs = []
    for seed in (5, 5, 6):
        with SimRobot(robot, q_start=Q0, seed=seed) as d:
            runs.append(_mocap(d, 50)[1])
    assert np.array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_open_robot_sim_and_the_driver_contract(robot):
    with open_robot("sim", robot, truth="rigid") as d:
        assert d.backend == "sim"
        v = d.command_velocity(np.array([10.0, 0, 0, 0, 0, 0]))  # clamped to the velocity limit
        assert v[0] == pytest.approx(robot.velocity[0])
        with pytest.raises(HardwareError):
            d.command_velocity(np.zeros(5))
    d.shutdown()  # idempotent


def test_bad_plant_options_and_truth_files(robot, tmp_path):
    with pytest.raises(ConfigError, match="unknown plant parameter 'camera_latency'"):
        SimRobot(robot, camera_latency=0.1)
    with pytest.raises(ConfigError, match="not found"):
        SimRobot(robot, truth=tmp_path / "nope.toml")
    bad = tmp_path / "truth.toml"
    bad.write_text("[plant]\nblossom_beta = 1.5\n")
    with pytest.raises(ConfigError, match="blossom_beta"):
        SimRobot(robot, truth=bad)
    ok = tmp_path / "only_plant.toml"
    ok.write_text("[plant]\ncamera_latency_s = 0.1\n")
    assert load_truth(ok).plant.camera_latency_s == 0.1
    assert load_truth(ok).static.EI == pytest.approx(load_truth().static.EI)


def test_truth_is_a_static_model_too(robot):
    m = BoomModel(params={"gravity_bending": {"EI": 50.0}})
    assert load_truth(m).static.EI == 50.0


def test_shipped_truth_file_and_plant_defaults_agree():
    """giraf_truth.toml is the documented default; PlantParams() must not drift from it."""
    from longreach.drivers.sim import PlantParams

    assert load_truth().plant == PlantParams()
