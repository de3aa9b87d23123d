"""Static pose measurements: joint readings and the motion-capture tip position.

The robot-level counterpart of the cantilever test: the arm is parked at static
configurations across the workspace (pitch, length, wrist, payload) and the mocap
tip position is recorded. The model's prediction is the deflection-corrected
forward kinematics T'(q) = T_0^3 · T_def(δ, φ) · T_3'^6 (SPEC §2, paper eq. 10) of
``physics.Arm``, so every boom effect — a user's included — acts through the
kinematics: δ moves the tip along the rigid boom frame's ŷ3 (the bending
direction), φ turns the wrist and the gripper beyond it.

Schema (one row per pose; CSV or parquet):

=================== ====== =====================================================
``pose_id``         int    optional (0, 1, … when absent)
one per joint       rad/m  named by the robot file's joints with their unit:
                           ``theta1_rad`` (or ``theta1_deg``) … ``d3_m`` …
                           (user-facing values, SPEC §2: θ2 = pitch, 0 horizontal)
``load_n``          N      payload hung at the tip (default 0)
``x_m, y_m, z_m``   m      measured tip (end-effector origin) position in the
                           robot base frame (mocap registered to the base)
=================== ====== =====================================================

Derived conditions for the reports: ``pitch_deg`` (θ2), ``length_m`` (= d3, the
boom coordinate of the grid; the free length is d3 − ``boom_length_offset_m``),
``load_n``.

A *design* says where to park the arm (``load_design``): a TOML ``[poses]`` table
(``pitches_deg``, ``lengths_m`` = d3, ``loads_n``, ``wrists`` = random wrist poses
per combination, ``yaw_deg`` = the range of θ1, ``seed``) or a table of joint values
used as it is.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError
from ..io import read_table, require_columns
from ..io.schema import load_checked
from ..io.tables import write_table
from ..io.tables import canonical_column
from ..kinematics import fk_frames
from ..physics.arm import Arm
from ..physics.model import BoomModel
from ..robot import Robot

XYZ = ["x_m", "y_m", "z_m"]

DEFAULT_PITCHES_DEG = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)
DEFAULT_LENGTHS_M = (0.6, 0.9, 1.2, 1.5, 1.8, 2.1)
DEFAULT_LOADS_N = (0.0, 2.0)
DEFAULT_WRISTS = 3
DEFAULT_YAW_DEG = 30.0
WRIST_RANGE_RAD = 0.6
NOISE_STREAM = 0x6E6F6973  # mocap noise: SeedSequence([seed, NOISE_STREAM])


def joint_columns(robot: Robot) -> list[str]:
    return [f"{n}_m" if p else f"{n}_rad" for n, p in zip(robot.joint_names, robot.prismatic)]


def pose_units(robot: Robot) -> dict[str, str]:
    units = {c: ("m" if c.endswith("_m") else "rad") for c in joint_columns(robot)}
    units.update({"load_n": "N", "x_m": "m", "y_m": "m", "z_m": "m", "pitch_deg": "deg", "length_m": "m"})
    return units


class PoseKinematics:
    """The deflection-corrected tip of fixed configurations as a function of (δ, φ) only.

    p = o3 + R03·(δ·ŷ + R_x(−φ)·p36): the rigid boom tip frame {3} (o3, R03) and the
    end-effector origin in the deflected frame {3'} (p36) are computed once, so a
    model is evaluated at every pose for the cost of its deflection (the fit calls
    this thousands of times). Identical to ``Arm(robot, model).tip_position`` (tested).
    """

    def __init__(self, robot: Robot, q: np.ndarray):
        q = np.atleast_2d(np.asarray(q, float))
        frames = fk_frames(robot, q)
        T03 = frames[:, robot.boom_joint]
        T06 = frames[:, -1]
        self.o3 = T03[:, :3, 3].copy()
        self.R03 = T03[:, :3, :3].copy()
        R30 = self.R03.swapaxes(-1, -2)
        self.p36 = (R30 @ (T06[:, :3, 3] - self.o3)[..., None])[..., 0]
        self.rigid_tip = T06[:, :3, 3].copy()

    @property
    def bending_direction(self) -> np.ndarray:
        """Unit vector (N, 3) along which δ moves the tip: the rigid boom frame's ŷ3 (down at θ2 = 0)."""
        return self.R03[:, :, 1]

    def tip(self, delta, phi) -> np.ndarray:
        c, s = np.cos(phi), np.sin(phi)
        p = self.p36
        local = np.stack([p[:, 0], delta + c * p[:, 1] + s * p[:, 2], -s * p[:, 1] + c * p[:, 2]], axis=-1)
        return self.o3 + (self.R03 @ local[..., None])[..., 0]


@dataclass
class PoseData:
    """Static poses: joint values (SI), payload and measured tip positions."""

    frame: pd.DataFrame
    robot: Robot
    source: str = ""
    _kin: PoseKinematics | None = field(default=None, repr=False, compare=False)

    @property
    def q(self) -> np.ndarray:
        return self.frame[joint_columns(self.robot)].to_numpy(float)

    @property
    def load_n(self) -> np.ndarray:
        return self.frame["load_n"].to_numpy(float)

    @property
    def measured(self) -> np.ndarray:
        return self.frame[XYZ].to_numpy(float)

    @property
    def length_m(self) -> np.ndarray:
        """The boom coordinate d3 of each pose (the grid's length)."""
        return self.frame["length_m"].to_numpy(float)

    @property
    def free_length_m(self) -> np.ndarray:
        """The cantilever (free) length L = d3 − boom_length_offset_m."""
        return np.asarray(self.robot.cantilever_length(self.length_m), float)

    @property
    def kinematics(self) -> PoseKinematics:
        if self._kin is None:
            self._kin = PoseKinematics(self.robot, self.q)
        return self._kin

    def __len__(self) -> int:
        return len(self.frame)

    def subset(self, mask) -> "PoseData":
        return PoseData(self.frame[np.asarray(mask)].reset_index(drop=True), self.robot, self.source)

    def deflection(self, model: BoomModel) -> tuple[np.ndarray, np.ndarray]:
        arm = Arm(self.robot, model)
        return arm.deflection(self.q, self.load_n)

    def tip(self, model: BoomModel) -> np.ndarray:
        """The model's tip position at every pose (N, 3), base frame."""
        delta, phi = self.deflection(model)
        return self.kinematics.tip(delta, phi)

    def predictor(self):
        """predict(model) → predicted tip positions, flattened like ``targets()``."""
        kin = self.kinematics
        q, load, robot = self.q, self.load_n, self.robot

        def predict(model: BoomModel) -> np.ndarray:
            delta, phi = Arm(robot, model).deflection(q, load)
            return kin.tip(delta, phi).ravel()

        return predict

    def targets(self) -> np.ndarray:
        return self.measured.ravel()

    def sigma(self):
        return None

    # -- per-pose numbers for the reports ------------------------------------------------
    def measured_deflection(self) -> np.ndarray:
        """How far the measured tip lies from the rigid kinematics' tip along the bending
        direction (m, positive = lower than rigid at θ2 = 0): the 'deflection' mocap sees."""
        kin = self.kinematics
        return np.einsum("ij,ij->i", self.measured - kin.rigid_tip, kin.bending_direction)

    def predicted_deflection(self, model: BoomModel) -> np.ndarray:
        """The model's tip displacement from the rigid tip along the bending direction (m)."""
        kin = self.kinematics
        return np.einsum("ij,ij->i", self.tip(model) - kin.rigid_tip, kin.bending_direction)

    def tip_error(self, model: BoomModel) -> np.ndarray:
        """|measured − model| per pose (m): the tip position error of the corrected kinematics."""
        return np.linalg.norm(self.measured - self.tip(model), axis=1)


def _add_conditions(df: pd.DataFrame, robot: Robot) -> pd.DataFrame:
    cols = joint_columns(robot)
    df["pitch_deg"] = np.degrees(df[cols[robot.boom_joint - 1]].to_numpy(float))
    df["length_m"] = df[cols[robot.boom_joint]].to_numpy(float)
    return df


def _restore_joint_names(df: pd.DataFrame, robot: Robot) -> pd.DataFrame:
    """``read_table`` knows lab words (``theta2`` is a pitch): give the joints their names back."""
    for name, pris in zip(robot.joint_names, robot.prismatic):
        for unit in (("m",) if pris else ("rad", "deg")):
            col = f"{name}_{unit}"
            canon = canonical_column(col)[0]
            if col not in df and canon != col and canon in df:
                df[col] = df[canon]
    return df


def _joint_frame(df: pd.DataFrame, path, robot: Robot, need_xyz: bool) -> pd.DataFrame:
    """Joint columns in SI (degrees converted), load_n defaulted, required columns checked."""
    df = _restore_joint_names(df, robot)
    for name, pris in zip(robot.joint_names, robot.prismatic):
        if not pris and f"{name}_rad" not in df and f"{name}_deg" in df:
            df[f"{name}_rad"] = np.radians(pd.to_numeric(df[f"{name}_deg"], errors="coerce"))
    if "load_n" not in df:
        df["load_n"] = 0.0
    need = {c: "joint reading (or <joint>_deg for a revolute joint)" for c in joint_columns(robot)}
    if need_xyz:
        need.update({c: "measured tip position (robot base frame)" for c in XYZ})
    need["load_n"] = "payload at the tip"
    require_columns(df, path, need)
    check = joint_columns(robot) + ["load_n"] + (XYZ if need_xyz else [])
    for c in check:
        vals = pd.to_numeric(df[c], errors="coerce")
        bad = ~np.isfinite(vals.to_numpy(float))
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise DataError(f"{path}: row {row + 1}, column '{c}': {df[c].iloc[row]!r} is not a number")
        df[c] = vals.astype(float)
    q = df[joint_columns(robot)].to_numpy(float)
    bad = (q < robot.lower - 1e-9) | (q > robot.upper + 1e-9)
    if bad.any():
        row, j = map(int, np.argwhere(bad)[0])
        raise DataError(f"{path}: row {row + 1}, column '{joint_columns(robot)[j]}' = {q[row, j]:.6g} is outside "
                        f"the robot's limits [{robot.lower[j]:.6g}, {robot.upper[j]:.6g}] ({robot.source or 'robot file'})")
    return df


def is_pose_table(columns, robot: Robot) -> bool:
    """True when ``columns`` hold every joint of ``robot`` (rad, deg or m) and x_m, y_m, z_m."""
    cols = set(columns) | set(_restore_joint_names(pd.DataFrame(columns=list(columns)), robot).columns)
    joints = all(f"{n}_m" in cols if p else (f"{n}_rad" in cols or f"{n}_deg" in cols)
                 for n, p in zip(robot.joint_names, robot.prismatic))
    return joints and set(XYZ) <= cols


def read_poses(path: str | os.PathLike, robot: Robot) -> PoseData:
    path = Path(path)
    df = _joint_frame(read_table(path), path, robot, need_xyz=True)
    if "pose_id" not in df:
        df["pose_id"] = np.arange(len(df))
    if len(df) == 0:
        raise DataError(f"{path}: no poses")
    return PoseData(_add_conditions(df.reset_index(drop=True), robot), robot, str(path))


def poses_from_frame(frame: pd.DataFrame, robot: Robot, source: str = "<table>") -> PoseData:
    """PoseData from an in-memory table with the schema's columns (e.g. ``simulate_poses`` output)."""
    df = _joint_frame(frame.copy().reset_index(drop=True), source, robot, need_xyz=True)
    if "pose_id" not in df:
        df["pose_id"] = np.arange(len(df))
    return PoseData(_add_conditions(df, robot), robot, source)


def pose_design(robot: Robot, pitches_deg=DEFAULT_PITCHES_DEG, lengths_m=DEFAULT_LENGTHS_M,
                loads_n=DEFAULT_LOADS_N, wrists: int = DEFAULT_WRISTS, seed: int = 0,
                yaw_deg: float = DEFAULT_YAW_DEG) -> pd.DataFrame:
    """Configurations across the workspace: pitch × length (d3) × payload × a few wrist poses.

    Why this design: the effects differ in how they grow with length (bending L³…L⁴,
    shoulder sag L², shear L, pre-curvature L² without cos θ2, offsets not at all), in
    load (an end-mass error acts like a load, pre-curvature does not) and in pitch
    (cos θ2 against pitch-free terms, sin θ2 for the beam-column); several wrist poses
    put the gripper's lever at different angles to the boom, so the tip rotation φ
    is seen as well as δ. Yaw (θ1 within ±``yaw_deg``) and wrist angles are random
    (seeded): they change no effect but make the poses a workspace survey.
    """
    rng = np.random.default_rng(seed)
    rows = []
    cols = joint_columns(robot)
    n = robot.n_joints
    wrist_j = list(range(robot.boom_joint + 1, n))
    for p in pitches_deg:
        for L in lengths_m:
            for load in loads_n:
                for _ in range(int(wrists)):
                    q = np.zeros(n)
                    q[0] = rng.uniform(-1.0, 1.0) * np.radians(yaw_deg)
                    q[robot.boom_joint - 1] = np.radians(p)
                    q[robot.boom_joint] = L
                    q[wrist_j] = rng.uniform(-WRIST_RANGE_RAD, WRIST_RANGE_RAD, len(wrist_j))
                    rows.append({**dict(zip(cols, q)), "load_n": float(load)})
    df = pd.DataFrame(rows, columns=cols + ["load_n"])
    if len(df) == 0:
        raise ConfigError("the pose design has no poses (an empty list of pitches, lengths, loads or wrists = 0)")
    robot.check_limits(df[cols].to_numpy())
    df.insert(0, "pose_id", np.arange(len(df)))
    return df


def _floats(section: dict, key: str, default, where: str) -> tuple:
    value = section.get(key, default)
    try:
        return tuple(float(v) for v in (value if isinstance(value, (list, tuple)) else [value]))
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: '{key}' must be a list of numbers, not {value!r}") from None


def load_design(path: str | os.PathLike | None, robot: Robot) -> pd.DataFrame:
    """Joint configurations (+ load_n) to measure: the default design, a TOML ``[poses]`` table
    or a table of joint values (CSV/parquet, the schema's joint columns and optional load_n)."""
    if path is None:
        return pose_design(robot)
    path = Path(path)
    if path.suffix.lower() == ".toml":
        data = load_checked(path, "design")
        sec = data.get("poses")
        if not isinstance(sec, dict):
            raise ConfigError(f"{path}: has no [poses] design table (pitches_deg, lengths_m, loads_n, wrists)")
        where = f"{path} [poses]"
        known = {"pitches_deg", "lengths_m", "loads_n", "wrists", "seed", "yaw_deg"}
        unknown = set(sec) - known
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)} (known: {', '.join(sorted(known))})")
        wrists, seed = sec.get("wrists", DEFAULT_WRISTS), sec.get("seed", 0)
        if not isinstance(wrists, int) or wrists < 1:
            raise ConfigError(f"{where}: 'wrists' must be a whole number ≥ 1, not {wrists!r}")
        if not isinstance(seed, int):
            raise ConfigError(f"{where}: 'seed' must be a whole number, not {seed!r}")
        try:
            return pose_design(robot, _floats(sec, "pitches_deg", DEFAULT_PITCHES_DEG, where),
                               _floats(sec, "lengths_m", DEFAULT_LENGTHS_M, where),
                               _floats(sec, "loads_n", DEFAULT_LOADS_N, where), wrists, seed,
                               _floats(sec, "yaw_deg", DEFAULT_YAW_DEG, where)[0])
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    df = _joint_frame(read_table(path), path, robot, need_xyz=False)
    if len(df) == 0:
        raise DataError(f"{path}: the design table has no rows")
    if "pose_id" not in df:
        df.insert(0, "pose_id", np.arange(len(df)))
    return df[["pose_id"] + joint_columns(robot) + ["load_n"]].reset_index(drop=True)


def simulate_poses(robot: Robot, truth: BoomModel, design: pd.DataFrame, noise_mm: float = 0.5,
                   seed: int = 0) -> pd.DataFrame:
    """Mocap tip positions of ``design`` on a robot whose boom follows ``truth``, with noise
    (Gaussian, ``noise_mm`` per coordinate, seeded)."""
    if truth.kind != "static":
        raise ConfigError("simulate poses needs a [static] truth model")
    if not noise_mm >= 0:
        raise ConfigError(f"noise must be ≥ 0 mm, not {noise_mm}")
    # a stream of its own: the design's random wrist poses come from default_rng(seed), and noise
    # drawn from the same stream would be correlated with the design
    rng = np.random.default_rng([int(seed), NOISE_STREAM])
    df = design.copy().reset_index(drop=True)
    q = df[joint_columns(robot)].to_numpy(float)
    tip = Arm(robot, truth).tip_position(q, df["load_n"].to_numpy(float))
    if not np.all(np.isfinite(tip)):
        raise ConfigError("the truth model gives non-finite tip positions on this design (beyond buckling? "
                          "check the lengths, loads and pitches)")
    tip = tip + rng.normal(0.0, noise_mm * 1e-3, tip.shape)
    for i, c in enumerate(XYZ):
        df[c] = tip[:, i]
    return _add_conditions(df, robot)


def write_poses(df: pd.DataFrame, path: str | os.PathLike, robot: Robot, provenance: dict | None = None) -> Path:
    """CSV or parquet (by suffix), atomically; parquet carries units and provenance."""
    path = Path(path)
    # the schema's columns only: pitch_deg and length_m are derived again on reading
    df = df[[c for c in ["pose_id"] + joint_columns(robot) + ["load_n"] + XYZ if c in df]
            + [c for c in df.columns if c not in ("pose_id", "pitch_deg", "length_m", "load_n", *XYZ,
                                                  *joint_columns(robot))]]
    return write_table(df, path, provenance, pose_units(robot))
