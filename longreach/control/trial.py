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
from .task import ControlGains, resolved_rates, task_twist

log = logging.getLogger(__name__)

RESET, HOLD, RUN, DONE, FAILED = range(5)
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
    gains = gains or ControlGains()
    timing = timing or TrialTiming()
    robot = driver.robot
    n = robot.n_joints
    boom = robot.boom_joint
    state = driver.read_state()
    single = np.ndim(state.q) == 1
    B = 1 if single else int(np.shape(state.q)[0])
    if len(plans) != B:
        raise LongreachError(f"{len(plans)} trial plan(s) for a driver of {B} robot(s)")
    dt = driver.period_s
    path = BatchPath.stack([p.path for p in plans])
    q_start = np.stack([np.asarray(p.q_start, float) for p in plans])
    T_task = np.stack([np.asarray(p.task_frame, float) for p in plans])
    R_te_ref = np.stack([np.asarray(p.R_task_ee, float) for p in plans])
    seeds = np.array([int(p.seed) for p in plans], dtype=np.int64)

    def one(x):
        return x[0] if single else x

    driver.prepare_trial(q_start=one(q_start), task_frame=one(T_task), seed=one(seeds))
    driver.need_camera(False)  # the approach: the tags are not in view yet
    camera_needed = False
    joint = JointVelocityControl(robot, B, gains.k_joint, joints=[j for j in range(n) if j != boom])
    pi = BoomPI(B, gains.boom_kp, gains.boom_ki, gains.boom_integral_max_m, gains.boom_pi)
    filt = PoseFilter(B, gains.filter_alpha)
    q_bt = quat_from_matrix(T_task[:, :3, :3])  # task-frame orientation in the base frame (estimated)
    bt_seen = np.zeros(B, bool)
    R_bt = matrix_from_quat(q_bt)
    phase = np.full(B, RESET)
    t_phase = np.zeros(B)
    t_run0 = np.full(B, np.inf)
    last_seen = np.zeros(B)
    reason = [""] * B
    max_err = np.zeros(B)
    sum_err2 = np.zeros(B)
    n_err = np.zeros(B)
    frames = np.zeros(B, int)
    tag_count = np.zeros(B)
    rec: list[tuple] = []
    wheel0 = np.full(B, np.nan)
    fusion = KinematicFusion(B, gains.fusion_tau_s) if gains.fusion_tau_s > 0 else None
    next_report = 1.0
    t = float(state.t_s)
    t0 = t
    truth = ground_truth_of(driver)
    hist: deque = deque(maxlen=64)  # the last ticks' (t, q, wheel): the joints at a sample's instant
    t_phase[:] = t
    last_seen[:] = t
    end_time = t + timing.reset_timeout_s + timing.hold_s + float(path.duration.max()) + 5.0
    try:
        while True:
            st = driver.read_state()
            se = driver.read_sensors()
            t = float(st.t_s)
            q = np.asarray(st.q, float).reshape(B, n)
            # the kinematics use the encoder wheel's boom length (the spool's is off by the
            # blossoming slack); the wheel's zero is referred to the boom coordinate at the start
            wheel = None if se.boom_wheel_m is None else np.asarray(se.boom_wheel_m, float).reshape(B)
            q_kin = q.copy()
            if wheel is not None:
                q_kin[:, boom] = np.where(np.isfinite(wheel0), wheel - wheel0, q[:, boom])
            if fusion is not None:
                fusion.record(t, q_kin)
            # ---- camera: fuse the tags, filter over time ---------------------------------------
            tags = _stack_tags(se.tag_poses, B)
            if tags is not None:
                p_m, quat_m, n_seen = fuse_tags(tags)
                seen = n_seen > 0
                filt.update(p_m, quat_m, seen, se.tag_t_s)
                last_seen = np.where(seen, t, last_seen)
                frames += 1
                tag_count += n_seen
                # task-frame orientation from the camera and the model's FK (before the run)
                est = seen & (phase <= HOLD)
                if est.any():
                    T_be, _ = arm.fk_and_jacobian(np.ascontiguousarray(q))
                    q_new = quat_from_matrix(T_be[:, :3, :3] @ matrix_from_quat(quat_m).swapaxes(-1, -2))
                    first = est & ~bt_seen
                    q_bt[first] = q_new[first]
                    blend = est & bt_seen
                    if blend.any():
                        q_bt[blend] = slerp(q_bt[blend], q_new[blend], timing.frame_alpha)
                    bt_seen |= est
                    R_bt = matrix_from_quat(q_bt)
                if fusion is not None and seen.any():
                    t_c = t if se.tag_t_s is None else float(np.min(se.tag_t_s))
                    T_c, _ = arm.fk_and_jacobian(np.ascontiguousarray(fusion.q_at(t_c)))
                    fusion.update(p_m, seen, t_c, (R_bt.swapaxes(-1, -2) @ T_c[:, :3, 3, None])[..., 0])
            # ---- phase changes ----------------------------------------------------------------
            at_start = np.all(np.abs(q - q_start) < timing.reset_tol, axis=1)
            go_hold = (phase == RESET) & at_start
            if go_hold.any():
                joint.reset(q, go_hold)
                pi.reset(go_hold)
                if wheel is not None:
                    wheel0[go_hold] = wheel[go_hold] - q[go_hold, boom]
                    q_kin[go_hold, boom] = q[go_hold, boom]
                phase[go_hold] = HOLD
                t_phase[go_hold] = t
            if go_hold.any() and not camera_needed:
                driver.need_camera(True)  # from the hold on the tags must be in view
                camera_needed = True
            go_run = (phase == HOLD) & (t - t_phase >= timing.hold_s - 1e-9) & filt.valid
            if go_run.any():
                phase[go_run] = RUN
                t_run0[go_run] = t
            tau = t - t_run0
            go_done = (phase == RUN) & (tau >= path.duration - 1e-9)
            phase[go_done] = DONE
            # ---- failures ---------------------------------------------------------------------
            active = (phase == HOLD) | (phase == RUN)
            lost = active & (t - last_seen > timing.track_timeout_s)
            for b in np.flatnonzero(lost):
                reason[b] = f"camera lost the tags for {t - last_seen[b]:.2f} s at t = {t - t0:.2f} s"
            phase[lost] = FAILED
            stuck = (phase == RESET) & (t - t_phase > timing.reset_timeout_s)
            for b in np.flatnonzero(stuck):
                reason[b] = f"did not reach the start configuration within {timing.reset_timeout_s:g} s"
            phase[stuck] = FAILED
            # ---- control ---------------------------------------------------------------------
            v_cmd = np.zeros((B, n))
            reset = phase == RESET
            if reset.any():
                v_cmd[reset] = np.clip(2.0 * (q_start - q), -0.5 * robot.velocity, 0.5 * robot.velocity)[reset]
            servo = ((phase == HOLD) | (phase == RUN)) & filt.valid
            p_ref, v_ref = path.at(np.where(phase == RUN, tau, 0.0))
            v_ref = np.where((phase == RUN)[:, None], v_ref, 0.0)  # hold still on the start point
            if servo.any():
                T_ee = filt.matrix()
                J_now = None
                if fusion is not None:
                    T_now, J_now = arm.fk_and_jacobian(np.ascontiguousarray(q_kin))
                    p_hat = fusion.estimate((R_bt.swapaxes(-1, -2) @ T_now[:, :3, 3, None])[..., 0])
                    T_ee = T_ee.copy()
                    T_ee[:, :3, 3] = np.where(fusion.valid[:, None], p_hat, T_ee[:, :3, 3])
                err = np.linalg.norm(p_ref - T_ee[:, :3, 3], axis=1)
                run = (phase == RUN) & servo
                max_err = np.where(run, np.maximum(max_err, err), max_err)
                sum_err2 += np.where(run, err**2, 0.0)
                n_err += run
                div = servo & (err > timing.max_error_m)
                for b in np.flatnonzero(div):
                    reason[b] = f"tracking error {err[b] * 1e3:.0f} mm exceeded {timing.max_error_m * 1e3:.0f} mm"
                phase[div] = FAILED
                servo &= ~div
                v_t, w_t = task_twist(T_ee[:, :3, 3], T_ee[:, :3, :3], p_ref, v_ref, R_te_ref, gains)
                if fusion is not None and gains.vibration_damping > 0:
                    # ride with the boom's first mode instead of fighting it: moving the base toward
                    # the tip's dynamic deflection feeds the mode energy out (paper eq. 13 alone, on
                    # the camera, pushes against it a camera latency late and undamps it)
                    v_t = v_t + gains.vibration_damping * fusion.dynamic
                v_b = (R_bt @ v_t[..., None])[..., 0]
                w_b = (R_bt @ w_t[..., None])[..., 0]
                qd_ref = resolved_rates(arm, q_kin, v_b, w_b, gains, J=J_now)
                qd_ref = np.where(servo[:, None], qd_ref, 0.0)
                v = joint.step(qd_ref, q, dt)
                v[:, boom] = pi.step(qd_ref[:, boom], None if se.boom_wheel_m_s is None else
                                     np.asarray(se.boom_wheel_m_s, float).reshape(B), dt)
                v_cmd[servo] = v[servo]
            bad = ~np.all(np.isfinite(v_cmd), axis=1)
            for b in np.flatnonzero(bad):
                reason[b] = "non-finite joint velocity command"
                phase[b] = FAILED
            v_cmd[(phase == DONE) | (phase == FAILED)] = 0.0
            # ---- record ----------------------------------------------------------------------
            # only the trial's one ground truth is recorded: a tick with no new frame of it
            # records nothing (the camera estimate is the controller's own feedback; scoring
            # it as ground truth would grade the controller by itself)
            tm = None
            if truth == "camera":
                if filt.valid.any():
                    tm = np.array([t])
                    xm = filt.p.reshape(B, 1, 3).copy()
            elif se.mocap_m is not None:
                tm = np.atleast_1d(np.asarray(se.mocap_t_s, float))
                xm = np.asarray(se.mocap_m, float).reshape(B, len(tm), 3)
            w_now = np.full(B, np.nan) if wheel is None else wheel.copy()
            if tm is not None and len(tm):
                ts = tm[None, :] - t_run0[:, None]  # path time of each sample (B, k)
                keep = (ts >= -1e-9) & (ts <= path.duration[:, None] + 1e-9) & (phase[:, None] != FAILED)
                if keep.any():
                    pr, _ = path.at(ts)
                    # the joints at each sample's own instant: between the last tick's reading and
                    # this one (a late tick gathers several samples; the boom moved meanwhile)
                    qs_k, ws_k = _at_instants(tm, hist, t, q, w_now)
                    rec.append((ts, xm, pr, keep, qs_k, joint.target[:, boom].copy(), ws_k))
            hist.append((t, q.copy(), w_now))
            if progress is not None and t - t0 >= next_report:
                progress(t - t0)
                next_report += 1.0
            if np.all((phase == DONE) | (phase == FAILED)):
                break
            if t > end_time:
                for b in np.flatnonzero((phase != DONE) & (phase != FAILED)):
                    reason[b] = f"trial did not finish within {end_time - t0:.1f} s"
                    phase[b] = FAILED
                break
            driver.command_velocity(one(v_cmd))
            driver.wait_tick()
    except HardwareError as exc:
        for b in range(B):
            if phase[b] != DONE:
                phase[b] = FAILED
                reason[b] = reason[b] or f"{driver.backend}: {exc}"
        driver.safe_stop(str(exc))
    driver.need_camera(False)
    try:
        driver.command_velocity(one(np.zeros((B, n))))
    except HardwareError:
        driver.safe_stop("could not command a stop after the trials")
    return _results(robot, plans, rec, phase, reason, max_err, sum_err2, n_err, frames, tag_count, truth)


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
    B = len(plans)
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
            m = keep[b]
            data = {"t_s": ts[b, m], "x_m": xm[b, m, 0], "y_m": xm[b, m, 1], "z_m": xm[b, m, 2],
                    "x_ref_m": pr[b, m, 0], "y_ref_m": pr[b, m, 1], "z_ref_m": pr[b, m, 2]}
            for j, c in enumerate(jcols):
                data[c] = qs[b, m, j]
            data[f"{robot.joint_names[boom]}_ref_m"] = dref[b, m]
            data["boom_wheel_m"] = wheel[b, m]
            data["source"] = truth  # per sample: evaluation checks each row against the trial's truth
            df = pd.DataFrame(data)
        else:  # no sample (the trial failed before its lap): the same columns, no rows
            cols = ["t_s", "x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m", *jcols,
                    f"{robot.joint_names[boom]}_ref_m", "boom_wheel_m"]
            df = pd.DataFrame({c: pd.Series(dtype=float) for c in cols})
            df["source"] = pd.Series(dtype=object)
        ok = phase[b] == DONE
        stats = {"source": truth, "max_camera_error_m": float(max_err[b]),
                 "rms_camera_error_m": float(np.sqrt(sum_err2[b] / n_err[b])) if n_err[b] else float("nan"),
                 "camera_frames": int(frames[b]),
                 "tags_per_frame": float(tag_count[b] / frames[b]) if frames[b] else 0.0}
        out.append(TrialResult(plan.trial_id, "ok" if ok else "failed", "" if ok else (reason[b] or "not finished"),
                               df, stats))
    return out
