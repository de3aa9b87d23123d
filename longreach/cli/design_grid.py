"""``longreach design-grid``: the next grid conditions (pitch, length, speed) that separate rival dynamic models."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ..errors import ConfigError
from .app import command, console, emit_json, split_names
from .options import EffectsFileOpt, JsonOpt, OverwriteOpt, RobotOpt


def _floats(text: Optional[str], option: str) -> list[float]:
    try:
        return [float(v) for v in split_names(text)]
    except ValueError:
        raise ConfigError(f"{option} '{text}': give numbers separated by commas") from None


def _rivals(between: str, effects_file):
    from . import checks
    from .dynamic import _truth
    from ..analysis.design_grid import GridRival

    paths = [Path(p) for p in split_names(between)]
    if len(paths) < 2 or len(set(paths)) < len(paths):
        raise ConfigError(f"--between '{between}': name two or more different truth files (fit-plant --out)")
    for p in paths:
        checks.input_file("--between", p, "truth file")
    return [GridRival(p.stem, _truth(p, effects_file)) for p in paths]


@command("design-grid")
def design_grid_cmd(
    run: Path = typer.Argument(..., help="the RUN in hand (run-grid or import-trials): its noise and its spec"),
    between: str = typer.Option(..., "--between", help="rival truth files to separate, comma-separated "
                                "(fit-plant --out for each candidate effect set)"),
    n: int = typer.Option(..., "--n", help="how many grid conditions to plan"),
    out: Path = typer.Option(..., "--out", help="plan to write: a grid spec TOML ([grid] conditions) for run-grid"),
    overwrite: bool = OverwriteOpt,
    pitch_deg: Optional[str] = typer.Option(None, "--pitch-deg", help="pitches to plan at (default: --levels "
                                            "values over the robot's θ2 range from 0°)"),
    lengths_m: Optional[str] = typer.Option(None, "--lengths-m", help="d3 lengths (default: --levels values over "
                                            "the robot's d3 range, the square within it)"),
    speeds_mm_s: Optional[str] = typer.Option(None, "--speeds-mm-s", help="task speeds (default: --levels values "
                                              "over the run's speeds)"),
    levels: int = typer.Option(3, "--levels", help="values per axis of the coarse design grid"),
    repetitions: Optional[int] = typer.Option(None, "--repetitions", help="trials per planned condition "
                                              "(default: the run's spec's)"),
    predict_repetitions: int = typer.Option(1, "--predict-repetitions", help="simulated trials per rival and "
                                            "condition for the predictions"),
    noise_rel: Optional[float] = typer.Option(None, "--noise-rel", help="trial-to-trial σ of ln point95 "
                                              "(default: from the run's repeated conditions)"),
    seed: int = typer.Option(0, "--seed", min=0, help="seed of the predictions (one for every rival: common random numbers)"),
    robot: Optional[Path] = RobotOpt,
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    json_out: bool = JsonOpt,
):
    """The next N grid conditions (pitch, d3 length, speed) that best separate rival dynamic models."""
    from . import checks
    from ..analysis import design_grid as dg
    from ..analysis.gridcompare import load_grid
    from ..experiments.gridspec import GridSpec
    from ..io import provenance, save_toml
    from ..robot import Robot

    checks.number("--n", n, ge=1)
    checks.output_file("--out", out, overwrite, suffixes=(".toml",))
    checks.input_dir("RUN", run, "RUN directory")
    checks.number("--predict-repetitions", predict_repetitions, ge=1)
    if repetitions is not None:
        checks.number("--repetitions", repetitions, ge=1)
    if noise_rel is not None:
        checks.positive("--noise-rel", noise_rel)
    from ..experiments.speed import check_slowest

    for v in _floats(speeds_mm_s, "--speeds-mm-s") or []:
        check_slowest(v, "--speeds-mm-s")  # 0.01 (m/s meant) simulated laps of hours
    rivals = _rivals(between, effects_file)
    measured = load_grid(run)
    base = dg.run_spec(run)
    spec = GridSpec.from_dict(base, f"{run}/run.toml") if base else GridSpec.load(dg.DEFAULT_GRID)
    limits = dg.grid_limits_for(Robot.load(robot), measured, _floats(pitch_deg, "--pitch-deg"),
                                _floats(lengths_m, "--lengths-m"), _floats(speeds_mm_s, "--speeds-mm-s"), levels,
                                spec.path["size_m"])
    sigma, source = (noise_rel, "--noise-rel") if noise_rel is not None else dg.run_noise(measured)
    plan = dg.plan_grid(rivals, limits, n, sigma, source, repetitions or spec.repetitions, predict_repetitions,
                        seed, spec)
    raw = dg.plan_spec(plan, spec.raw, name=f"design_{out.stem}")
    from ..experiments.speed import check_grid_speeds

    # what run-grid will read and check: refused here, before anything is written
    check_grid_speeds(GridSpec.from_dict(raw, str(out)), robot, None)
    prov = provenance([run / "trials.parquet"] if (run / "trials.parquet").is_file() else [], n=n, between=between)
    save_toml(out, raw, header=f"longreach design-grid {run}: {n} conditions separating "
              f"{', '.join(r.name for r in rivals)}\nrun it: longreach run-grid --spec {out} --out RUN2\n"
              f"inputs: {prov.get('inputs', '')}")
    d = {"out": str(out), **plan.to_dict()}
    if json_out:
        emit_json(d)
        return
    _print_grid_plan(plan, d, run, out)


def _print_grid_plan(plan, d: dict, run: Path, out: Path) -> None:
    from .design import plan_table

    console.print(f"design-grid {run}: noise σ(ln point95) = {plan.sigma_log:.3f} per trial ({plan.noise_source}); "
                  f"{plan.n_grid} conditions on the design grid, {plan.predict_repetitions} simulated trial(s) per "
                  "rival and condition", highlight=False)
    console.print(plan_table(
        f"plan: {len(plan.points)} conditions × {plan.repetitions} trials (worst-pair expected Δχ² after each)",
        ["#", "pitch", "d3", "speed"] + [f"{r.name} point95 [mm]" for r in plan.rivals] + ["Δχ²"],
        [[str(i + 1), f"{row['pitch_deg']:g}°", f"{row['length_m']:.3f} m", f"{row['speed_mm_s']:g} mm/s",
          *[f"{row[f'p95_{j}_m'] * 1e3:.2f}" for j in range(len(plan.rivals))], f"{row['expected_delta_bic']:+.1f}"]
         for i, row in plan.points.iterrows()]))
    if plan.n_needed is not None:
        console.print(f"smallest N expected to reach Δχ² ≥ {plan.target:g} (no condition counting for more than a "
                      f"third): {plan.n_needed}")
    else:
        console.print(f"Δχ² ≥ {plan.target:g} is not expected on this design grid (widen it: --pitch-deg, "
                      "--lengths-m, --speeds-mm-s, --levels; or more --repetitions)")
    console.print(f"wrote {out}; run it (`longreach run-grid --spec {out} --out RUN2`), then fit-plant / compare-grid "
                  "on it", highlight=False)
