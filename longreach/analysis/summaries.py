"""The summary dicts of fits and runs (the commands' ``--json`` bodies), built from library results.

Each function here is the library twin of the dict a command builds (``cli.calibrate.fit_summary``,
the payloads of ``cli.vibration.fit_vibration``, ``cli.evaluate.tube_report`` and
``cli.grid.run_grid_cmd``), so that ``longreach.api`` and the CLI can print the same numbers.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import pandas as pd

from ..errors import FitError
from .residuals import residual_table

CONDITIONS = ["length_m", "load_n", "pitch_deg"]
TUBE_CONDITION_COLUMNS = ["pitch_deg", "length_m", "speed_mm_s", "e_m", "n_trials", "n_full_trials", "point95_m",
                          "tube95_m", "max_m", "spread_m", "n_points", "n_nan_dropped", "status", "offset_x_m",
                          "offset_y_m", "offset_z_m", "suspect"]
TUBE_TRIAL_COLUMNS = ["trial_id", "pitch_deg", "length_m", "speed_mm_s", "rep", "status", "reason", "e_m",
                      "point95_m", "tube95_m", "n_points", "suspect"]


def calibration_summary(result, data, noise_m: float | None = None) -> dict:
    """calibrate-ei's JSON body (SPEC §5 keys: EI_Nm2, EI_ci95_Nm2, rms_m, n, effects) with the adequacy."""
    from .adequacy import assess_deflection_fit

    base = result.param("gravity_bending.EI")
    table = residual_table(data.frame, result.residuals[: len(data)], CONDITIONS)
    adequacy = assess_deflection_fit(data, result, noise_m).to_dict()
    return {
        "adequate": adequacy["adequate"], "noise_m": adequacy["noise_m"], "noise_source": adequacy["noise_source"],
        "lack_of_fit": adequacy["lack_of_fit"], "adequacy": adequacy,
        "EI_Nm2": base.value, "EI_ci95_Nm2": list(base.ci95), "rms_m": result.rms, "n": result.n, "bic": result.bic,
        "effects": result.model.describe(),
        "params": {p.key: p.as_dict() for p in result.params},
        "by_condition": table.to_dict(orient="records"),
        "warnings": result.warnings,
    }


def frequency_adequacy_of(meas, diag) -> dict:
    """Frequency data: does the selected f(L) model explain them to their noise? ({} for other kinds)"""
    return diag.frequency_adequacy()


def fit_vibration_records(records: Sequence[str | os.PathLike], model, *, length_m: float | None = None,
                          length_offset_m: float = 0.0, window: str = "auto", axis: str = "auto",
                          mass_source: str = "") -> tuple[list, list, dict]:
    """Fit every record and the f_n(L) models: (record fits, model fits, fit-vibration's JSON body)."""
    from ..calibration.vibration import compare_models, fit_record, frequency_table, read_record

    fits = [fit_record(read_record(p, length_m=length_m, length_offset_m=length_offset_m), window=window,
                       axis=axis, tip_mass_kg=model.end_mass) for p in records]
    table = frequency_table(fits)
    models, model_note = [], ""
    n_needed = 1 + sum(len(model.effect(e).param_names) for e in model.params)
    if len(fits) < n_needed:
        if model.effects:
            raise FitError(f"{len(fits)} record(s) cannot fit the f(L) model cantilever + {', '.join(model.effects)} "
                           f"({n_needed - 1} parameter(s)); give at least {n_needed} records or drop effects")
        model_note = "one record cannot fit EI: give records at two or more lengths for the f(L) model"
    else:
        models = compare_models(table, model, source=", ".join(str(p) for p in records[:3])
                                + (" …" if len(records) > 3 else ""))
    chosen = models[-1] if models else None
    notes = []
    if chosen is not None and not chosen.effects and chosen.rms_rel > 0.1:
        notes.append(f"the pure cantilever misses f_n by {100 * chosen.rms_rel:.0f}% RMS; "
                     "try --effects joint_compliance (the base joint as a torsional spring)")
    comparison = [m.as_dict() for m in models]
    payload = {
        "records": [f.as_dict() for f in fits], "model": comparison[-1] if comparison else None,
        "comparison": comparison,
        "improvement": (models[0].rms_rel / chosen.rms_rel) if len(models) > 1 and chosen.rms_rel > 0 else None,
        "window": window, "axis": axis, "length_offset_m": length_offset_m,
        "tip_mass_kg": model.end_mass, "tip_mass_source": mass_source,
        "outputs": {"out": None, "save": None, "plots": []}, "notes": notes,
    }
    if model_note:
        payload["model_note"] = model_note
    return fits, models, payload


def stored_references(run: Path, trials: pd.DataFrame, samples: pd.DataFrame) -> tuple[pd.DataFrame, dict]:
    """The reference path of every trial of a RUN: the stored ones (references/), else the runner's
    commanded positions in the samples (``experiments.paths.run_references`` with no goal file)."""
    from ..experiments.paths import run_references

    return run_references(run, trials, samples)


def tube_summary(run, report, metric: str, align: str, out=None) -> dict:
    """tube-report's JSON body (SPEC §5: conditions [{pitch_deg, length_m, speed_mm_s, e_m, n_trials}])."""
    from ..experiments.tube import METRIC_TEXT

    return {
        "run": str(run), "out": None if out is None else str(out), "metric": metric,
        "metric_description": METRIC_TEXT[metric], "align": align,
        "conditions": report.conditions[TUBE_CONDITION_COLUMNS].to_dict("records"),
        "trials": report.trials[TUBE_TRIAL_COLUMNS].to_dict("records"), "warnings": list(report.warnings),
        "plots": [], "n_suspect": int(report.conditions["suspect"].sum()),
    }


def grid_summary(res, seed: int, backend: str, workers: int, wall_s: float) -> dict:
    """run-grid's JSON body (SPEC §5: n_trials, n_ok, n_failed, motion_s, wall_s, real_time_factor)."""
    return {"run_dir": str(res.run_dir), "n_trials": res.n_trials, "n_run": res.n_run,
            "n_skipped": res.n_skipped, "n_ok": res.n_ok, "n_failed": res.n_failed,
            "motion_s": res.motion_s, "wall_s": wall_s, "real_time_factor": res.motion_s / wall_s if wall_s else None,
            "seed": seed, "backend": backend, "workers": workers, "scheduler": None, "on_fault": "continue",
            "stopped": res.stopped, "ignored_options": res.ignored_options}


def speed_warnings(emap, picks: list) -> list[str]:
    """pick-speed's warnings (``cli.evaluate._pick_warnings``): a map built on suspect conditions,
    configurations outside the measured grid, s* at the fastest measured speed."""
    from ..experiments.error_map import OutOfGrid

    warnings = []
    if emap.suspect:
        c = emap.suspect[0]
        warnings.append(f"the map is built on {len(emap.suspect)} condition(s) whose e tube-report flagged as not a "
                        f"task error (e.g. pitch {c['pitch_deg']:g}°, length {c['length_m']:g} m, speed "
                        f"{c['speed_mm_s']:g} mm/s: points that do not follow their reference); fix the run before "
                        "trusting speeds from it")
    outside = []
    for p in picks:
        try:
            emap.check_in_grid(p.pitch_deg, p.length_m, emap.speed_mm_s.min())
        except OutOfGrid:
            outside.append(p)
    if outside:
        p = outside[0]
        warnings.append(f"{len(outside)} configuration(s) lie outside the measured grid (e.g. pitch {p.pitch_deg:g}°, "
                        f"length {p.length_m:g} m): their e and s* are extrapolated, not measured")
    fast = [p for p in picks if p.limited_by == "grid"]
    if fast:
        warnings.append(f"s* = {emap.speed_mm_s.max():g} mm/s is the fastest measured speed at {len(fast)} "
                        "configuration(s): e stays below ē there, but the map does not say whether a faster speed "
                        "is safe (it is not extrapolated in speed)")
    return warnings
