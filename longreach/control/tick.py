"""The servo tick compiled in one kernel: FK + J with deflection, eq. 13, the damped solve.

``servo_rates(fast_arm, q, T_ee, p_ref, v_ref, R_ref, R_bt, gains)`` is, for B
configurations, what the trial loop's servo does in numpy calls (``task.task_twist``,
the task frame's rotation into the base frame, ``task.resolved_rates`` through the
deflection-corrected Jacobian of ``FastArm``), as one numba loop: the boom model's table,
the kinematics, the twist and the damped solve per configuration, nothing allocated
per configuration. The same mathematics; the orientation log and the speed clamp are
written out per element, so the numbers agree with the numpy path to rounding (tested),
not bit for bit — the trial loop keeps its numpy path (its grid runs are pinned bytes);
this kernel is the single-configuration tick the benchmark sets against Pinocchio.
"""

from __future__ import annotations

import math

import numpy as np

from ..kinematics.fast import _jit, fk_jac_batch
from ..physics.table import table_eval
from .task import ControlGains, damped_solve_batch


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
