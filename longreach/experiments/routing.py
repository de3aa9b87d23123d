"""Cable routing (paper section VII): a demonstrated primitive replayed at each hook.

Hooks: each hook's AprilTag pose in the robot base frame (position and a
roll-pitch-yaw orientation). The primitive (x, y, z in the hook-tag frame, e.g.
the authors' ``CLIVE_TRAJ_SMOOTH.csv``) is mapped into the base frame for each
hook; inverse kinematics of the deflection-corrected arm gives the pitch θ2 and
boom length d3 there, ``pick_speed`` on the error map gives s*, and the primitive
is timed at s*. Success at a hook: the executed path passes within the capture
radius of the capture point (where the cable wraps the hook; by default the
primitive's point nearest the tag) and never strays further than the clearance
from the demonstrated path (no collision with the hook or wall).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DataError
from ..io import load_toml, read_table
from ..io.schema import validate
from ..kinematics import resolved_rate
from ..kinematics.rotation import rotation_rpy
from ..physics.arm import Arm


@dataclass
class Hook:
    """A hook: its tag's pose in the base frame and the success criteria."""

    name: str
    position_m: np.ndarray
    rpy_deg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    capture_radius_m: float = 0.025
    clearance_m: float = 0.04

    @property
    def rotation(self) -> np.ndarray:
        return rotation_rpy(*np.radians(self.rpy_deg))

    def to_base(self, points_tag: np.ndarray) -> np.ndarray:
        return np.asarray(points_tag) @ self.rotation.T + self.position_m


def load_hooks(path: str | os.PathLike) -> list[Hook]:
    """Hooks from TOML (``[[hook]]`` tables) or CSV (name, x_m, y_m, z_m, roll_deg, pitch_deg, yaw_deg)."""
    path = Path(path)
    if path.suffix.lower() == ".toml":
        data = load_toml(path)
        rows = data.get("hook")
        if not rows:
            raise ConfigError(f"{path}: no [[hook]] tables")
        validate("hooks", data, path)
    else:
        rows = read_table(path).to_dict(orient="records")
    hooks = []
    for i, r in enumerate(rows):
        try:
            pos = np.array(r["position_m"] if "position_m" in r else [r["x_m"], r["y_m"], r["z_m"]], dtype=float)
            rpy = np.array(r.get("rpy_deg", [r.get("roll_deg", 0.0), r.get("pitch_deg_tag", 0.0), r.get("yaw_deg", 0.0)]),
                           dtype=float)
        except KeyError as exc:
            raise ConfigError(f"{path}: hook {i + 1} lacks {exc} (give position_m = [x, y, z] or x_m, y_m, z_m)") from None
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ConfigError(f"{path}: hook {i + 1} position must be three finite numbers")
        hooks.append(Hook(str(r.get("name", i + 1)), pos, rpy, float(r.get("capture_radius_mm", 25.0)) / 1e3,
                          float(r.get("clearance_mm", 40.0)) / 1e3))
    return hooks


def load_primitive(path: str | os.PathLike) -> np.ndarray:
    """A demonstrated path (N, 3) in the hook-tag frame, repeated points removed."""
    df = read_table(path)
    cols = [c for c in ("x", "y", "z") if c in df] or [c for c in ("x_m", "y_m", "z_m") if c in df]
    if len(cols) != 3:
        raise DataError(f"{path}: needs columns x, y, z (m, hook-tag frame); has {', '.join(df.columns)}")
    pts = df[cols].to_numpy(float)
    if not np.all(np.isfinite(pts)):
        raise DataError(f"{path}: NaN in the primitive")
    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
    pts = pts[keep]
    if len(pts) < 2:
        raise DataError(f"{path}: the primitive has fewer than two distinct points")
    return pts


def time_path(points: np.ndarray, speed_m_s: float, dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Resample a path at constant speed: times (K,) and positions (K, 3)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    if speed_m_s <= 0:
        raise ConfigError("speed must be positive")
    T = s[-1] / speed_m_s
    t = np.arange(0.0, T + dt, dt)
    st = np.clip(t * speed_m_s, 0, s[-1])
    return t, np.column_stack([np.interp(st, s, points[:, i]) for i in range(3)])


def inverse_kinematics(arm: Arm, target_m: np.ndarray, q0: np.ndarray, iterations: int = 200,
                       tol_m: float = 1e-5) -> np.ndarray:
    """Joint values putting the deflection-corrected tip at ``target_m`` (wrist held at q0's)."""
    q = np.asarray(q0, dtype=float).copy()
    robot = arm.robot
    mask = np.zeros(robot.n_joints, bool)
    mask[: robot.boom_joint + 1] = True  # base and boom place the wrist; the wrist keeps its pose
    for _ in range(iterations):
        T, J = arm.fk_and_jacobian(q)
        err = target_m - T[:3, 3]
        if np.linalg.norm(err) < tol_m:
            break
        dq = np.zeros_like(q)
        dq[mask] = resolved_rate(J[:3][:, mask], err, damping=0.05)
        q = robot.clip(q + dq)
    else:
        raise ConfigError(f"the hook at {np.round(target_m, 3).tolist()} m is out of reach")
    return q


def capture_point(primitive: np.ndarray) -> np.ndarray:
    """Where the cable wraps the hook: the primitive's point nearest the hook's tag."""
    return primitive[int(np.argmin(np.linalg.norm(primitive, axis=1)))]


# ---- planning and running ---------------------------------------------------------------

def hook_frame(hook: Hook) -> np.ndarray:
    """The hook tag's pose T_base_tag (4×4)."""
    T = np.eye(4)
    T[:3, :3] = hook.rotation
    T[:3, 3] = hook.position_m
    return T


def hook_configuration_pose(arm, hook: Hook, point_tag: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Joint values putting the end-effector at ``point_tag`` (tag frame) with the camera on the tag.

    The end-effector holds the tag's orientation (its z axis, the camera's, along the
    tag's z), as in the grid's task frame; the deflection-corrected arm of ``arm``.
    """
    from ..control.reference import solve_ik

    T_bt = hook_frame(hook)
    target = T_bt.copy()
    target[:3, 3] = T_bt[:3, :3] @ point_tag + T_bt[:3, 3]
    q0 = np.asarray(q0, float).copy()
    q0[0] = np.arctan2(target[1, 3], target[0, 3])  # face the target: IK then only refines
    q, res = solve_ik(arm, q0, target[None], iterations=80)
    if res[0] > 1e-4:
        raise ConfigError(f"hook {hook.name}: the primitive's point {np.round(point_tag, 3).tolist()} (tag frame) "
                          f"is out of reach with the camera on the tag (IK residual {res[0] * 1e3:.1f} mm)")
    return q[0]


@dataclass
class HookResult:
    """One row of the paper's Table I, and what the run showed."""

    hook: str
    pitch_deg: float
    length_m: float
    speed_mm_s: float | None
    predicted_e_m: float | None
    measured_e_m: float | None = None
    capture_miss_m: float | None = None
    max_deviation_m: float | None = None
    success: bool = False
    status: str = "not run"
    reason: str = ""
    limited_by: str = ""

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class RouteInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``route``: ``results`` and ``trials`` as far as they went, ``n_ended`` of
    them whole (a hook running then is the last trial, failed with reason ``INTERRUPTED``)."""

    def __init__(self, results: list, trials: list, n_ended: int):
        super().__init__()
        self.results, self.trials, self.n_ended = results, trials, n_ended


def route(hooks: list[Hook], primitive: np.ndarray, emap, max_error_m: float, arm, backend: str = "sim",
          robot=None, backend_options: dict | None = None, seed: int = 0, gains=None, timing=None,
          q_home=None, extrapolate: bool = False):
    """Route a cable through ``hooks``: pick s* per hook from ``emap`` and replay the primitive.

    ``arm`` is what the controller believes (FastArm/Arm). One driver runs the hooks in
    order; each trial's reset phase is the transit from the previous hook. Returns
    ([HookResult], [TrialResult]).
    """
    from ..control.reference import BatchPath
    from ..control.trial import INTERRUPTED, TrialPlan, TrialsInterrupted, TrialTiming
    from ..drivers.base import open_robot
    from .speed import pick_speed

    robot = robot or arm.robot
    q0 = np.asarray(q_home if q_home is not None else _home(robot), float)
    cap = capture_point(primitive)
    results: list[HookResult] = []
    plans = []
    for hook in hooks:
        q_hook = hook_configuration_pose(arm, hook, cap, q0)
        pitch = float(np.degrees(q_hook[robot.boom_joint - 1]))
        d3 = float(q_hook[robot.boom_joint])
        pick = pick_speed(emap, pitch, d3, max_error_m, extrapolate=extrapolate)
        res = HookResult(hook.name, pitch, d3, pick.speed_mm_s, pick.predicted_e_m, limited_by=pick.limited_by)
        results.append(res)
        if not pick.safe:
            res.status, res.reason = "skipped", f"no measured speed keeps e ≤ {max_error_m * 1e3:g} mm here"
            continue
        q_start = hook_configuration_pose(arm, hook, primitive[0], q_hook)
        plans.append((res, hook, TrialPlan(f"hook_{hook.name}", q_start, hook_frame(hook),
                                           BatchPath(primitive, pick.speed_mm_s / 1000.0), np.eye(3),
                                           seed + len(plans))))
    trials = []
    if plans:
        timing = timing or TrialTiming()
        options = dict(backend_options or {})
        with open_robot(backend, robot, **options) as driver:
            try:
                _run_hooks(driver, plans, trials, arm, gains, timing, primitive, cap)
            except TrialsInterrupted as exc:  # Ctrl-C: the robot stopped; the hooks that ended are kept
                trials.append(exc.results[0])
                plans[len(trials) - 1][0].status = "failed"
                plans[len(trials) - 1][0].reason = INTERRUPTED
                raise RouteInterrupted(results, trials, len(trials) - 1) from None
            except KeyboardInterrupt:  # between two hooks
                raise RouteInterrupted(results, trials, len(trials)) from None
    return results, trials


def _run_hooks(driver, plans, trials, arm, gains, timing, primitive, cap) -> None:
    """Run each planned hook on ``driver`` in turn, appending its trial to ``trials``."""
    from ..control.trial import run_trials
    from .tube import nearest_reference

    for res, hook, plan in plans:
        out = run_trials(driver, [plan], arm, gains, timing)[0]
        trials.append(out)
        res.status, res.reason = out.status, out.reason
        pts = out.samples[["x_m", "y_m", "z_m"]].to_numpy(float) if len(out.samples) else np.zeros((0, 3))
        if out.status != "ok" or len(pts) < 10:
            res.success = False
            continue
        ref = _dense(primitive)
        dist, _ = nearest_reference(pts, ref)
        res.measured_e_m = float(np.percentile(dist, 95))
        res.max_deviation_m = float(dist.max())
        res.capture_miss_m = float(np.linalg.norm(pts - cap, axis=1).min())
        res.success = bool(res.capture_miss_m <= hook.capture_radius_m and res.max_deviation_m <= hook.clearance_m)
        if not res.success:
            res.reason = (f"missed the capture region by {res.capture_miss_m * 1e3:.1f} mm"
                          if res.capture_miss_m > hook.capture_radius_m else
                          f"strayed {res.max_deviation_m * 1e3:.1f} mm from the demonstrated path "
                          f"(clearance {hook.clearance_m * 1e3:.0f} mm)")


def _home(robot) -> np.ndarray:
    q = np.zeros(robot.n_joints)
    q[robot.boom_joint - 1] = np.radians(20.0)
    q[robot.boom_joint] = 1.2
    return q  # wrist neutral: the camera looks along the boom, at the wall in front


def _dense(points: np.ndarray, spacing_m: float = 0.001) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    n = max(int(s[-1] / spacing_m), 2)
    st = np.linspace(0, s[-1], n)
    return np.column_stack([np.interp(st, s, points[:, i]) for i in range(3)])


def primitive_tag_layout(primitive: np.ndarray, margin_m: float = 0.05, spacing_m: float = 0.06) -> list[list[float]]:
    """Tag centres (tag frame x, y) on a grid spanning the primitive.

    The wrist camera sees a disc of radius ≈ distance · tan(FOV/2) on the board: about
    9 cm where the primitive passes 13 cm from the hook's tag, so tags must sit closer
    than that everywhere along the path or the camera loses the board.
    """
    lo = primitive[:, :2].min(axis=0) - margin_m
    hi = primitive[:, :2].max(axis=0) + margin_m
    xs = np.linspace(lo[0], hi[0], max(int(np.ceil((hi[0] - lo[0]) / spacing_m)) + 1, 2))
    ys = np.linspace(lo[1], hi[1], max(int(np.ceil((hi[1] - lo[1]) / spacing_m)) + 1, 2))
    return [[float(x), float(y)] for x in xs for y in ys]
