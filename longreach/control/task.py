"""Task-space control (paper eq. 13) through the deflection-corrected Jacobian.

v_task = k_ff·ṗ_task + K_p (p_task − p_ee) in the task frame, plus an orientation term
K_r·log(R_ref R_eeᵀ) that keeps the camera facing the board; both rotated into the
base frame and resolved with q̇ = J†(q)·[v; ω], J the Jacobian of the model the
controller believes (``physics.Arm`` with its effects, compiled by ``FastArm``) and J†
its damped pseudoinverse (exact away from singularities).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..errors import ConfigError
from ..kinematics.fast import _inline, _jit
from ..kinematics.rotation import rot_log


@dataclass(frozen=True)
class ControlGains:
    """Controller settings (SI). Defaults: the calibrated sim reproduces the paper's grid."""

    kp_task: float = 0.5  # 1/s, eq. 13 proportional gain on the camera's tip error
    feedforward: float = 1.0  # gain on the reference velocity ṗ_task
    kr_task: float = 1.0  # 1/s on the orientation error
    max_task_speed_m_s: float = 0.25  # clamp on |v_task|
    k_joint: float = 4.0  # 1/s, eq. 2 position-target gain of the revolute joints
    boom_pi: bool = True  # eq. 3 PI loop on the encoder wheel
    boom_kp: float = 0.5
    boom_ki: float = 10.0  # 1/s
    boom_integral_max_m: float = 0.3
    filter_alpha: float = 0.5  # SLERP/lerp fraction per fused camera frame
    damping: float = 0.05  # damped pseudoinverse (kinematics.damped_pinv law): λ up to 0.05 …
    threshold: float = 0.1  # … when σ_min < 0.1 (the vertical boom: lateral motion only through yaw)
    # Kinematic fusion of the camera (control.pose.KinematicFusion): the servo's tip position is
    # the model's FK of the joint readings plus a camera-vs-model offset low-passed with this time
    # constant (latency compensated, vibration kept out of the feedback). 0 = the camera's filtered
    # pose alone (the paper's loop, which the calibrated sim grid reproduces).
    fusion_tau_s: float = 0.0
    # With fusion: velocity (per metre of the camera's dynamic deflection, 1/s) with which the
    # servo moves the tip along with the boom's first mode, damping it. 0 = off.
    vibration_damping: float = 0.0

    def updated(self, **changes) -> "ControlGains":
        names = {f.name for f in fields(self)}
        bad = set(changes) - names
        if bad:
            raise ConfigError(f"unknown controller setting(s) {sorted(bad)} (known: {', '.join(sorted(names))})")
        vals = asdict(self)
        for k, v in changes.items():
            vals[k] = bool(v) if isinstance(vals[k], bool) else float(v)
        return ControlGains(**vals)


@_inline
def _chol_solve(L, b, x, m):
    """Solve L Lᵀ x = b (L lower-triangular, m × m) in place into x."""
    for i in range(m):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * x[k]
        x[i] = acc / L[i, i]
    for i in range(m - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, m):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]


@_inline
def _cholesky(A, L, m):
    for j in range(m):
        acc = A[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(acc) if acc > 1e-300 else 1e-150
        for i in range(j + 1, m):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
        for i in range(j):
            L[i, j] = 0.0


@_inline
def _inv_frobenius2(L, z, m):
    """‖L⁻¹‖_F² of a lower-triangular L (m × m): the columns of L⁻¹ by forward substitution."""
    total = 0.0
    for k in range(m):
        for i in range(m):
            if i < k:
                z[i] = 0.0
                continue
            acc = 1.0 if i == k else 0.0
            for j in range(k, i):
                acc -= L[i, j] * z[j]
            z[i] = acc / L[i, i]
            total += z[i] * z[i]
    return total


@_jit
def damped_solve_batch(J, v, damping, threshold, out):
    """out[c] = J[c]ᵀ (J[c] J[c]ᵀ + λ²I)⁻¹ v[c] for every configuration c.

    The damping law of ``kinematics.damped_pinv``: λ² = damping²·(1 − (σ_min/threshold)²)
    below the threshold, 0 above; σ_min² = λ_min(JJᵀ) by inverse iteration on the Cholesky
    factor, run only where a cheap lower bound of λ_min does not already put σ_min above the
    threshold (no allocation per configuration: this runs for every trial at every tick).
    """
    N, m, n = J.shape
    thr2 = threshold * threshold
    A = np.empty((m, m))
    L = np.empty((m, m))
    x = np.empty(m)
    y = np.empty(m)
    for c in range(N):
        for i in range(m):
            for j in range(i + 1):
                acc = 0.0
                for k in range(n):
                    acc += J[c, i, k] * J[c, j, k]
                A[i, j] = acc
                A[j, i] = acc
        _cholesky(A, L, m)
        # λ_min(A) ≥ 1/‖L⁻¹‖_F² (‖A⁻¹‖₂ ≤ ‖L⁻¹‖_F²): 1 % above threshold², far beyond rounding,
        # there is no damping whatever the inverse iteration would estimate (its estimate
        # bounds λ_min from above), so it is skipped: the same solve to the bit
        if _inv_frobenius2(L, y, m) * thr2 * 1.01 >= 1.0:
            for i in range(m):
                x[i] = 1.0 + 0.37 * i - 0.11 * i * i  # fixed start: deterministic
            lam_min = 0.0
            for it in range(12):
                nrm = 0.0
                for i in range(m):
                    nrm += x[i] * x[i]
                nrm = math.sqrt(nrm)
                for i in range(m):
                    x[i] /= nrm
                _chol_solve(L, x, y, m)
                dot = 0.0
                for i in range(m):
                    dot += x[i] * y[i]
                lam_min = 1.0 / dot if dot > 0 else 0.0
                for i in range(m):
                    x[i] = y[i]
            smin = math.sqrt(lam_min) if lam_min > 0 else 0.0
            ratio = smin / threshold
            if ratio < 1.0:
                lam2 = damping * damping * (1.0 - ratio * ratio)
                for i in range(m):
                    A[i, i] += lam2
                _cholesky(A, L, m)
        _chol_solve(L, v[c], y, m)
        for k in range(n):
            acc = 0.0
            for i in range(m):
                acc += J[c, i, k] * y[i]
            out[c, k] = acc


def task_twist(p_ee, R_ee, p_ref, v_ref, R_ref, gains: ControlGains):
    """Eq. 13 in the task frame: (v (B, 3), ω (B, 3))."""
    v = gains.feedforward * v_ref + gains.kp_task * (p_ref - p_ee)
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    v = np.where(speed > gains.max_task_speed_m_s, v * gains.max_task_speed_m_s / np.maximum(speed, 1e-12), v)
    w = gains.kr_task * rot_log(R_ref @ R_ee.swapaxes(-1, -2))
    return v, w


def resolved_rates(arm, q, v_base, w_base, gains: ControlGains, J=None, rows=None) -> np.ndarray:
    """q̇ = J†(q) [v; ω] for B configurations (base-frame twist); ``J`` = the arm's Jacobian at q
    when the caller has it already. ``rows`` (B,) bool: solve only those (the others get 0;
    a lockstep batch skips its finished trials) — each row's numbers are the same either way."""
    q = np.ascontiguousarray(q, float)
    if rows is not None and not np.all(rows):
        idx = np.flatnonzero(rows)
        out = np.zeros(q.shape)
        if len(idx):
            out[idx] = resolved_rates(arm, q[idx], v_base[idx], w_base[idx], gains, None if J is None else J[idx])
        return out
    if J is None:
        _, J = arm.fk_and_jacobian(q)
    tw = np.ascontiguousarray(np.concatenate([v_base, w_base], axis=1))
    out = np.empty(q.shape)
    damped_solve_batch(np.ascontiguousarray(J), tw, gains.damping, gains.threshold, out)
    return out
