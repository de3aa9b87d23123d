"""The explain loop: compare, diagnose, history, loop (``simulate`` is in ``cli.simulate``)."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, List, Optional

import typer

from ..analysis.defaults import CV_FOLDS, DELTA_BIC
from ..errors import ConfigError
from ..resources import resource
from . import checks
from .app import command, console, emit_json, split_names
from .options import (EffectsFileOpt, EffectsOpt, JsonOpt, RhoOpt, RobotOpt, TipMassOpt, TrustEffectsOpt, start_model,
                      use_effects)

if TYPE_CHECKING:  # imported where used: `longreach --help` stays cheap
    from ..analysis.measurements import Measurements
    from ..physics.model import BoomModel

# ---- models from the shared options --------------------------------------------------------

def _base_model(kind: str, robot_file, effects, effects_files, tip_mass_kg, rho_kg_m) -> BoomModel:
    """The start model from the robot file (the one way: ``BoomModel.from_robot``)."""
    from ..robot import Robot

    return start_model(Robot.load(robot_file), "static" if kind in ("static", "poses") else "vibration", effects,
                       effects_files, tip_mass_kg, rho_kg_m)


def _model_from_file(path: Path, data: Measurements, effects_files, tip_mass_kg, rho_kg_m,
                     effects: Optional[str] = None) -> BoomModel:
    """``--model CAL.toml``: the model the data's kind needs (``modelbuild.model_from_file``)."""
    from ..modelbuild import model_from_file

    return model_from_file(path, data.model_kind, split_names(effects), effects_files, tip_mass_kg, rho_kg_m,
                           what=data.what)


def _check_save(save: Optional[Path]) -> None:
    from ..io.schema import load_checked

    if save is None:
        return
    if save.suffix.lower() != ".toml" or save.is_dir():
        raise ConfigError(f"--save {save}: a calibration is a .toml file")
    checks.writable("--save", save)
    if save.is_file():
        load_checked(save, "model")  # an unreadable existing calibration: fail before any work


def _mm(x: float | None, unit: str) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    return f"{x * 1e3:.3f} mm" if unit == "m" else f"{x * 100:.2f} %"


# ---- compare ---------------------------------------------------------------------------

@command("compare")
def compare_cmd(
    data: Path = typer.Argument(..., help="deflection, frequency or pose measurements (SPEC §4, docs/loop.md)"),
    model: Optional[List[Path]] = typer.Option(None, "--model", help="calibration/truth TOML (repeatable; the "
                                               "first is 'before', the last 'after'); default: the robot's base model"),
    robot: Optional[Path] = RobotOpt,
    effects: Optional[str] = typer.Option(None, "--effects", help="with no --model: effects to add to the base"),
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    trust_effects: bool = TrustEffectsOpt,
    tip_mass_kg: Optional[float] = TipMassOpt,
    rho_kg_m: Optional[float] = RhoOpt,
    plot: Optional[Path] = typer.Option(None, "--plot", help="write residual plots into this folder"),
    json_out: bool = JsonOpt,
):
    """Residuals of one or more models on the same data: by condition, worst first, structure, plots."""
    import numpy as np
    from rich.table import Table
    from ..analysis.compare import cell_label, compare, plot_comparison
    from ..analysis.measurements import read_measurements
    from ..robot import Robot
    use_effects(effects_file, trust_effects)
    checks.output_dir("--plot", plot)
    checks.model_options(tip_mass_kg, rho_kg_m)
    checks.input_file("DATA", data, "measurements file")
    checks.input_files("--model", model or [], "calibration file")
    meas = read_measurements(data, robot=Robot.load(robot))
    if model:
        models = [(p.stem, _model_from_file(p, meas, effects_file, tip_mass_kg, rho_kg_m)) for p in model]
    else:
        models = [("base", _base_model(meas.kind, robot, effects, effects_file, tip_mass_kg, rho_kg_m))]
    cmp = compare(meas, models)
    payload = cmp.to_dict()
    if plot:
        payload["plots"] = [str(p) for p in plot_comparison(cmp, plot)]
    if json_out:
        emit_json(payload)
        return
    unit = meas.unit
    console.print(f"compare {data}: {len(meas)} {meas.what} measurements, residual = measured − model"
                  + ("" if unit == "m" else " (relative)")
                  + (" along the bending direction (ŷ3); tip error = |measured − model| in 3-D"
                     if meas.kind == "poses" else ""))
    t = Table(title="RMS by model")
    poses = meas.kind == "poses"
    for col in ("model", "effects", "RMS", "max |residual|") + (("tip error RMS", "max tip error") if poses else ()):
        t.add_column(col)
    for m in cmp.models:
        extra = (_mm(m.tip_rms, unit), _mm(float(np.nanmax(m.tip_error)), unit)) if poses else ()
        t.add_row(m.label, ", ".join(m.model.effects) or "base only", _mm(m.rms, unit), _mm(m.max_abs, unit), *extra)
    console.print(t)
    table = cmp.table()
    t = Table(title="RMS by condition (worst first for the first model)")
    for col in ["variable", "level", "n"] + [f"RMS {m.label}" for m in cmp.models]:
        t.add_column(col)
    for _, row in table.head(14).iterrows():
        t.add_row(row["variable"], f"{row['level']:.4g}", str(int(row["n"])),
                  *[_mm(row[f"rms_{m.label}"], unit) for m in cmp.models])
    console.print(t)
    for m in cmp.models:
        first = m.cells.head(5)
        cols = [c for c in first.columns if c not in ("n", "mean", "rms") and not c.endswith(("_min", "_max"))]
        t = Table(title=f"{m.label}: worst conditions")
        for col in cols + ["n", "mean", "RMS"]:
            t.add_column(col)
        for _, row in first.iterrows():
            t.add_row(*[cell_label(row, c) for c in cols], str(int(row["n"])),
                      (f"{row['mean'] * 1e3:+.2f} mm" if unit == "m" else f"{row['mean'] * 100:+.2f} %"),
                      _mm(row["rms"], unit))
        console.print(t)
        st = m.structure
        dw = st.get("durbin_watson")
        console.print(f"{m.label}: Durbin–Watson along length "
                      f"{'–' if dw is None else f'{dw:.2f}'} (≈2 = noise), runs z "
                      f"{'–' if st.get('runs_z') is None else format(st['runs_z'], '+.1f')}")
        for f in m.findings:
            console.print(f"  • {f}", markup=False, highlight=False)
    if len(cmp.models) >= 2:
        console.print(f"RMS {cmp.models[0].label} → {cmp.models[-1].label}: {_mm(cmp.models[0].rms, unit)} → "
                      f"{_mm(cmp.models[-1].rms, unit)} (×{payload['rms_ratio']:.2f})")
    if plot:
        console.print(f"wrote {len(payload['plots'])} figure(s) in {plot}")


# ---- diagnose --------------------------------------------------------------------------

@command("diagnose")
def diagnose_cmd(
    data: List[Path] = typer.Argument(..., help="deflection, frequency or pose measurements (SPEC §4, docs/loop.md); "
                                      "several files (e.g. the data and a design's results) are one data set"),
    model: Optional[Path] = typer.Option(None, "--model", help="start from this calibration TOML (default: the "
                                         "robot's base model)"),
    robot: Optional[Path] = RobotOpt,
    effects: Optional[str] = EffectsOpt,
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    trust_effects: bool = TrustEffectsOpt,
    tip_mass_kg: Optional[float] = TipMassOpt,
    rho_kg_m: Optional[float] = RhoOpt,
    candidates: Optional[str] = typer.Option(None, "--candidates", help="only try these effects (comma-separated)"),
    threshold: float = typer.Option(DELTA_BIC, "--min-delta-bic", help="add an effect while it lowers BIC by this much"),
    folds: int = typer.Option(CV_FOLDS, "--folds", help="cross-validation folds (whole lengths held out)"),
    save: Optional[Path] = typer.Option(None, "--save", help="write the selected model into this calibration TOML "
                                        "(and append to its history)"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write the step, ranking and residual plots here"),
    noise_mm: Optional[float] = typer.Option(None, "--noise-mm", help="the measurement noise (σ, mm), when the data "
                                             "cannot tell it (no repeated conditions, no visible resolution)"),
    robust: bool = typer.Option(False, "--robust", help="a soft-L1 loss: outliers weigh less in every fit"),
    write_effect: Optional[Path] = typer.Option(None, "--write-effect", help="when the model is inadequate, write "
                                                "the missing term it found as a user effect (FILE.py, for "
                                                "--effects-file)"),
    json_out: bool = JsonOpt,
):
    """Which physical effect is the model missing? Rank candidates by BIC, add while ΔBIC ≥ 10, with CV and CIs;
    then: does the result explain the data to the noise, and if not, what form has the missing term?"""
    from ..analysis.diagnose import diagnose, plot_diagnosis, save_calibration
    from ..robot import Robot

    use_effects(effects_file, trust_effects)
    _check_diagnose_options(data, model, plot, save, folds, tip_mass_kg, rho_kg_m, threshold, noise_mm, write_effect)
    from ..analysis.design import read_measurement_files

    meas = read_measurement_files(data, robot=Robot.load(robot))
    data = data[0] if len(data) == 1 else " + ".join(str(p) for p in data)
    if model:
        start = _model_from_file(model, meas, effects_file, tip_mass_kg, rho_kg_m, effects)
    else:
        start = _base_model(meas.kind, robot, effects, effects_file, tip_mass_kg, rho_kg_m)
    # the boom cannot bend behind its pitch axis: a length effect may add at most the boom
    # that lies between the stated clamp and that axis (the robot's boom_length_offset_m)
    behind = Robot.load(robot).boom_length_offset_m
    noise = None if noise_mm is None else noise_mm * (1e-3 if meas.unit == "m" else 1e-2)
    diag = diagnose(meas, start, candidates=split_names(candidates) or None, threshold=threshold, folds=folds,
                    max_extra_length_m=behind, noise=noise, robust=robust)
    payload = diag.to_dict()
    if write_effect is not None:
        payload["effect_written"] = _write_effect(diag, write_effect)
    adequacy = diag.frequency_adequacy()
    for key, value in adequacy.items():  # the general adequacy report, where diagnose has one, takes precedence
        payload.setdefault(key, value)
    if plot:
        payload["plots"] = [str(p) for p in plot_diagnosis(diag, plot)]
    if save:
        payload.update(save_calibration(diag, save, data))
    if json_out:
        emit_json(payload)
        return
    from ..reports.diagnosis import diagnosis_text

    console.print(diagnosis_text(diag, str(data), diag.to_dict(), adequacy), markup=False, highlight=False,
                  soft_wrap=True)
    if plot:
        console.print(f"wrote {len(payload['plots'])} figure(s) in {plot}")
    if save:
        console.print(f"saved {save} (history version {payload['history_version']} in {payload['history']})")
    if payload.get("effect_written"):
        console.print(f"wrote the missing term as the user effect {write_effect.stem} in {write_effect}: try it with "
                      f"--effects-file {write_effect}", highlight=False)


def _check_diagnose_options(data, model, plot, save, folds, tip_mass_kg, rho_kg_m, threshold, noise_mm,
                            write_effect) -> None:
    checks.output_dir("--plot", plot)
    _check_save(save)
    if folds < 2:
        raise ConfigError(f"--folds must be ≥ 2, not {folds}")
    checks.model_options(tip_mass_kg, rho_kg_m)
    checks.number("--min-delta-bic", threshold, ge=0)
    checks.input_files("DATA", data, "measurements file")
    checks.input_file("--model", model, "calibration file")
    checks.number("--noise-mm", noise_mm, gt=0, unit="mm")
    if write_effect is not None and (write_effect.suffix != ".py" or not write_effect.stem.isidentifier()):
        raise ConfigError(f"--write-effect {write_effect}: give a .py file whose name is a Python identifier "
                          "(it names the effect), e.g. missing_term.py")
    # a file diagnose wrote before is replaced; a user's file of that name never is
    checks.own_or_new("--write-effect", write_effect, "effect file",
                      own_header=b'"""A user effect written by longreach diagnose --write-effect')


def _write_effect(diag, path: Path) -> str:
    """The missing term as a user effect file, or a ConfigError saying why there is none."""
    from ..analysis.form import write_effect as write_effect_file

    if diag.form is None or not diag.form.found:
        why = "the model explains the data to the noise" if diag.verdict != "inadequate" else \
            "no term of the library explains the residual"
        raise ConfigError(f"--write-effect {path}: nothing written: {why}")
    return str(write_effect_file(diag.form, path))


# ---- history ---------------------------------------------------------------------------

@command("history")
def history_cmd(
    calibration: Path = typer.Argument(..., help="calibration TOML whose history to show"),
    json_out: bool = JsonOpt,
):
    """How the error fell across the versions of a calibration (every --save appends one)."""
    from rich.table import Table

    from ..analysis.history import history_path, history_summary, read_history

    rows = history_summary(read_history(calibration))
    if json_out:
        emit_json({"calibration": str(calibration), "history": str(history_path(calibration)), "versions": rows})
        return
    t = Table(title=f"history of {calibration}")
    kinds = {r["kind"] for r in rows}
    cols = ["ver.", "time (UTC)", "command"] + (["kind"] if len(kinds) > 1 else []) + ["effects", "n", "RMS", "change"]
    for col in cols:
        t.add_column(col)
    for r in rows:
        unit = r["rms_unit"]
        change = "" if r["rms_ratio"] is None else f"×{r['rms_ratio']:.2f}"
        cells = [str(r["version"]), r["time_utc"][:16].replace("T", " "), r["command"]]
        cells += [r["kind"]] if len(kinds) > 1 else []
        cells += [", ".join(r["effects"]) or "base only", str(r["n"]), _mm(r["rms"], unit), change]
        t.add_row(*cells)
    console.print(t)
    for r in (r for r in rows if r["command"] == "design"):  # a design step: what it planned
        console.print(f"v{r['version']} design: {r['note']}", highlight=False)
    data = {(Path(r["data_file"]).name, r["data_sha256"][:12]) for r in rows}
    for name, h in sorted(data):
        console.print(f"data: {name} (sha256 {h}…)", highlight=False)


# ---- the loop end to end ------------------------------------------------------------------

@command("loop")
def loop_cmd(
    truth: Path = typer.Option(..., "--truth", help="truth file: the robot as it really is (sim), e.g. "
                               "experiments/hidden_shoulder.toml"),
    out: Path = typer.Option(..., "--out", help="folder for every step's files (before/, after/, maps, poses, "
                             "corrected.toml, compare.csv, figures/)"),
    spec: Path = typer.Option(resource("experiments/grid_375_fused.toml"), "--spec",
                              show_default="shipped grid_375_fused.toml",
                              help="grid spec (default experiments/grid_375_fused.toml: the model-aware controller)"),
    model: Optional[Path] = typer.Option(None, "--model", help="what the controller believes at first (default: "
                                         "the robot file's boom)"),
    robot: Optional[Path] = RobotOpt,
    design: Optional[Path] = typer.Option(None, "--design", help="pose design (as simulate poses --design)"),
    noise_mm: float = typer.Option(0.5, "--noise-mm", help="mocap noise of the poses"),
    seed: int = typer.Option(0, "--seed", min=0, help="run seed of both grids"),
    max_pitch_deg: float = typer.Option(30.0, "--max-pitch-deg", help="where the effect matters: pitch at most"),
    min_length_m: float = typer.Option(1.5, "--min-length-m", help="where the effect matters: d3 at least"),
    workers: int = typer.Option(min(2, os.cpu_count() or 1), "--workers", show_default="2 on two or more cores",
                                help="local worker processes: 2 or more run the independent grids (repeat, "
                                "oracle) beside the before → diagnose → after chain (the same numbers as 1)"),
    resume: bool = typer.Option(False, "--resume", help="finish an interrupted loop in --out"),
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    trust_effects: bool = TrustEffectsOpt,
    json_out: bool = JsonOpt,
):
    """run-grid → tube-report/build-map → simulate poses → diagnose → run-grid --model → compare-maps, and the
    acceptance: the median task error where the effect matters falls ≥ 1.5×, no condition worse than its spread."""
    from rich.table import Table

    from ..analysis.loop import Region, run_loop

    use_effects(effects_file, trust_effects)
    checks.nonnegative("--noise-mm", noise_mm, "mm")
    checks.number("--max-pitch-deg", max_pitch_deg, unit="°")
    checks.nonnegative("--min-length-m", min_length_m, "m")
    checks.number("--workers", workers, ge=1)
    checks.input_file("--model", model, "calibration file")  # --truth and --spec: run_loop names them
    checks.output_dir("--out", out)

    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not resume:
        raise ConfigError(f"--out {out}: already holds files; pass --resume to finish that loop, or choose another")

    def progress(step):
        if not json_out:
            console.print(f"[bold]loop:[/bold] {step} …")

    res = run_loop(truth, spec, out, robot_file=robot, start_model=model, seed=seed, pose_design=design,
                   noise_mm=noise_mm, region=Region(max_pitch_deg, min_length_m), workers=workers, resume=resume,
                   plots=True, progress=progress)
    payload = res.to_dict()
    if json_out:
        emit_json(payload)
        return
    d, a = res.diagnosis, res.acceptance
    found = "; ".join(f"{k} {p['value']:.4g} [{p['ci95'][0]:.4g}, {p['ci95'][1]:.4g}] {p['unit']}"
                      for k, p in payload["diagnosis"]["params"].items())
    console.print(f"diagnosed from {len(d.data)} poses: {', '.join(d.selected) or 'nothing'} — {found}",
                  highlight=False)
    t = Table(title=f"median task error where the effect matters ({a['region']}, {a['n_region']} conditions)")
    for col in ("", "before", "after", "reduction"):
        t.add_column(col)
    t.add_row(a["region"], f"{a['median_before_m'] * 1e3:.2f} mm", f"{a['median_after_m'] * 1e3:.2f} mm",
              f"×{a['reduction_x']:.2f} (target ≥ {a['min_reduction_x']:g})")
    t.add_row("whole grid", f"{a['median_before_all_m'] * 1e3:.2f} mm", f"{a['median_after_all_m'] * 1e3:.2f} mm",
              f"×{a['median_before_all_m'] / a['median_after_all_m']:.2f}")
    if a.get("oracle_reduction") is not None:
        t.add_row("oracle (the true model)", f"{a['median_before_m'] * 1e3:.2f} mm",
                  f"{a['oracle_median_after_m'] * 1e3:.2f} mm", f"×{a['oracle_reduction']:.2f}")
    console.print(t)
    if a.get("verdict"):
        console.print(f"oracle: {a['verdict']}", highlight=False, markup=False)
    for w in a["worse_than_spread"]:
        console.print(f"worse by more than the run-to-run spread: pitch {w['pitch_deg']:g}°, d3 {w['length_m']:g} m, "
                      f"{w['speed_mm_s']:g} mm/s: {w['e_before_m'] * 1e3:.2f} → {w['e_after_m'] * 1e3:.2f} mm "
                      f"(spread {w['spread_m'] * 1e3:.2f} mm)", highlight=False)
    verdict = "[green]passed[/green]" if a["passed"] else "[red]not passed[/red]"
    console.print(f"acceptance {verdict}; files in {out} (compare-maps {out / 'before_map.parquet'} "
                  f"{out / 'after_map.parquet'}), {len(res.plots)} figure(s) in {out / 'figures'}")
