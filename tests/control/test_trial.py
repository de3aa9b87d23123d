"""The control core in closed loop on the simulated robot (known answers: the reference path)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from longreach.control import (BatchPath, BoomPI, ControlGains, JointVelocityControl, TrialPlan, TrialTiming,
                               densify, plan_square, run_trials, square_points)
from longreach.drivers.sim import SimRobot
from longreach.errors import ConfigError
from longreach.experiments.boomtest import boom_test
from longreach.physics import Arm, BoomModel
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot

WRIST = np.radians([90, 120, 0])
STANDOFF = 0.278


@pytest.fixture(scope="module")
def robot():
    return Robot.load()


def plans(arm, pitch_deg, d3, speed_mm_s, size=0.1, seed=1):
    qc, qs, T_bt, R_te, corners = plan_square(arm, np.radians(np.atleast_1d(pitch_deg)), d3, WRIST, STANDOFF, size)
    return [TrialPlan(f"t{i}", qs[i], T_bt[i], BatchPath(corners, speed_mm_s / 1000), R_te[i], seed + i)
            for i in range(len(qs))]


def p95(samples, size=0.1):
    ref = densify(square_points(size, (0, 0, -STANDOFF)), 400)
    d, _ = cKDTree(ref).query(samples[["x_m", "y_m", "z_m"]].to_numpy())
    return np.percentile(d, 95)


def test_tracks_a_slow_square_within_2_mm_on_a_rigid_truth(robot):
    arm = FastArm(Arm(robot, None))
    with SimRobot(robot, truth="rigid", seed=3) as d:
        (res,) = run_trials(d, plans(arm, 0.0, 0.9, 17.0), arm, timing=TrialTiming(hold_s=1.0))
    assert res.status == "ok", res.reason
    s = res.samples
    assert s["t_s"].iloc[-1] == pytest.approx(0.4 / 0.017, abs=0.02)  # one full lap recorded
    assert np.allclose(np.diff(s["t_s"]), 1 / 120, atol=1e-6)  # at the mocap rate
    assert p95(s) < 0.002
    assert res.stats["camera_frames"] > 0.9 * 30 * (0.4 / 0.017)


def test_deflection_compensated_square_stays_within_the_models_prediction(robot):
    """Truth = the controller's model (deflection, first mode; no blossoming, no disturbance)."""
    model = BoomModel(params={"gravity_bending": {"EI": robot.EI_Nm2}}, end_mass=robot.end_mass_kg)
    arm = FastArm(Arm(robot, model))
    with SimRobot(robot, truth=model, seed=4, blossom_beta=0.0, disturbance_m_s2=0.0) as d:
        (res,) = run_trials(d, plans(arm, 0.0, 1.2, 17.0), arm, timing=TrialTiming(hold_s=1.0))
    assert res.status == "ok", res.reason
    assert p95(res.samples) < 0.003
    # the tip really was deflected: the model's sag at this length is over a centimetre
    q = np.array([0, 0, 1.2, *WRIST])
    assert np.linalg.norm(Arm(robot, model).tip_position(q) - Arm(robot, None).tip_position(q)) > 0.01


def test_batched_trials_equal_the_same_trials_alone(robot):
    arm = FastArm(Arm(robot, BoomModel(params={"gravity_bending": {"EI": robot.EI_Nm2}})))
    ps = plans(arm, [0.0, 90.0], [0.6, 1.5], 80.0, size=0.04, seed=7)
    timing = TrialTiming(hold_s=0.5)
    with SimRobot(robot, batch=2) as d:
        both = run_trials(d, ps, arm, timing=timing)
    for plan, res in zip(ps, both):
        with SimRobot(robot) as d1:  # a single robot: (n,) shapes, like the hardware driver
            (alone,) = run_trials(d1, [plan], arm, timing=timing)
        assert res.status == alone.status == "ok"
        assert res.samples.equals(alone.samples)


def test_a_retired_robot_holds_and_the_others_step_as_before(robot):
    # the trial loop retires a batch's ended trials: the sim stops stepping them; the others'
    # joints, boom, motion capture and camera are the same bits as in a batch that never retires
    q0 = np.array([[0.0, 0.3, 1.2, *WRIST], [0.1, 0.8, 0.9, *WRIST], [-0.1, 1.2, 1.5, *WRIST]])
    v = np.array([0.05, -0.04, 0.02, 0.0, 0.0, 0.0])
    runs = []
    for retire in (False, True):
        with SimRobot(robot, batch=3) as d:
            d.prepare_trial(q_start=q0, seed=np.array([1, 2, 3]))
            seen = []
            for k in range(60):
                if retire and k == 20:
                    d.retire(np.array([False, True, False]))
                    held = d.read_state().q[1].copy()
                d.command_velocity(np.tile(v, (3, 1)) * np.array([[1.0], [0.0 if retire and k >= 20 else 1.0], [1.0]]))
                d.wait_tick()
                se = d.read_sensors()
                seen.append((d.read_state().q.copy(), se.boom_wheel_m.copy(), se.mocap_m,
                             None if not se.tag_poses else np.stack([se.tag_poses[i] for i in sorted(se.tag_poses)], 1)))
        runs.append(seen)
    for (q_a, w_a, m_a, t_a), (q_b, w_b, m_b, t_b) in zip(*runs):
        live = [0, 2]
        assert np.array_equal(q_a[live], q_b[live]) and np.array_equal(w_a[live], w_b[live])
        assert (m_a is None) == (m_b is None) and (m_a is None or np.array_equal(m_a[live], m_b[live]))
        assert (t_a is None) == (t_b is None) and (t_a is None or np.array_equal(t_a[live], t_b[live], equal_nan=True))
    q_end, _, m_end, _ = runs[1][-1]
    assert np.array_equal(q_end[1], held) and not np.array_equal(runs[0][-1][0][1], held)
    assert m_end is not None and np.isnan(m_end[1]).all() and np.isfinite(m_end[[0, 2]]).all()


def test_lost_tags_fail_the_trial_safely(robot):
    arm = FastArm(Arm(robot, None))
    with SimRobot(robot, truth="rigid", camera_occlusion_p=1.0, camera_recovery_p=0.0) as d:
        (res,) = run_trials(d, plans(arm, 0.0, 0.9, 80.0), arm, timing=TrialTiming(hold_s=0.5))
        assert np.all(d.read_state().qd == 0.0) or np.abs(d.read_state().qd).max() < 1e-6
    assert res.status == "failed" and "camera lost the tags" in res.reason


def test_pi_loop_reduces_the_boom_error_against_blossoming():
    off = boom_test(pi=False, laps=2, speed_mm_s=67.0, seed=2).metrics()
    on = boom_test(pi=True, laps=2, speed_mm_s=67.0, seed=2).metrics()
    assert on["boom_rms_error_m"] < 0.6 * off["boom_rms_error_m"]
    # without the loop the spool swings well beyond the boom (the authors: ratio ≈ 0.4)
    assert off["ratio"] < 0.75


def test_joint_layer_eq2_and_pi_eq3(robot):
    jc = JointVelocityControl(robot, 1, k_pos=4.0)
    jc.reset(np.zeros((1, 6)) + [0, 0, 1.0, 0, 0, 0])
    v = jc.step(np.array([[0.1, 0, 0, 0, 0, 0]]), np.array([[0.0, 0, 1.0, 0, 0, 0]]), 0.01)
    assert jc.target[0, 0] == pytest.approx(0.001)  # θ* += Δt·θ̇_ref
    assert v[0, 0] == pytest.approx(0.1 + 4.0 * 0.001)
    pi = BoomPI(1, kp=0.5, ki=10.0)
    out = pi.step(np.array([0.05]), np.array([0.0]), 0.01)  # boom not moving: blossoming
    assert out[0] == pytest.approx(0.05 + 0.5 * 0.05 + 10.0 * 0.05 * 0.01)
    assert BoomPI(1, enabled=False).step(np.array([0.05]), np.array([0.0]), 0.01)[0] == 0.05


def test_gains_refuse_unknown_settings():
    with pytest.raises(ConfigError, match="kp_tsk"):
        ControlGains().updated(kp_tsk=1.0)


class _CtrlCAt(SimRobot):
    """The sim robot, with a Ctrl-C arriving at tick ``at`` (as SIGINT would, in the loop)."""

    def __init__(self, *a, at: int, **k):
        super().__init__(*a, **k)
        self.at, self.ticks, self.stops = at, 0, 0

    def wait_tick(self):
        self.ticks += 1
        if self.ticks == self.at:
            raise KeyboardInterrupt
        return super().wait_tick()

    def _stop(self):
        self.stops += 1
        return super()._stop()


def test_ctrl_c_keeps_the_trials_that_had_ended_and_stops_the_robot(robot):
    """A fast and a slow trial in lockstep, Ctrl-C after the fast one's lap: the fast one is
    whole and bit-equal to an uninterrupted run; the slow one is marked interrupted (not kept)."""
    arm = FastArm(Arm(robot, BoomModel(params={"gravity_bending": {"EI": robot.EI_Nm2}})))
    fast = plans(arm, 0.0, 0.6, 80.0, size=0.04, seed=3)[0]
    slow = plans(arm, 0.0, 0.6, 17.0, size=0.04, seed=4)[0]
    timing = TrialTiming(hold_s=0.5)
    with SimRobot(robot, batch=2) as d:
        full = run_trials(d, [fast, slow], arm, timing=timing)
    lap_fast = 0.16 / 0.080  # s
    lap_slow = 0.16 / 0.017
    at = int(round((timing.hold_s + lap_fast + 0.5 * (lap_slow - lap_fast)) * 100)) + 300  # mid slow lap
    with _CtrlCAt(robot, batch=2, at=at) as d:
        with pytest.raises(KeyboardInterrupt) as info:
            run_trials(d, [fast, slow], arm, timing=timing)
        assert d.stops >= 1  # the robot got its safe stop before the interrupt went on
    from longreach.control.trial import INTERRUPTED, TrialsInterrupted

    assert isinstance(info.value, TrialsInterrupted)
    got_fast, got_slow = info.value.results
    assert got_fast.status == "ok" and got_fast.samples.equals(full[0].samples)
    assert got_slow.status == "failed" and got_slow.reason == INTERRUPTED
