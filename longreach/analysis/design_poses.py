"""Pose plans: the joint configurations and payloads that best separate rival models on the robot.

The same criterion as for deflections (``analysis.design``: refit-aware T-optimal expected
ΔBIC, greedy, soft maximin over the ordered pairs), on pose data: a condition is a
configuration (pitch θ2, boom d3, yaw and wrist at 0) with a payload, and each yields three
readings — the mocap tip's x, y, z in the base frame, as ``experiments.poses`` predicts
them (the deflection-corrected kinematics). Pitch is what a single cantilever test lacks:
gravity terms scale with cos θ2, pre-curvature and a datum offset do not, so the boom
pointing up and level tells a shoulder spring from a curved boom.

Limits: the robot's d3 and θ2 ranges (pitches every ``PITCH_STEP_DEG`` within them up to
75° unless given), payloads 0 … the data's largest (20 N when the data carry none), and at each
configuration no more load than bends the boom (by the best rival) past the data's largest
deflection/length ratio (at least 2 %) or, pointing up, past half the buckling load. The plan
file is a pose design table (``pose_id``, the joint columns, ``load_n``): ``simulate poses
--at`` fills it from a truth, ``measure-poses --plan`` drives the robot there.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError, FitError
from ..physics.arm import Arm
from ..physics.model import BoomModel
from .design_deflection import Limits, candidate_grid, robot_limits
from .design_rivals import Rival, noise_estimate, planning_start
from .design_search import RivalPlan, criterion_name, plan_from_rivals, smallest_n
from .diagnose import DELTA_BIC
from .measurements import Measurements

log = logging.getLogger(__name__)

PITCH_STEP_DEG = 15.0
# the boom on end (90°) bends under nothing a shoulder spring or EI would show, carries the largest axial
# load, and the simulated robot's tip hunted there (12 cm standard deviation at d3 = 3 m): not by default
MAX_DEFAULT_PITCH_DEG = 75.0
POSE_GRID_LENGTHS = 12
POSE_GRID_LOAD_STEPS = 2  # payloads 0, ½ and all of the allowed load


def pose_limits_for(robot, data: Measurements | None = None, pitches_deg=None, max_load_n=None,
                    max_deflection_ratio=None) -> Limits:
    """The design space of a pose plan: cantilever lengths and pitches from the robot, loads from the data."""
    lo, hi, plo, phi = robot_limits(robot)
    if pitches_deg is None:
        first = math.ceil(plo / PITCH_STEP_DEG) * PITCH_STEP_DEG
        pitches_deg = tuple(float(p) for p in np.arange(first, min(phi, MAX_DEFAULT_PITCH_DEG) + 1e-9,
                                                         PITCH_STEP_DEG))
    data_load, data_ratio = 0.0, 0.0
    if data is not None and data.poses is not None and len(data):
        p = data.poses
        data_load = float(np.nanmax(p.load_n))
        with np.errstate(all="ignore"):
            ratio = np.abs(p.measured_deflection()) / p.free_length_m
        data_ratio = float(np.nanmax(ratio)) if np.isfinite(ratio).any() else 0.0
    lim = Limits(lo, hi, (data_load if data_load > 0 else 20.0) if max_load_n is None else float(max_load_n),
                 max(data_ratio, 0.02) if max_deflection_ratio is None else float(max_deflection_ratio),
                 pitches_deg=tuple(float(p) for p in pitches_deg), min_pitch_deg=plo, max_pitch_deg=phi)
    lim.check()
    return lim


def pose_grid(robot, model: BoomModel, limits: Limits, n_lengths: int = POSE_GRID_LENGTHS,
              n_loads: int = POSE_GRID_LOAD_STEPS) -> pd.DataFrame:
    """Candidate poses: the deflection grid's (length, load, pitch) as configurations (yaw, wrist 0)."""
    from ..experiments.poses import joint_columns

    g = candidate_grid(model, limits, n_lengths, n_loads)
    q = np.zeros((len(g), robot.n_joints))
    q[:, robot.boom_joint - 1] = np.radians(g["pitch_deg"].to_numpy(float))
    q[:, robot.boom_joint] = np.round(g["length_m"].to_numpy(float) + robot.boom_length_offset_m, 6)
    inside = np.all((q >= robot.lower - 1e-12) & (q <= robot.upper + 1e-12), axis=1)
    df = pd.DataFrame(q[inside], columns=joint_columns(robot))
    df["load_n"] = g["load_n"].to_numpy(float)[inside]
    df.insert(0, "pose_id", np.arange(len(df)))
    return df


def pose_predictor(robot, design: pd.DataFrame):
    """predict(model) → the tip positions (G × 3, base frame) of ``design``'s poses."""
    from ..experiments.poses import PoseKinematics, joint_columns

    q = design[joint_columns(robot)].to_numpy(float)
    load = design["load_n"].to_numpy(float)
    kin = PoseKinematics(robot, q)

    def predict(model: BoomModel) -> np.ndarray:
        delta, phi = Arm(robot, model).deflection(q, load)
        return kin.tip(delta, phi)

    return predict


@dataclass(kw_only=True)
class PosePlan(RivalPlan):
    """The proposed poses, the rivals, and the expected ΔBIC as poses are added."""

    design: pd.DataFrame  # pose_id, joint columns, load_n (the plan file)
    points: pd.DataFrame  # pitch_deg, d3_m, load_n, expected_delta_bic (for the table)
    predicted: dict  # rival name → tip positions (N × 3) at the planned poses
    sigma_m: float
    noise_source: str

    @property
    def conditions(self) -> pd.DataFrame:
        return self.design.copy()

    def to_dict(self) -> dict:
        return {"kind": "poses", "n": len(self.design), "noise_m": self.sigma_m, "noise_source": self.noise_source,
                "rivals": [{"name": r.name, "effects": r.effects, "bic": r.bic,
                            "delta_bic": r.bic - self.rivals[0].bic, "params": r.fit.effect_params()}
                           for r in self.rivals],
                **self.outcome_dict(len(self.design)),
                "points": [{c: float(v) for c, v in row.items()} for _, row in self.points.iterrows()]}


def plan_poses(data: Measurements, start: BoomModel, n: int, limits: Limits, between: list[str] | None = None,
               refit: bool = True, threshold: float = DELTA_BIC, posterior: bool = True) -> PosePlan:
    """The next ``n`` poses within ``limits`` that best separate the rivals fitted to pose ``data``."""
    if data.kind != "poses" or data.poses is None:
        raise ConfigError(f"{data.source}: a pose plan needs pose measurements; these are {data.what} data")
    robot = data.poses.robot
    n, rivals, _ = planning_start(n, limits, data, start, between, threshold, robot.boom_length_offset_m)
    sigma, source = noise_estimate(data, rivals[0].fit)
    if not sigma > 0:
        raise FitError("the data fit the best model exactly: no noise to plan against")
    grid = pose_grid(robot, rivals[0].fit.model, limits)
    if len(grid) < n:
        raise ConfigError(f"--n {n}: only {len(grid)} distinct admissible poses on the planning grid")
    chosen, curve, _, now, preds, rivals, pairs = plan_from_rivals(
        data, rivals, grid, sigma, n, refit=refit, target=threshold, predict=pose_predictor(robot, grid),
        posterior=posterior)
    design = grid.iloc[chosen[:n]].reset_index(drop=True)
    design["pose_id"] = np.arange(n)
    from ..experiments.poses import joint_columns

    cols = joint_columns(robot)
    points = pd.DataFrame({"pitch_deg": np.degrees(design[cols[robot.boom_joint - 1]].to_numpy(float)),
                           "d3_m": design[cols[robot.boom_joint]].to_numpy(float),
                           "load_n": design["load_n"].to_numpy(float), "expected_delta_bic": curve[:n]})
    n_needed = smallest_n(curve, now, threshold)
    log.info("pose design: %d rivals, σ = %.3g m, worst-pair ΔBIC %.1f now → %.1f after %d poses", len(rivals),
             sigma, now, curve[n - 1], n)
    predicted = {r.name: np.asarray(p)[chosen[:n]] for r, p in zip(rivals, preds)}
    return PosePlan(design=design, points=points, predicted=predicted, rivals=rivals, sigma_m=sigma, noise_source=source,
                    limits=limits, curve=curve, n_needed=n_needed, delta_bic_now=now, pair_curves=pairs, target=threshold,
                    criterion=criterion_name(refit, posterior))


def read_pose_plan(path, robot) -> pd.DataFrame:
    """A pose plan (a pose design table: the joint columns, optional load_n), checked: a table (not a
    TOML design), not empty, numbers, within the robot's joint limits, loads ≥ 0, no pose twice."""
    from ..experiments.poses import joint_columns, load_design

    path = Path(path)
    if path.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise DataError(f"{path}: a pose plan is a table (.csv or .parquet; longreach design --out)")
    df = load_design(path, robot)
    cols = joint_columns(robot)
    bad = np.flatnonzero(df["load_n"].to_numpy(float) < 0)
    if bad.size:
        raise DataError(f"{path}: row {bad[0] + 1}, column 'load_n' = {df['load_n'].iloc[bad[0]]:g}: "
                        "load must be ≥ 0")
    key = df[cols + ["load_n"]].round(6)
    dup = key.duplicated(keep="first").to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        first = int(np.flatnonzero((key == key.iloc[i]).all(axis=1).to_numpy())[0])
        raise DataError(f"{path}: row {i + 1} repeats the pose of row {first + 1}; a plan lists each pose once")
    return df
