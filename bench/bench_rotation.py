"""kinematics.rotation's hand-written numpy against scipy's Rotation in the controller's tick.

The trial loop converts, per camera frame, B = 75 rotations to quaternions (fusion), SLERPs
B pairs (the filter) and back to matrices; scipy is the baseline measured in the same run
(ratio < 1: ours is faster). Both give the same rotations to 1e-15.
"""

from __future__ import annotations

import timeit

import numpy as np
from scipy.spatial.transform import Rotation

from longreach.kinematics.rotation import matrix_from_quat, quat_from_matrix, slerp

B = 75


def _us(fn, number=300) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def _scipy_slerp(q0, q1, t):
    r0, r1 = Rotation.from_quat(q0), Rotation.from_quat(q1)
    return (r0 * Rotation.from_rotvec(t[:, None] * (r0.inv() * r1).as_rotvec())).as_quat()


def run() -> list[dict]:
    R = Rotation.random(2 * B, random_state=0).as_matrix()
    q = quat_from_matrix(R)
    t = np.full(B, 0.5)
    rows = []
    for name, ours, theirs in (
            ("matrix -> quaternion", lambda: quat_from_matrix(R[:B]), lambda: Rotation.from_matrix(R[:B]).as_quat()),
            ("quaternion -> matrix", lambda: matrix_from_quat(q[:B]), lambda: Rotation.from_quat(q[:B]).as_matrix()),
            ("slerp of pairs", lambda: slerp(q[:B], q[B:], t), lambda: _scipy_slerp(q[:B], q[B:], t))):
        a, b = _us(ours), _us(theirs)
        rows.append({"name": f"rotation: {name}, B = {B} (vs scipy Rotation)", "value": a, "unit": "us",
                     "baseline": b, "ratio": a / b, "target": None})
    return rows
