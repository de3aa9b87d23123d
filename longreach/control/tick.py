"""The servo tick compiled in one kernel: FK + J with deflection, eq. 13, the damped solve.

Two kernels. ``control_batch`` is the trial loop's whole command of a tick for B trials in
lockstep (the approach in joint space, the camera error and its statistics, eq. 13 in the
base frame, J† through the deflection-corrected Jacobian, eq. 2's position targets and
eq. 3's PI loop, the finished trials' zero command): the numpy calls it replaced, element
by element in their order, so the grid's numbers are the same bit for bit
(tests/control/test_tick.py sets it against that numpy path, kept there as the reference).

``servo_rates(fast_arm, q, T_ee, p_ref, v_ref, R_ref, R_bt, gains)`` is the servo alone
for B configurations (``task.task_twist``, the rotation into the base frame,
``task.resolved_rates`` through the deflection-corrected Jacobian of ``FastArm``): the
boom model's table, the kinematics, the twist and the damped solve per configuration,
nothing allocated per configuration, its own orientation log and speed clamp (equal to
the numpy servo to rounding, tested): the single-configuration tick the benchmark sets
against Pinocchio.
"""

from __future__ import annotations

import math

import numpy as np

from ..kinematics.fast import _jit, fk_jac_batch
from ..kinematics.rotation_kernels import matrix_from_quat_row
from ..physics.table import table_eval
from .task import ControlGains, damped_solve_batch
from .twist import twist_row

RESET, HOLD, RUN, DONE, FAILED = range(5)  # a trial's phase (control.trial); the ended ones last: phase >= DONE
DIVERGED, NON_FINITE = 1, 2  # control_batch's flags: why a trial failed in this tick


@_jit
def _rot_log_rel(R_ref, R_ee, out):
    """out = log(R_ref R_eeᵀ) (rotation vector), as ``rotation.rot_log``."""
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += R_ref[i, k] * R_ee[j, k]
            M[i, j] = s
    vx, vy, vz = 0.5 * (M[2, 1] - M[1, 2]), 0.5 * (M[0, 2] - M[2, 0]), 0.5 * (M[1, 0] - M[0, 1])
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    f = 1.0 if s < 1e-12 else math.atan2(s, c) / s
    out[0], out[1], out[2] = vx * f, vy * f, vz * f


@_jit
def servo_kernel(a, alpha, d0, th0, offs, pris, boom, pitch, loff, tab, has_table,
                 q, T_ee, p_ref, v_ref, R_ref, R_bt, ff, kp, kr, vmax, damping, threshold, out):
    """out[b] = J†(q[b]) R_bt[b] (eq. 13 twist of the tip pose T_ee[b] toward the reference)."""
    x0, hx, nx, y0, hy, ny, F, FX, FY, FXY = tab
    B, n = q.shape
    xs, ys = np.empty(1), np.empty(1)
    tout = np.zeros((1, 2, 3))
    dl, ph = np.zeros(1), np.zeros(1)
    dd, dp = np.zeros((1, n)), np.zeros((1, n))
    T1, J1 = np.empty((1, 4, 4)), np.empty((1, 6, n))
    tw = np.empty((1, 6))
    w = np.empty(3)
    for b in range(B):
        if has_table:
            xs[0], ys[0] = q[b, pitch], q[b, boom] - loff
            table_eval(x0, hx, nx, y0, hy, ny, F, FX, FY, FXY, xs, ys, tout)
            dl[0], ph[0] = tout[0, 0, 0], tout[0, 1, 0]
            dd[0, pitch], dd[0, boom] = tout[0, 0, 1], tout[0, 0, 2]
            dp[0, pitch], dp[0, boom] = tout[0, 1, 1], tout[0, 1, 2]
        fk_jac_batch(a, alpha, d0, th0, offs, pris, boom, q[b:b + 1], dl, ph, dd, dp, T1, J1)
        vx = ff * v_ref[b, 0] + kp * (p_ref[b, 0] - T_ee[b, 0, 3])
        vy = ff * v_ref[b, 1] + kp * (p_ref[b, 1] - T_ee[b, 1, 3])
        vz = ff * v_ref[b, 2] + kp * (p_ref[b, 2] - T_ee[b, 2, 3])
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > vmax:
            g = vmax / max(speed, 1e-12)
            vx, vy, vz = vx * g, vy * g, vz * g
        _rot_log_rel(R_ref[b], T_ee[b, :3, :3], w)
        for i in range(3):
            tw[0, i] = R_bt[b, i, 0] * vx + R_bt[b, i, 1] * vy + R_bt[b, i, 2] * vz
            tw[0, 3 + i] = kr * (R_bt[b, i, 0] * w[0] + R_bt[b, i, 1] * w[1] + R_bt[b, i, 2] * w[2])
        damped_solve_batch(J1, tw, damping, threshold, out[b:b + 1])


class ServoTick:
    """The compiled servo of one controller model and gains: ``tick(q, T_ee, p_ref, v_ref,
    R_ref, R_bt, out=None)`` → joint rates (B, n); arrays with a leading batch axis B
    (C-contiguous float64 pass without a copy), or a single configuration's (B = 1)."""

    def __init__(self, fast_arm, gains: ControlGains | None = None):
        g = gains or ControlGains()
        tab = fast_arm.table
        robot = fast_arm.robot
        args = tab._args if tab is not None else (0.0, 1.0, 2, 0.0, 1.0, 2, *([np.zeros((2, 2, 2))] * 4))
        self._pre = (*fast_arm._arr, int(fast_arm.arm.pitch), float(robot.boom_length_offset_m), args,
                     tab is not None)
        self._gains = (g.feedforward, g.kp_task, g.kr_task, g.max_task_speed_m_s, g.damping, g.threshold)
        self.n = robot.n_joints

    def __call__(self, q, T_ee, p_ref, v_ref, R_ref, R_bt, out=None) -> np.ndarray:
        q = _c(q, (-1, self.n))
        B = q.shape[0]
        out = np.empty((B, self.n)) if out is None else out
        servo_kernel(*self._pre, q, _c(T_ee, (B, 4, 4)), _c(p_ref, (B, 3)), _c(v_ref, (B, 3)), _c(R_ref, (B, 3, 3)),
                     _c(R_bt, (B, 3, 3)), *self._gains, out)
        return out


def _c(x, shape):
    return np.ascontiguousarray(np.reshape(x, shape), dtype=float)


def servo_rates(fast_arm, q, T_ee, p_ref, v_ref, R_ref, R_bt, gains: ControlGains | None = None,
                out=None) -> np.ndarray:
    """Joint rates (B, n) of the visual servo for B configurations (see the module); a
    loop calling it often builds one ``ServoTick`` instead."""
    B = np.atleast_2d(q).shape[0]

    def arr(x, shape):
        return np.broadcast_to(np.asarray(x, float), shape)

    return ServoTick(fast_arm, gains)(q, arr(T_ee, (B, 4, 4)), arr(p_ref, (B, 3)), arr(v_ref, (B, 3)),
                                      arr(R_ref, (B, 3, 3)), arr(R_bt, (B, 3, 3)), out)


def table_args(fast_arm):
    """The kernels' view of a ``FastArm``: (MDH arrays…, pitch joint, boom length offset,
    deflection table arguments, whether there is a table)."""
    tab = fast_arm.table
    args = tab._args if tab is not None else (0.0, 1.0, 2, 0.0, 1.0, 2, *([np.zeros((2, 2, 2))] * 4))
    return (*fast_arm._arr, int(fast_arm.arm.pitch), float(fast_arm.robot.boom_length_offset_m), args,
            tab is not None)


@_jit
def _clip(x, lo, hi):
    """numpy's ``clip`` of one float (NaN passes, ties keep the bound as numpy does)."""
    y = x if (x != x or x > lo) else lo
    return y if (y != y or y < hi) else hi


@_jit
def control_batch(a, alpha, d0, th0, offs, pris, boom, pitch, loff, tab, has_table,
                  phase, q, q_kin, q_start, v_lo, v_hi, fp, fq, p_over, over, p_ref, v_ref, R_te, R_bt, extra,
                  ff, kp, v_max, kr, damping, threshold, max_error_m, max_err, sum_err2, n_err,
                  j_lo, j_hi, dt, k_pos, jmask, target, pi_on, wheel_v, integral, b_kp, b_ki, i_max,
                  err, flag, v_cmd):
    """One tick's joint velocity command ``v_cmd`` (B, n) of the trial loop (``_TrialLoop.control``).

    In: the phases (updated: a diverged or non-finite trial FAILS, ``flag`` says which), the
    joints ``q`` and the kinematics' ``q_kin``, the filtered camera pose (``fp`` (B, 3),
    ``fq`` (B, 4)), its position replaced by ``p_over`` where ``over`` (the kinematic fusion),
    the reference point and velocity, R_task_ee to hold, R_bt, an extra task velocity.
    State carried in place: the camera-error statistics, eq. 2's ``target``, eq. 3's
    ``integral``. ``err`` gets each servoed trial's camera error.
    """
    x0, hx, nx, y0, hy, ny, F, FX, FY, FXY = tab
    B, n = q.shape
    servo = np.zeros(B, np.bool_)
    any_servo = False
    for b in range(B):
        flag[b] = 0
        for j in range(n):
            v_cmd[b, j] = 0.0
        if phase[b] == RESET:  # the approach in joint space
            for j in range(n):
                v_cmd[b, j] = _clip(2.0 * (q_start[b, j] - q[b, j]), v_lo[j], v_hi[j])
        if (phase[b] == HOLD or phase[b] == RUN) and math.isfinite(fp[b, 0]):
            servo[b] = True
            any_servo = True
    if any_servo:
        idx = np.empty(B, np.int64)
        tw = np.empty((B, 6))
        R = np.empty((3, 3))
        E = np.empty((3, 3))
        pe = np.empty(3)
        v = np.empty(3)
        w = np.empty(3)
        ns = 0
        for b in range(B):
            if not servo[b]:
                continue
            for i in range(3):
                pe[i] = p_over[b, i] if over[b] else fp[b, i]
            d0_, d1_, d2_ = p_ref[b, 0] - pe[0], p_ref[b, 1] - pe[1], p_ref[b, 2] - pe[2]
            e = math.sqrt(d0_ * d0_ + d1_ * d1_ + d2_ * d2_)
            err[b] = e
            if phase[b] == RUN:
                max_err[b] = max_err[b] if max_err[b] >= e else e
                sum_err2[b] += e * e
                n_err[b] += 1.0
            if e > max_error_m:
                flag[b] = DIVERGED
                phase[b] = FAILED
                servo[b] = False
                continue
            # eq. 13 (task.task_twist) + extra, rotated into the base frame (twist.base_twist)
            matrix_from_quat_row(fq[b], R)
            twist_row(pe, R, p_ref[b], v_ref[b], R_te[b], R_bt[b], extra[b], ff, kp, v_max, kr, E, v, w, tw[ns])
            idx[ns] = b
            ns += 1
        # J† at the servoed trials' kinematic joints (task.resolved_rates, rows=servo)
        qs = np.empty((ns, n))
        xs, ys = np.empty(ns), np.empty(ns)
        dl, ph = np.zeros(ns), np.zeros(ns)
        dd, dp = np.zeros((ns, n)), np.zeros((ns, n))
        for k in range(ns):
            for j in range(n):
                qs[k, j] = q_kin[idx[k], j]
            xs[k], ys[k] = qs[k, pitch], qs[k, boom] - loff
        if has_table and ns > 0:
            tout = np.empty((ns, 2, 3))
            table_eval(x0, hx, nx, y0, hy, ny, F, FX, FY, FXY, xs, ys, tout)
            for k in range(ns):
                dl[k], ph[k] = tout[k, 0, 0], tout[k, 1, 0]
                dd[k, pitch], dd[k, boom] = tout[k, 0, 1], tout[k, 0, 2]
                dp[k, pitch], dp[k, boom] = tout[k, 1, 1], tout[k, 1, 2]
        T = np.empty((ns, 4, 4))
        J = np.empty((ns, 6, n))
        fk_jac_batch(a, alpha, d0, th0, offs, pris, boom, qs, dl, ph, dd, dp, T, J)
        rates = np.empty((ns, n))
        damped_solve_batch(J, tw[:ns], damping, threshold, rates)
        qd = np.zeros((B, n))
        for k in range(ns):
            for j in range(n):
                qd[idx[k], j] = rates[k, j]
        # eq. 2 (JointVelocityControl.step) and eq. 3 (BoomPI.step) for every trial
        for b in range(B):
            for j in range(n):
                t = _clip(target[b, j] + dt * qd[b, j], j_lo[j], j_hi[j])
                target[b, j] = t
                if servo[b]:
                    v_cmd[b, j] = qd[b, j] + k_pos * (t - q[b, j]) if jmask[j] else qd[b, j]
            if pi_on:
                e = qd[b, boom] - wheel_v[b]
                integral[b] = _clip(integral[b] + e * dt, -i_max, i_max)
                if servo[b]:
                    v_cmd[b, boom] = qd[b, boom] + b_kp * e + b_ki * integral[b]
            elif servo[b]:
                v_cmd[b, boom] = qd[b, boom]
    for b in range(B):
        finite = True
        for j in range(n):
            finite = finite and math.isfinite(v_cmd[b, j])
        if not finite:
            flag[b] = NON_FINITE
            phase[b] = FAILED
        if phase[b] == DONE or phase[b] == FAILED:
            for j in range(n):
                v_cmd[b, j] = 0.0
