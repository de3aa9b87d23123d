"""measure-poses on the sim: the measured poses are simulate_poses' for the same truth,
within the noise; payloads, faults, the CLI and its bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.drivers import open_robot
from longreach.drivers.sim.truth import load_truth
from longreach.errors import ConfigError, HardwareError
from longreach.experiments.measure import MeasureSettings, measure_poses
from longreach.experiments.poses import XYZ, joint_columns, pose_design, read_poses, simulate_poses
from longreach.physics.arm import Arm
from longreach.robot import Robot

runner = CliRunner()

# a robot whose shoulder gives (k = 300 N·m/rad: ~10 mm more sag at 2 m than the model)
HIDDEN = """
[static]
base = "gravity_bending"
rho_kg_m = 0.188
end_mass_kg = 0.5
g_m_s2 = 9.81
[static.effects.gravity_bending]
EI = 107.554
[static.effects.shoulder_compliance]
k = 300.0
"""


@pytest.fixture(scope="module")
def robot(robot_file):
    return Robot.load(robot_file)


@pytest.fixture
def truth_file(tmp_path):
    p = tmp_path / "hidden.toml"
    p.write_text(HIDDEN)
    return p


def small_design(robot):
    return pose_design(robot, pitches_deg=(0, 60), lengths_m=(0.8, 1.6, 2.1), loads_n=(0.0, 3.0), wrists=1, seed=3)


def test_sim_poses_agree_with_simulate_poses_of_the_same_truth(robot, truth_file):
    design = small_design(robot)
    truth = load_truth(truth_file).static
    # a quiet plant (no base disturbance): what is left is the mocap noise (0.2 mm per sample)
    with open_robot("sim", robot, truth=str(truth_file), mocap_frame="base", seed=4, disturbance_m_s2=0.0) as drv:
        res = measure_poses(drv, design)
    assert res.failed == [] and res.n_ok == len(design) == 12
    poses = res.poses
    # the joint readings are the design (the boom's from the encoder wheel, within the 1 mm tolerance)
    assert np.allclose(poses["d3_m"], design["d3_m"], atol=1e-3)
    assert np.allclose(poses["theta2_rad"], design["theta2_rad"], atol=2e-3)
    expected = simulate_poses(robot, truth, poses, noise_mm=0.0)
    err = np.linalg.norm(poses[XYZ].to_numpy() - expected[XYZ].to_numpy(), axis=1)
    assert err.max() < 0.5e-3, err  # simulate_poses' own noise is 0.5 mm per coordinate
    # ... and they really see the hidden effect: the nominal model is off by millimetres
    nominal = Arm(robot, _nominal(robot)).tip_position(poses[joint_columns(robot)].to_numpy(),
                                                       poses["load_n"].to_numpy())
    off = np.linalg.norm(poses[XYZ].to_numpy() - nominal, axis=1)
    assert off.max() > 10 * err.max() and off.max() > 5e-3
    # the payload changed the sag as the truth says: 3 N vs none at the same configuration
    sag = poses.groupby("load_n")["z_m"].mean()
    assert sag[0.0] > sag[3.0]


def _nominal(robot):
    from longreach.experiments.grid import controller_model

    return controller_model(robot, None)


def test_a_vibrating_boom_still_measures_within_its_scatter(robot):
    """The default plant keeps the boom ringing (base disturbance): the averages scatter by
    a fraction of the tip's vibration, never by more."""
    design = pose_design(robot, pitches_deg=(0, 45), lengths_m=(1.0, 1.8), loads_n=(0.0,), wrists=1, seed=1)
    with open_robot("sim", robot, mocap_frame="base", seed=2) as drv:
        res = measure_poses(drv, design, MeasureSettings(record_s=4.0))
    assert res.n_ok == 4
    expected = simulate_poses(robot, load_truth(None).static, res.poses, noise_mm=0.0)
    err = np.linalg.norm(res.poses[XYZ].to_numpy() - expected[XYZ].to_numpy(), axis=1)
    assert np.all(res.poses["tip_std_m"] > 2e-4)  # it does vibrate (more than the mocap noise)
    assert np.all(err < 0.5e-3 + 1.5 * res.poses["tip_std_m"].to_numpy()), (err, res.poses["tip_std_m"])


def test_payloads_need_a_backend_or_a_person_to_hang_them(robot):
    design = small_design(robot)

    class NoHands:
        """A backend that cannot hang a payload (as the real robot's driver)."""

        def __init__(self, drv):
            self.drv = drv

        def __getattr__(self, name):
            if name in ("supports_payload", "set_payload"):
                raise AttributeError(name)
            return getattr(self.drv, name)

    with open_robot("sim", robot, mocap_frame="base", disturbance_m_s2=0.0) as drv:
        with pytest.raises(ConfigError, match="cannot hang them"):
            measure_poses(NoHands(drv), design)
        asked = []
        hands = NoHands(drv)
        res = measure_poses(hands, design.iloc[:3], change_payload=lambda load: (asked.append(load),
                                                                                  drv.set_payload(load)))
    assert asked == [3.0, 0.0] and res.n_ok == 3  # design order: 0 N, 3 N, then 0 N again
    with open_robot("sim", robot) as drv:  # task-frame mocap: refused before anything moves
        with pytest.raises(ConfigError, match="mocap_frame='base'"):
            measure_poses(drv, design)


def _drop_mocap_under_load(drv):
    """The mocap drops out whenever the 3 N payload hangs (the emulators' dropout, on the sim)."""
    real_sensors, real_payload = drv._read_sensors, drv.set_payload
    state = {"load": 0.0}

    def sensors():
        if state["load"] == 3.0:
            raise HardwareError("mocap dropout: no gripper sample for 300 ms")
        return real_sensors()

    def payload(load):
        state["load"] = load
        real_payload(load)

    drv._read_sensors, drv.set_payload = sensors, payload


def test_a_mocap_fault_fails_the_pose_and_stop_keeps_what_was_measured(robot):
    design = small_design(robot).iloc[:4]  # loads 0, 3, 0, 3 N
    with open_robot("sim", robot, mocap_frame="base", disturbance_m_s2=0.0) as drv:
        _drop_mocap_under_load(drv)
        res = measure_poses(drv, design, on_fault="stop")
    assert res.n_ok == 1 and list(res.poses["pose_id"]) == [0]
    assert res.stopped == {"pose_id": 1, "reason": "mocap dropout: no gripper sample for 300 ms"}
    assert res.failed == [res.stopped]
    with open_robot("sim", robot, mocap_frame="base", disturbance_m_s2=0.0) as drv:
        _drop_mocap_under_load(drv)
        res = measure_poses(drv, design, on_fault="continue")
    assert list(res.poses["pose_id"]) == [0, 2] and [f["pose_id"] for f in res.failed] == [1, 3]
    assert res.stopped is None


def test_cli_measure_poses_writes_the_pose_schema(robot, truth_file, tmp_path):
    design = small_design(robot).iloc[[0, 1, 7]]
    dfile = tmp_path / "design.csv"
    design.to_csv(dfile, index=False)
    out = tmp_path / "poses.parquet"
    r = runner.invoke(app, ["measure-poses", "--backend", "sim", "--truth", str(truth_file), "--design", str(dfile),
                            "--out", str(out), "--option", "disturbance_m_s2=0", "--json"])
    assert r.exit_code == 0, r.output
    payload = json.loads(r.stdout)
    assert payload["n_ok"] == 3 and payload["n_failed"] == 0 and payload["out"] == str(out)
    data = read_poses(out, robot)  # the schema compare/diagnose read
    assert len(data) == 3 and np.allclose(data.q[:, 2], design["d3_m"], atol=1e-3)
    expected = simulate_poses(robot, load_truth(truth_file).static, data.frame, noise_mm=0.0)
    assert np.abs(data.measured - expected[XYZ].to_numpy()).max() < 0.5e-3


@pytest.mark.parametrize("args, match", [
    (["--out", "poses.txt"], "unknown output format"),
    (["--out", "p.csv", "--option", "no_such_thing=1"], "no backend knows"),
    (["--out", "p.csv", "--on-fault", "maybe"], "--on-fault"),
    (["--out", "p.csv", "--backend", "nope"], "unknown backend"),
    (["--out", "p.csv", "--record-s", "0"], "record_s must be > 0"),
])
def test_cli_bad_input_is_one_line_exit_2_nothing_written(tmp_path, args, match, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["measure-poses", *args])
    assert r.exit_code == 2, r.output
    assert match in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_a_window_shorter_than_the_booms_period_is_not_judged():
    """The 3 m boom near vertical rings at ~0.36 Hz: a 2 s window holds under one of its periods
    (its mean and scatter say nothing yet), a 6 s one two; mocap noise alone crosses its mean often."""
    from longreach.experiments.measure import _periods_seen

    f, fs = 0.36, 120.0
    ring = lambda T: np.outer(0.05 * np.sin(2 * np.pi * f * np.arange(0, T, 1 / fs) + 0.3), [1.0, 0.2, 0.6])
    assert _periods_seen(ring(2.0)) < 1
    assert 2 <= _periods_seen(ring(6.0)) < 2.5
    noise = np.random.default_rng(0).normal(0, 2e-4, (240, 3))
    assert _periods_seen(noise) > 20
