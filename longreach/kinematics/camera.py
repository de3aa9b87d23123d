"""The simulated camera's frame as one compiled kernel (the sim's per-frame cost).

``camera_frame`` is the mathematics of ``drivers/sim/plant.py``'s ``_camera`` (which it
replaces there): per trial and tag, the tag's pose in the camera, whether it is in the
field of view, the detector's noisy estimate (rotation noise applied as a rotation
vector, Rodrigues; position noise added), and the end-effector pose in the task frame
that estimate implies with the nominal tag layout (NaN where not seen). Written with
the rigid structure of the transforms (no 4 × 4 products with the zeros and ones), so
it agrees with the numpy version to rounding (tests/kinematics/test_camera.py), not
bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from .fast import _jit


@_jit
def _rodrigues(w0, w1, w2, R):
    th = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if th < 1e-12:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / (th * th)
    K = ((0.0, -w2, w1), (w2, 0.0, -w0), (-w1, w0, 0.0))
    for i in range(3):
        for j in range(3):
            kk = K[i][0] * K[0][j] + K[i][1] * K[1][j] + K[i][2] * K[2][j]
            R[i, j] = (1.0 if i == j else 0.0) + a * K[i][j] + b * kk


@_jit
def camera_frame(T_task_cam, tag_xy, nom_xy, rot, pos, occluded, cos_half_fov, out):
    """out[b, t] (4, 4): the end-effector pose in the task frame that tag t's detection
    implies for trial b, NaN where the tag is out of view or ``occluded[b, t]``.

    ``T_task_cam`` (B, 4, 4) the camera (end effector) in the task frame, ``tag_xy``
    (B, nt, 2) the tags' true positions on the board, ``nom_xy`` (nt, 2) the layout
    the detector believes, ``rot``/``pos`` (B, nt, 3) the detector's rotation (rad)
    and position (m) noise of this frame.
    """
    B, nt = tag_xy.shape[0], tag_xy.shape[1]
    Rn = np.empty((3, 3))
    Re = np.empty((3, 3))
    pc = np.empty(3)
    for b in range(B):
        T = T_task_cam[b]
        for t in range(nt):
            # the tag in the camera: Rᵀ (p_tag − p_cam), rotation Rᵀ
            d0 = tag_xy[b, t, 0] - T[0, 3]
            d1 = tag_xy[b, t, 1] - T[1, 3]
            d2 = -T[2, 3]
            for i in range(3):
                pc[i] = T[0, i] * d0 + T[1, i] * d1 + T[2, i] * d2
            dist = math.sqrt(pc[0] * pc[0] + pc[1] * pc[1] + pc[2] * pc[2])
            o = out[b, t]
            if not (pc[2] > 0 and pc[2] >= dist * cos_half_fov) or occluded[b, t]:
                for i in range(4):
                    for j in range(4):
                        o[i, j] = np.nan
                continue
            _rodrigues(rot[b, t, 0], rot[b, t, 1], rot[b, t, 2], Rn)
            for i in range(3):  # the estimate: R_noise · Rᵀ, p + noise
                for j in range(3):
                    Re[i, j] = Rn[i, 0] * T[j, 0] + Rn[i, 1] * T[j, 1] + Rn[i, 2] * T[j, 2]
                pc[i] += pos[b, t, i]
            # nominal tag pose · estimate⁻¹ = [[Reᵀ, p_nom − Reᵀ p_est], [0, 1]]
            for i in range(3):
                for j in range(3):
                    o[i, j] = Re[j, i]
                o[i, 3] = -(Re[0, i] * pc[0] + Re[1, i] * pc[1] + Re[2, i] * pc[2])
            o[0, 3] += nom_xy[t, 0]
            o[1, 3] += nom_xy[t, 1]
            o[3, 0] = o[3, 1] = o[3, 2] = 0.0
            o[3, 3] = 1.0
