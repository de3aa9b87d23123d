"""Ground truth is the motion capture's, and only its: never the controller's estimate.

The simulator's camera is biased by a known offset (the tag poses the controller fuses sit
20 mm off along the task z axis), so the controller's estimate and the mocap disagree by a
known amount. Known answers: every recorded sample is, bit for bit, a sample the mocap stream
delivered (its instant and its position); the tracking error the samples show moves by the
bias the controller was fed (it servoes its biased estimate onto the path, so the real tip,
which the mocap sees, is off); a stream that goes silent leaves a gap (no camera sample fills
it), and a lap with no mocap at all is a failed trial that says so — in the trial loop and in
the RUN a grid writes.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from longreach.control import BatchPath, TrialPlan, TrialTiming, plan_square, run_trials
from longreach.drivers import register
from longreach.drivers.registry import BACKENDS
from longreach.drivers.sim import SimRobot
from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, run_grid
from longreach.physics import Arm
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot

WRIST = np.radians([90, 120, 0])
STANDOFF = 0.278
BIAS = np.array([0.0, 0.0, 0.020])  # m, task frame: what the camera adds to every tag pose
SILENT_AFTER_S = 0.6  # path time after which the mocap of the 'going silent' robot delivers nothing


class Recording(SimRobot):
    """The simulator, keeping every mocap sample it hands to the controller."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.delivered_t: list[np.ndarray] = []
        self.delivered_x: list[np.ndarray] = []

    def _read_sensors(self):
        s = super()._read_sensors()
        if s.mocap_m is not None:
            self.delivered_t.append(np.atleast_1d(np.asarray(s.mocap_t_s, float)).copy())
            self.delivered_x.append(np.asarray(s.mocap_m, float).reshape(-1, 3).copy())
        return s


class BiasedCamera(Recording):
    """Every tag pose the controller sees is moved by BIAS (a mis-surveyed tag board)."""

    def _read_sensors(self):
        s = super()._read_sensors()
        for k, T in list(s.tag_poses.items()):
            T = np.array(T, float, copy=True)
            T[..., :3, 3] += BIAS
            s.tag_poses[k] = T
        return s


class NoMocap(SimRobot):
    """Declares motion capture (the default ``ground_truth``) but its stream never delivers."""

    def _read_sensors(self):
        s = super()._read_sensors()
        s.mocap_m = s.mocap_t_s = None
        return s


class MocapGoesSilent(Recording):
    """Its stream delivers until SILENT_AFTER_S into the lap, then nothing."""

    lap_start: float | None = None

    def _read_sensors(self):
        s = Recording._read_sensors(self)
        if self.lap_start is not None and s.t_s - self.lap_start > SILENT_AFTER_S:
            s.mocap_m = s.mocap_t_s = None
        return s


@pytest.fixture(scope="module")
def robot():
    return Robot.load()


@pytest.fixture(scope="module")
def arm(robot):
    return FastArm(Arm(robot, None))


def plan(arm, size=0.04, speed_mm_s=80.0):
    _, qs, T_bt, R_te, corners = plan_square(arm, np.radians([0.0]), [0.6], WRIST, STANDOFF, size)
    return TrialPlan("t0", qs[0], T_bt[0], BatchPath(corners, speed_mm_s / 1000), R_te[0], 1)


def run(cls, robot, arm):
    with cls(robot, truth="rigid", seed=3, disturbance_m_s2=0.0) as d:
        (res,) = run_trials(d, [plan(arm)], arm, timing=TrialTiming(hold_s=0.5))
    return d, res


def error(samples: pd.DataFrame) -> np.ndarray:
    return samples[["x_m", "y_m", "z_m"]].to_numpy() - samples[["x_ref_m", "y_ref_m", "z_ref_m"]].to_numpy()


def test_every_sample_is_a_mocap_sample_when_the_camera_disagrees_by_a_known_offset(robot, arm):
    d, res = run(BiasedCamera, robot, arm)
    assert res.status == "ok", res.reason
    s = res.samples
    assert len(s) > 100 and set(s["source"]) == {"mocap"} and res.stats["source"] == "mocap"
    # bit for bit: each recorded position is one the stream delivered (its 0.2 mm noise makes
    # every mocap position a different float; the camera's estimate is none of them)
    x_all = np.concatenate(d.delivered_x)
    delivered = {tuple(x) for x in x_all}
    recorded = [tuple(x) for x in s[["x_m", "y_m", "z_m"]].to_numpy()]
    assert all(x in delivered for x in recorded), sum(x not in delivered for x in recorded)
    # and at the instants it delivered them: the steps between samples are the mocap's 120 Hz
    assert np.allclose(np.diff(s["t_s"].to_numpy()) * 120.0, 1.0, atol=1e-6)


def test_the_mocap_shows_the_error_the_biased_camera_hides(robot, arm):
    """The controller servoes its estimate (the mocap + BIAS, seen through the camera) onto the
    path; the real tip, which the samples hold, is then off along z, by a sizeable part of BIAS.
    Were the camera's estimate recorded, the error would look as small as the unbiased run's."""
    _, fair = run(Recording, robot, arm)
    _, biased = run(BiasedCamera, robot, arm)
    dz_fair, dz_biased = error(fair.samples)[:, 2].mean(), error(biased.samples)[:, 2].mean()
    assert abs(dz_fair) < 1e-3, dz_fair
    shift = dz_biased - dz_fair
    assert -BIAS[2] <= shift < -0.25 * BIAS[2], (dz_fair, dz_biased)  # the same sign and order as the bias
    # in the plane of the square (the bias is out of it) the two runs agree
    assert np.abs(error(fair.samples)[:, :2].mean(0) - error(biased.samples)[:, :2].mean(0)).max() < 1e-3


def test_a_silent_stream_leaves_a_gap_nothing_fills(robot, arm):
    class Silent(MocapGoesSilent):
        def _prepare_trial(self, **setup):
            super()._prepare_trial(**setup)
            self.lap_start = None

        def _need_camera(self, b):
            super()._need_camera(b)
            if b and self.lap_start is None:
                self.lap_start = self.plant.t + 0.5  # the hold (0.5 s), then the lap

    _, res = run(Silent, robot, arm)
    s = res.samples
    t = s["t_s"].to_numpy()
    assert set(s["source"]) == {"mocap"}
    assert len(t) and t.max() <= SILENT_AFTER_S + 0.05, t.max()  # nothing after the stream went silent
    assert len(t) <= (SILENT_AFTER_S + 0.05) * 120 + 2  # at most the mocap's own 120 Hz samples before it


def test_a_lap_without_any_mocap_sample_is_a_failed_trial_that_says_so(robot, arm):
    _, res = run(NoMocap, robot, arm)
    assert res.status == "failed" and "no mocap sample" in res.reason, (res.status, res.reason)
    assert len(res.samples) == 0  # nothing stands in for the missing ground truth


def test_the_grid_records_the_missing_ground_truth_in_its_trials_table(tmp_path):
    spec = tmp_path / "grid.toml"
    spec.write_text("[grid]\npitch_deg = [0]\nlength_m = [0.6]\nspeed_mm_s = [80]\nrepetitions = 1\n"
                    "[path]\nsize_m = 0.04\n[trial]\nhold_s = 0.3\n")
    register("trust_nomocap", NoMocap)
    try:
        res = run_grid(GridSpec.load(spec), tmp_path / "RUN", backend="trust_nomocap")
    finally:
        BACKENDS.pop("trust_nomocap", None)
    trials, samples = trials_io.read_run(tmp_path / "RUN")
    assert res.n_failed == 1 and res.n_ok == 0
    row = trials.iloc[0]
    assert row["status"] == "failed" and "no mocap sample" in row["reason"] and row["n_samples"] == 0
    assert len(samples) == 0
