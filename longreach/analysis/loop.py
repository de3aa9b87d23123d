"""The whole loop at the task level: a hidden effect found from the robot's own poses.

What a user of the real robot does, as one function (``run_loop``) over the same
library calls the commands make:

1. ``run-grid`` with the model the controller believes (the robot file's boom, or a
   start calibration) on a robot that really is ``truth`` → the *before* run;
2. ``tube-report`` / ``build-map`` → the before error map (where the task error is large);
3. ``simulate poses`` on the same robot (joint readings + mocap tip, base frame);
4. ``diagnose`` the poses, starting from the controller's model → the missing effect(s),
   saved as a calibration;
5. ``run-grid --model`` that calibration → the *after* run and map;
6. ``compare-maps BEFORE AFTER`` → the ratio per condition, and the acceptance:
   where the effect matters (``Region``) the median task error falls at least
   ``min_reduction``× and no condition anywhere is worse by more than its run-to-run
   spread.

Every intermediate file is written in ``out`` (the same files the commands write), so
each step can be inspected or repeated by hand (docs/loop.md).

Where the effect matters: the long boom at low pitch — by default pitch ≤ 30° and
d3 ≥ 1.5 m (``Region``; on the paper's grid the 0° row at 1.5 and 1.8 m). Shoulder
compliance and an end-mass error bend the boom in proportion to cos θ2 and grow as
L² … L³, so that is where a model without them misplaces the tip by 3–6 cm
(``static_shift`` gives the numbers for any pair of models) and where that error
outweighs what the robot's dynamics add anyway. At 45° the tip is still misplaced by
3–5 cm, but the first mode, softened toward the vertical, adds as much again and the
correction lowers e there by 1.1–1.5× only (docs/loop.md has the numbers for both
regions); at short lengths and near vertical the model error is a few mm.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError
from ..experiments import trials as trials_io
from ..experiments.error_map import ErrorMap, compare_maps
from ..experiments.grid import GridSpec, controller_model, run_grid
from ..experiments.poses import load_design as load_pose_design, poses_from_frame, simulate_poses, write_poses
from ..experiments.tube import METRIC_TEXT, TubeReport, evaluate_run, read_for_tubes
from ..io import provenance, write_parquet
from ..io.files import MARKER, atomic_path, dir_marker, mark_dir
from ..physics.arm import Arm
from ..physics.model import BoomModel, load_static_model, save_model
from ..robot import Robot
from .diagnose import Diagnosis, diagnose
from .save import save_calibration
from .measurements import measurements_from_poses, read_measurements

log = logging.getLogger(__name__)

MIN_REDUCTION = 1.5


@dataclass(frozen=True)
class Region:
    """The conditions where the effect matters: pitch ≤ ``max_pitch_deg`` and d3 ≥ ``min_length_m``."""

    max_pitch_deg: float = 30.0
    min_length_m: float = 1.5

    def mask(self, table: pd.DataFrame) -> np.ndarray:
        p = table["pitch_deg"].to_numpy(float)
        L = table["length_m"].to_numpy(float)
        return (p <= self.max_pitch_deg + 1e-9) & (L >= self.min_length_m - 1e-9)

    def describe(self) -> str:
        return f"pitch ≤ {self.max_pitch_deg:g}°, d3 ≥ {self.min_length_m:g} m"


def static_shift(robot: Robot, before: BoomModel, after: BoomModel, spec: GridSpec) -> pd.DataFrame:
    """How far the two models place the tip apart (m) at each (pitch, length) of the grid's
    squares (θ1 = 0, the grid's wrist): the static error the effect causes there."""
    rows = []
    wrist = np.radians(spec.path["wrist_deg"])
    for p in spec.axes["pitch_deg"]:
        for L in spec.axes["length_m"]:
            q = np.zeros(robot.n_joints)
            q[robot.boom_joint - 1], q[robot.boom_joint] = math.radians(p), L
            q[robot.boom_joint + 1:] = wrist
            d = Arm(robot, after).tip_position(q) - Arm(robot, before).tip_position(q)
            rows.append({"pitch_deg": p, "length_m": L, "shift_m": float(np.linalg.norm(d))})
    return pd.DataFrame(rows)


def acceptance(comparison: pd.DataFrame, region: Region = Region(), min_reduction: float = MIN_REDUCTION) -> dict:
    """The loop's acceptance on a ``compare_maps`` table.

    ``reduction_x`` = median e before / median e after over the region's conditions;
    passed when it is ≥ ``min_reduction`` and no condition of the whole grid is worse
    after by more than its run-to-run spread (``worse_than_spread``).
    """
    m = region.mask(comparison)
    if not m.any():
        raise ConfigError(f"no condition of the grid lies where the effect matters ({region.describe()})")
    sub = comparison[m]
    med_b, med_a = float(sub["e_before_m"].median()), float(sub["e_after_m"].median())
    red = med_b / med_a if med_a > 0 else math.inf
    worse = comparison[comparison["worse_than_spread"]]
    out = {
        "region": region.describe(), "n_region": int(m.sum()),
        "median_before_m": med_b, "median_after_m": med_a, "reduction_x": red,
        "median_ratio_region": float(sub["ratio"].median()),
        "min_reduction_x": min_reduction, "reduction_ok": bool(red >= min_reduction),
        "median_before_all_m": float(comparison["e_before_m"].median()),
        "median_after_all_m": float(comparison["e_after_m"].median()),
        "n_worse_than_spread": int(len(worse)),
        "worse_than_spread": worse[["pitch_deg", "length_m", "speed_mm_s", "e_before_m", "e_after_m",
                                    "spread_m"]].to_dict("records"),
        "worst_ratio": float(comparison["ratio"].max()),
    }
    out["passed"] = bool(out["reduction_ok"] and out["n_worse_than_spread"] == 0)
    return out


def oracle_verdict(acc: dict, oracle: dict) -> dict:
    """Compare the corrected model's reduction with the oracle's: the same grid run with the true model.

    The oracle's reduction is the most any calibration can achieve on this robot and grid;
    when it is below the target, the target is not reachable at all (the effect is too small
    against what the dynamics add anyway), and the corrected model's shortfall is not a
    failure of the diagnosis. Returns ``oracle_reduction``, ``reachable``, ``of_oracle``
    (the corrected reduction over the oracle's) and ``verdict`` (one sentence).
    """
    red, orc, target = acc["reduction_x"], oracle["reduction_x"], acc["min_reduction_x"]
    reachable = bool(orc >= target)
    of_oracle = red / orc if orc > 0 and math.isfinite(orc) else math.nan
    if not reachable:
        verdict = (f"not reachable: even the true model lowers the median task error only {orc:.2f}× where the "
                   f"effect matters (target {target:g}×); the effect is too small against the dynamics' error "
                   f"there (the corrected model: {red:.2f}×)")
    elif acc["reduction_ok"]:
        verdict = f"reached: {red:.2f}× of the true model's {orc:.2f}× (target {target:g}×)"
    else:
        verdict = (f"reachable but not reached: the corrected model lowers the error {red:.2f}×, the true model "
                   f"{orc:.2f}× (target {target:g}×): the diagnosed calibration misses part of the effect")
    return {"oracle_reduction": orc, "oracle_median_after_m": oracle["median_after_m"], "reachable": reachable,
            "of_oracle": of_oracle, "verdict": verdict}


def with_run_spread(comparison: pd.DataFrame, before: ErrorMap, repeat: ErrorMap) -> pd.DataFrame:
    """Add the run-to-run spread (|e| difference between two runs of the same model, other
    seeds) to a ``compare_maps`` table and judge ``worse_than_spread`` against the larger
    of it and the repetitions' spread."""
    out = comparison.copy()
    args = (out["pitch_deg"], out["length_m"], out["speed_mm_s"])
    run_spread = np.abs(np.asarray(before(*args, extrapolate=True)) - np.asarray(repeat(*args, extrapolate=True)))
    out["run_spread_m"] = run_spread
    out["spread_m"] = np.fmax(out["spread_m"].to_numpy(float), run_spread)
    out["worse_than_spread"] = (out["e_after_m"] - out["e_before_m"]) > np.nan_to_num(out["spread_m"].to_numpy(float))
    return out


def evaluate(run_dir: Path, metric: str = "point95") -> tuple[TubeReport, ErrorMap]:
    """tube-report + build-map of a run: the task tubes (written to RUN/tubes.parquet) and the map."""
    run_dir = Path(run_dir)
    trials, samples = read_for_tubes(run_dir, sample_references=False)
    refs = {rid: trials_io.read_reference(run_dir, rid) for rid in trials["reference_id"].unique() if rid}
    report = evaluate_run(trials, samples, refs, metric=metric)
    write_parquet(report.table(), run_dir / "tubes.parquet",
                  provenance=provenance([run_dir / trials_io.TRIALS_FILE], run=str(run_dir), metric=metric,
                                        metric_description=METRIC_TEXT[metric]),
                  units={"e_m": "m", "point95_m": "m", "tube95_m": "m", "radii_m": "m", "spread_m": "m"})
    emap = ErrorMap.from_table(report.conditions, metric=metric, source=str(run_dir / "tubes.parquet"))
    return report, emap


@dataclass
class LoopResult:
    """Everything the loop produced (files in ``out``) and its acceptance."""

    out: Path
    truth: str
    spec: str
    before_run: Path
    after_run: Path
    before_tubes: TubeReport
    after_tubes: TubeReport
    before_map: ErrorMap
    after_map: ErrorMap
    poses_file: Path
    diagnosis: Diagnosis
    calibration: Path
    comparison: pd.DataFrame
    region: Region
    acceptance: dict
    shift: pd.DataFrame
    wall_s: dict = field(default_factory=dict)
    plots: list = field(default_factory=list)

    def to_dict(self) -> dict:
        d = self.diagnosis
        params = d.to_dict()["params"]
        return {
            "out": str(self.out), "truth": self.truth, "spec": self.spec,
            "before_run": str(self.before_run), "after_run": str(self.after_run),
            "before_map": str(self.out / "before_map.parquet"), "after_map": str(self.out / "after_map.parquet"),
            "poses": str(self.poses_file), "calibration": str(self.calibration),
            "diagnosis": {"selected": d.selected, "rms_before_m": d.rms_before, "rms_after_m": d.rms_after,
                          "params": params, "warnings": d.warnings},
            "acceptance": self.acceptance,
            "oracle_reduction": self.acceptance.get("oracle_reduction"), "reachable": self.acceptance.get("reachable"),
            # the same numbers over the mid pitch as well (the first mode dominates there)
            "acceptance_pitch_le_45": acceptance(self.comparison, Region(45.0, self.region.min_length_m),
                                                 self.acceptance["min_reduction_x"]),
            "conditions": self.comparison.to_dict("records"),
            "static_shift": self.shift.to_dict("records"),
            "wall_s": self.wall_s, "plots": [str(p) for p in self.plots],
        }


def claim_loop_folder(out, resume: bool = False) -> Path:
    """Check that the loop may write ``out``: a new or empty folder, or (``resume``) a
    folder a loop made (its marker; a loop of older versions: its before/ RUN). A folder
    of the user's is never written into (a resume would replace its poses, maps …)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    if not out.is_dir() or not any(out.iterdir()):
        return out
    if not resume:
        raise ConfigError(f"--out {out}: already holds files; pass --resume to finish that loop, or choose another")
    marker = dir_marker(out)
    legacy = marker is None and trials_io.is_run_dir(out / "before")
    if not legacy and (marker is None or marker.get("kind") != "loop"):
        raise ConfigError(f"--out {out}: holds files but is not a folder the loop made (no {MARKER}); "
                          "nothing in it is touched: choose another --out")
    return out


def run_loop(truth, spec, out, robot_file=None, start_model=None, seed: int = 0, pose_design=None,
             noise_mm: float = 0.5, pose_seed: int = 0, metric: str = "point95", workers: int = 1,
             region: Region = Region(), min_reduction: float = MIN_REDUCTION, candidates=None,
             resume: bool = False, plots: bool = False, progress=None, repeat: bool = True,
             oracle: bool = True) -> LoopResult:
    """Run the loop (module docstring) for a robot that really is ``truth`` (a truth file).

    ``spec``: a grid spec (path or ``GridSpec``); ``start_model``: the calibration the
    controller believes at first (None = the robot file's boom); ``pose_design``: a pose
    design file (None = the default workspace survey); ``progress(step)`` is called
    with a short text before each step. ``resume`` finishes interrupted runs in ``out``.
    ``repeat`` runs the nominal grid a second time with the next seed: the difference
    between the two runs is the run-to-run spread the acceptance measures a worse
    condition against (the spread of one run's repetitions alone is smaller: they share
    the run's start configurations and model). ``oracle`` runs the grid once more with the
    controller believing the truth's own model (``oracle_verdict``: is the target reachable?).
    """
    from ..drivers.sim.truth import load_truth
    from ..resources import resolve

    out = Path(out)
    gs = spec if isinstance(spec, GridSpec) else GridSpec.load(spec)
    from ..experiments.speed import check_grid_speeds

    check_grid_speeds(gs, robot_file, start_model)  # as run-grid's command does: before the loop's folder is made
    robot = Robot.load(robot_file)
    believed = load_static_model(start_model) if start_model else controller_model(robot, None)
    truth = resolve(Path(truth), "experiments")  # a bare name may be a shipped truth
    true_robot = load_truth(truth)  # the sim's reading: missing tables are the default robot's
    design = load_pose_design(pose_design, robot)  # every input checked before anything is written
    claim_loop_folder(out, resume)
    out.mkdir(parents=True, exist_ok=True)
    mark_dir(out, "loop")
    step = _Steps(progress)
    # with two or more workers the grids that wait for nothing (the repeat, the oracle) run
    # beside the others on a process of their own, each grid on one process: the same grids,
    # seeds and files, the cores shared without splitting any grid (its fixed cost once)
    side = _SideGrids() if workers >= 2 and (repeat or oracle) else None
    w = 1 if side is not None else workers

    def grid_args(run_dir, model_file, run_seed):
        return dict(seed=run_seed, robot_file=robot_file, model_file=model_file, truth=truth, resume=resume,
                    workers=w)

    def grid(run_name, which, run_dir, model_file, run_seed=seed):
        """run-grid into ``run_dir``, then its tubes and map: (TubeReport, ErrorMap)."""
        step(f"run-grid {run_name}", lambda: run_grid(gs, run_dir, **grid_args(run_dir, model_file, run_seed)))
        return step(f"tube-report + build-map ({which})", lambda: evaluate(run_dir, metric))

    def beside(run_name, run_dir, model_file, run_seed=seed):
        """run-grid into ``run_dir`` on the side process, started now (without one: run by ``waited``)."""
        if side is None:
            return (run_name, model_file, run_seed)
        if progress is not None:
            progress(f"run-grid {run_name} (beside the others)")
        return side.submit(f"run-grid {run_name}", gs, run_dir, grid_args(run_dir, model_file, run_seed))

    def waited(handle, which, run_dir):
        """That grid's (TubeReport, ErrorMap), once it has run."""
        if side is None:
            run_name, model_file, run_seed = handle
            return grid(run_name, which, run_dir, model_file, run_seed)
        step.wall.update(side.result(handle))
        return step(f"tube-report + build-map ({which})", lambda: evaluate(run_dir, metric))

    before_run, after_run = out / "before", out / "after"
    try:
        if repeat:
            repeat_job = beside("(nominal model, next seed)", out / "repeat", start_model, seed + 1)
        if oracle:
            oracle_model = _write_oracle(out, true_robot, truth)
            oracle_job = beside("--model truth (the oracle)", out / "oracle", oracle_model)
        before_tubes, before_map = grid("(nominal model)", "before", before_run, start_model)
        before_map.save(out / "before_map.parquet", provenance=provenance([before_run / "tubes.parquet"]))
        repeat_map = waited(repeat_job, "repeat", out / "repeat")[1] if repeat else None
        poses_file, calibration = out / "poses.parquet", out / "corrected.toml"
        diag = _diagnose_poses(step, robot, true_robot, design, believed, truth, pose_design, poses_file,
                               calibration, noise_mm, pose_seed, candidates, resume)
        after_tubes, after_map = grid("--model corrected", "after", after_run, calibration)
        after_map.save(out / "after_map.parquet", provenance=provenance([after_run / "tubes.parquet"]))
        comparison = compare_maps(before_map, after_map)
        if repeat_map is not None:
            comparison = with_run_spread(comparison, before_map, repeat_map)
        with atomic_path(out / "compare.csv") as tmp:  # never half a table, even on a crash
            comparison.to_csv(tmp, index=False, float_format="%.6g")
        acc = acceptance(comparison, region, min_reduction)
        if oracle:
            _, oracle_map = waited(oracle_job, "oracle", out / "oracle")
            acc.update(oracle_verdict(acc, acceptance(compare_maps(before_map, oracle_map), region, min_reduction)))
    finally:
        if side is not None:
            side.close()
    result = LoopResult(out=out, truth=str(truth), spec=gs.source, before_run=before_run, after_run=after_run,
                        before_tubes=before_tubes, after_tubes=after_tubes, before_map=before_map,
                        after_map=after_map, poses_file=poses_file, diagnosis=diag, calibration=calibration,
                        comparison=comparison, region=region, acceptance=acc,
                        shift=static_shift(robot, believed, diag.model, gs), wall_s=step.wall)
    if plots:
        result.plots = plot_loop(result, out / "figures")
    return result


def _timed_grid(name, gs, run_dir, kwargs, effects) -> dict:
    """``run_grid`` in the side process: its wall time under ``name``."""
    import time

    from ..physics.model import session_effects_files, trusting_named_effects, use_effects_files

    files, trust = effects
    if list(files) != session_effects_files() or trust != trusting_named_effects():
        use_effects_files(list(files), trust_named=trust)  # a spawned process starts without them
    t0 = time.perf_counter()
    run_grid(gs, run_dir, **kwargs)
    return {name: time.perf_counter() - t0}


class _SideGrids:
    """One process beside the loop that runs the grids given to it, one after the other."""

    def __init__(self):
        import concurrent.futures as cf
        import multiprocessing as mp

        from ..experiments.gridexec import start_method

        self.pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context(start_method()))

    def submit(self, name, gs, run_dir, kwargs):
        from ..physics.model import session_effects_files, trusting_named_effects

        effects = (tuple(session_effects_files()), bool(trusting_named_effects()))
        return self.pool.submit(_timed_grid, name, gs, run_dir, kwargs, effects)

    def result(self, handle) -> dict:
        return handle.result()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class _Steps:
    """Runs the loop's steps: says each one (``progress``), times it into ``wall`` and logs it."""

    def __init__(self, progress):
        self.progress, self.wall = progress, {}

    def __call__(self, name, fn):
        import time

        if self.progress is not None:
            self.progress(name)
        t0 = time.perf_counter()
        res = fn()
        self.wall[name] = time.perf_counter() - t0
        log.info("loop: %s in %.1f s", name, self.wall[name])
        return res


def _diagnose_poses(step, robot, true_robot, design, believed, truth, pose_design, poses_file, calibration,
                    noise_mm, pose_seed, candidates, resume):
    """Simulate the poses on the true robot, diagnose the believed model on them, save the calibration."""
    def poses():
        df = simulate_poses(robot, true_robot.static, design, noise_mm=noise_mm, seed=pose_seed)
        write_poses(df, poses_file, robot, provenance([truth] + ([pose_design] if pose_design else []),
                                                      seed=pose_seed, noise_mm=noise_mm))
        return df

    # resuming: the poses and the calibration the after-run was started with are kept as they are
    keep = resume and poses_file.is_file() and calibration.is_file()
    if keep:
        data = read_measurements(poses_file, kind="poses", robot=robot)
    else:
        pose_df = step("simulate poses", poses)
        data = measurements_from_poses(poses_from_frame(pose_df, robot, str(poses_file)))
    diag = step("diagnose", lambda: diagnose(data, believed, candidates=candidates,
                                             max_extra_length_m=robot.boom_length_offset_m))
    if not keep:
        calibration.unlink(missing_ok=True)
        calibration.with_name(calibration.stem + ".history.parquet").unlink(missing_ok=True)
        save_calibration(diag, calibration, poses_file)
    return diag


def _write_oracle(out: Path, true_robot, truth: Path) -> Path:
    """The truth's static model as the controller's calibration (``oracle.toml``)."""
    oracle_model = out / "oracle.toml"
    m = true_robot.static.copy()
    m.effects_files = [str(f if Path(f).is_absolute() else (truth.parent / f).resolve()) for f in m.effects_files]
    oracle_model.unlink(missing_ok=True)
    save_model(oracle_model, m, header="the oracle: the truth's own static model, as a calibration")
    return oracle_model


def plot_loop(result: LoopResult, out_dir) -> list[Path]:
    """compare-maps figures per pitch and the diagnosis figures, in ``out_dir``."""
    from ..experiments import figures
    from .diagnose_plots import plot_diagnosis

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    mb, ma = result.before_map, result.after_map
    if len(mb.length_m) > 1 and len(mb.speed_mm_s) > 1:
        for p in mb.pitch_deg:
            paths.append(figures.compare_figure(mb, ma, p, out_dir / f"compare_pitch{p:g}.png",
                                                names=("nominal model", "diagnosed model")))
    paths += plot_diagnosis(result.diagnosis, out_dir, stem="diagnose_poses")
    return paths
