"""Speed selection from the error map (paper eq. 12, Table I).

s* is the largest speed such that e(θ2, d3, s) ≤ ē for *every* speed from the
slowest measured one up to s*: conservative when e is not monotone in speed (a
dip at a faster speed is never jumped to). For fixed θ2 and d3 the trilinear map
is piecewise linear in s between measured speeds, so s* is found exactly: the
first crossing of ē, or the fastest measured speed when e stays below ē (the map
is not extrapolated in speed). When even the slowest speed exceeds ē there is no
safe speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError
from ..io import read_table
from ..io.schema import load_checked
from .error_map import ErrorMap


@dataclass
class SpeedPick:
    pitch_deg: float
    length_m: float
    max_error_m: float
    speed_mm_s: float | None          # None: no measured speed is safe
    predicted_e_m: float | None
    limited_by: str                   # "error" (e reaches ē), "grid" (fastest measured), "none" (unsafe)
    e_slowest_m: float

    @property
    def safe(self) -> bool:
        return self.speed_mm_s is not None

    def as_dict(self) -> dict:
        return {"pitch_deg": self.pitch_deg, "length_m": self.length_m, "max_error_m": self.max_error_m,
                "speed_mm_s": self.speed_mm_s, "predicted_e_m": self.predicted_e_m,
                "limited_by": self.limited_by, "e_slowest_m": self.e_slowest_m, "safe": self.safe}


def pick_speed(emap: ErrorMap, pitch_deg: float, length_m: float, max_error_m: float,
               extrapolate: bool = False) -> SpeedPick:
    """The largest safe speed s* (mm/s) at one configuration."""
    if not np.isfinite(max_error_m) or max_error_m <= 0:
        raise DataError(f"the error threshold must be a positive number of metres (got {max_error_m})")
    s = emap.speed_mm_s
    e = np.atleast_1d(emap(np.full(len(s), pitch_deg), np.full(len(s), length_m), s, extrapolate=extrapolate))
    return pick_on_curve(s, e, pitch_deg, length_m, max_error_m)


def pick_on_curve(s, e, pitch_deg: float, length_m: float, max_error_m: float) -> SpeedPick:
    """s* on a curve e(s) known at the speeds ``s`` (increasing), linear between them."""
    s, e = np.asarray(s, float), np.asarray(e, float)
    common = dict(pitch_deg=float(pitch_deg), length_m=float(length_m), max_error_m=float(max_error_m),
                  e_slowest_m=float(e[0]))
    if e[0] > max_error_m:
        return SpeedPick(speed_mm_s=None, predicted_e_m=None, limited_by="none", **common)
    for k in range(len(s) - 1):
        if e[k + 1] > max_error_m:
            frac = (max_error_m - e[k]) / (e[k + 1] - e[k])
            star = s[k] + frac * (s[k + 1] - s[k])
            return SpeedPick(speed_mm_s=float(star), predicted_e_m=float(max_error_m), limited_by="error", **common)
    return SpeedPick(speed_mm_s=float(s[-1]), predicted_e_m=float(e[-1]), limited_by="grid", **common)


_HOOK_ALIASES = {"theta2_deg": "pitch_deg", "theta_2_deg": "pitch_deg", "d3_m": "length_m",
                 "name": "hook", "id": "hook"}


def read_hooks(path: str | Path) -> pd.DataFrame:
    """Hooks with a pitch and a length: CSV/parquet (``hook, pitch_deg, length_m``;
    lab headers such as ``Pitch (deg)`` and ``theta2_deg``/``d3_m`` accepted) or TOML
    (``[[hooks]]`` tables with ``name``, ``pitch_deg``, ``length_m``)."""
    path = Path(path)
    if path.suffix.lower() == ".toml":
        doc = load_checked(path, "speed_hooks")
        rows = doc.get("hooks")
        if not isinstance(rows, list) or not rows:
            raise DataError(f"{path}: expected [[hooks]] tables with name, pitch_deg, length_m")
        df = pd.DataFrame(rows)
    else:
        df = read_table(path)
    df = df.rename(columns={k: v for k, v in _HOOK_ALIASES.items() if k in df.columns and v not in df.columns})
    for col in ("pitch_deg", "length_m"):
        if col not in df.columns:
            raise DataError(f"{path}: hooks need a '{col}' column/key; found {', '.join(map(str, df.columns))}")
        vals = pd.to_numeric(df[col], errors="coerce")
        if vals.isna().any():
            row = int(np.flatnonzero(vals.isna().to_numpy())[0])
            raise DataError(f"{path}: hook {row + 1}: {col} = '{df[col].iloc[row]}' is not a number")
        df[col] = vals.astype(float)
    if "hook" not in df.columns:
        df["hook"] = [str(i + 1) for i in range(len(df))]
    df["hook"] = df["hook"].astype(str)
    return df


def pick_speeds(emap: ErrorMap, hooks: pd.DataFrame, max_error_m: float, extrapolate: bool = False) -> pd.DataFrame:
    """A Table I style table: hook, θ2, d3, s*, predicted e (and why s* stops)."""
    rows = []
    for h in hooks.to_dict("records"):
        pick = pick_speed(emap, h["pitch_deg"], h["length_m"], max_error_m, extrapolate=extrapolate)
        rows.append({"hook": h["hook"], **pick.as_dict()})
    return pd.DataFrame(rows)


def path_speed_limit(arm, q: np.ndarray, task_frame: np.ndarray, points: np.ndarray) -> tuple[float, int]:
    """The fastest speed (mm/s) at which the tip can follow ``points`` (a polyline in the
    task frame) from configuration ``q`` within the robot's joint velocity limits, and
    the joint that sets it.

    The tip moves at speed s along each side with the end-effector orientation held, so
    the joint rates solve J(q) q̇ = (s·û, 0) (resolved rate, paper eq. 2); q̇ scales
    with s, so the limit is s = min over sides and joints of v_max,j / |q̇_j(û)|. A
    task speed beyond it cannot be commanded (the spool and the joints saturate and
    the trial would be a standstill, not a measurement).
    """
    robot = arm.robot
    q = np.atleast_2d(np.asarray(q, float))
    _, J = arm.fk_and_jacobian(q)
    J = J[0]
    pts = np.asarray(points, float)
    sides = np.diff(pts, axis=0)
    norms = np.linalg.norm(sides, axis=1)
    sides = sides[norms > 1e-12] / norms[norms > 1e-12, None]
    best, joint = np.inf, -1
    R = np.asarray(task_frame, float)[:3, :3]
    for u in np.unique(np.round(sides, 9), axis=0):
        twist = np.r_[R @ u, 0.0, 0.0, 0.0]          # 1 m/s along the side, no rotation
        qdot = np.linalg.lstsq(J, twist, rcond=None)[0]
        with np.errstate(divide="ignore"):
            ratio = np.where(np.abs(qdot) > 1e-12, robot.velocity / np.abs(qdot), np.inf)
        j = int(np.argmin(ratio))
        if ratio[j] < best:
            best, joint = float(ratio[j]), j
    return best * 1000.0, joint


def check_path_speed(arm, q: np.ndarray, task_frame: np.ndarray, points: np.ndarray, speed_mm_s: float,
                     where: str = "") -> None:
    """Refuse a task speed that needs a joint faster than its velocity limit (names the joint and the limit)."""
    from ..errors import ConfigError

    limit, j = path_speed_limit(arm, q, task_frame, points)
    if speed_mm_s > limit:
        robot = arm.robot
        unit, scale = ("m/s", 1.0) if robot.prismatic[j] else ("deg/s", 180 / np.pi)
        raise ConfigError(f"{where}speed {speed_mm_s:g} mm/s is beyond what the robot can do here: it needs joint "
                          f"{robot.joint_names[j]} faster than its velocity limit {robot.velocity[j] * scale:g} {unit} "
                          f"([limits] velocity in {robot.source or 'the robot description'}); the fastest this "
                          f"path allows is {limit:.0f} mm/s")


MIN_SPEED_MM_S = 1.0  # slower, a 10 cm square takes over 6 min a lap: a speed in m/s written as mm/s


def check_slowest(speed_mm_s: float, where: str) -> None:
    """Refuse a task speed below :data:`MIN_SPEED_MM_S` before anything runs: 0.05 (m/s meant)
    as mm/s ran a simulated lap of 2 h, and the command seemed to hang."""
    from ..errors import ConfigError

    if speed_mm_s < MIN_SPEED_MM_S:
        raise ConfigError(f"{where} {speed_mm_s:g} mm/s is slower than {MIN_SPEED_MM_S:g} mm/s (a lap of hours); "
                          "a speed in m/s? give mm/s")


def check_grid_speeds(spec, robot_file=None, model_file=None) -> None:
    """Refuse a grid whose fastest speed needs a joint beyond its velocity limit at any
    of its configurations (checked before any trial runs, with what the controller believes)."""
    from ..physics.arm import Arm
    from ..physics.fastarm import FastArm
    from ..robot import Robot
    from .grid import Trial, controller_model, plans_for

    check_slowest(min(spec.axes["speed_mm_s"]), f"{spec.source}: [grid] speed_mm_s")
    robot = Robot.load(robot_file)
    arm = FastArm(Arm(robot, controller_model(robot, str(model_file) if model_file else None)))
    fastest = max(spec.axes["speed_mm_s"])
    trials = [Trial(f"speed_check_{i}", p, L, fastest, 0, 0)
              for i, (p, L) in enumerate((p, L) for p in spec.axes["pitch_deg"] for L in spec.axes["length_m"])]
    for t, plan in zip(trials, plans_for(spec, arm, trials)):
        check_path_speed(arm, plan.q_start, plan.task_frame, plan.path.points[0], fastest,
                         where=f"{spec.source}: [grid] speed_mm_s at pitch {t.pitch_deg:g}°, length {t.length_m:g} m: ")

