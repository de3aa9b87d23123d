"""Static pose measurements on a robot (``measure-poses``): any backend, the pose schema of
``experiments.poses``.

For each configuration of a design (pitch, length, wrist, payload — ``poses.load_design``)
the routine drives the robot there in joint space, waits for the boom to settle, and
records the joint readings and the motion-capture tip position in the robot base frame:

1. *payload*: a backend that can hang one (``supports_payload``: the simulator, the
   emulated hardware) is told ``set_payload(load_n)``; on the real robot a person does
   it, asked through ``change_payload(load_n)`` (the CLI prompts), and a design with
   payloads and no way to hang them is refused before anything moves;
2. *move*: joint-space approach ``q̇ = k·(q* − q)``, clipped to a fraction of each
   joint's velocity limit, until every joint is within tolerance. The boom closes on
   the encoder wheel when there is one: the spool's count is off the real boom by the
   blossoming slack, the wheel measures the boom itself. A joint the driver holds at
   its limit (the spool at its end stop while the slack keeps the boom short of the
   target) counts as reached where it stands; ``note`` says so;
3. *settle*: zero velocity, windows of ``settle_window_s``, grown while the tip moves
   by more than ``settle_tol_m`` and the window holds fewer than two of its oscillations
   (the long boom near vertical rings slower than any fixed window; at most four windows), until the tip's mean over a window agrees with the previous window's (within
   ``settle_tol_m``, or the tip's scatter when the boom keeps vibrating: the window means
   of a ringing boom wander by that much, and so will the record's)
   *and* the ringing has died out: the scatter is down to ``settle_tol_m`` or has
   stopped shrinking (a steady disturbance, which the record averages out);
4. *record*: ``record_s`` of motion capture averaged into ``x_m, y_m, z_m`` (base frame,
   the driver opened with ``mocap_frame="base"``), the joint readings averaged over the
   same ticks (``d3_m`` from the wheel; the spool's own reading in ``d3_spool_m``).

A pose that cannot be measured (not reached, never settled, a device fault, a mocap
dropout) is left out of the poses and listed in ``failed`` with the reason; the robot
is safe-stopped and, with ``on_fault="continue"``, enabled again for the next pose, or
the routine stops there (``"stop"``) keeping every pose measured so far.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import ConfigError, HardwareError
from .poses import XYZ, joint_columns

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MeasureSettings:
    gain_1_s: float = 2.0  # joint-space approach gain
    speed_fraction: float = 0.5  # of each joint's velocity limit
    tol_rad: float = 2e-3
    tol_m: float = 1e-3
    move_timeout_s: float = 60.0
    settle_window_s: float = 2.0
    settle_tol_m: float = 3e-4
    settle_timeout_s: float = 30.0
    record_s: float = 3.0
    blocked_s: float = 0.5  # a joint held at its limit this long counts as reached
    no_mocap_s: float = 1.0  # no mocap sample this long after a move: the backend has none

    def updated(self, **changes) -> "MeasureSettings":
        from dataclasses import fields, replace

        names = {f.name for f in fields(self)}
        bad = set(changes) - names
        if bad:
            raise ConfigError(f"measure-poses: unknown setting(s) {', '.join(sorted(bad))} (known: {', '.join(sorted(names))})")
        new = replace(self, **{k: float(v) for k, v in changes.items()})
        for name in names:
            if not getattr(new, name) > 0:
                raise ConfigError(f"measure-poses: {name} must be > 0, not {getattr(new, name)}")
        return new


@dataclass
class PoseMeasurement:
    poses: pd.DataFrame  # the pose schema (pose_id, joints, load_n, x_m, y_m, z_m) + what was seen
    failed: list[dict] = field(default_factory=list)  # [{"pose_id", "reason"}]
    stopped: dict | None = None  # on_fault = "stop": the pose that stopped the routine
    n_design: int = 0

    @property
    def n_ok(self) -> int:
        return len(self.poses)


class _PoseFailed(Exception):
    pass


def _needs_payload(driver, design: pd.DataFrame, change_payload) -> None:
    loads = design["load_n"].to_numpy(float)
    if np.any(loads != 0) and not getattr(driver, "supports_payload", False) and change_payload is None:
        raise ConfigError(f"the design hangs payloads (load_n up to {loads.max():g} N) but backend "
                          f"'{driver.backend}' cannot hang them itself: run interactively (you are asked to hang "
                          f"each one) or use a design with load_n = 0")


def measure_poses(driver, design: pd.DataFrame, settings: MeasureSettings | None = None, on_fault: str = "continue",
                  change_payload=None, progress=None) -> PoseMeasurement:
    """Measure ``design`` (``pose_id``, joint columns, ``load_n``) on an enabled ``driver``.

    The driver's motion capture must be in the robot base frame (``mocap_frame="base"``).
    ``change_payload(load_n)`` is called when the payload must change and the backend
    cannot change it; ``progress(done, total)`` after every pose.
    """
    s = settings or MeasureSettings()
    if on_fault not in ("continue", "stop"):
        raise ConfigError(f"on_fault must be 'continue' or 'stop', not {on_fault!r}")
    if getattr(driver, "mocap_frame", "base") != "base":
        raise ConfigError(f"measure-poses needs the motion capture in the robot base frame: open the "
                          f"'{driver.backend}' backend with mocap_frame='base'")
    robot = driver.robot
    cols = joint_columns(robot)
    missing = [c for c in cols + ["load_n"] if c not in design]
    if missing:
        raise ConfigError(f"the pose design lacks column(s) {', '.join(missing)}")
    design = design.reset_index(drop=True)
    if "pose_id" not in design:
        design = design.assign(pose_id=np.arange(len(design)))
    robot.check_limits(design[cols].to_numpy(float))
    _needs_payload(driver, design, change_payload)
    if np.ndim(driver.read_state().q) != 1:
        raise ConfigError("measure-poses drives one robot (a lockstep batch backend is not supported)")
    # a simulator starts at the first pose; a real robot ignores this and drives there
    driver.prepare_trial(q_start=design.loc[0, cols].to_numpy(float))
    rows, failed, stopped_box = [], [], [None]
    Q = design[cols].to_numpy(float)
    try:
        _measure_all(driver, design, Q, s, on_fault, change_payload, progress, rows, failed, stopped_box)
    except KeyboardInterrupt:  # Ctrl-C: the robot stops; the poses measured are kept
        driver.safe_stop()
        raise MeasureInterrupted(PoseMeasurement(_pose_frame(rows, robot), failed, None, len(design))) from None
    driver.safe_stop()
    return PoseMeasurement(_pose_frame(rows, robot), failed, stopped_box[0], len(design))


class MeasureInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``measure_poses``: ``result`` holds the poses measured before it (whole)."""

    def __init__(self, result: PoseMeasurement):
        super().__init__()
        self.result = result


def _measure_all(driver, design, Q, s, on_fault, change_payload, progress, rows, failed, stopped_box) -> None:
    """Each pose of ``design`` in turn: its row appended to ``rows`` (a failure to ``failed``;
    ``on_fault="stop"``: the pose that stopped the routine in ``stopped_box[0]``)."""
    load = 0.0
    for i in range(len(design)):
        pid = design["pose_id"].iloc[i]
        pid = pid.item() if hasattr(pid, "item") else pid
        q_target = Q[i]
        want = float(design["load_n"].iloc[i])
        try:
            if driver.fault:
                driver.enable()
            if want != load:
                if getattr(driver, "supports_payload", False):
                    driver.set_payload(want)
                else:
                    change_payload(want)
                load = want
            rows.append({"pose_id": pid, **_measure_one(driver, q_target, s), "load_n": want})
        except (HardwareError, _PoseFailed) as exc:
            reason = str(exc)
            log.warning("pose %s: %s", pid, reason)
            failed.append({"pose_id": pid, "reason": reason})
            driver.safe_stop(f"pose {pid}: {reason}")
            if on_fault == "stop":
                stopped_box[0] = {"pose_id": pid, "reason": reason}
                break
        if progress is not None:
            progress(i + 1, len(design))


def _pose_frame(rows: list[dict], robot) -> pd.DataFrame:
    cols = joint_columns(robot)
    extra = [f"{robot.joint_names[robot.boom_joint]}_spool_m", "tip_std_m", "n_mocap", "settle_s", "t_s", "note"]
    df = pd.DataFrame(rows, columns=["pose_id", *cols, "load_n", *XYZ, *extra])
    df["pitch_deg"] = np.degrees(df[cols[robot.boom_joint - 1]].to_numpy(float))
    df["length_m"] = df[cols[robot.boom_joint]].to_numpy(float)
    return df


def _measure_one(driver, q_target: np.ndarray, s: MeasureSettings) -> dict:
    """Move to ``q_target``, wait for the boom to settle, record: the pose's row."""
    robot = driver.robot
    boom = robot.boom_joint
    t, note = _move(driver, q_target, s)
    t, settle_s = _settle(driver, t, s)
    t_rec0 = t
    xs, q_avg, spool = _record(driver, t, s)
    out = dict(zip(joint_columns(robot), q_avg))
    out.update(dict(zip(XYZ, xs.mean(axis=0))))
    out.update({f"{robot.joint_names[boom]}_spool_m": spool, "tip_std_m": float(np.sqrt(np.mean(xs.var(axis=0)))),
                "n_mocap": int(len(xs)), "settle_s": float(settle_s), "t_s": float(t_rec0), "note": note})
    return out


def _tick(driver):
    """One reading: ``(t, q, q_meas, mocap_t, mocap_xyz)``, ``q_meas`` with the wheel's boom length."""
    st = driver.read_state()
    se = driver.read_sensors()
    q = np.asarray(st.q, float)
    q_meas = q.copy()
    if se.boom_wheel_m is not None:
        q_meas[driver.robot.boom_joint] = float(se.boom_wheel_m)
    tm = None if se.mocap_m is None else np.atleast_1d(np.asarray(se.mocap_t_s, float))
    xm = None if se.mocap_m is None else np.asarray(se.mocap_m, float).reshape(-1, 3)
    return float(st.t_s), q, q_meas, tm, xm


def _move(driver, q_target: np.ndarray, s: MeasureSettings) -> tuple[float, str]:
    """Joint-space approach until every joint is within tolerance (or held at its limit):
    ``(t, note)``, the note naming the joints held short."""
    robot = driver.robot
    n = robot.n_joints
    tol = np.where(robot.prismatic, s.tol_m, s.tol_rad)
    vmax = s.speed_fraction * robot.velocity
    t, q, q_meas, _, _ = _tick(driver)
    t0 = t
    blocked_since = np.full(n, np.inf)
    while True:
        off = np.abs(q_target - q_meas) > tol
        blocked = t - blocked_since >= s.blocked_s
        if not np.any(off & ~blocked):
            break
        if t - t0 > s.move_timeout_s:
            j = int(np.argmax(np.where(off & ~blocked, np.abs(q_target - q_meas) / tol, 0.0)))
            raise _PoseFailed(f"did not reach the pose within {s.move_timeout_s:g} s ({robot.joint_names[j]} "
                              f"off by {abs(q_target[j] - q_meas[j]):.4g})")
        v = np.clip(s.gain_1_s * (q_target - q_meas), -vmax, vmax)
        sent = driver.command_velocity(v)
        # the driver refuses motion past a joint limit: that joint is as close as it gets
        held = off & (np.asarray(sent) == 0) & (v != 0)
        blocked_since = np.where(held, np.minimum(blocked_since, t), np.inf)
        driver.wait_tick()
        t, q, q_meas, _, _ = _tick(driver)
    note = "; ".join(f"{robot.joint_names[j]} held at its limit {q_meas[j]:.4g} (asked {q_target[j]:.4g})"
                     for j in np.flatnonzero((np.abs(q_target - q_meas) > tol)))
    return t, note


def _periods_seen(xs) -> float:
    """Full oscillations in a window of tip samples: half the crossings of its mean along the
    direction it moves most (a window shorter than the boom's period sees fewer than one)."""
    x = np.asarray(xs, float)
    if len(x) < 3:
        return 0.0
    x = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    p = x @ vt[0]
    return float(np.count_nonzero(np.signbit(p[1:]) != np.signbit(p[:-1]))) / 2.0


def _settle(driver, t: float, s: MeasureSettings) -> tuple[float, float]:
    """Hold still until two windows' mean tips agree and the ringing has died out or stopped
    shrinking: ``(t, settle_s)``."""
    zero = np.zeros(driver.robot.n_joints)
    t_settle0 = t
    buf_x = []
    prev = prev_scatter = None
    last_sample = t
    window_start, window_end = t, t + s.settle_window_s
    while True:
        driver.command_velocity(zero)
        driver.wait_tick()
        t, q, q_meas, tm, xm = _tick(driver)
        if xm is not None and len(xm):
            buf_x.extend(xm)
            last_sample = t
        elif t - last_sample > s.no_mocap_s:
            raise _PoseFailed(f"no motion-capture sample for {t - last_sample:.1f} s "
                              f"(measure-poses needs mocap: the tip's ground truth)")
        if t >= window_end:
            mean = np.mean(buf_x, axis=0) if buf_x else None
            scatter = float(np.sqrt(np.mean(np.var(buf_x, axis=0)))) if len(buf_x) > 1 else 0.0
            if (scatter >= s.settle_tol_m and _periods_seen(buf_x) < 2
                    and t - window_start < 4 * s.settle_window_s):
                # a boom ringing slower than the window: a part of a period says nothing about
                # its mean or whether it is dying out, so the window grows until it holds two
                # (up to four windows: a tip that drifts one way has no period to wait for)
                window_end = t + s.settle_window_s
                continue
            if mean is not None and prev is not None:
                still = np.linalg.norm(mean - prev) < max(s.settle_tol_m, scatter)
                rung_down = scatter < s.settle_tol_m or scatter > 0.8 * prev_scatter
                if still and rung_down:
                    break
            prev, prev_scatter = mean, scatter
            buf_x = []
            window_start, window_end = t, t + s.settle_window_s
        if t - t_settle0 > s.settle_timeout_s:
            raise _PoseFailed(f"the boom did not settle within {s.settle_timeout_s:g} s (the tip's mean still "
                              f"drifting, or its vibration still dying out)")
    return t, t - t_settle0


def _record(driver, t: float, s: MeasureSettings) -> tuple[np.ndarray, np.ndarray, float]:
    """``record_s`` of mocap and joint readings held still: ``(tips (k, 3), mean joints, mean spool)``."""
    boom = driver.robot.boom_joint
    zero = np.zeros(driver.robot.n_joints)
    t_rec0 = t
    xs, qs, spool = [], [], []
    last_sample = t
    while t - t_rec0 < s.record_s:
        driver.command_velocity(zero)
        driver.wait_tick()
        t, q, q_meas, tm, xm = _tick(driver)
        qs.append(q_meas)
        spool.append(q[boom])
        if xm is not None and len(xm):
            xs.extend(xm)
            last_sample = t
        elif t - last_sample > s.no_mocap_s:
            raise _PoseFailed(f"no motion-capture sample for {t - last_sample:.1f} s while recording")
    if not xs:
        raise _PoseFailed("no motion-capture sample while recording")
    return np.asarray(xs), np.mean(qs, axis=0), float(np.mean(spool))
