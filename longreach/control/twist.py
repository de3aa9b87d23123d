"""Eq. 13 for a batch of trials and its rotation into the base frame, as one compiled kernel.

What the trial loop's servo did in a dozen numpy calls per tick (``task.task_twist``, an
optional velocity term, ``R_bt @ v`` and ``R_bt @ ω``): the same formulas per trial,
element by element. The 3 × 3 products are plain loops where numpy's ``@`` goes through
BLAS, so the numbers agree to rounding (1e-15 relative), not bit for bit
(tests/control/test_twist.py).
"""

from __future__ import annotations

import math

import numpy as np

from ..kinematics.fast import _jit, njit


def _inline(fn):
    """Compiled into each caller (no call, no array bookkeeping per trial): the row kernel
    that ``base_twist`` and the trial loop's ``tick.control_batch`` share."""
    return njit(inline="always", cache=True, fastmath=False, nogil=True)(fn) if njit else fn


@_inline
def twist_row(p_ee, R_ee, p_ref, v_ref, R_ref, R_bt, extra_v, ff, kp, v_max, kr, E, v, w, out):
    """out (6,) = (R_bt v, R_bt ω) of one trial, (v, ω) eq. 13 in the task frame plus ``extra_v``
    on v after its clamp; ``E`` (3, 3), ``v``, ``w`` (3,) are scratch."""
    for i in range(3):
        v[i] = ff * v_ref[i] + kp * (p_ref[i] - p_ee[i])
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if speed > v_max:
        for i in range(3):
            v[i] = v[i] * v_max / max(speed, 1e-12)
    for i in range(3):
        v[i] += extra_v[i]
        for j in range(3):  # R_ref R_eeᵀ
            E[i, j] = R_ref[i, 0] * R_ee[j, 0] + R_ref[i, 1] * R_ee[j, 1] + R_ref[i, 2] * R_ee[j, 2]
    w[0], w[1], w[2] = 0.5 * (E[2, 1] - E[1, 2]), 0.5 * (E[0, 2] - E[2, 0]), 0.5 * (E[1, 0] - E[0, 1])
    s = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])  # sin θ
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)  # cos θ
    ang = math.atan2(s, c)
    for i in range(3):
        w[i] = kr * (w[i] if s < 1e-12 else w[i] * ang / s)
    for i in range(3):
        out[i] = R_bt[i, 0] * v[0] + R_bt[i, 1] * v[1] + R_bt[i, 2] * v[2]
        out[3 + i] = R_bt[i, 0] * w[0] + R_bt[i, 1] * w[1] + R_bt[i, 2] * w[2]


@_jit
def base_twist(p_ee, R_ee, p_ref, v_ref, R_ref, R_bt, extra_v, ff, kp, v_max, kr, out):
    """out[b] = (R_bt v, R_bt ω) (6,) with (v, ω) = eq. 13 in the task frame (``task_twist``)
    plus ``extra_v[b]`` on v (after its clamp)."""
    E = np.empty((3, 3))
    v = np.empty(3)
    w = np.empty(3)
    for b in range(p_ee.shape[0]):
        twist_row(p_ee[b], R_ee[b], p_ref[b], v_ref[b], R_ref[b], R_bt[b], extra_v[b], ff, kp, v_max, kr, E, v, w,
                  out[b])
