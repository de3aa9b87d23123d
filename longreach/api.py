"""The Python API: what the commands do, as functions returning result objects.

>>> import longreach as lr
>>> r = lr.calibrate_ei("deflection_test_040425.csv", tip_mass_kg=0.025484, rho_kg_m=0.188)
>>> r.EI_Nm2, r.rms_m            # 91.246 N·m², 0.00635 m
>>> print(r.report())            # the text calibrate-ei prints
>>> fig = r.plot()               # a matplotlib Figure (no pyplot), or r.plot(ax=my_axes)

Every function takes SI values (units in the argument names) and returns a result of
``longreach.results`` with ``report()``, ``_repr_html_()``, ``plot(ax=None)`` and
``to_dict()`` (the command's ``--json`` body). Data may be a file path or a pandas
DataFrame (canonical columns, or lab-sheet headers with units in parentheses). Bad input
raises a ``longreach.errors.LongreachError`` (``DataError``, ``ConfigError``, ``FitError``)
with a one-line message naming the file, column or argument. Nothing here imports the CLI.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Iterable, Sequence

import pandas as pd

from .errors import ConfigError, DataError
from .resources import resource
from .modelbuild import as_model, effect_names, load_robot, start_model
from .physics.model import BoomModel
from .results import CalibrationResult, DiagnosisResult, GridResult, SpeedResult, TubeResult, VibrationResult
from .robot import Robot

PathLike = str | os.PathLike
Data = PathLike | pd.DataFrame
DEFAULT_GRID_SPEC = resource("experiments/grid_375.toml")  # shipped with the package

__all__ = ["calibrate_ei", "diagnose", "fit_vibration", "grid_spec", "run_grid", "tube_report", "pick_speed", "load_robot",
           "start_model", "read_measurements"]


def _positive(name: str, value, *, zero_ok: bool = False, unit: str = "") -> None:
    if value is None:
        return
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}={value!r}: must be a number{f' ({unit})' if unit else ''}") from None
    if not math.isfinite(v) or not (v >= 0 if zero_ok else v > 0):
        raise ConfigError(f"{name}={value!r}: must be {'≥ 0' if zero_ok else '> 0'}{f' {unit}' if unit else ''}")


def read_measurements(data: Data | Sequence[PathLike], kind: str | None = None, robot: PathLike | Robot | None = None):
    """Deflection, frequency or pose measurements (``analysis.measurements.Measurements``) from a path,
    several paths (one data set) or a DataFrame; ``kind`` None = recognised from the columns."""
    from .analysis.measurements import measurements_from_frame, read_measurements as read_file

    rob = None if robot is None else load_robot(robot)
    if isinstance(data, pd.DataFrame):
        return measurements_from_frame(data, kind, robot=rob)
    if isinstance(data, (list, tuple)):
        from .analysis.design import read_measurement_files

        return read_measurement_files([Path(p) for p in data], robot=rob if rob is not None else Robot.load())
    path = Path(data)
    if path.is_dir():
        raise DataError(f"{path}: is a folder; give the measurements file")
    return read_file(path, kind, robot=rob)


def _label(data) -> str:
    if isinstance(data, pd.DataFrame):
        return "<DataFrame>"
    if isinstance(data, (list, tuple)):
        return " + ".join(str(p) for p in data)
    return str(data)


def calibrate_ei(data: Data, *, effects: str | Iterable[str] = (), tip_mass_kg: float | None = None,
                 rho_kg_m: float | None = None, robot: PathLike | Robot | None = None, noise_mm: float | None = None,
                 effects_files: Sequence[PathLike] = ()) -> CalibrationResult:
    """Fit EI (N·m²) and the chosen ``effects`` to static deflection data (``calibrate-ei``).

    ``tip_mass_kg``/``rho_kg_m`` replace the robot file's end mass and boom density; ``noise_mm``
    is the measurement σ for the adequacy test when the data cannot tell it. The result holds the
    fit (``.fit``: parameters with 95% CIs, residuals), ``.EI_Nm2``, ``.rms_m`` and the summary.
    """
    from .analysis.summaries import calibration_summary
    from .calibration.deflection import fit_deflection

    _positive("tip_mass_kg", tip_mass_kg, zero_ok=True, unit="kg")
    _positive("rho_kg_m", rho_kg_m, unit="kg/m")
    _positive("noise_mm", noise_mm, unit="mm")
    model = start_model("static", robot, effects, effects_files, tip_mass_kg, rho_kg_m)
    meas = read_measurements(data, "static")
    fit = fit_deflection(meas.deflection, model)
    summary = calibration_summary(fit, meas.deflection, None if noise_mm is None else noise_mm * 1e-3)
    return CalibrationResult(fit, meas.deflection, summary, _label(data))


def diagnose(data: Data | Sequence[PathLike], *, model: BoomModel | PathLike | None = None,
             robot: PathLike | Robot | None = None, effects: str | Iterable[str] = (),
             tip_mass_kg: float | None = None, rho_kg_m: float | None = None,
             candidates: str | Iterable[str] | None = None, min_delta_bic: float | None = None,
             folds: int | None = None, noise: float | None = None, robust: bool = False,
             effects_files: Sequence[PathLike] = ()) -> DiagnosisResult:
    """Which physical effect is the model missing? (``diagnose``): rank candidates by ΔBIC, add while
    ΔBIC ≥ ``min_delta_bic`` (default 10), with cross-validated RMS over ``folds`` and CIs, then judge
    whether the selection explains the data to the noise.

    ``model``: the start (a ``BoomModel`` or a calibration TOML; default the robot's base model);
    ``noise``: the measurement σ in the data's unit (m for deflections and poses, relative for
    frequencies) when the data cannot tell it; ``robust``: a soft-L1 loss.
    """
    from .analysis import diagnose as dg
    from .analysis.summaries import frequency_adequacy_of

    if folds is not None and int(folds) < 2:
        raise ConfigError(f"folds={folds}: must be ≥ 2")
    if min_delta_bic is not None and not float(min_delta_bic) >= 0:
        raise ConfigError(f"min_delta_bic={min_delta_bic}: must be ≥ 0")
    _positive("noise", noise)
    rob = load_robot(robot)
    meas = read_measurements(data, robot=rob)
    start = as_model(model, meas.kind, rob, effects, effects_files, tip_mass_kg, rho_kg_m)
    diag = dg.diagnose(meas, start, candidates=effect_names(candidates) or None,
                       threshold=dg.DELTA_BIC if min_delta_bic is None else float(min_delta_bic),
                       folds=dg.CV_FOLDS if folds is None else int(folds),
                       max_extra_length_m=rob.boom_length_offset_m, noise=noise, robust=robust)
    payload = diag.to_dict()
    freq = frequency_adequacy_of(meas, diag)
    for key, value in freq.items():
        payload.setdefault(key, value)
    return DiagnosisResult(diag, payload, _label(data), freq)


def fit_vibration(records: PathLike | Sequence[PathLike], *, length_m: float | None = None,
                  length_offset_m: float = 0.0, window: str = "auto", axis: str = "auto",
                  effects: str | Iterable[str] = (), tip_mass_kg: float | None = None, rho_kg_m: float | None = None,
                  robot: PathLike | Robot | None = None, effects_files: Sequence[PathLike] = ()) -> VibrationResult:
    """Damped-sinusoid fit of each vibration record (f_n Hz, ζ with 95% CIs, window, R²) and the
    f_n(L) model with the chosen vibration ``effects`` (``fit-vibration``).

    ``length_m``: the records' boom length (default: a length_m column or the file name);
    ``length_offset_m``: added to each record's length to give the model's free length;
    ``window``: 'auto', 'full' or 'T0:T1' (s); ``axis``: 'auto', 'pc' or a column name.
    """
    from .analysis.summaries import fit_vibration_records
    from .calibration.vibration import parse_window

    paths = [Path(records)] if isinstance(records, (str, os.PathLike)) else [Path(p) for p in records]
    if not paths:
        raise ConfigError("records: give at least one vibration record")
    parse_window(window)
    _positive("tip_mass_kg", tip_mass_kg, zero_ok=True, unit="kg")
    _positive("rho_kg_m", rho_kg_m, unit="kg/m")
    _positive("length_m", length_m, unit="m")
    rob = load_robot(robot)
    model = start_model("vibration", rob, effects, effects_files, tip_mass_kg, rho_kg_m)
    source = "tip_mass_kg" if tip_mass_kg is not None else \
        f"the robot's end_mass_kg in {Path(rob.source).name if rob.source else 'the robot file'}"
    fits, models, payload = fit_vibration_records(paths, model, length_m=length_m, length_offset_m=length_offset_m,
                                                  window=window, axis=axis, mass_source=source)
    return VibrationResult(fits, models, payload)


def grid_spec(path: PathLike | None = None, **grid) -> dict:
    """A grid spec as a dict (default ``experiments/grid_375.toml``), its ``[grid]`` axes replaced by
    ``grid`` (e.g. ``pitch_deg=[0], length_m=[0.6], speed_mm_s=[17, 80], repetitions=1``): a smaller
    experiment for ``run_grid(out, spec)`` without writing a TOML."""
    from .io import load_toml

    path = Path(path) if path is not None else DEFAULT_GRID_SPEC
    if not path.is_file():
        raise ConfigError(f"spec {path}: no such file (the grid spec)")
    spec = load_toml(path)
    unknown = sorted(set(grid) - set(spec.get("grid", {})) - {"g_m_s2", "end_mass_kg", "EI_scale"})
    if unknown:
        raise ConfigError(f"grid_spec: unknown [grid] key(s) {', '.join(unknown)} (known: "
                          f"{', '.join(sorted(spec.get('grid', {})))})")
    spec["grid"] = {**spec.get("grid", {}), **grid}
    return spec


def run_grid(out: PathLike, spec: PathLike | dict | None = None, *, backend: str = "sim", truth: PathLike | None = None,
             model: PathLike | None = None, seed: int = 0, limit: int | None = None, workers: int = 1,
             robot: PathLike | None = None, resume: bool = False, backend_options: dict | None = None) -> GridResult:
    """Run the trial grid into the RUN folder ``out`` (``run-grid``): ``spec`` a grid TOML or its dict
    (default ``experiments/grid_375.toml``), on ``backend`` ('sim' or 'hardware'); ``truth`` what the
    sim's plant really is, ``model`` the calibration the controller believes; ``limit`` runs at most
    that many of the missing trials; ``resume`` finishes an interrupted run."""
    from .analysis.summaries import grid_summary
    from .experiments.grid import GridSpec, run_grid as run
    from .experiments.speed import check_grid_speeds

    if isinstance(spec, dict):
        gs = GridSpec.from_dict(spec, source="spec (a dict)")
    else:
        path = Path(spec) if spec is not None else DEFAULT_GRID_SPEC
        if not path.is_file():
            raise ConfigError(f"spec {path}: no such file (the grid spec)")
        gs = GridSpec.load(path)
    for name, p in (("truth", truth), ("model", model), ("robot", robot)):
        if p is not None and not Path(p).is_file():
            raise ConfigError(f"{name} {p}: no such file")
    check_grid_speeds(gs, robot, model)
    t0 = time.perf_counter()
    res = run(gs, Path(out), seed=seed, backend=backend, robot_file=robot, model_file=model, truth=truth,
              resume=resume, workers=workers, backend_options=backend_options, limit=limit)
    summary = grid_summary(res, seed, backend, workers, time.perf_counter() - t0)
    return GridResult(res, summary)


def tube_report(run: PathLike | GridResult, *, metric: str = "point95", align: str = "none",
                min_points: int | None = None, reference: PathLike | None = None,
                out: PathLike | None = None, overwrite: bool = False,
                camera_truth: bool = False) -> TubeResult:
    """Task tubes per condition (the union of its repetitions) and per trial, and the task error e (m)
    (``tube-report``). ``metric``: 'point95' (the authors' code) or 'tube95' (the paper's text);
    ``align``: 'none', 'fit' or 'fit-reference'; ``reference``: a goal file for every trial (default:
    each trial's stored reference); ``out``: also write the tubes table (parquet) there;
    ``camera_truth``: also score trials recorded on the camera's pose (no motion capture)."""
    from .analysis.summaries import stored_references, tube_summary
    from .experiments import trials as trials_io
    from .experiments.tube import DEFAULT_MIN_POINTS, METRICS, evaluate_run, load_reference

    run = run.run_dir if isinstance(run, GridResult) else Path(run)
    if metric not in METRICS:
        raise ConfigError(f"metric={metric!r}: must be one of {', '.join(METRICS)}")
    if align not in ("none", "fit", "fit-reference"):
        raise ConfigError(f"align={align!r}: must be one of none, fit, fit-reference")
    if not run.is_dir():
        raise DataError(f"{run}: no such RUN folder (from import-trials or run-grid)")
    trials, samples = trials_io.read_run(run)
    if reference is not None:
        trials, refs = trials.assign(reference_id="given"), {"given": load_reference(reference)}
    else:
        trials, refs = stored_references(run, trials, samples)
    rep = evaluate_run(trials, samples, refs, metric=metric, align=align,
                       min_points=DEFAULT_MIN_POINTS if min_points is None else int(min_points),
                       camera_truth=camera_truth)
    if out is not None:
        _write_tubes(Path(out), rep, run, metric, align, overwrite)
    return TubeResult(rep, tube_summary(run, rep, metric, align, out))


def _write_tubes(out: Path, rep, run: Path, metric: str, align: str, overwrite: bool) -> None:
    from .experiments import trials as trials_io
    from .experiments.tube import METRIC_TEXT
    from .io import claim_output, provenance, write_parquet

    if out.suffix.lower() not in (".parquet", ".pq"):
        raise ConfigError(f"out {out}: the tubes table is a .parquet file")
    if out.exists() and not overwrite:
        raise ConfigError(f"out {out}: exists; pass overwrite=True to replace it")
    out = claim_output(out, overwrite=True)
    write_parquet(rep.table(), out, provenance=provenance([run / trials_io.TRIALS_FILE], run=str(run), metric=metric,
                                                          align=align, metric_description=METRIC_TEXT[metric]),
                  units={"e_m": "m", "point95_m": "m", "tube95_m": "m", "radii_m": "m", "spread_m": "m"})


def _error_map(source):
    from .experiments.error_map import ErrorMap

    if isinstance(source, ErrorMap):
        return source
    if isinstance(source, TubeResult):
        return source.error_map()
    path = Path(source)
    if not path.is_file():
        raise DataError(f"{path}: no such file (an error map from build-map, or a tubes.parquet)")
    return ErrorMap.load(path)


def pick_speed(error_map, max_error_m: float, *, pitch_deg: float | None = None, length_m: float | None = None,
               hooks: PathLike | pd.DataFrame | None = None, extrapolate: bool = False) -> SpeedResult:
    """The largest speed s* (mm/s) with e ≤ ē = ``max_error_m`` at every speed up to it (paper eq. 12,
    ``pick-speed``), at one configuration (``pitch_deg`` θ2, ``length_m`` d3) or per hook (a CSV/TOML
    or DataFrame of hook, pitch_deg, length_m: Table I). ``error_map``: an ``ErrorMap``, a
    ``TubeResult``, or a map/tubes parquet file."""
    from .analysis.summaries import speed_warnings
    from .experiments.speed import pick_speed as pick, pick_speeds, read_hooks

    _positive("max_error_m", max_error_m, unit="m")
    emap = _error_map(error_map)
    if hooks is not None:
        if isinstance(hooks, pd.DataFrame):
            missing = [c for c in ("hook", "pitch_deg", "length_m") if c not in hooks.columns]
            if missing:
                raise DataError(f"hooks: missing column(s) {', '.join(missing)} (a hook table has hook, pitch_deg, "
                                f"length_m); columns present: {', '.join(map(str, hooks.columns))}")
        table = pick_speeds(emap, hooks if isinstance(hooks, pd.DataFrame) else read_hooks(hooks), float(max_error_m),
                            extrapolate=extrapolate)
        summary = {"map": emap.source, "max_error_m": float(max_error_m), "hooks": table.to_dict("records"),
                   "warnings": speed_warnings(emap, list(table.itertuples()))}
        return SpeedResult(emap, summary, table=table)
    if pitch_deg is None or length_m is None:
        raise ConfigError("give pitch_deg and length_m (or hooks=)")
    p = pick(emap, float(pitch_deg), float(length_m), float(max_error_m), extrapolate=extrapolate)
    return SpeedResult(emap, {"map": emap.source, **p.as_dict(), "warnings": speed_warnings(emap, [p])}, pick=p)
