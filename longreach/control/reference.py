"""Reference paths in the task frame and the geometry of a trial (board, start pose).

A path is a polyline followed at constant speed along its arc length, with sharp
corners (the paper's 10 cm square: "includes sharp corners that can induce large
tracking errors"). ``BatchPath`` holds B paths with the same number of vertices and
evaluates them together: ``at(t)`` with t (B, k) → positions and velocities (B, k, 3).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..kinematics import fk_frames
from ..kinematics.fast import _jit, damped_solve
from ..kinematics.fast import njit as _has_numba
from ..kinematics.rotation import board_frame, rot_log  # noqa: F401  board_frame: control's name for it


def square_points(size_m: float, center=(0.0, 0.0, 0.0), laps: int = 1) -> np.ndarray:
    """Corners of a square in the task x-y plane, from (−s/2, −s/2): +x, +y, −x, −y; closed."""
    if not size_m > 0:
        raise ConfigError(f"square size must be > 0 m, not {size_m}")
    c = np.asarray(center, float)
    h = size_m / 2
    lap = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]])
    pts = np.concatenate([np.tile(lap, (int(laps), 1)), lap[:1]])
    return pts + c


def densify(points: np.ndarray, n: int = 200) -> np.ndarray:
    """``n`` points evenly spaced along a closed or open polyline (for a reference file)."""
    P = np.asarray(points, float)
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0, cum[-1], n, endpoint=np.allclose(P[0], P[-1]) is False)
    return np.stack([np.interp(s, cum, P[:, i]) for i in range(3)], axis=1)


class BatchPath:
    """B polylines (B, M, 3) in the task frame, each followed at its own speed (B,)."""

    def __init__(self, points, speed_m_s):
        P = np.asarray(points, float)
        if P.ndim == 2:
            P = P[None]
        self.points = P
        self.speed = np.broadcast_to(np.asarray(speed_m_s, float), (P.shape[0],)).copy()
        if np.any(self.speed <= 0):
            raise ConfigError("path speed must be > 0")
        seg = np.linalg.norm(np.diff(P, axis=1), axis=2)  # (B, M-1)
        self.cum = np.concatenate([np.zeros((P.shape[0], 1)), np.cumsum(seg, axis=1)], axis=1)
        self.length = self.cum[:, -1]
        self.duration = self.length / self.speed
        with np.errstate(invalid="ignore", divide="ignore"):
            self.dirs = np.where(seg[..., None] > 0, np.diff(P, axis=1) / seg[..., None], 0.0)
        self._rows = np.arange(P.shape[0])

    @classmethod
    def stack(cls, paths: list["BatchPath"]) -> "BatchPath":
        M = {p.points.shape[1] for p in paths}
        if len(M) != 1:
            raise ConfigError("paths run together need the same number of vertices")
        return cls(np.concatenate([p.points for p in paths]), np.concatenate([p.speed for p in paths]))

    @property
    def start(self) -> np.ndarray:
        return self.points[:, 0]

    def at(self, t):
        """Reference position and velocity at path time t (B,) or (B, k); held at the ends."""
        t = np.asarray(t, float)
        squeeze = t.ndim == 1
        t2 = t[:, None] if squeeze else t
        if _path_at is not None and t2.shape[0] == len(self.speed):  # compiled: the same arithmetic
            p = np.empty(t2.shape + (3,))
            v = np.empty(t2.shape + (3,))
            _path_at(self.points, self.cum, self.dirs, self.speed, self.duration, np.ascontiguousarray(t2), p, v)
            return (p[:, 0], v[:, 0]) if squeeze else (p, v)
        s = np.clip(t2, 0.0, self.duration[:, None]) * self.speed[:, None]  # (B, k)
        nseg = self.dirs.shape[1]
        idx = (self.cum[:, None, 1:-1] <= s[..., None]).sum(-1)  # segment index (B, k)
        idx = np.minimum(idx, nseg - 1)
        rows = self._rows[:, None]
        s0 = self.cum[rows, idx]
        p0 = self.points[rows, idx]
        d = self.dirs[rows, idx]
        p = p0 + d * (s - s0)[..., None]
        moving = (t2 >= 0) & (t2 < self.duration[:, None])
        v = np.where(moving[..., None], d * self.speed[:, None, None], 0.0)
        if squeeze:
            return p[:, 0], v[:, 0]
        return p, v


def _path_at_loops(points, cum, dirs, speed, duration, t, p, v):
    """``BatchPath.at`` as loops (per element the numpy path's operations, in its order)."""
    B, k = t.shape
    nseg = dirs.shape[1]
    for b in range(B):
        for j in range(k):
            tt = t[b, j]
            s = min(max(tt, 0.0), duration[b]) * speed[b]
            idx = 0
            for m in range(1, cum.shape[1] - 1):
                if cum[b, m] <= s:
                    idx += 1
            idx = min(idx, nseg - 1)
            ds = s - cum[b, idx]
            moving = tt >= 0.0 and tt < duration[b]
            for i in range(3):
                p[b, j, i] = points[b, idx, i] + dirs[b, idx, i] * ds
                v[b, j, i] = dirs[b, idx, i] * speed[b] if moving else 0.0


_path_at = _jit(_path_at_loops) if _has_numba else None


def solve_ik(arm, q0, T_target, iterations: int = 40, tol_m: float = 1e-7):
    """Configurations (B, n) whose deflection-corrected pose (per ``arm``) reaches T_target (B, 4, 4).

    Resolved-rate iterations with the damped pseudoinverse from ``q0``; returns (q, residual_m).
    """
    q = np.array(np.atleast_2d(q0), float)
    T_target = np.broadcast_to(T_target, (len(q), 4, 4))
    res = np.full(len(q), np.inf)
    for _ in range(iterations):
        T, J = arm.fk_and_jacobian(q)
        e_p = T_target[:, :3, 3] - T[:, :3, 3]
        e_w = rot_log(T_target[:, :3, :3] @ T[:, :3, :3].swapaxes(-1, -2))
        res = np.linalg.norm(e_p, axis=1)
        if np.all(res < tol_m) and np.all(np.abs(e_w) < 1e-7):
            break
        tw = np.concatenate([e_p, e_w], axis=1)
        for b in range(len(q)):
            q[b] += damped_solve(np.ascontiguousarray(J[b]), np.ascontiguousarray(tw[b]), 1e-3, 1e-2)
        q = arm.robot.clip(q)
    return q, res


def plan_square(arm, pitch_rad, d3_m, wrist_rad, standoff_m: float, size_m: float):
    """Where a square trial happens, from what the controller believes (``arm``).

    The square is centred on the end-effector at the condition's configuration
    (θ1 = 0, θ2 = pitch, d3 = length, the wrist turning the camera to the board); the
    board faces the camera at ``standoff_m``. Returns (q_center, q_start, T_base_task,
    R_task_ee, corners in the task frame (5, 3)) for B conditions.
    """
    robot = arm.robot
    pitch = np.atleast_1d(np.asarray(pitch_rad, float))
    d3 = np.broadcast_to(np.asarray(d3_m, float), pitch.shape)
    B = len(pitch)
    qc = np.zeros((B, robot.n_joints))
    qc[:, robot.boom_joint - 1] = pitch
    qc[:, robot.boom_joint] = d3
    qc[:, robot.boom_joint + 1:] = np.asarray(wrist_rad, float)
    robot.check_limits(qc)
    T, _ = arm.fk_and_jacobian(qc)
    boom_axis = fk_frames(robot, qc)[:, robot.boom_joint, :3, 2]
    T_bt = board_frame(T, boom_axis, standoff_m)
    corners = square_points(size_m, (0.0, 0.0, -standoff_m))
    R_te = T_bt[:, :3, :3].swapaxes(-1, -2) @ T[:, :3, :3]
    target = T.copy()
    target[:, :3, 3] = (T_bt[:, :3, :3] @ corners[0] + T_bt[:, :3, 3])
    with np.errstate(over="ignore", invalid="ignore"):  # a corner metres away: the residual, not a warning
        qs, res = solve_ik(arm, qc, target)
    if np.any(~(res <= 1e-5)):
        raise ConfigError(f"cannot reach the square's start corner (IK residual {res.max() * 1e3:.2f} mm) "
                          f"at pitch {np.degrees(pitch[np.argmax(res)]):.1f} deg, d3 {d3[np.argmax(res)]:.3f} m")
    return qc, qs, T_bt, R_te, corners
