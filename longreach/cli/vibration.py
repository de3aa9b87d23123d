"""fit-vibration: damped-sinusoid fits of boom vibration records and the f_n(L) model."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ..errors import ConfigError, DataError, FitError
from . import checks
from .app import command, console, emit_json
from .options import EffectsFileOpt, JsonOpt, OverwriteOpt, RhoOpt, RobotOpt, start_model

OUT_SUFFIXES = (".parquet", ".pq", ".csv")


def _check_outputs(out: Optional[Path], save: Optional[Path], plot: Optional[Path], overwrite: bool) -> None:
    if out is not None and out.suffix.lower() not in OUT_SUFFIXES:
        raise DataError(f"{out}: --out must end in .parquet or .csv")
    checks.output_file("--out", out, overwrite, suffixes=OUT_SUFFIXES)
    if save is not None and (save.suffix.lower() != ".toml" or save.is_dir()):
        raise ConfigError(f"{save}: --save writes a calibration TOML; give a .toml path")
    checks.writable("--save", save)
    if plot is not None and plot.exists() and not plot.is_dir():
        raise DataError(f"{plot}: --plot needs a folder, and this is a file")
    checks.output_dir("--plot", plot)


def _fmt_ci(ci) -> str:
    return f"[{ci[0]:.4g}, {ci[1]:.4g}]"


def _print_summary(payload: dict) -> None:
    from ..reports.fits import vibration_text

    console.print(vibration_text(payload), markup=False, highlight=False, soft_wrap=True)


@command("fit-vibration")
def fit_vibration(
    records: List[Path] = typer.Argument(..., help="vibration records (CSV/parquet: t_s or t, accel_x…, optional pitch_pos)"),
    length_m: Optional[float] = typer.Option(None, "--length-m", help="boom length of the record(s) (default: a length_m column or the file name, e.g. 42p6in, 150cm, 1.2m)"),
    length_offset_m: float = typer.Option(0.0, "--length-offset-m", help="added to each record's length to give the free length of the model (the authors' step files: 0.265)"),
    window: str = typer.Option("auto", "--window", help="auto (excitation end → noise floor), full (excitation end → record end) or T0:T1 in the record's seconds, either end open (4:)"),
    axis: str = typer.Option("auto", "--axis", help="signal to fit: auto (the axis with most oscillation energy), pc (first principal component) or a column name"),
    effects: Optional[str] = typer.Option(None, "--effects", help="vibration effects to add to the cantilever, comma-separated (e.g. joint_compliance,length_offset)"),
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    tip_mass_kg: Optional[float] = typer.Option(None, "--tip-mass-kg", help="mass at the boom tip during the test (default: the robot's end_mass_kg)"),
    rho_kg_m: Optional[float] = RhoOpt,
    robot: Optional[Path] = RobotOpt,
    out: Optional[Path] = typer.Option(None, "--out", help="write the frequency measurements here (.parquet or .csv; SPEC §4)"),
    save: Optional[Path] = typer.Option(None, "--save", help="write the fitted f(L) model into this calibration TOML ([vibration] table)"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write each record's fit and f(L) with the models into this folder"),
    overwrite: bool = OverwriteOpt,
    json_out: bool = JsonOpt,
):
    """Fit a damped sinusoid to each record (f_n, ζ with 95% CIs, chosen window, R²) and the f_n(L) model."""
    from ..calibration.vibration import (fit_length_models, fit_record, frequency_table, parse_window, read_record,
                                         save_frequency_model, write_frequencies)
    from ..calibration.deflection import MAX_BOOM_M
    from ..io import provenance
    from ..robot import Robot

    seen: dict = {}
    for r in records:  # one record twice is not two lengths: the f(L) fit would count it twice
        if r.resolve() in seen:
            raise checks.OptionError(f"RECORDS {r}: given twice (also as {seen[r.resolve()]}); give each record once")
        seen[r.resolve()] = r
    _, w0, w1 = parse_window(window)
    for end in (w0, w1):
        checks.nonnegative("--window", end, "s", why=f"'{window}' names times in the record")
    _check_outputs(out, save, plot, overwrite)
    checks.model_options(tip_mass_kg, rho_kg_m)
    checks.positive("--length-m", length_m, "m")
    checks.number("--length-m", length_m, le=MAX_BOOM_M, unit="m", why="longer than any boom: a length in mm? give metres")
    checks.number("--length-offset-m", length_offset_m, unit="m")
    checks.input_files("RECORDS", records, "vibration record")
    rob = Robot.load(robot)
    model = start_model(rob, "vibration", effects, effects_file, tip_mass_kg, rho_kg_m)
    mass = model.end_mass
    mass_source = ("--tip-mass-kg" if tip_mass_kg is not None
                   else f"the robot's end_mass_kg in {Path(rob.source).name if rob.source else 'the robot file'}")

    fits = [fit_record(read_record(p, length_m=length_m, length_offset_m=length_offset_m), window=window,
                       axis=axis, tip_mass_kg=mass) for p in records]
    table = frequency_table(fits)

    models, model_note = fit_length_models(table, model, source=", ".join(str(p) for p in records[:3])
                                           + (" …" if len(records) > 3 else ""))
    if not models and save is not None:
        raise FitError(f"{save}: --save needs the f(L) model, which needs records at two or more lengths")
    chosen = models[-1] if models else None

    notes = []
    if chosen is not None and not chosen.effects and chosen.rms_rel > 0.1:
        notes.append(f"the pure cantilever misses f_n by {100 * chosen.rms_rel:.0f}% RMS; "
                     "try --effects joint_compliance (the base joint as a torsional spring)")
    outputs = {"out": None, "save": None, "plots": []}
    if out is not None:
        write_frequencies(table, out, provenance=provenance(records, window=window, axis=axis,
                                                             length_offset_m=length_offset_m, tip_mass_kg=mass))
        outputs["out"] = str(out)
    if save is not None and chosen is not None:
        save_frequency_model(save, chosen, rob.end_mass_kg, records, window, length_offset_m, mass)
        outputs["save"] = str(save)
    if plot is not None:
        from ..calibration.vibration_plots import plot_all

        outputs["plots"] = [str(p) for p in plot_all(fits, models, plot)]

    comparison = [m.as_dict() for m in models]
    payload = {
        "records": [f.as_dict() for f in fits],
        "model": comparison[-1] if comparison else None,
        "comparison": comparison,
        "improvement": (models[0].rms_rel / chosen.rms_rel) if len(models) > 1 and chosen.rms_rel > 0 else None,
        "window": window, "axis": axis, "length_offset_m": length_offset_m,
        "tip_mass_kg": mass, "tip_mass_source": mass_source,
        "outputs": outputs, "notes": notes,
    }
    if model_note:
        payload["model_note"] = model_note
    if json_out:
        emit_json(payload)
    else:
        _print_summary(payload)
