"""End-effector pose from AprilTags (paper §IV-D): fuse several tags, filter with SLERP.

Quaternions are ``kinematics.rotation``'s (x, y, z, w), arrays with leading batch axes.
This is the toolkit's one pose filter: the trial loop fuses the driver's per-tag poses
(``Sensors.tag_poses``) and filters them here, for every backend alike. A tag that was not seen
is NaN in its pose; fusion averages the tags that were (positions mean, quaternions
sign-aligned mean, renormalised: exact for one tag, the chordal mean for close ones).
The temporal filter moves the estimate a fraction ``alpha`` of the way to each new
fused measurement — lerp for position, SLERP for orientation.
"""

from __future__ import annotations

import numpy as np

from ..kinematics.rotation_kernels import fuse_tags_batch
from ..kinematics.rotation import IDENTITY_QUAT, matrix_from_quat, quat_from_matrix, quat_mean, slerp


def fuse_tags(poses) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fuse per-tag estimates (…, K, 4, 4), NaN = not seen → (p (…, 3), quat (…, 4), n_seen (…))."""
    poses = np.asarray(poses, float)
    if poses.ndim == 4:  # a batch (B, K, 4, 4): the compiled kernel, the same numbers bit for bit
        B = poses.shape[0]
        p, qs, n = np.empty((B, 3)), np.empty((B, 4)), np.empty(B, np.int64)
        fuse_tags_batch(np.ascontiguousarray(poses), p, qs, n)
        return p, qs, n
    seen = np.isfinite(poses[..., 0, 0])
    n = seen.sum(-1)
    w = seen[..., None].astype(float)
    P = np.where(seen[..., None], poses[..., :3, 3], 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = (P * w).sum(-2) / n[..., None]
    Q = quat_from_matrix(np.where(seen[..., None, None], poses[..., :3, :3], np.eye(3)))
    qs = quat_mean(Q, w[..., 0])
    p = np.where(n[..., None] > 0, p, np.nan)
    qs = np.where(n[..., None] > 0, qs, np.nan)
    return p, qs, n


class PoseFilter:
    """Temporal filter of the fused end-effector pose for B trials (lerp + SLERP)."""

    def __init__(self, batch: int, alpha: float = 0.5):
        if not 0 < alpha <= 1:
            raise ValueError("alpha must be in (0, 1]")
        self.alpha = float(alpha)
        self.p = np.full((batch, 3), np.nan)
        self.q = np.full((batch, 4), np.nan)
        self.t = np.full(batch, -np.inf)  # capture time of the last measurement used
        self._T = None

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.p[:, 0])

    def reset(self, mask=None) -> None:
        m = slice(None) if mask is None else mask
        self.p[m] = np.nan
        self.q[m] = np.nan
        self.t[m] = -np.inf
        self._T = None

    def update(self, p, q, seen, t) -> None:
        """Blend in the fused measurement where ``seen`` (B,) — the first one is taken as it is."""
        seen = np.asarray(seen, bool)
        first = seen & ~self.valid
        blend = seen & self.valid
        self.p[first] = p[first]
        self.q[first] = q[first]
        if blend.any():
            a = self.alpha
            self.p[blend] = self.p[blend] + a * (p[blend] - self.p[blend])
            self.q[blend] = slerp(self.q[blend], q[blend], a)
        self.t = np.where(seen, t, self.t)
        self._T = None

    def matrix(self) -> np.ndarray:
        """The filtered poses (B, 4, 4) (identity rotation where there is none yet)."""
        if self._T is not None:
            return self._T
        T = np.tile(np.eye(4), (len(self.p), 1, 1))
        T[:, :3, :3] = matrix_from_quat(np.where(np.isfinite(self.q), self.q, IDENTITY_QUAT))
        T[:, :3, 3] = self.p
        self._T = T
        return T


class KinematicFusion:
    """The camera's end-effector position fused with the model's forward kinematics.

    The camera sees the true tip, but late (exposure, detection, transport: tens of
    ms), at 30 Hz, noisily, and with the boom's vibration on it; the model's FK of the
    joint readings is immediate and smooth but wrong by whatever the model misses. A
    complementary filter takes each from where it is good: in the task frame,

        p̂(t) = R_btᵀ·p_FK(q(t)) + o,   o ← o + g·(p_cam(t_c) − R_btᵀ·p_FK(q(t_c)) − o)

    where t_c is the camera's capture time (the joint readings at that instant come
    from a short history, so the latency is compensated exactly for everything the
    model explains), g = 1 − exp(−Δt/τ) per frame, and the first frame sets o. The
    offset o absorbs the board's unknown position and the model's slowly varying
    error; vibration faster than 1/τ is averaged out of it, so the servo does not
    chase (and feed) the boom's first mode. The better the model, the less o has to
    change along a path and the better p̂ is between camera updates.

    What the camera saw beyond p̂ at its last frame, ``dynamic`` = p_cam(t_c) − p̂(t_c),
    is the tip's dynamic deflection (the first mode), which the servo can damp.
    """

    def __init__(self, batch: int, tau_s: float, history: int = 64):
        if not tau_s > 0:
            raise ValueError("tau_s must be > 0")
        self.tau = float(tau_s)
        self.offset = np.full((batch, 3), np.nan)
        self.dynamic = np.zeros((batch, 3))
        self.t_last = np.full(batch, np.nan)
        self._t: list[float] = []
        self._q: list[np.ndarray] = []
        self._history = int(history)

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.offset[:, 0])

    def record(self, t: float, q) -> None:
        """Joint readings (B, n) used by the kinematics at controller time t."""
        self._t.append(float(t))
        self._q.append(np.array(q, float))
        if len(self._t) > self._history:
            del self._t[0], self._q[0]

    def q_at(self, t: float) -> np.ndarray:
        """Joint readings at time t, linearly interpolated in the history (held at its ends)."""
        ts = self._t
        if len(ts) == 1 or t <= ts[0]:
            return self._q[0]
        if t >= ts[-1]:
            return self._q[-1]
        k = int(np.searchsorted(ts, t))
        a = (t - ts[k - 1]) / max(ts[k] - ts[k - 1], 1e-12)
        return self._q[k - 1] + a * (self._q[k] - self._q[k - 1])

    def update(self, p_cam, seen, t_c: float, p_fk_task_at_capture) -> None:
        """Blend in camera positions (task frame) where ``seen``; ``p_fk_task_at_capture`` is
        R_btᵀ·p_FK(q(t_c)) (B, 3)."""
        seen = np.asarray(seen, bool) & np.isfinite(np.asarray(p_cam)[:, 0])
        meas = np.asarray(p_cam, float) - np.asarray(p_fk_task_at_capture, float)
        first = seen & ~self.valid
        blend = seen & self.valid
        self.offset[first] = meas[first]
        if blend.any():
            dt = np.clip(t_c - self.t_last[blend], 0.0, None)
            g = (1.0 - np.exp(-dt / self.tau))[:, None]
            self.offset[blend] += g * (meas[blend] - self.offset[blend])
        self.dynamic[seen] = meas[seen] - self.offset[seen]
        self.t_last = np.where(seen, t_c, self.t_last)

    def estimate(self, p_fk_task_now) -> np.ndarray:
        """p̂ (B, 3) in the task frame (NaN where no camera frame was seen yet)."""
        return np.asarray(p_fk_task_now, float) + self.offset
