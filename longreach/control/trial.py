"""The trial loop: drive any ``RobotDriver`` around a reference path in the task frame.

One trial: *reset* (joint-space move to the start configuration), *hold* (visual servo
on the path's start point while the task frame's orientation is estimated from the
camera and the model's FK), *run* (eq. 13 along the path at its speed, the 100 Hz
joint layer and the boom's PI loop below it), then hold still. The loop only uses the
driver's public interface; a backend that steps B robots in lockstep (the simulator)
runs B trials at once, a real robot runs one — the loop treats both the same way
(arrays with a leading axis B; a single robot is B = 1).

The servo's tip position is the camera's filtered pose (the paper's loop) or, with
``ControlGains.fusion_tau_s`` > 0, the model's FK of the joint readings plus the
camera's low-passed offset (``pose.KinematicFusion``: latency compensated, the first
mode kept out of the feedback), and ``vibration_damping`` > 0 moves the tip along with
the camera-seen dynamic deflection to damp that mode (docs/loop.md).

What is recorded, per trial, while it runs: every motion-capture sample (task frame)
with the reference point at that instant and the joint/boom readings of the tick
(``trial_id, t_s, x_m, y_m, z_m, x_ref_m, y_ref_m, z_ref_m, <joint columns>,
d3_ref_m, boom_wheel_m, source``), ``t_s`` from the start of the path, the joints
interpolated to the sample's instant. A trial records one ground truth, the driver's
``ground_truth``: every motion-capture sample (``source = mocap``), or, on a driver
without motion capture, the fused camera pose once per tick (``source = camera``);
never the camera in a tick that happened to bring no motion-capture frame.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import HardwareError, LongreachError
from .joint import BoomPI, JointVelocityControl
from ..kinematics.rotation import matrix_from_quat, quat_from_matrix, slerp
from .pose import KinematicFusion, PoseFilter, fuse_tags
from .reference import BatchPath
from .task import ControlGains
from .tick import DONE, FAILED, HOLD, NON_FINITE, RESET, RUN, control_batch, table_args

log = logging.getLogger(__name__)

GROUND_TRUTHS = ("mocap", "camera")


@dataclass
class TrialPlan:
    """One trial, independent of the backend."""

    trial_id: str
    q_start: np.ndarray  # (n,) joint configuration at the path's start
    task_frame: np.ndarray  # (4, 4) expected board pose in the base frame (first guess)
    path: BatchPath  # a single path (B = 1)
    R_task_ee: np.ndarray  # (3, 3) end-effector orientation to hold, in the task frame
    seed: int = 0


@dataclass
class TrialResult:
    trial_id: str
    status: str  # ok | failed
    reason: str
    samples: pd.DataFrame
    stats: dict = field(default_factory=dict)


@dataclass(frozen=True)
class TrialTiming:
    hold_s: float = 1.5
    reset_timeout_s: float = 30.0
    reset_tol: float = 2e-3  # rad or m
    track_timeout_s: float = 0.5  # no tag seen this long → failed
    max_error_m: float = 0.15  # camera tip error beyond this → failed (diverged)
    frame_alpha: float = 0.2  # blending of the task-frame orientation estimate during hold


def _joint_columns(robot) -> list[str]:
    return [f"{name}_{'m' if p else 'rad'}" for name, p in zip(robot.joint_names, robot.prismatic)]


def _stack_tags(tag_poses: dict, B: int) -> np.ndarray | None:
    if not tag_poses:
        return None
    arr = [np.asarray(v, float).reshape(B, 4, 4) for _, v in sorted(tag_poses.items())]
    return np.stack(arr, axis=1)


def run_trials(driver, plans: list[TrialPlan], arm, gains: ControlGains | None = None,
               timing: TrialTiming | None = None, progress=None) -> list[TrialResult]:
    """Run ``plans`` on ``driver`` (one per robot of the driver) and return their results.

    ``arm`` is what the controller believes (a ``FastArm``/``Arm`` with
    ``fk_and_jacobian``). ``progress(t_s)`` is called once per second of controller time.
    """
    loop = _TrialLoop(driver, plans, arm, gains or ControlGains(), timing or TrialTiming())
    interrupted = False
    try:
        while True:
            se, q, wheel, q_kin = loop.sense()
            loop.see(se, q, q_kin)
            tau = loop.change_phases(q, wheel, q_kin)
            loop.fail_lost_or_stuck()
            v_cmd = loop.control(se, q, q_kin, tau)
            loop.record(se, q, wheel)
            if loop.report(progress) or loop.finished():
                break
            loop.retire_ended()
            driver.command_velocity(loop.one(v_cmd))
            driver.wait_tick()
    except HardwareError as exc:
        for b in range(loop.B):
            if loop.phase[b] != DONE:
                loop.phase[b] = FAILED
                loop.reason[b] = loop.reason[b] or f"{driver.backend}: {exc}"
        driver.safe_stop(str(exc))
    except KeyboardInterrupt:  # Ctrl-C: stop the robot, keep the trials that had already ended
        interrupted = True
        for b in range(loop.B):
            if loop.phase[b] not in (DONE, FAILED):
                loop.phase[b] = FAILED
                loop.reason[b] = INTERRUPTED
        driver.safe_stop()
    driver.need_camera(False)
    try:
        driver.command_velocity(loop.one(np.zeros((loop.B, loop.n))))
    except HardwareError:
        driver.safe_stop("could not command a stop after the trials")
    results = _results(driver.robot, plans, loop.rec, loop.phase, loop.reason, loop.max_err, loop.sum_err2,
                       loop.n_err, loop.frames, loop.tag_count, loop.truth)
    if interrupted:
        raise TrialsInterrupted(results)
    return results


INTERRUPTED = "interrupted (Ctrl-C) before it ended"


class TrialsInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``run_trials``: the robot was stopped and ``results`` holds every trial,
    those that had not ended failed with reason ``INTERRUPTED`` (not finished work: a resumed
    run runs them again); the trials that had ended are whole."""

    def __init__(self, results: list[TrialResult]):
        super().__init__()
        self.results = results


class _TrialLoop:
    """B trials run together, one tick at a time: the state ``run_trials`` carries from tick
    to tick, and each step of a tick (sense, see, phases, failures, control, record)."""

    def __init__(self, driver, plans: list[TrialPlan], arm, gains: ControlGains, timing: TrialTiming):
        self.driver, self.arm, self.gains, self.timing = driver, arm, gains, timing
        robot = self.robot = driver.robot
        n = self.n = robot.n_joints
        boom = self.boom = robot.boom_joint
        if plans:  # the compiled path kernel is ready before the robot's clock is read (a cold numba cache)
            self.path = BatchPath.stack([p.path for p in plans])
            self.path.at(np.zeros(len(plans)))
        state = driver.read_state()
        self.single = np.ndim(state.q) == 1
        B = self.B = 1 if self.single else int(np.shape(state.q)[0])
        if len(plans) != B:
            raise LongreachError(f"{len(plans)} trial plan(s) for a driver of {B} robot(s)")
        self.dt = driver.period_s
        self.q_start = np.stack([np.asarray(p.q_start, float) for p in plans])
        T_task = np.stack([np.asarray(p.task_frame, float) for p in plans])
        self.R_te_ref = np.stack([np.asarray(p.R_task_ee, float) for p in plans])
        seeds = np.array([int(p.seed) for p in plans], dtype=np.int64)
        driver.prepare_trial(q_start=self.one(self.q_start), task_frame=self.one(T_task), seed=self.one(seeds))
        driver.need_camera(False)  # the approach: the tags are not in view yet
        self.camera_needed = False
        self.joint = JointVelocityControl(robot, B, gains.k_joint, joints=[j for j in range(n) if j != boom])
        self.pi = BoomPI(B, gains.boom_kp, gains.boom_ki, gains.boom_integral_max_m, gains.boom_pi)
        self.filt = PoseFilter(B, gains.filter_alpha)
        self.q_bt = quat_from_matrix(T_task[:, :3, :3])  # task-frame orientation in the base frame (estimated)
        self.bt_seen = np.zeros(B, bool)
        self.R_bt = matrix_from_quat(self.q_bt)
        self._no_extra, self._no_over, self._zeros = np.zeros((B, 3)), np.zeros(B, bool), np.zeros(B)
        self._kernel_arm = table_args(arm)  # the controller's model as the compiled tick takes it
        self._v_lo, self._v_hi = -0.5 * robot.velocity, 0.5 * robot.velocity  # the approach's speed limit
        self.phase = np.full(B, RESET)
        self.t_run0 = np.full(B, np.inf)
        self.reason = [""] * B
        self.max_err, self.sum_err2, self.n_err = np.zeros(B), np.zeros(B), np.zeros(B)
        self.frames, self.tag_count = np.zeros(B, int), np.zeros(B)
        self.rec: list[tuple] = []
        self.wheel0 = np.full(B, np.nan)
        self.fusion = KinematicFusion(B, gains.fusion_tau_s) if gains.fusion_tau_s > 0 else None
        self.next_report = 1.0
        self.n_retired = 0  # trials the driver was told have ended (retire_ended)
        self.t = self.t0 = float(state.t_s)
        self.truth = ground_truth_of(driver)
        self.hist: deque = deque(maxlen=64)  # the last ticks' (t, q, wheel): the joints at a sample's instant
        self.t_phase = np.full(B, self.t)
        self.last_seen = np.full(B, self.t)
        # each trial's own deadline (a batch may mix speeds: each path has its duration)
        self.end_time = self.t + timing.reset_timeout_s + timing.hold_s + self.path.duration + 5.0

    def one(self, x):
        return x[0] if self.single else x

    def sense(self):
        """Read the joints and sensors: ``(sensors, q, wheel, q_kin)``."""
        st = self.driver.read_state()
        se = self.driver.read_sensors()
        self.t = t = float(st.t_s)
        q = np.asarray(st.q, float).reshape(self.B, self.n)
        # the kinematics use the encoder wheel's boom length (the spool's is off by the
        # blossoming slack); the wheel's zero is referred to the boom coordinate at the start
        wheel = None if se.boom_wheel_m is None else np.asarray(se.boom_wheel_m, float).reshape(self.B)
        q_kin = q.copy()
        if wheel is not None:
            q_kin[:, self.boom] = np.where(np.isfinite(self.wheel0), wheel - self.wheel0, q[:, self.boom])
        if self.fusion is not None:
            self.fusion.record(t, q_kin)
        return se, q, wheel, q_kin

    def see(self, se, q, q_kin) -> None:
        """Camera: fuse the tags, filter over time, estimate the task frame (before the run)."""
        tags = _stack_tags(se.tag_poses, self.B)
        if tags is None:
            return
        t, arm, fusion = self.t, self.arm, self.fusion
        p_m, quat_m, n_seen = fuse_tags(tags)
        seen = n_seen > 0
        self.filt.update(p_m, quat_m, seen, se.tag_t_s)
        self.last_seen = np.where(seen, t, self.last_seen)
        live = (self.phase != DONE) & (self.phase != FAILED)  # a trial that ended counts no more frames
        self.frames += live
        self.tag_count += np.where(live, n_seen, 0)
        # task-frame orientation from the camera and the model's FK (before the run)
        est = seen & (self.phase <= HOLD)
        if est.any():
            T_be, _ = arm.fk_and_jacobian(np.ascontiguousarray(q))
            q_new = quat_from_matrix(T_be[:, :3, :3] @ matrix_from_quat(quat_m).swapaxes(-1, -2))
            first = est & ~self.bt_seen
            self.q_bt[first] = q_new[first]
            blend = est & self.bt_seen
            if blend.any():
                self.q_bt[blend] = slerp(self.q_bt[blend], q_new[blend], self.timing.frame_alpha)
            self.bt_seen |= est
            self.R_bt = matrix_from_quat(self.q_bt)
        if fusion is not None and seen.any():
            t_c = t if se.tag_t_s is None else float(np.min(se.tag_t_s))
            T_c, _ = arm.fk_and_jacobian(np.ascontiguousarray(fusion.q_at(t_c)))
            fusion.update(p_m, seen, t_c, (self.R_bt.swapaxes(-1, -2) @ T_c[:, :3, 3, None])[..., 0])

    def change_phases(self, q, wheel, q_kin) -> np.ndarray:
        """Reset → hold at the start, hold → run after ``hold_s``, run → done at the path's end;
        returns each trial's path time."""
        t, phase, boom = self.t, self.phase, self.boom
        at_start = np.all(np.abs(q - self.q_start) < self.timing.reset_tol, axis=1)
        go_hold = (phase == RESET) & at_start
        if go_hold.any():
            self.joint.reset(q, go_hold)
            self.pi.reset(go_hold)
            if wheel is not None:
                self.wheel0[go_hold] = wheel[go_hold] - q[go_hold, boom]
                q_kin[go_hold, boom] = q[go_hold, boom]
            phase[go_hold] = HOLD
            self.t_phase[go_hold] = t
        if go_hold.any() and not self.camera_needed:
            self.driver.need_camera(True)  # from the hold on the tags must be in view
            self.camera_needed = True
        go_run = (phase == HOLD) & (t - self.t_phase >= self.timing.hold_s - 1e-9) & self.filt.valid
        if go_run.any():
            phase[go_run] = RUN
            self.t_run0[go_run] = t
        tau = t - self.t_run0
        go_done = (phase == RUN) & (tau >= self.path.duration - 1e-9)
        phase[go_done] = DONE
        return tau

    def fail_lost_or_stuck(self) -> None:
        t, phase, timing = self.t, self.phase, self.timing
        active = (phase == HOLD) | (phase == RUN)
        lost = active & (t - self.last_seen > timing.track_timeout_s)
        if lost.any():
            for b in np.flatnonzero(lost):
                self.reason[b] = f"camera lost the tags for {t - self.last_seen[b]:.2f} s at t = {t - self.t0:.2f} s"
            phase[lost] = FAILED
        stuck = (phase == RESET) & (t - self.t_phase > timing.reset_timeout_s)
        if stuck.any():
            for b in np.flatnonzero(stuck):
                self.reason[b] = f"did not reach the start configuration within {timing.reset_timeout_s:g} s"
            phase[stuck] = FAILED

    def control(self, se, q, q_kin, tau) -> np.ndarray:
        """The joint velocity command (B, n): the approach in joint space, then the visual servo
        (eq. 13 on the camera's or the fused tip pose, resolved into joint rates): one compiled
        kernel (``tick.control_batch``) for the whole batch."""
        phase, gains, fusion, arm, B = self.phase, self.gains, self.fusion, self.arm, self.B
        run = phase == RUN
        p_ref, v_ref = self.path.at(np.where(run, tau, 0.0))
        v_ref = np.where(run[:, None], v_ref, 0.0)  # hold still on the start point
        p_over, over, extra = self._no_extra, self._no_over, self._no_extra
        if fusion is not None:
            T_now, _ = arm.fk_and_jacobian(np.ascontiguousarray(q_kin))
            p_over = np.ascontiguousarray(fusion.estimate((self.R_bt.swapaxes(-1, -2) @ T_now[:, :3, 3, None])[..., 0]))
            over = fusion.valid
            if gains.vibration_damping > 0:
                # ride with the boom's first mode instead of fighting it: moving the base toward
                # the tip's dynamic deflection feeds the mode energy out (paper eq. 13 alone, on
                # the camera, pushes against it a camera latency late and undamps it)
                extra = np.ascontiguousarray(gains.vibration_damping * fusion.dynamic, dtype=float)
        wheel_v = None if se.boom_wheel_m_s is None else np.asarray(se.boom_wheel_m_s, float).reshape(B)
        v_cmd, err, flag = np.empty((B, self.n)), np.empty(B), np.empty(B, np.int64)
        control_batch(*self._kernel_arm, phase, q, np.ascontiguousarray(q_kin), self.q_start, self._v_lo, self._v_hi,
                      self.filt.p, self.filt.q, p_over, over, p_ref, v_ref, self.R_te_ref,
                      np.ascontiguousarray(self.R_bt), extra, gains.feedforward, gains.kp_task,
                      gains.max_task_speed_m_s, gains.kr_task, gains.damping, gains.threshold,
                      self.timing.max_error_m, self.max_err, self.sum_err2, self.n_err, self.robot.lower,
                      self.robot.upper, self.dt, self.joint.k_pos, self.joint.mask, self.joint.target,
                      self.pi.enabled and wheel_v is not None, self._zeros if wheel_v is None else wheel_v,
                      self.pi.integral, self.pi.kp, self.pi.ki, self.pi.integral_max_m, err, flag, v_cmd)
        if flag.any():
            for b in np.flatnonzero(flag):
                self.reason[b] = ("non-finite joint velocity command" if flag[b] == NON_FINITE else
                                  f"tracking error {err[b] * 1e3:.0f} mm exceeded {self.timing.max_error_m * 1e3:.0f} mm")
        return v_cmd

    def record(self, se, q, wheel) -> None:
        """Keep this tick's ground-truth samples with the reference and the joints at their instants.

        Only the trial's one ground truth is recorded: a tick with no new frame of it records
        nothing (the camera estimate is the controller's own feedback; scoring it as ground
        truth would grade the controller by itself)."""
        B, t, path = self.B, self.t, self.path
        tm = None
        if self.truth == "camera":
            if self.filt.valid.any():
                tm = np.array([t])
                xm = self.filt.p.reshape(B, 1, 3).copy()
        elif se.mocap_m is not None:
            tm = np.atleast_1d(np.asarray(se.mocap_t_s, float))
            xm = np.asarray(se.mocap_m, float).reshape(B, len(tm), 3)
        w_now = np.full(B, np.nan) if wheel is None else wheel.copy()
        if tm is not None and len(tm):
            ts = tm[None, :] - self.t_run0[:, None]  # path time of each sample (B, k)
            keep = (ts >= -1e-9) & (ts <= path.duration[:, None] + 1e-9) & (self.phase[:, None] != FAILED)
            if keep.any():
                pr, _ = path.at(ts)
                # the joints at each sample's own instant: between the last tick's reading and
                # this one (a late tick gathers several samples; the boom moved meanwhile)
                qs_k, ws_k = _at_instants(tm, self.hist, t, q, w_now)
                self.rec.append((ts, xm, pr, keep, qs_k, self.joint.target[:, self.boom].copy(), ws_k))
        self.hist.append((t, q.copy(), w_now))

    def report(self, progress) -> bool:
        """``progress(t)`` once per second of controller time; True when every trial has ended."""
        t = self.t
        if progress is not None and t - self.t0 >= self.next_report:
            progress(t - self.t0)
            self.next_report += 1.0
        return bool((self.phase >= DONE).all())  # DONE or FAILED, the last two phases

    def retire_ended(self) -> None:
        """Tell the driver which trials have ended (after their last record): a lockstep
        simulator stops stepping them while the slowest of the batch goes on."""
        if self.B == 1:
            return
        ended = self.phase >= DONE  # DONE or FAILED
        n = int(np.count_nonzero(ended))
        if n > self.n_retired:
            self.driver.retire(ended)
            self.n_retired = n

    def finished(self) -> bool:
        """Past the time a trial had: it fails if still going; True when every trial has ended."""
        late = (self.phase < DONE) & (self.t > self.end_time)  # still going (not DONE nor FAILED), past its time
        if late.any():
            for b in np.flatnonzero(late):
                self.reason[b] = f"trial did not finish within {self.end_time[b] - self.t0:.1f} s"
                self.phase[b] = FAILED
        return bool((self.phase >= DONE).all())


def _at_instants(tm: np.ndarray, hist: deque, t: float, q: np.ndarray, wheel: np.ndarray):
    """Joints (B, k, n) and wheel (B, k) at the samples' instants ``tm`` (k,): linear between
    the tick readings around each (the last ticks in ``hist``, this one at ``t``), held
    outside them."""
    if not hist:
        k = len(tm)
        return np.repeat(q[:, None, :], k, axis=1), np.repeat(wheel[:, None], k, axis=1)
    t_prev, q_prev, w_prev = hist[-1]
    if np.all(tm >= t_prev):  # the usual case: every sample arrived since the last tick
        span = t - t_prev
        a = np.clip((tm - t_prev) / span, 0.0, 1.0) if span > 0 else np.ones(len(tm))
        return (q_prev[:, None, :] + a[None, :, None] * (q - q_prev)[:, None, :],
                w_prev[:, None] + a[None, :] * (wheel - w_prev)[:, None])
    ht = np.array([h[0] for h in hist] + [t])
    hq = np.stack([h[1] for h in hist] + [q])  # (H, B, n)
    hw = np.stack([h[2] for h in hist] + [wheel])  # (H, B)
    i = np.clip(np.searchsorted(ht, tm), 1, len(ht) - 1)
    dt = ht[i] - ht[i - 1]
    a = np.clip(np.where(dt > 0, (tm - ht[i - 1]) / np.where(dt > 0, dt, 1.0), 1.0), 0.0, 1.0)
    qs = hq[i - 1] + a[:, None, None] * (hq[i] - hq[i - 1])  # (k, B, n)
    ws = hw[i - 1] + a[:, None] * (hw[i] - hw[i - 1])
    return qs.transpose(1, 0, 2), ws.T


def ground_truth_of(driver) -> str:
    """The one source a trial on ``driver`` records as ground truth (``driver.ground_truth``:
    ``mocap`` — a motion-capture stream, real or simulated — or ``camera`` for a robot with
    nothing but its own camera, which evaluation then reports as such)."""
    truth = str(getattr(driver, "ground_truth", "mocap") or "mocap")
    if truth not in GROUND_TRUTHS:
        raise LongreachError(f"{driver.backend}: unknown ground-truth source {truth!r} (one of {', '.join(GROUND_TRUTHS)})")
    return truth


def _results(robot, plans, rec, phase, reason, max_err, sum_err2, n_err, frames, tag_count,
             truth) -> list[TrialResult]:
    jcols = _joint_columns(robot)
    boom = robot.boom_joint
    n = len(jcols)
    cols = ["t_s", "x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m", *jcols,
            f"{robot.joint_names[boom]}_ref_m", "boom_wheel_m"]
    if rec:
        ts = np.concatenate([r[0] for r in rec], axis=1)
        xm = np.concatenate([r[1] for r in rec], axis=1)
        pr = np.concatenate([r[2] for r in rec], axis=1)
        keep = np.concatenate([r[3] for r in rec], axis=1)
        ks = [r[0].shape[1] for r in rec]
        qs = np.concatenate([r[4] for r in rec], axis=1)
        dref = np.concatenate([np.repeat(r[5][:, None], k, axis=1) for r, k in zip(rec, ks)], axis=1)
        wheel = np.concatenate([r[6] for r in rec], axis=1)
    out = []
    for b, plan in enumerate(plans):
        if rec:
            m = np.flatnonzero(keep[b])
            # the float columns as one (rows, columns) block: one pandas block, no copy per column
            blk = np.empty((len(cols), len(m)))
            blk[0] = ts[b, m]
            blk[1:4] = xm[b, m].T
            blk[4:7] = pr[b, m].T
            blk[7:7 + n] = qs[b, m].T
            blk[7 + n] = dref[b, m]
            blk[8 + n] = wheel[b, m]
            df = pd.DataFrame(blk.T, columns=cols, copy=False)
            df["source"] = truth  # per sample: evaluation checks each row against the trial's truth
        else:  # no sample (the trial failed before its lap): the same columns, no rows
            df = pd.DataFrame({c: pd.Series(dtype=float) for c in cols})
            df["source"] = pd.Series(dtype=object)
        ok = phase[b] == DONE
        if ok and not len(df):  # a lap without one ground-truth sample has no result to score: say so
            ok, reason[b] = False, f"no {truth} sample during the lap (ground truth missing)"
        stats = {"source": truth, "max_camera_error_m": float(max_err[b]),
                 "rms_camera_error_m": float(np.sqrt(sum_err2[b] / n_err[b])) if n_err[b] else float("nan"),
                 "camera_frames": int(frames[b]),
                 "tags_per_frame": float(tag_count[b] / frames[b]) if frames[b] else 0.0}
        out.append(TrialResult(plan.trial_id, "ok" if ok else "failed", "" if ok else (reason[b] or "not finished"),
                               df, stats))
    return out
