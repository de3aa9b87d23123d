"""run-grid, boom-test and measure-poses on HardwareRobot wired to the emulators, end to end.

The emulated robot (AK motors on python-can's virtual bus, the XL430s on a pty, the tag
board seen by a camera and the gripper by a NatNet stream that both follow the emulated
joints through the kinematics) runs through the very same trial loop as the simulator.
Everything here runs in real time, so the trials are short (a 4 cm square at 80 mm/s).
"""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.drivers.hardware import HardwareRobot
from longreach.kinematics.rotation import inv_pose as invert_pose
from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, controller_model, plans_for, run_grid
from longreach.physics.arm import Arm
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot

runner = CliRunner()

SPEC = """
[grid]
pitch_deg = [0]
length_m = [0.6]
speed_mm_s = [80]
repetitions = {reps}
[path]
size_m = 0.04
[trial]
hold_s = 0.5
"""
EMULATED = ["--option", "emulate=true", "--option", "watchdog_periods=1000"]  # a shared 2-core box is no RTOS
JOINTS = ["theta1_rad", "theta2_rad", "d3_m", "theta4_rad", "theta5_rad", "theta6_rad"]


DEVICE_THREADS = ("ak-emulator", "dynamixel-emulator", "longreach-camera", "fake-natnet", "longreach-watchdog")


@pytest.fixture(autouse=True)
def no_device_left_running():
    """Every driver is shut down when its command returns: no emulator, camera or watchdog thread
    outlives it (a leaked one would starve the next test's 100 Hz loop)."""
    yield
    import time

    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        alive = [t.name for t in threading.enumerate() if t.name.startswith(DEVICE_THREADS)]
        if not alive:
            return
        time.sleep(0.05)
    raise AssertionError(f"threads still running after the test: {alive}")


@pytest.fixture(scope="module")
def robot(robot_file):
    return Robot.load(robot_file)


def spec_file(tmp_path, reps=2):
    p = tmp_path / f"spec_{reps}.toml"
    p.write_text(SPEC.format(reps=reps))
    return p


@pytest.fixture
def scenes(monkeypatch):
    """Every emulated HardwareRobot's emulators, per trial: [(driver, trial index)], and a hook
    ``on_trial[k] = fn(driver)`` run as trial k starts (fault injection)."""
    seen, on_trial = [], {}
    orig = HardwareRobot._prepare_trial

    def prepare(self, **setup):
        orig(self, **setup)
        k = len(seen)
        seen.append(self)
        if k in on_trial:
            on_trial[k](self)

    monkeypatch.setattr(HardwareRobot, "_prepare_trial", prepare)
    return seen, on_trial


def assert_all_ground_truth(trials, samples):
    """Every recorded sample is the live mocap's (never the camera's estimate in a tick that
    brought no mocap frame), and evaluation scores every sample of every usable trial."""
    from longreach.experiments.tube import evaluate_run, square_path

    assert set(trials["sample_source"]) == {"mocap"}
    assert len(samples) and set(samples["source"]) == {"mocap"}, samples["source"].value_counts()
    n = samples.groupby("trial_id").size()
    assert (n.reindex(trials["trial_id"], fill_value=0).to_numpy() == trials["n_samples"].to_numpy()).all()
    rep = evaluate_run(trials, samples, {trials["reference_id"].iloc[0]: square_path(0.04, (0, 0, -0.278))})
    ok = trials.set_index("trial_id").loc[rep.trials["trial_id"], "n_samples"].to_numpy()
    assert (rep.trials["n_not_ground_truth"] == 0).all() and (rep.trials["n_points"].to_numpy() == ok).all()


def later(seconds, fn):
    t = threading.Timer(seconds, fn)
    t.daemon = True
    t.start()


def test_run_grid_backend_hardware_runs_the_trials_with_live_mocap(robot, tmp_path, scenes):
    seen, _ = scenes
    out = tmp_path / "run"
    spec = spec_file(tmp_path)
    r = runner.invoke(app, ["run-grid", "--backend", "hardware", *EMULATED, "--option", "disturbance_m_s2=0.1",
                            "--spec", str(spec), "--out", str(out), "--truth", str(tmp_path / "sim-only.toml"),
                            "--json"])
    assert r.exit_code == 0, r.output
    payload = json.loads(r.stdout)
    assert payload["n_run"] == 2 and payload["n_ok"] == 2, payload
    # sim options went to no one here (HardwareRobot would have refused them)
    assert payload["ignored_options"] == {"disturbance_m_s2": ["sim"], "truth": ["sim"]}
    assert len(seen) == 2 and all(isinstance(d, HardwareRobot) for d in seen)
    trials, samples = trials_io.read_run(out)
    assert set(trials["backend"]) == {"hardware"} and set(trials["status"]) == {"ok"}
    assert set(trials["sample_source"]) == {"mocap"}  # the live NatNet stream, not the camera
    # every sample is ground truth, whatever ticks brought no mocap frame (a loaded machine)
    assert len(samples) and set(samples["source"]) == {"mocap"}
    from longreach.experiments.tube import evaluate_run, square_path

    rep = evaluate_run(trials, samples, {trials["reference_id"].iloc[0]: square_path(0.04, (0, 0, -0.278))})
    assert (rep.trials["n_not_ground_truth"] == 0).all() and (rep.trials["n_points"] == trials["n_samples"]).all()
    gs = GridSpec.load(spec)
    arm = Arm(robot, controller_model(robot, None))
    plans = {p.trial_id: p for p in plans_for(gs, FastArm(arm), gs.trials(0))}
    for tid, s in samples.groupby("trial_id"):
        t = s["t_s"].to_numpy()
        # mocap samples at ~120 Hz over the whole lap, on the controller's clock from the lap's start
        assert np.all(np.diff(t) > 0) and t[0] >= 0 and t[-1] <= 2.0 + 1e-6
        assert len(t) > 0.6 * 120 * 2.0 and t[-1] - t[0] > 1.9
        # each sample pairs with the joint readings of its tick: the kinematics of those joints
        # put the tip where the mocap saw it (the task frame of the trial's plan)
        T_tb = invert_pose(plans[tid].task_frame)
        p = arm.fk(s[JOINTS].to_numpy())[:, :3, 3] @ T_tb[:3, :3].T + T_tb[:3, 3]
        pair = np.linalg.norm(p - s[["x_m", "y_m", "z_m"]].to_numpy(), axis=1)
        assert np.median(pair) < 1.5e-3 and np.percentile(pair, 95) < 3e-3, (tid, np.percentile(pair, [50, 95]))
        # and the reference at each sample's t_s is where the tip was (a clock off by 0.25 s is 20 mm)
        track = np.linalg.norm(s[["x_m", "y_m", "z_m"]].to_numpy() - s[["x_ref_m", "y_ref_m", "z_ref_m"]].to_numpy(),
                               axis=1)
        # (the message says whether the stream or the loop stalled: the longest gap between samples)
        assert np.percentile(track, 95) < 10e-3, (tid, np.percentile(track, 95), "longest sample gap s",
                                                  float(np.diff(t).max()), "worst at t_s", float(t[np.argmax(track)]))


def test_unknown_options_are_refused_before_anything_runs(tmp_path):
    r = runner.invoke(app, ["run-grid", "--backend", "hardware", "--option", "emulat=true", "--spec",
                            str(spec_file(tmp_path)), "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and "emulat" in r.stderr and "no backend knows" in r.stderr
    assert not (tmp_path / "run").exists()


def test_lost_tags_fail_the_trial_safely_and_the_run_continues(robot, tmp_path, scenes):
    seen, on_trial = scenes
    logs = {}

    def occlude(drv):
        logs["ak"] = drv.emulators["ak"]
        cam = drv.emulators["camera"]
        later(1.0, lambda: setattr(cam, "occluded", True))

    def uncover(drv):
        logs["n_before"] = {n: len(e.kinds()) for n, e in drv.emulators["ak"].items()}
        drv.emulators["camera"].occluded = False

    on_trial[0], on_trial[1] = occlude, uncover
    res = run_grid(GridSpec.load(spec_file(tmp_path)), tmp_path / "run", backend="hardware",
                   backend_options={"emulate": True, "watchdog_periods": 1000})
    trials, samples = trials_io.read_run(tmp_path / "run")
    by = trials.set_index("trial_id")
    assert res.n_failed == 1 and res.n_ok == 1 and res.stopped is None
    assert_all_ground_truth(trials, samples)
    assert by.loc["p0_L0.6_s80_r0", "status"] == "failed"
    assert "camera lost the tags" in by.loc["p0_L0.6_s80_r0", "reason"]
    assert by.loc["p0_L0.6_s80_r1", "status"] == "ok"
    # the failed trial ended the hardware way: zero velocity, motor mode left; the next one entered it again
    for name, emu in logs["ak"].items():
        log = emu.log
        exits = [i for i, rec in enumerate(log) if rec.kind == "exit"]
        first_exit = exits[0]
        assert first_exit < logs["n_before"][name], name  # before trial 1 started
        cmds = [rec for rec in log[:first_exit] if rec.kind == "command"]
        assert abs(cmds[-1].v) < 0.05, (name, cmds[-1])
        assert "enter" in [rec.kind for rec in log[first_exit:]], name


def test_mocap_dropout_with_on_fault_stop_ends_the_run_keeping_the_finished_trials(robot, tmp_path, scenes):
    seen, on_trial = scenes
    on_trial[1] = lambda drv: later(1.0, drv.emulators["mocap"].pause)
    out = tmp_path / "run"
    r = runner.invoke(app, ["run-grid", "--backend", "hardware", *EMULATED,
                            "--spec", str(spec_file(tmp_path, reps=3)), "--out", str(out), "--on-fault", "stop",
                            "--json"])
    assert r.exit_code == 1, r.output
    payload = json.loads(r.stdout)
    assert payload["stopped"]["trial_id"] == "p0_L0.6_s80_r1" and "mocap dropout" in payload["stopped"]["reason"]
    assert "run stopped (--on-fault stop)" in r.stderr and "--resume" in r.stderr
    trials, samples = trials_io.read_run(out)
    by = trials.set_index("trial_id")
    assert list(by.index) == ["p0_L0.6_s80_r0", "p0_L0.6_s80_r1"]  # the third never ran
    assert_all_ground_truth(trials, samples)
    assert by.loc["p0_L0.6_s80_r0", "status"] == "ok"
    assert by.loc["p0_L0.6_s80_r1", "status"] == "failed" and "mocap dropout" in by.loc["p0_L0.6_s80_r1", "fault"]
    assert len(seen) == 2


def test_boom_test_backend_hardware(tmp_path):
    r = runner.invoke(app, ["boom-test", "--backend", "hardware", *EMULATED,
                            "--laps", "2", "--speed-mm-s", "80", "--length-m", "0.6", "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert m["status"] == "ok", m
    # the emulated boom follows its spool exactly (no blossoming): the wheel swings as the spool does
    assert m["ratio"] == pytest.approx(1.0, abs=0.1) and m["cmd_swing_m"] > 0.01


def test_boom_test_backend_hardware_with_a_required_camera(tmp_path, robot_file):
    """``[hardware.camera] required = true``: the tags are out of view during the approach, so the
    check waits for the hold; the trial runs (it used to fault in the approach, and boom-test then
    ended in KeyError('d3_m'))."""
    text = robot_file.read_text().replace("required = false", "required = true")
    assert "required = true" in text
    rf = tmp_path / "giraf_required.toml"
    rf.write_text(text)
    r = runner.invoke(app, ["boom-test", "--backend", "hardware", *EMULATED, "--robot", str(rf),
                            "--laps", "1", "--speed-mm-s", "80", "--length-m", "0.6", "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert m["status"] == "ok", m
    assert m["n_samples"] > 0


def test_boom_test_backend_hardware_reports_a_failed_trial(tmp_path, scenes):
    """A fault before the lap: boom-test says the trial failed and why (no samples, no KeyError)."""
    _, on_trial = scenes
    on_trial[0] = lambda drv: drv.emulators["ak"]["theta1"].inject_error(1)
    r = runner.invoke(app, ["boom-test", "--backend", "hardware", *EMULATED,
                            "--laps", "1", "--speed-mm-s", "80", "--length-m", "0.6", "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert m["status"] == "failed" and "over-temperature" in m["reason"] and m["n_samples"] == 0, m


def test_measure_poses_on_emulated_hardware(robot):
    from longreach.drivers import open_robot
    from longreach.experiments.measure import MeasureSettings, measure_poses
    from longreach.experiments.poses import XYZ, pose_design, simulate_poses

    design = pose_design(robot, pitches_deg=(20,), lengths_m=(0.7,), loads_n=(0.0, 5.0), wrists=1, seed=2)
    quick = MeasureSettings(settle_window_s=0.4, record_s=0.5)
    with open_robot("hardware", robot, emulate=True, camera=None, watchdog_periods=1000, mocap_frame="base") as drv:
        res = measure_poses(drv, design, quick)
    assert res.n_ok == 2, res.failed
    # the emulated world's tip is the nominal kinematics of its joints (with the payload's sag)
    expected = simulate_poses(robot, controller_model(robot, None), res.poses, noise_mm=0.0)
    err = np.linalg.norm(res.poses[XYZ].to_numpy() - expected[XYZ].to_numpy(), axis=1)
    assert err.max() < 1e-3, err
    assert np.allclose(res.poses["d3_m"], 0.7, atol=1.5e-3)
