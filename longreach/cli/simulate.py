"""``longreach simulate deflection|vibration|poses``: synthetic measurements from a truth file, seeded.

``simulate`` is a sub-app; another area adds its own subcommand with
``@simulate_command("NAME")`` (see :func:`simulate_command`). ``--at PLAN`` measures
exactly a plan's conditions (``longreach design --out``), checked against the robot's limits.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable, List, Optional

import typer

from ..errors import ConfigError
from . import checks
from .app import Group, app, command, console, emit_json
from .options import EffectsFileOpt, JsonOpt, OverwriteOpt, RobotOpt, TrustEffectsOpt, use_effects

if TYPE_CHECKING:  # imported where used: `longreach --help` stays cheap
    from ..physics.model import BoomModel

# ---- simulate: a sub-app other areas extend ----------------------------------------------

simulate_app = typer.Typer(name="simulate", cls=Group, no_args_is_help=True, add_completion=False, rich_markup_mode=None,
                           help="Synthetic measurements from a truth file (data with a hidden effect), seeded.")
app.add_typer(simulate_app, name="simulate", rich_help_panel="Explain")


def simulate_command(name: str, **kwargs) -> Callable:
    """Register ``longreach simulate NAME`` with the toolkit's error handling (one line, exit 2)."""
    return command(name, parent=simulate_app, label=f"simulate {name}", **kwargs)


TruthArg = typer.Argument(None, help="truth TOML (the calibration schema with any effects); or --truth")
TruthOpt = typer.Option(None, "--truth", help="truth TOML (same as the argument)")


def _truth_path(arg: Optional[Path], opt: Optional[Path]) -> Path:
    if arg is not None and opt is not None and arg != opt:
        raise ConfigError(f"two truth files given ({arg} and --truth {opt}); give one")
    path = arg or opt
    if path is None:
        raise ConfigError("no truth file: give TRUTH.toml (or --truth TRUTH.toml)")
    from ..resources import resolve

    return resolve(path, "experiments")  # a bare name may be a shipped truth (hidden_shoulder)


def _truth(path: Path, kind: str) -> "BoomModel":
    from ..physics.model import load_model_file

    model = load_model_file(path)[kind]
    if model is None:
        table = "[static]" if kind == "static" else "[vibration]"
        raise ConfigError(f"{path}: has no {table} model table; a truth file for this simulation needs one")
    return model


def _check_out(out: Path, overwrite: bool = False) -> None:
    if out.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise ConfigError(f"{out}: unknown output format '{out.suffix}' (use .csv or .parquet)")
    checks.output_file("--out", out, overwrite)


SeedOpt = typer.Option(0, "--seed", min=0, help="random seed: the same seed gives the same file")


def _inputs(truth: Optional[Path], truth_opt: Optional[Path], at: Optional[Path], design: Optional[Path], out: Path,
            overwrite: bool, effects_file: Optional[List[Path]], trust_effects: bool, plan: str = "plan") -> Path:
    """What every simulation checks first (the effects files, the truth file, --at or --design,
    --out): the truth file's path."""
    use_effects(effects_file, trust_effects)
    truth = _truth_path(truth, truth_opt)
    checks.input_file("TRUTH", truth, "truth file")
    checks.input_file("--at", at, plan)
    _check_out(out, overwrite)
    if at is not None and design is not None:
        raise ConfigError("--at and --design both given; give one")
    return truth


def _sources(truth: Path, *more: Optional[Path]) -> list:
    return [truth] + [p for p in more if p]


def _report(out: Path, df, seed: int, noise: dict, truth: Path, model: "BoomModel", json_out: bool, line: str,
            **more) -> None:
    """The summary every simulation prints (``--json``: as one object; else ``line``)."""
    from ..io import file_sha256

    summary = {"out": str(out), "n": len(df), "seed": seed, **noise, "truth": str(truth),
               "truth_sha256": file_sha256(truth), "effects": model.describe(),
               "lengths_m": sorted(set(df["length_m"].round(6))), **more}
    if json_out:
        emit_json(summary)
    else:
        console.print(line)


@simulate_command("deflection")
def simulate_deflection_cmd(
    truth: Optional[Path] = TruthArg,
    truth_opt: Optional[Path] = TruthOpt,
    out: Path = typer.Option(..., "--out", help="where to write the measurements (.csv or .parquet)"),
    design: Optional[Path] = typer.Option(None, "--design", help="design TOML ([deflection]) or a table of "
                                          "conditions (length_m, load_n, pitch_deg); default: 8 lengths × 4 loads "
                                          "× 4 pitches"),
    noise_mm: float = typer.Option(0.5, "--noise-mm", help="Gaussian noise on each deflection reading"),
    seed: int = SeedOpt,
    resolution_mm: float = typer.Option(0.0, "--resolution-mm", help="round readings to this step (0 = off)"),
    rotation_noise_mrad: Optional[float] = typer.Option(None, "--rotation-noise-mrad",
                                                        help="also measure tip rotation, with this noise"),
    at: Optional[Path] = typer.Option(None, "--at", help="a plan (longreach design --out): measure exactly its "
                                      "conditions, checked against the robot's limits"),
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    trust_effects: bool = TrustEffectsOpt,
    overwrite: bool = OverwriteOpt,
    json_out: bool = JsonOpt,
):
    """Static deflection measurements of the truth model ([static] table) over a design, with noise."""
    from ..analysis.simulate import load_design, simulate_deflection, write_measurements
    from ..io import provenance
    from ..robot import Robot

    checks.nonnegative("--noise-mm", noise_mm, "mm")
    checks.nonnegative("--resolution-mm", resolution_mm, "mm")
    checks.nonnegative("--rotation-noise-mrad", rotation_noise_mrad, "mrad")
    truth = _inputs(truth, truth_opt, at, design, out, overwrite, effects_file, trust_effects)
    model = _truth(truth, "static")
    if at is not None:
        from ..analysis.design import plan_limits, read_plan
        from ..analysis.simulate import DeflectionDesign

        design = at
        d = DeflectionDesign(rows=read_plan(at, plan_limits(Robot.load())))
    else:
        d = load_design(design, "static")
    df = simulate_deflection(model, d, noise_m=noise_mm * 1e-3, seed=seed,
                             rotation_noise_rad=None if rotation_noise_mrad is None else rotation_noise_mrad * 1e-3,
                             resolution_m=resolution_mm * 1e-3, source=str(truth))
    write_measurements(df, out, provenance(_sources(truth, design), seed=seed, noise_mm=noise_mm,
                                           resolution_mm=resolution_mm))
    _report(out, df, seed, {"noise_m": noise_mm * 1e-3}, truth, model, json_out,
            f"wrote {out}: {len(df)} deflection measurements of {truth} "
            f"({', '.join(model.effects) or 'base only'}), noise {noise_mm:g} mm, seed {seed}",
            pitches_deg=sorted(set(df["pitch_deg"].round(6))), max_load_n=float(df["load_n"].max()),
            max_deflection_m=float(df["deflection_m"].max()))


@simulate_command("vibration")
def simulate_vibration_cmd(
    truth: Optional[Path] = TruthArg,
    truth_opt: Optional[Path] = TruthOpt,
    out: Path = typer.Option(..., "--out", help="where to write the frequency measurements (.csv or .parquet)"),
    design: Optional[Path] = typer.Option(None, "--design", help="design TOML ([vibration]) or a table with "
                                          "length_m (and tip_mass_kg); default: 8 lengths × 3 repeats"),
    noise_rel: float = typer.Option(0.005, "--noise-rel", help="relative Gaussian noise on each frequency"),
    noise_hz: float = typer.Option(0.0, "--noise-hz", help="absolute Gaussian noise on each frequency"),
    zeta: Optional[float] = typer.Option(None, "--zeta", help="damping ratio to write in the zeta column"),
    at: Optional[Path] = typer.Option(None, "--at", help="a vibration plan (longreach design --out on frequency "
                                      "data): one record per row, checked against the robot's lengths"),
    seed: int = SeedOpt,
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    trust_effects: bool = TrustEffectsOpt,
    overwrite: bool = OverwriteOpt,
    json_out: bool = JsonOpt,
):
    """First-mode frequency measurements (SPEC §4 frequency columns) of the truth model ([vibration] table)."""
    from ..analysis.simulate import load_design, simulate_vibration, write_measurements
    from ..io import provenance
    from ..robot import Robot

    checks.nonnegative("--noise-rel", noise_rel)
    checks.nonnegative("--noise-hz", noise_hz, "Hz")
    checks.number("--zeta", zeta, ge=0, lt=1, why="an underdamped boom rings: 0 ≤ ζ < 1")
    truth = _inputs(truth, truth_opt, at, design, out, overwrite, effects_file, trust_effects)
    model = _truth(truth, "vibration")
    if at is not None:
        from ..analysis.design_deflection import plan_limits
        from ..analysis.design_vibration import read_vibration_plan
        from ..analysis.simulate import VibrationDesign

        lim = plan_limits(Robot.load())
        design, d = at, VibrationDesign(rows=read_vibration_plan(at, lim), repeats=1)
    else:
        d = load_design(design, "vibration")
    df = simulate_vibration(model, d, noise_rel=noise_rel, noise_hz=noise_hz, seed=seed, zeta=zeta, source=str(truth))
    write_measurements(df, out, provenance(_sources(truth, design), seed=seed, noise_rel=noise_rel,
                                           noise_hz=noise_hz))
    _report(out, df, seed, {"noise_rel": noise_rel, "noise_hz": noise_hz}, truth, model, json_out,
            f"wrote {out}: {len(df)} frequency measurements of {truth} "
            f"({', '.join(model.effects) or 'cantilever only'}), noise {noise_rel:g} rel., seed {seed}",
            f_hz_range=[float(df["f_hz"].min()), float(df["f_hz"].max())])


@simulate_command("poses")
def simulate_poses_cmd(
    truth: Optional[Path] = TruthArg,
    truth_opt: Optional[Path] = TruthOpt,
    out: Path = typer.Option(..., "--out", help="where to write the pose measurements (.csv or .parquet)"),
    design: Optional[Path] = typer.Option(None, "--design", help="design TOML ([poses]: pitches_deg, lengths_m, "
                                          "loads_n, wrists, yaw_deg, seed) or a table of joint values (+ load_n); "
                                          "default: 7 pitches × 6 lengths × 2 loads × 3 wrist poses"),
    noise_mm: float = typer.Option(0.5, "--noise-mm", help="Gaussian mocap noise per coordinate"),
    seed: int = SeedOpt,
    at: Optional[Path] = typer.Option(None, "--at", help="a pose plan (longreach design --out on pose data): "
                                      "measure exactly its poses, checked against the robot's limits"),
    robot: Optional[Path] = RobotOpt,
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    trust_effects: bool = TrustEffectsOpt,
    overwrite: bool = OverwriteOpt,
    json_out: bool = JsonOpt,
):
    """Static poses of the whole robot (joint readings + mocap tip, base frame) on the truth's boom.

    The truth file is read as run-grid's sim reads it: its [static] model (absent: the
    simulator's default robot, giraf_truth.toml); the tip is the deflection-corrected FK.
    """
    from ..analysis.simulate import check_physical
    from ..io import provenance
    from ..robot import Robot

    from ..drivers.sim.truth import load_truth
    from ..experiments.poses import load_design as load_pose_design, simulate_poses, write_poses

    checks.nonnegative("--noise-mm", noise_mm, "mm")
    truth = _inputs(truth, truth_opt, at, design, out, overwrite, effects_file, trust_effects, "pose plan")
    rob = Robot.load(robot)
    model = load_truth(truth).static
    check_physical(model, str(truth))
    if at is not None:
        from ..analysis.design_poses import read_pose_plan

        design, d = at, read_pose_plan(at, rob)
    else:
        d = load_pose_design(design, rob)
    df = simulate_poses(rob, model, d, noise_mm=noise_mm, seed=seed)
    write_poses(df, out, rob, provenance(_sources(truth, design, robot), seed=seed, noise_mm=noise_mm))
    pitches, lengths, loads = (sorted(set(df[c].round(6))) for c in ("pitch_deg", "length_m", "load_n"))
    _report(out, df, seed, {"noise_m": noise_mm * 1e-3}, truth, model, json_out,
            f"wrote {out}: {len(df)} poses of {truth} ({', '.join(model.effects) or 'base only'}): "
            f"{len(pitches)} pitches × {len(lengths)} lengths × {len(loads)} loads, mocap noise {noise_mm:g} mm, "
            f"seed {seed}", pitches_deg=pitches, loads_n=loads)
