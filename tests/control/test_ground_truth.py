"""One ground truth per trial: the trial loop records only the driver's declared source,
each sample carries it, and the evaluation drops (and counts) any sample that is not it.

Known answers: a simulated robot whose motion capture is withheld in two ticks of three
(the ticks a loaded machine runs late in) — every recorded sample must still be a
motion-capture sample at a motion-capture instant (the 120 Hz grid), none the camera's
estimate at a tick instant.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from longreach.control import BatchPath, TrialPlan, TrialTiming, plan_square, run_trials, square_points
from longreach.drivers.sim import SimRobot
from longreach.experiments.tube import evaluate_run, square_path
from longreach.errors import DataError
from longreach.physics import Arm
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot

WRIST = np.radians([90, 120, 0])
STANDOFF = 0.278


@pytest.fixture(scope="module")
def robot():
    return Robot.load()


def plan(arm, size=0.04, speed_mm_s=80.0):
    _, qs, T_bt, R_te, corners = plan_square(arm, np.radians([0.0]), [0.6], WRIST, STANDOFF, size)
    return TrialPlan("t0", qs[0], T_bt[0], BatchPath(corners, speed_mm_s / 1000), R_te[0], 1)


class SparseMocap(SimRobot):
    """The simulator with its motion capture handed over only every third tick (the others
    bring none: the samples are held back and arrive, all of them, with the next third tick)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.reads = 0
        self.delivered: list[float] = []
        self._held_t: list = []
        self._held_x: list = []

    def _read_sensors(self):
        s = super()._read_sensors()
        self.reads += 1
        if s.mocap_m is not None:
            self._held_t.append(np.atleast_1d(s.mocap_t_s))
            self._held_x.append(np.asarray(s.mocap_m).reshape(-1, 3))
        if self.reads % 3 or not self._held_t:
            s.mocap_m = s.mocap_t_s = None
            return s
        s.mocap_t_s = np.concatenate(self._held_t)
        s.mocap_m = np.concatenate(self._held_x)
        self.delivered.extend(s.mocap_t_s.tolist())
        self._held_t, self._held_x = [], []
        return s


class CameraOnly(SimRobot):
    ground_truth = "camera"


def test_a_tick_without_a_mocap_frame_records_no_sample(robot):
    arm = FastArm(Arm(robot, None))
    p = plan(arm)
    with SparseMocap(robot, truth="rigid", seed=3) as d:
        (res,) = run_trials(d, [p], arm, timing=TrialTiming(hold_s=0.5))
        delivered = np.array(d.delivered)
    assert res.status == "ok", res.reason
    s = res.samples
    assert res.stats["source"] == "mocap" and set(s["source"]) == {"mocap"}
    # every sample is a motion-capture sample: on the mocap's 120 Hz grid (a camera sample
    # sits at a 100 Hz tick in between), and none is missing over the lap
    t_s = s["t_s"].to_numpy()
    lap = p.path.duration[0]
    steps = np.diff(t_s) * 120.0
    assert np.allclose(steps, 1.0, atol=1e-6), np.unique(np.round(steps, 3))
    # (the last two ticks' samples, still held back when the lap ended, are the only ones missing)
    assert 0 <= lap * 120 - len(s) <= 3
    assert delivered.size > len(s)  # (the driver did deliver them, in bursts)


def test_the_joints_of_a_sample_are_those_of_its_instant(robot):
    """Late ticks gather several samples: each pairs with the joints at its own instant, so the
    rigid truth's kinematics of the recorded joints give the recorded tip within the mocap noise."""
    arm = FastArm(Arm(robot, None))
    p = plan(arm)
    with SparseMocap(robot, truth="rigid", seed=3, disturbance_m_s2=0.0) as d:
        (res,) = run_trials(d, [p], arm, timing=TrialTiming(hold_s=0.5))
    s = res.samples
    cols = [f"{n}_{'m' if pr else 'rad'}" for n, pr in zip(robot.joint_names, robot.prismatic)]
    q = s[cols].to_numpy().copy()
    q[:, robot.boom_joint] = s["boom_wheel_m"].to_numpy()  # the wheel measures the boom
    from longreach.kinematics.rotation import inv_pose as invert_pose

    T_tb = invert_pose(p.task_frame)
    tip = Arm(robot, None).fk(q)[:, :3, 3] @ T_tb[:3, :3].T + T_tb[:3, 3]
    err = np.linalg.norm(tip - s[["x_m", "y_m", "z_m"]].to_numpy(), axis=1)
    # 80 mm/s over a 30 ms late tick is 2.4 mm; the joints of the tick instead of the
    # sample's instant would leave the samples of each late tick that far apart
    assert np.percentile(err, 95) < 1.5e-3, np.percentile(err, [50, 95])


def test_a_driver_without_mocap_declares_the_camera_and_the_report_says_so(robot):
    arm = FastArm(Arm(robot, None))
    p = plan(arm)
    with CameraOnly(robot, truth="rigid", seed=3) as d:
        (res,) = run_trials(d, [p], arm, timing=TrialTiming(hold_s=0.5))
    assert res.stats["source"] == "camera" and set(res.samples["source"]) == {"camera"}
    trials = pd.DataFrame([{"trial_id": "t0", "pitch_deg": 0.0, "length_m": 0.6, "speed_mm_s": 80.0, "rep": 0,
                            "status": res.status, "reference_id": "sq", "sample_source": "camera"}])
    samples = res.samples.assign(trial_id="t0")
    refs = {"sq": square_path(0.04, (0, 0, -STANDOFF))}
    # the camera is the controller's own feedback: not scored unless asked for, and then said so
    with pytest.raises(DataError, match="no trial has an independent ground truth"):
        evaluate_run(trials, samples, refs)
    rep = evaluate_run(trials, samples, refs, camera_truth=True)
    assert any("camera's pose" in w for w in rep.warnings), rep.warnings
    assert rep.trials["n_not_ground_truth"].iloc[0] == 0


def test_camera_scored_trials_are_left_out_beside_mocap_trials():
    trials, samples, refs = _run(n_truth=200)
    cam = samples.assign(trial_id="t1", source="camera", z_m=samples["z_m"] + 0.3)
    both = pd.concat([trials, trials.assign(trial_id="t1", sample_source="camera")], ignore_index=True)
    rep = evaluate_run(both, pd.concat([samples, cam], ignore_index=True), refs)
    # the camera trial 0.3 m off the square would dominate the condition: it is not scored
    assert list(rep.trials["trial_id"]) == ["t0"]
    assert rep.conditions["e_m"].iloc[0] == pytest.approx(0.0, abs=1e-12)
    assert any("1 trial(s) recorded on the camera's pose" in w and "not scored" in w for w in rep.warnings)
    scored = evaluate_run(both, pd.concat([samples, cam], ignore_index=True), refs, camera_truth=True)
    assert len(scored.trials) == 2 and scored.conditions["e_m"].iloc[0] > 0.25


def _run(n_truth=200, n_camera=0, camera_offset_m=0.3):
    """A synthetic trial on a 0.1 m square: ``n_truth`` mocap samples on the path itself and
    ``n_camera`` camera samples ``camera_offset_m`` off it."""
    ref = square_path(0.1, (0, 0, 0), n_points=400)
    rng = np.random.default_rng(0)
    pts = ref[rng.integers(0, len(ref), n_truth)]
    cam = ref[rng.integers(0, len(ref), n_camera)] + [0, 0, camera_offset_m]
    samples = pd.DataFrame(np.vstack([pts, cam]), columns=["x_m", "y_m", "z_m"])
    samples["source"] = ["mocap"] * n_truth + ["camera"] * n_camera
    samples["trial_id"] = "t0"
    trials = pd.DataFrame([{"trial_id": "t0", "pitch_deg": 0.0, "length_m": 0.6, "speed_mm_s": 80.0, "rep": 0,
                            "status": "ok", "reference_id": "sq", "sample_source": "mocap"}])
    return trials, samples, {"sq": ref}


def test_evaluation_drops_and_counts_samples_that_are_not_the_trials_ground_truth():
    trials, samples, refs = _run(n_truth=200, n_camera=20)
    rep = evaluate_run(trials, samples, refs)
    # the 20 camera samples 0.3 m off the square would be the 95th percentile: dropped, e is 0
    assert rep.trials["n_not_ground_truth"].iloc[0] == 20 and rep.trials["n_points"].iloc[0] == 200
    assert rep.conditions["e_m"].iloc[0] == pytest.approx(0.0, abs=1e-12)
    assert any("20 sample(s) not from their trial's ground truth" in w for w in rep.warnings), rep.warnings


def test_old_datasets_without_a_source_column_evaluate_as_before():
    trials, samples, refs = _run(n_truth=200, n_camera=20)
    old = evaluate_run(trials.drop(columns="sample_source"), samples.drop(columns="source"), refs)
    assert old.trials["n_points"].iloc[0] == 220  # nothing to tell them apart: all kept
    assert old.conditions["e_m"].iloc[0] > 0.25
    assert old.trials["n_not_ground_truth"].iloc[0] == 0
