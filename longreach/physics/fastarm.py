"""The arm with compiled kernels: the 100 Hz control tick and big batches.

``FastArm(arm)`` tabulates the arm's boom model once (``DeflectionTable``) and
then evaluates deflection-corrected FK + Jacobian with the numba kernels of
``kinematics.fast``. Same numbers as ``Arm`` to well below a micrometre.
"""

from __future__ import annotations

import numpy as np

from ..kinematics.fast import damped_solve, fk_jac_batch, fk_jac_batch_parallel, robot_arrays
from .arm import Arm
from .table import DeflectionTable


class FastArm:
    def __init__(self, arm: Arm, load_n: float = 0.0, **table_options):
        self.arm = arm
        self.robot = arm.robot
        self._arr = robot_arrays(arm.robot)
        self.table = None
        if arm.model is not None:
            r = arm.robot
            p, b = arm.pitch, arm.boom
            opts = {"pitch_range": (min(r.lower[p], -0.1) - 0.05, max(r.upper[p], 0.1) + 0.05),
                    "length_range": (max(r.cantilever_length(r.lower[b]) - 0.05, 1e-3),
                                     r.cantilever_length(r.upper[b]) + 0.05)}
            opts.update(table_options)
            self.table = DeflectionTable(arm.model, load_n=load_n, **opts)
        n = self.robot.n_joints
        self._T1 = np.empty((1, 4, 4))
        self._J1 = np.empty((1, 6, n))

    def deflection_terms(self, q):
        q = np.atleast_2d(np.asarray(q, dtype=float))
        N, n = q.shape
        dd = np.zeros((N, n))
        dp = np.zeros((N, n))
        if self.table is None:
            z = np.zeros(N)
            return z, z, dd, dp
        p, b = self.arm.pitch, self.arm.boom
        out = self.table.evaluate(q[:, p], q[:, b] - self.robot.boom_length_offset_m)
        dd[:, p], dd[:, b] = out[:, 0, 1], out[:, 0, 2]
        dp[:, p], dp[:, b] = out[:, 1, 1], out[:, 1, 2]
        return out[:, 0, 0].copy(), out[:, 1, 0].copy(), dd, dp

    def fk_and_jacobian(self, q, out=None):
        """Batched T (N,4,4), J (N,6,n) for q (N,n). ``out=(T, J)``: written into those
        (C-contiguous float64) arrays block by block, so the peak memory is the outputs and
        a few MB (the deflection terms of one block), not 1.3× the outputs."""
        q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
        if out is not None:
            return self._fk_and_jacobian_into(q, *out)
        delta, phi, dd, dp = self.deflection_terms(q)
        T = np.empty((q.shape[0], 4, 4))
        J = np.empty((q.shape[0], 6, q.shape[1]))
        if q.shape[0] >= 4096:
            fk_jac_batch_parallel(*self._arr, q, delta, phi, dd, dp, T, J, 2048)
        else:
            fk_jac_batch(*self._arr, q, delta, phi, dd, dp, T, J)
        return T, J

    def _fk_and_jacobian_into(self, q, T, J, block: int = 16384):
        N, n = q.shape
        for arr, shape in ((T, (N, 4, 4)), (J, (N, 6, n))):
            if not (isinstance(arr, np.ndarray) and arr.shape == shape and arr.dtype == np.float64
                    and arr.flags.c_contiguous and arr.flags.writeable):
                raise ValueError(f"out: arrays of shape {(N, 4, 4)} and {(N, 6, n)}, C-contiguous float64")
        for lo in range(0, N, block):
            hi = min(N, lo + block)
            delta, phi, dd, dp = self.deflection_terms(q[lo:hi])
            if hi - lo >= 4096:
                fk_jac_batch_parallel(*self._arr, q[lo:hi], delta, phi, dd, dp, T[lo:hi], J[lo:hi], 2048)
            else:
                fk_jac_batch(*self._arr, q[lo:hi], delta, phi, dd, dp, T[lo:hi], J[lo:hi])
        return T, J

    def tick(self, q, v_task, damping: float = 1e-3, threshold: float = 1e-2):
        """One resolved-rate step for one configuration: (tip position, q̇) for a
        task-space velocity v_task (3 = position, 6 = position + angular)."""
        q2 = np.ascontiguousarray(np.asarray(q, dtype=float).reshape(1, -1))
        delta, phi, dd, dp = self.deflection_terms(q2)
        fk_jac_batch(*self._arr, q2, delta, phi, dd, dp, self._T1, self._J1)
        v = np.asarray(v_task, dtype=float)
        J = np.ascontiguousarray(self._J1[0, : v.size])
        return self._T1[0, :3, 3].copy(), damped_solve(J, v, damping, threshold)
