"""calibrate-ei: EI (and chosen effects) from static deflection data."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from . import checks
from .app import command, console, emit_json
from .options import EffectsFileOpt, EffectsOpt, JsonOpt, RhoOpt, RobotOpt, TipMassOpt, static_model

CONDITIONS = ["length_m", "load_n", "pitch_deg"]


def fit_summary(result, data, noise_m: float | None = None) -> dict:
    """The JSON body shared by calibrate-ei and friends (SPEC §5 keys), with the fit's adequacy."""
    from ..analysis.summaries import calibration_summary

    return calibration_summary(result, data, noise_m)


def print_fit(summary: dict, title: str) -> None:
    from ..reports.fits import calibration_text

    console.print(calibration_text(summary, title), markup=False, highlight=False, soft_wrap=True)


@command("calibrate-ei")
def calibrate_ei(
    data: Path = typer.Argument(..., help="deflection measurements (CSV/parquet; SPEC §4)"),
    effects: Optional[str] = EffectsOpt,
    effects_file: Optional[List[Path]] = EffectsFileOpt,
    tip_mass_kg: Optional[float] = TipMassOpt,
    rho_kg_m: Optional[float] = RhoOpt,
    robot: Optional[Path] = RobotOpt,
    save: Optional[Path] = typer.Option(None, "--save", help="write the fitted model into this calibration TOML"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write Fig. 2B-style fit and residual plots here"),
    noise_mm: Optional[float] = typer.Option(None, "--noise-mm", help="the measurement noise (σ, mm) for the "
                                             "adequacy test, when the data cannot tell it"),
    json_out: bool = JsonOpt,
):
    """Fit EI (and the chosen effects) to static deflection data, with 95% CIs, residuals by condition and
    whether the model explains the data to the noise."""
    from ..calibration.deflection import fit_deflection, read_deflection
    from ..io import file_sha256
    from ..physics.model import save_model

    checks.model_options(tip_mass_kg, rho_kg_m)
    checks.input_file("DATA", data, "deflection file")
    checks.output_dir("--plot", plot)
    if save is not None and (save.suffix.lower() != ".toml" or save.is_dir()):
        raise checks.OptionError(f"--save {save}: a calibration is a .toml file")
    checks.writable("--save", save)
    checks.number("--noise-mm", noise_mm, gt=0, unit="mm")
    _, model = static_model(robot, effects, effects_file, tip_mass_kg, rho_kg_m)
    measurements = read_deflection(data)
    result = fit_deflection(measurements, model)
    summary = fit_summary(result, measurements, None if noise_mm is None else noise_mm * 1e-3)
    if plot:
        summary["plots"] = [str(p) for p in __import__("longreach.calibration.plots", fromlist=["x"])
                            .plot_deflection_fit(measurements, result, plot)]
    if save:
        from ..analysis.history import append_history
        from ..io.files import ctrl_c_held

        with ctrl_c_held():  # the calibration and its history's new version, both or neither
            save_model(save, result.model, extra={"fit": {"static": {
                "data": str(data), "data_sha256": file_sha256(data), "rms_m": result.rms, "n": result.n}}})
            append_history(save, result, data)
        summary["saved"] = str(save)
    if json_out:
        emit_json(summary)
    else:
        print_fit(summary, f"calibrate-ei {data}")
        if save:
            console.print(f"saved {save}")
