"""Compiled kernels for the control tick and big batches (numba; numpy fallback).

The same mathematics as ``fk.py``/``jacobian.py``/``rate.py``, written as loops
over configurations so one configuration costs microseconds instead of hundreds
of numpy calls. ``tests/kinematics`` checks them against the numpy reference.
"""

from __future__ import annotations

import numpy as np

try:  # numba is a declared dependency; keep the toolkit importable without it
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None


def _jit(fn):
    return njit(cache=True, fastmath=False, nogil=True)(fn) if njit else fn


def _inline(fn):
    """A small kernel compiled into each caller (no call and no array reference counting
    per configuration: the per-configuration helpers of the batch kernels)."""
    return njit(inline="always", cache=True, fastmath=False, nogil=True)(fn) if njit else fn


@_inline
def _mul44(A, B, out):
    for i in range(4):
        for j in range(4):
            s = 0.0
            for k in range(4):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@_inline
def _link(a, alpha, d, theta, out):
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    out[0, 0] = ct
    out[0, 1] = -st
    out[0, 2] = 0.0
    out[0, 3] = a
    out[1, 0] = st * ca
    out[1, 1] = ct * ca
    out[1, 2] = -sa
    out[1, 3] = -sa * d
    out[2, 0] = st * sa
    out[2, 1] = ct * sa
    out[2, 2] = ca
    out[2, 3] = ca * d
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@_jit
def fk_jac_batch(a, alpha, d0, th0, offs, pris, boom, q, delta, phi, ddq, dpq, T_out, J_out):
    """T (N,4,4) and J (N,6,n) for N configurations, deflection inserted after ``boom``."""
    N, n = q.shape
    T = np.empty((4, 4))
    tmp = np.empty((4, 4))
    L = np.empty((4, 4))
    D = np.zeros((4, 4))
    P = np.empty((n, 3))
    Z = np.empty((n, 3))
    R3 = np.empty((3, 3))  # allocated once: nothing per configuration
    p3p = np.empty(3)
    for c in range(N):
        for i in range(4):
            for j in range(4):
                T[i, j] = 1.0 if i == j else 0.0
        for i in range(n):
            v = q[c, i] + offs[i]
            if pris[i]:
                _link(a[i], alpha[i], d0[i] + v, th0[i], L)
            else:
                _link(a[i], alpha[i], d0[i], th0[i] + v, L)
            if i == boom + 1:
                cp, sp = np.cos(phi[c]), np.sin(phi[c])
                D[0, 0] = 1.0
                D[1, 1] = cp
                D[1, 2] = sp
                D[2, 1] = -sp
                D[2, 2] = cp
                D[1, 3] = delta[c]
                D[3, 3] = 1.0
                _mul44(T, D, tmp)
                T[:, :] = tmp
            _mul44(T, L, tmp)
            T[:, :] = tmp
            for k in range(3):
                P[i, k] = T[k, 3]
                Z[i, k] = T[k, 2]
            if i == boom:
                R3[:, :] = T[:3, :3]
                for k in range(3):
                    p3p[k] = T[k, 3] + T[k, 1] * delta[c]
        T_out[c, :, :] = T
        pe = P[n - 1]
        for j in range(n):
            lx, ly, lz = pe[0] - P[j, 0], pe[1] - P[j, 1], pe[2] - P[j, 2]
            zx, zy, zz = Z[j, 0], Z[j, 1], Z[j, 2]
            if pris[j]:
                J_out[c, 0, j], J_out[c, 1, j], J_out[c, 2, j] = zx, zy, zz
                J_out[c, 3, j], J_out[c, 4, j], J_out[c, 5, j] = 0.0, 0.0, 0.0
            else:
                J_out[c, 0, j] = zy * lz - zz * ly
                J_out[c, 1, j] = zz * lx - zx * lz
                J_out[c, 2, j] = zx * ly - zy * lx
                J_out[c, 3, j], J_out[c, 4, j], J_out[c, 5, j] = zx, zy, zz
            dd, dp = ddq[c, j], dpq[c, j]
            if dd != 0.0 or dp != 0.0:
                wx, wy, wz = -R3[0, 0] * dp, -R3[1, 0] * dp, -R3[2, 0] * dp
                mx, my, mz = pe[0] - p3p[0], pe[1] - p3p[1], pe[2] - p3p[2]
                J_out[c, 0, j] += R3[0, 1] * dd + wy * mz - wz * my
                J_out[c, 1, j] += R3[1, 1] * dd + wz * mx - wx * mz
                J_out[c, 2, j] += R3[2, 1] * dd + wx * my - wy * mx
                J_out[c, 3, j] += wx
                J_out[c, 4, j] += wy
                J_out[c, 5, j] += wz


@_inline
def _fk_chain(a, alpha, d0, th0, offs, pris, boom, qc, delta_c, phi_c, T, tmp, L, D):
    """T (4, 4) ← the deflected chain's pose at one configuration ``qc`` (n,)."""
    n = qc.shape[0]
    for i in range(4):
        for j in range(4):
            T[i, j] = 1.0 if i == j else 0.0
    for i in range(n):
        v = qc[i] + offs[i]
        if pris[i]:
            _link(a[i], alpha[i], d0[i] + v, th0[i], L)
        else:
            _link(a[i], alpha[i], d0[i], th0[i] + v, L)
        if i == boom + 1:
            cp, sp = np.cos(phi_c), np.sin(phi_c)
            D[0, 0] = 1.0
            D[1, 1] = cp
            D[1, 2] = sp
            D[2, 1] = -sp
            D[2, 2] = cp
            D[1, 3] = delta_c
            D[3, 3] = 1.0
            _mul44(T, D, tmp)
            T[:, :] = tmp
        _mul44(T, L, tmp)
        T[:, :] = tmp


@_jit
def _chain_buffers():
    """The pose, a scratch product, a link and a deflection matrix for ``_fk_chain``."""
    return np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)), np.zeros((4, 4))


@_jit
def fk_batch(a, alpha, d0, th0, offs, pris, boom, q, delta, phi, T_out):
    """T (N,4,4) alone: ``fk_jac_batch``'s pose, the same operations, without the Jacobian."""
    T, tmp, L, D = _chain_buffers()
    for c in range(q.shape[0]):
        _fk_chain(a, alpha, d0, th0, offs, pris, boom, q[c], delta[c], phi[c], T, tmp, L, D)
        T_out[c, :, :] = T


@_jit
def fk_batch_pre(a, alpha, d0, th0, offs, pris, boom, q, delta, phi, pre, per, live, T_out):
    """T_out[c] = pre[c // per] · fk_batch's T[c]: the poses already in another frame
    (the sim's task frame; the product a plain loop, not BLAS: equal to ``pre @ T`` to rounding);
    NaN where ``live[c // per]`` is False (a retired trial of the sim: nothing computed)."""
    T, tmp, L, D = _chain_buffers()
    for c in range(q.shape[0]):
        if not live[c // per]:
            T_out[c, :, :] = np.nan
            continue
        _fk_chain(a, alpha, d0, th0, offs, pris, boom, q[c], delta[c], phi[c], T, tmp, L, D)
        _mul44(pre[c // per], T, T_out[c])


@_jit
def damped_solve(J, v, damping, threshold):
    """q̇ = Jᵀ(JJᵀ + λ²I)⁻¹ v with the same λ law as ``rate.damped_pinv``."""
    m = J.shape[0]
    A = J @ J.T
    ev = np.linalg.eigvalsh(A)
    smin = np.sqrt(max(ev[0], 0.0))
    ratio = min(smin / threshold, 1.0)
    lam2 = damping * damping * (1.0 - ratio * ratio)
    for i in range(m):
        A[i, i] += lam2
    x = np.linalg.solve(A, v)
    return J.T @ x


def robot_arrays(robot):
    """The MDH table as the contiguous arrays the kernels take."""
    return (np.ascontiguousarray(robot.a), np.ascontiguousarray(robot.alpha), np.ascontiguousarray(robot.d),
            np.ascontiguousarray(robot.theta), np.ascontiguousarray(robot.offsets),
            np.ascontiguousarray(robot.prismatic.astype(np.bool_)), int(robot.boom_joint))


def _pjit(fn):
    return njit(cache=True, nogil=True, parallel=True)(fn) if njit else fn


if njit:
    from numba import prange
else:  # pragma: no cover
    prange = range


@_pjit
def fk_jac_batch_parallel(a, alpha, d0, th0, offs, pris, boom, q, delta, phi, ddq, dpq, T_out, J_out, chunk):
    """``fk_jac_batch`` split into chunks over the machine's cores (same numbers)."""
    N = q.shape[0]
    nchunks = (N + chunk - 1) // chunk
    for k in prange(nchunks):
        lo = k * chunk
        hi = min(N, lo + chunk)
        fk_jac_batch(a, alpha, d0, th0, offs, pris, boom, q[lo:hi], delta[lo:hi], phi[lo:hi], ddq[lo:hi],
                     dpq[lo:hi], T_out[lo:hi], J_out[lo:hi])
