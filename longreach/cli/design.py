"""``longreach design``: the next deflection readings or robot poses that separate the rival models."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, List, Optional

import typer

from ..errors import ConfigError
from .app import command, console, emit_json, split_names
from .explain import _base_model, _model_from_file
from .options import EffectsFileOpt, EffectsOpt, JsonOpt, OverwriteOpt, RhoOpt, RobotOpt, TipMassOpt

if TYPE_CHECKING:  # imported where used: `longreach --help` stays cheap
    from rich.table import Table


def _floats(text: Optional[str], option: str) -> list[float]:
    try:
        return [float(v) for v in split_names(text)]
    except ValueError:
        raise ConfigError(f"{option} '{text}': give numbers separated by commas") from None


def _check_outputs(out: Path, overwrite: bool, plot: Optional[Path], history: Optional[Path]) -> None:
    if out.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise ConfigError(f"--out {out}: unknown plan format '{out.suffix}' (use .csv or .parquet)")
    if out.exists() and not overwrite:
        raise ConfigError(f"--out {out}: exists; pass --overwrite to replace it")
    if plot is not None and plot.exists() and not plot.is_dir():
        raise ConfigError(f"--plot {plot}: exists and is not a folder")
    if history is not None and (history.suffix.lower() != ".toml" or not history.is_file()):
        raise ConfigError(f"--history {history}: give an existing calibration .toml (its history is beside it)")


@command("design")
def design_cmd(
    data: List[Path] = typer.Argument(..., help="deflection or pose measurements in hand (several files are one "
                                      "data set)"),
    n: int = typer.Option(..., "--n", help="how many new readings to plan"),
    out: Path = typer.Option(..., "--out", help="plan file to write (.csv or .parquet: length_m, load_n, pitch_deg)"),
    overwrite: bool = OverwriteOpt,
    between: Optional[str] = typer.Option(None, "--between", help="separate these effects (comma-separated); "
                                          "default: every model within ΔBIC 10 of the best"),
    model: Optional[Path] = typer.Option(None, "--model", help="start from this calibration TOML"),
    robot: Optional[Path] = RobotOpt,
    effects: Optional[str] = EffectsOpt,
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    tip_mass_kg: Optional[float] = TipMassOpt,
    rho_kg_m: Optional[float] = RhoOpt,
    min_length_m: Optional[float] = typer.Option(None, "--min-length-m", help="shortest cantilever length "
                                                 "(default: the robot's d3 minimum − boom_length_offset_m)"),
    max_length_m: Optional[float] = typer.Option(None, "--max-length-m", help="longest cantilever length "
                                                 "(default: the robot's d3 maximum − boom_length_offset_m)"),
    max_load_n: Optional[float] = typer.Option(None, "--max-load-n", help="largest tip load (default: twice the "
                                               "data's largest; poses: the data's)"),
    max_moment_nm: Optional[float] = typer.Option(None, "--max-moment-nm", help="largest root moment of the tip "
                                                  "load, load × length (default: the data's largest)"),
    max_deflection_ratio: Optional[float] = typer.Option(None, "--max-deflection-ratio",
                                                         help="no load bending the boom past this × L (default: the "
                                                         "data's largest deflection/length)"),
    pitch_deg: Optional[str] = typer.Option(None, "--pitch-deg", help="pitches to plan at, comma-separated "
                                            "(default: 0, 45, 90° within the robot's θ2 range, and the data's)"),
    no_refit: bool = typer.Option(False, "--no-refit", help="plain T-optimal score: rivals not refitted to the new "
                                  "readings (optimistic)"),
    point_estimates: bool = typer.Option(False, "--point-estimates", help="score at the rivals' fitted "
                                         "parameters only, not averaged over their posterior (a few draws)"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write the figure (rivals over length, the plan, "
                                        "ΔBIC against N) into this folder"),
    tip_masses_kg: Optional[str] = typer.Option(None, "--tip-masses-kg", help="vibration: tip masses to plan at, "
                                                "comma-separated (default: the data's smallest and largest)"),
    excitation: str = typer.Option("drop_impulse", "--excitation", help="vibration: how each record is excited "
                                   "(drop_impulse, step_velocity; a condition of the record, not of the model)"),
    history: Optional[Path] = typer.Option(None, "--history", help="record this design step in the history of "
                                           "this calibration TOML (`longreach history` shows it)"),
    json_out: bool = JsonOpt,
):
    """The next N deflection readings (length, load, pitch) or poses (joints, payload) that best separate the models."""
    from ..analysis.design import limits_for, plan_deflection, plot_plan, read_measurement_files, write_plan
    from ..io import provenance
    from ..robot import Robot

    if n <= 0:
        raise ConfigError(f"--n must be ≥ 1, not {n}")
    _check_outputs(out, overwrite, plot, history)
    rob = Robot.load(robot)
    meas = read_measurement_files(data, robot=rob)
    if model:
        start = _model_from_file(model, meas, effects_file, tip_mass_kg, rho_kg_m, effects)
    else:
        start = _base_model(meas.kind, robot, effects, effects_file, tip_mass_kg, rho_kg_m)
    names = split_names(between) or None
    if between is not None and not names:
        raise ConfigError("--between is empty: name at least two effects")
    pitches = _floats(pitch_deg, "--pitch-deg") or None
    prov = provenance(list(data) + ([model] if model else []), n=n, between=between or "")
    if meas.kind != "static":
        if min_length_m is not None or max_length_m is not None or max_moment_nm is not None or plot is not None:
            raise ConfigError("--min-length-m, --max-length-m, --max-moment-nm and --plot are for deflection plans; "
                              f"a {meas.what} plan uses the robot's ranges")
        plan = _other_plan(meas, start, n, names, not no_refit, rob, pitches, max_load_n, max_deflection_ratio,
                           _floats(tip_masses_kg, "--tip-masses-kg") or None, excitation, not point_estimates)
        _write_other(plan, out, rob, prov)
        _record(history, plan, data, out)
        return _print_other_plan(plan, meas, data, out, json_out)
    limits = limits_for(rob, meas, min_length_m, max_length_m, max_load_n, max_deflection_ratio, pitches,
                        max_moment_nm)
    plan = plan_deflection(meas, start, n, limits, between=names, refit=not no_refit,
                           max_extra_length_m=rob.boom_length_offset_m, posterior=not point_estimates)
    write_plan(plan, out, overwrite=overwrite, provenance=prov)
    _record(history, plan, data, out)
    payload = {"out": str(out), **plan.to_dict()}
    if plot is not None:
        payload["plots"] = [str(p) for p in plot_plan(plan, plot)]
    if json_out:
        emit_json(payload)
        return
    _print_plan(plan, meas, data, out, plot, payload)


def _print_plan(plan, meas, data, out: Path, plot: Optional[Path], payload: dict) -> None:
    """The rivals, the planned readings with each rival's prediction, the pairs, the N needed."""
    from rich.table import Table

    console.print(f"design {meas.source}: {len(meas)} readings; noise σ = {plan.sigma_m * 1e3:.3f} mm "
                  f"({plan.noise_source})", highlight=False)
    t = Table(title="rival models (fitted to the data in hand)")
    for col in ("model", "ΔBIC to best", "RMS", "parameters"):
        t.add_column(col)
    for r in plan.rivals:
        params = "; ".join(f"{p.key} {p.value:.4g} {p.unit}" for p in r.fit.params)
        t.add_row(r.name, f"{r.bic - plan.rivals[0].bic:+.1f}", f"{r.fit.rms * 1e3:.3f} mm", params)
    console.print(t)
    console.print(plan_table(f"plan: {len(plan.points)} readings (worst-pair expected ΔBIC after each)",
                             ["#", "length", "load", "pitch"] + [f"{r.name} [mm]" for r in plan.rivals] + ["ΔBIC"],
                             [[str(i + 1), f"{row['length_m']:.3f} m", f"{row['load_n']:.2f} N",
                               f"{row['pitch_deg']:g}°", *[f"{row[f'pred_{j}_m'] * 1e3:.1f}"
                                                           for j in range(len(plan.rivals))],
                               f"{row['expected_delta_bic']:+.1f}"] for i, row in plan.points.iterrows()]))
    d = plan.to_dict()
    console.print(_pairs_table(d["pairs"]))
    console.print(f"worst-pair ΔBIC now {plan.delta_bic_now:+.1f} → expected {d['expected_delta_bic']:+.1f} after "
                  f"these {len(plan.points)} readings (hardest: {d['hardest_pair'][0]} true, "
                  f"{d['hardest_pair'][1]} refitted)", highlight=False)
    if plan.n_needed is not None:
        console.print(f"smallest N expected to reach ΔBIC ≥ {plan.target:g}: {plan.n_needed}")
    else:
        console.print(f"ΔBIC ≥ {plan.target:g} is not expected within {len(plan.curve)} readings in these limits "
                      "(widen them: --max-load-n, --pitch-deg, lengths)")
    if plot is not None:
        console.print(f"wrote {len(payload['plots'])} figure(s) in {plot}")
    console.print(f"wrote {out}; measure it (or `simulate deflection TRUTH --at {out}`), then "
                  f"`diagnose {' '.join(str(p) for p in data)} RESULTS.csv`", highlight=False)


def plan_table(title: str, columns: list[str], rows: list[list[str]]) -> "Table":
    """A plan's rows under its columns (design and design-grid print their plans alike)."""
    from rich.table import Table

    t = Table(title=title)
    for col in columns:
        t.add_column(col)
    for row in rows:
        t.add_row(*row)
    return t


def _record(history: Optional[Path], plan, data: List[Path], out: Path) -> None:
    if history is not None:
        from ..analysis.history import append_design_step

        append_design_step(history, plan, data[0] if len(data) == 1 else " + ".join(map(str, data)), out)


def _other_plan(meas, start, n, names, refit, rob, pitches, max_load_n, max_ratio, tip_masses, excitation,
                posterior):
    """A pose plan (joint configurations, payloads) or a vibration plan (lengths, tip masses)."""
    from ..analysis.design_poses import plan_poses, pose_limits_for

    if meas.kind == "poses":
        return plan_poses(meas, start, n, pose_limits_for(rob, meas, pitches, max_load_n, max_ratio), between=names,
                          refit=refit, posterior=posterior)
    from ..analysis.design_vibration import plan_vibration, vibration_limits_for

    if pitches is not None and len(pitches) != 1:
        raise ConfigError("--pitch-deg: a vibration plan records at one pitch (the frequency model has none)")
    limits = vibration_limits_for(rob, meas, tip_masses, pitches[0] if pitches else 0.0, excitation)
    return plan_vibration(meas, start, n, limits, between=names, refit=refit,
                          max_extra_length_m=rob.boom_length_offset_m, posterior=posterior)


def _write_other(plan, out: Path, rob, prov: dict) -> None:
    from ..experiments.poses import write_poses

    if hasattr(plan, "design"):
        write_poses(plan.design, out, rob, prov)
        return
    from ..io.tables import write_table

    write_table(plan.conditions, out, prov, {"length_m": "m", "tip_mass_kg": "kg", "pitch_deg": "deg"})


def _pairs_table(pairs: list) -> "Table":
    from rich.table import Table

    t = Table(title="expected ΔBIC after the plan, if each rival were the truth")
    for col in ("truth", "rival (refitted)", "expected ΔBIC"):
        t.add_column(col)
    for p in sorted(pairs, key=lambda p: p["expected_delta_bic"]):
        t.add_row(p["truth"], p["rival_refitted"], f"{p['expected_delta_bic']:+.1f}")
    return t


def _print_other_plan(plan, meas, data, out: Path, json_out: bool) -> None:
    """The planned poses or records, the pairs, the N needed (or the JSON)."""
    from rich.table import Table

    d = {"out": str(out), **plan.to_dict()}
    if json_out:
        emit_json(d)
        return
    noise = (f"{d['noise_m'] * 1e3:.3f} mm per coordinate" if "noise_m" in d
             else f"{d['noise_rel'] * 100:.2f} % of the frequency")
    console.print(f"design {meas.source}: {len(meas)} {meas.what} measurements; noise σ = {noise}", highlight=False)
    pts = plan.points
    t = Table(title=f"plan: {len(pts)} {'poses (yaw and wrist 0)' if d['kind'] == 'poses' else 'records'}; "
              "worst-pair expected ΔBIC after each")
    heads = {"expected_delta_bic": "ΔBIC", "tip_mass_kg": "tip mass [kg]", "length_m": "length [m]",
             "pitch_deg": "pitch [°]", "d3_m": "d3 [m]", "load_n": "load [N]"}
    heads.update({f"f_{i}_hz": f"{r.name} [Hz]" for i, r in enumerate(plan.rivals)})
    for col in ["#"] + [heads.get(c, c) for c in pts.columns]:
        t.add_column(col)
    for i, row in pts.iterrows():
        t.add_row(str(i + 1), *[f"{v:.3f}" if isinstance(v, float) else str(v) for v in row.tolist()])
    console.print(t)
    console.print(_pairs_table(d["pairs"]))
    console.print(f"rivals: {', '.join(r.name for r in plan.rivals)}; worst-pair ΔBIC now {plan.delta_bic_now:+.1f} "
                  f"→ expected {d['expected_delta_bic']:+.1f}", highlight=False)
    console.print(f"smallest N expected to reach ΔBIC ≥ {plan.target:g}: {plan.n_needed}" if plan.n_needed is not None
                  else f"ΔBIC ≥ {plan.target:g} is not expected within {len(plan.curve)} in these limits")
    how = (f"measure-poses --plan {out}` or `simulate poses TRUTH --at {out}" if d["kind"] == "poses"
           else f"simulate vibration TRUTH --at {out}")
    console.print(f"wrote {out}; measure it (`{how}`), then `diagnose {' '.join(str(p) for p in data)} RESULTS.csv`",
                  highlight=False)
