"""Evaluation commands (paper §VI, Table I): import-trials, tube-report, build-map,
pick-speed, compare-maps. Parse, call ``longreach.experiments``, print."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, List, Literal, Optional

import typer

from ..errors import DataError
from ..experiments.defaults import DEFAULT_MIN_POINTS, FORMATS
from . import checks
from .app import command, console, emit_json, err_console
from .options import JsonOpt, OverwriteOpt

if TYPE_CHECKING:  # imported where used: `longreach --help` stays cheap
    import numpy as np
    import pandas as pd
    from rich.table import Table

    from ..experiments.error_map import ErrorMap


def _warn(cmd: str, warnings: list[str]) -> None:
    for w in warnings:
        err_console.print(f"longreach {cmd}: warning: {w}", markup=False, highlight=False, soft_wrap=True)


def _floats(text: str, n: int, what: str) -> list[float]:
    import numpy as np

    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise DataError(f"{what} '{text}' must be {n} comma-separated numbers") from None
    if len(vals) != n:
        raise DataError(f"{what} '{text}' must be {n} comma-separated numbers")
    if not all(np.isfinite(vals)):
        raise DataError(f"{what} '{text}' must be {n} finite numbers")
    return vals


def _grid_table(rows: pd.DataFrame, pitch: float, value: str, title: str, scale: float = 1000.0,
                fmt: str = "{:.2f}") -> Table:
    from ..reports.runs import condition_grid

    return condition_grid(rows, pitch, value, title, scale, fmt)


# --------------------------------------------------------------------------- import-trials

@command("import-trials")
def import_trials(
    files: List[Path] = typer.Argument(..., help="trajectory logs: *_CONVERTED.csv, NatNet logs or Motive CSV exports"),
    mapping: Path = typer.Option(..., "--mapping", help="TOML mapping file names → conditions and references "
                                 "(e.g. experiments/giraf_grid.toml)"),
    out: Path = typer.Option(..., "--out", help="RUN directory to write (trials.parquet, samples/, references/)"),
    fmt: Optional[str] = typer.Option(None, "--format", help=f"force the input format ({', '.join(FORMATS)}); default: detect"),
    no_split: bool = typer.Option(False, "--no-split", help="one trial per file (do not split runs into laps)"),
    min_points: int = typer.Option(DEFAULT_MIN_POINTS, "--min-points", help="fewest usable samples a file may have"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing RUN directory"),
    json_out: bool = JsonOpt,
):
    """External trajectory logs → the trials dataset (SPEC §4), laps split into repetitions."""
    from rich.console import Console
    from rich.table import Table

    from ..experiments import trials as trials_io
    from ..experiments.importers import import_files, load_mapping
    from ..io import provenance

    checks.choice("--format", fmt, list(FORMATS))
    checks.number("--min-points", min_points, ge=1)
    checks.input_files("FILES", files, "trajectory log")
    checks.output_dir("--out", out)
    if overwrite and out.is_dir() and any(out.iterdir()) and trials_io.is_run_dir(out):
        trials_io.check_replaceable(out)  # before the reading: a user's file inside the RUN is never deleted
    m = load_mapping(mapping)
    res = import_files(files, m, fmt=fmt, min_points=min_points, split=False if no_split else None)
    prov = provenance([mapping, *files], mapping=str(mapping), format=fmt, split=not no_split)
    trials_io.write_run(out, res.trials, res.samples, res.references, provenance=prov, overwrite=overwrite)
    t = res.trials
    summary = {
        "run": str(out), "n_files": len(res.files), "n_trials": int(len(t)),
        "n_partial": int((t["status"] == "partial").sum()), "n_samples": int(len(res.samples)),
        "n_nan_dropped": int(sum(f["n_nan_dropped"] for f in res.files)),
        "n_conditions": int(t[["pitch_deg", "length_m", "speed_mm_s"]].drop_duplicates().shape[0]),
        "references": sorted(res.references), "files": res.files, "warnings": res.warnings,
    }
    _warn("import-trials", res.warnings)
    if json_out:
        emit_json(summary)
        return
    tab = Table(title=f"import-trials → {out}")
    for col in ("file", "θ2 °", "L m", "s mm/s", "samples", "trials (partial)", "NaN"):
        tab.add_column(col, no_wrap=col == "file", justify="left" if col == "file" else "right")
    for f in sorted(res.files, key=lambda f: (f["pitch_deg"], f["length_m"], f["speed_mm_s"])):
        tab.add_row(Path(f["file"]).name, f"{f['pitch_deg']:g}", f"{f['length_m']:g}", f"{f['speed_mm_s']:g}",
                    str(f["n_samples"]), f"{f['n_trials']} ({f['n_partial']})", str(f["n_nan_dropped"]))
    Console(width=max(console.width, 110)).print(tab)  # file names are long: do not fold them
    console.print(f"{summary['n_trials']} trials ({summary['n_partial']} partial laps, kept and flagged) in "
                  f"{summary['n_conditions']} conditions, {summary['n_samples']} samples → {out}")


# --------------------------------------------------------------------------- tube-report

def _run_references(run: Path, trials: pd.DataFrame, samples: pd.DataFrame, reference: Optional[Path],
                    square_m: Optional[float], plane: str, center_m: Optional[str]) -> tuple[pd.DataFrame, dict]:
    from ..experiments.paths import run_references

    center = _floats(center_m, 3, "--center-m") if center_m and reference is None and square_m is not None else None
    return run_references(run, trials, samples, reference, square_m, plane, center)


def _tube_plots(plot: Path, report, samples: pd.DataFrame, plot_condition: Optional[str],
                plot_pitch: Optional[float]) -> list[str]:
    import numpy as np
    import pandas as pd

    from ..experiments import figures

    plot.mkdir(parents=True, exist_ok=True)
    conds, trials = report.conditions, report.trials
    by_trial = {tid: g[["x_m", "y_m", "z_m"]].to_numpy(float) for tid, g in samples.groupby("trial_id", sort=False, observed=True)}
    offs = {r.trial_id: np.array([r.offset_x_m, r.offset_y_m, r.offset_z_m]) for r in trials.itertuples()}

    def trajs(c):
        sel = trials[np.isclose(trials["pitch_deg"], c.pitch_deg) & np.isclose(trials["length_m"], c.length_m) &
                     np.isclose(trials["speed_mm_s"], c.speed_mm_s)]
        return [by_trial[t] - offs[t] for t in sel["trial_id"] if t in by_trial]

    out = []
    if plot_condition:
        p, L, s = _floats(plot_condition, 3, "--plot-condition")
        chosen = conds[np.isclose(conds["pitch_deg"], p) & np.isclose(conds["length_m"], L) & np.isclose(conds["speed_mm_s"], s)]
        if chosen.empty:
            raise DataError(f"--plot-condition {plot_condition}: no such condition in the run")
    else:  # one example per pitch: the middle length and speed of its grid
        chosen = []
        for p, g in conds.groupby("pitch_deg"):
            Ls, Ss = sorted(g["length_m"].unique()), sorted(g["speed_mm_s"].unique())
            pick = g[np.isclose(g["length_m"], Ls[len(Ls) // 2]) & np.isclose(g["speed_mm_s"], Ss[len(Ss) // 2])]
            chosen.append(pick if len(pick) else g.iloc[[0]])
        chosen = pd.concat(chosen)
    for c in chosen.itertuples():
        k = list(conds.index).index(c.Index)
        path = plot / f"fig5a_pitch{c.pitch_deg:g}_L{c.length_m:g}_s{c.speed_mm_s:g}.png"
        title = (f"Fig. 5A: pitch {c.pitch_deg:g}°, length {c.length_m:g} m, speed {c.speed_mm_s:g} mm/s, "
                 f"{c.n_trials} repetitions")
        out.append(str(figures.fig5a(report.references[c.reference_id], report.condition_radii[k], trajs(c), title,
                                     path, e_m=c.e_m if np.isfinite(c.e_m) else None)))
    pitches = [plot_pitch] if plot_pitch is not None else sorted(conds["pitch_deg"].unique())
    for p in pitches:
        g = conds[np.isclose(conds["pitch_deg"], p)]
        if g.empty:
            raise DataError(f"--plot-pitch-deg {p:g}: no condition at that pitch")
        cells = {}
        for c in g.itertuples():
            k = list(conds.index).index(c.Index)
            cells[(c.length_m, c.speed_mm_s)] = (report.references[c.reference_id], report.condition_radii[k],
                                                 [t[::2] for t in trajs(c)], c.e_m)
        path = plot / f"fig5b_pitch{p:g}.png"
        out.append(str(figures.fig5b(cells, sorted(g["length_m"].unique()), sorted(g["speed_mm_s"].unique()), p, path,
                                     metric=report.metric)))
    return out


MAX_SQUARE_M = 10.0  # a goal square larger than this is no task of a long-reach arm (its side was given in mm)


@command("tube-report")
def tube_report(
    run: Path = typer.Argument(..., help="RUN directory (from import-trials or run-grid)"),
    metric: Literal["point95", "tube95"] = typer.Option("point95", "--metric", help="point95: 95th pct of point-to-nearest-reference distances "
                               "(the authors' code, reproduces their numbers); tube95: 95th pct of tube radii (the paper's text)"),
    reference: Optional[Path] = typer.Option(None, "--reference", help="goal file (x,y,z m) to use for every trial"),
    square_m: Optional[float] = typer.Option(None, "--square-m", help="use a square of this side (m) as the reference"),
    plane: str = typer.Option("xy", "--plane", help="plane of the --square-m square: xy, xz or yz"),
    center_m: Optional[str] = typer.Option(None, "--center-m", help="centre x,y,z (m) of the square (default: the "
                                           "centroid of each pitch's points)"),
    align: Literal["none", "fit", "fit-reference"] = typer.Option("none", "--align", help="none; fit: in-plane offset minimising e per condition; "
                              "fit-reference: one offset per reference path"),
    out: Optional[Path] = typer.Option(None, "--out", help="where to write the tubes table (default RUN/tubes.parquet)"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write Fig. 5A (one condition) and 5B (tube grid) PNGs here"),
    plot_condition: Optional[str] = typer.Option(None, "--plot-condition", help="pitch,length,speed of the Fig. 5A condition"),
    plot_pitch_deg: Optional[float] = typer.Option(None, "--plot-pitch-deg", help="pitch of the Fig. 5B grid (default: each)"),
    min_points: int = typer.Option(DEFAULT_MIN_POINTS, "--min-points", help="fewest points for a per-trial metric"),
    camera_truth: bool = typer.Option(False, "--camera-truth", help="also score trials recorded on the camera's pose "
                                      "(a robot without motion capture: the controller's own feedback, not a ground truth)"),
    overwrite: bool = OverwriteOpt,
    json_out: bool = JsonOpt,
):
    """Task tubes per condition (union of its repetitions) and per trial, and the task error e."""
    from ..experiments import trials as trials_io
    from ..experiments.tube import evaluate_run, read_for_tubes, METRIC_TEXT, METRICS
    from ..io import claim_output, provenance, write_parquet

    if metric not in METRICS:
        raise DataError(f"--metric '{metric}' must be one of {', '.join(METRICS)}")
    if run.exists() and not run.is_dir():
        raise checks.OptionError(f"RUN {run}: is a file; give the RUN directory (from import-trials or run-grid)")
    checks.choice("--plane", plane, ["xy", "xz", "yz"])
    checks.choice("--align", align, ["none", "fit", "fit-reference"])
    checks.positive("--square-m", square_m, "m")
    checks.number("--square-m", square_m, le=MAX_SQUARE_M, unit="m", why="a side in mm? give metres")
    if reference is not None and square_m is not None:  # which one would be the goal? say, do not pick
        raise checks.OptionError("--reference and --square-m both give the reference path; give one")
    for name, value in (("--plot-condition", plot_condition), ("--plot-pitch-deg", plot_pitch_deg)):
        if value is not None and plot is None:  # a figure asked for and silently not drawn
            raise checks.OptionError(f"{name} chooses what --plot draws; give --plot FOLDER too")
    checks.number("--min-points", min_points, ge=1)
    checks.number("--plot-pitch-deg", plot_pitch_deg, unit="°")
    checks.input_file("--reference", reference, "goal file")
    if center_m is not None:
        _floats(center_m, 3, "--center-m")
        if square_m is None:
            raise checks.OptionError("--center-m places the --square-m square; give --square-m SIDE too")
    if plot_condition is not None:
        _floats(plot_condition, 3, "--plot-condition")
    checks.output_file("--out", out or (run / "tubes.parquet"), overwrite, suffixes=(".parquet", ".pq"),
                       default=out is None)
    checks.output_dir("--plot", plot)
    trials, samples = read_for_tubes(run, sample_references=reference is None and square_m is None)
    trials, refs = _run_references(run, trials, samples, reference, square_m, plane, center_m)
    report = evaluate_run(trials, samples, refs, metric=metric, min_points=min_points, align=align,
                          camera_truth=camera_truth)
    out = claim_output(out or (run / "tubes.parquet"), overwrite=True)  # replaces a tubes table, never a user's file
    table = report.table()
    write_parquet(table, out, provenance=provenance([run / trials_io.TRIALS_FILE] + ([reference] if reference else []),
                                                    run=str(run), metric=metric, align=align, square_m=square_m,
                                                    metric_description=METRIC_TEXT[metric]),
                  units={"e_m": "m", "point95_m": "m", "tube95_m": "m", "radii_m": "m", "spread_m": "m"})
    plots = _tube_plots(plot, report, samples, plot_condition, plot_pitch_deg) if plot else []
    cond_cols = ["pitch_deg", "length_m", "speed_mm_s", "e_m", "n_trials", "n_full_trials", "point95_m", "tube95_m",
                 "max_m", "spread_m", "n_points", "n_nan_dropped", "status", "offset_x_m", "offset_y_m", "offset_z_m",
                 "suspect"]
    trial_cols = ["trial_id", "pitch_deg", "length_m", "speed_mm_s", "rep", "status", "reason", "e_m", "point95_m",
                  "tube95_m", "n_points", "suspect"]
    summary = {
        "run": str(run), "out": str(out), "metric": metric, "metric_description": METRIC_TEXT[metric],
        "align": align, "conditions": report.conditions[cond_cols].to_dict("records"),
        "trials": report.trials[trial_cols].to_dict("records"), "warnings": report.warnings, "plots": plots,
        "n_suspect": int(report.conditions["suspect"].sum()),
    }
    _warn("tube-report", report.warnings)
    if json_out:
        emit_json(summary)
        return
    console.print(f"task error e = {metric}: {METRIC_TEXT[metric]}")
    for p in sorted(report.conditions["pitch_deg"].unique()):
        console.print(_grid_table(report.conditions, p, "e_m", f"e (mm) at pitch {p:g}°, over every point of each condition"))
    console.print(f"{len(report.trials)} trials in {len(report.conditions)} conditions → {out}")
    for p in plots:
        console.print(f"plot {p}")


# --------------------------------------------------------------------------- build-map

@command("build-map")
def build_map(
    tubes: Path = typer.Argument(..., help="tubes.parquet from tube-report (or a CSV of pitch_deg,length_m,speed_mm_s,e_m|e_mm)"),
    out: Optional[Path] = typer.Option(None, "--out", help="map file to write (default: error_map.parquet beside TUBES)"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write Fig. 5C (per pitch), 5D and 5E PNGs here"),
    speed_mm_s: float = typer.Option(50.0, "--speed-mm-s", help="speed of the Fig. 5D workspace slice"),
    slice_speeds: str = typer.Option("17,80", "--slice-speeds", help="speeds of the Fig. 5E slices (mm/s)"),
    hooks: Optional[Path] = typer.Option(None, "--hooks", help="hooks (CSV/TOML with pitch_deg, length_m) to mark on Fig. 5D"),
    at: Optional[List[str]] = typer.Option(None, "--at", help="also print e at pitch,length,speed (repeatable)"),
    extrapolate: bool = typer.Option(False, "--extrapolate", help="allow --at queries outside the measured grid"),
    overwrite: bool = OverwriteOpt,
    json_out: bool = JsonOpt,
):
    """The trilinear error map e(θ2, d3, s) of paper eq. 11, saved with its grid and provenance."""
    import numpy as np

    from ..experiments.error_map import ErrorMap
    from ..experiments.speed import read_hooks
    from ..io import claim_output, provenance

    checks.positive("--speed-mm-s", speed_mm_s, "mm/s")
    for v in _floats(slice_speeds, len(slice_speeds.split(",")), "--slice-speeds"):
        checks.positive("--slice-speeds", v, "mm/s")
    checks.input_file("--hooks", hooks, "hooks file")
    checks.output_file("--out", out or tubes.with_name("error_map.parquet"), overwrite, suffixes=(".parquet", ".pq"),
                       default=out is None)
    checks.output_dir("--plot", plot)
    emap = ErrorMap.from_tubes(tubes)
    out = claim_output(out or tubes.with_name("error_map.parquet"), overwrite=True)  # never a user's file
    queries = []  # answered before anything is written, so a refused query leaves no output
    for q in at or []:
        p, L, s = _floats(q, 3, "--at")
        queries.append({"pitch_deg": p, "length_m": L, "speed_mm_s": s,
                        "e_m": float(emap(p, L, s, extrapolate=extrapolate))})
    hook_rows = read_hooks(hooks).to_dict("records") if hooks else None
    emap.save(out, provenance=provenance([tubes], tubes=str(tubes)))
    plots, warnings = [], []
    if plot:
        from ..experiments import figures

        plot.mkdir(parents=True, exist_ok=True)
        for p in emap.pitch_deg:
            plots.append(str(figures.fig5c(emap, p, plot / f"fig5c_pitch{p:g}.png")))
        if len(emap.pitch_deg) > 1 and len(emap.length_m) > 1:
            lo, hi = emap.speed_mm_s.min(), emap.speed_mm_s.max()
            s5d = float(np.clip(speed_mm_s, lo, hi))
            if s5d != speed_mm_s:
                warnings.append(f"Fig. 5D speed {speed_mm_s:g} mm/s is outside the grid; drawn at {s5d:g} mm/s")
            plots.append(str(figures.fig5d(emap, s5d, plot / f"fig5d_speed{s5d:g}.png", hooks=hook_rows)))
            speeds = [float(np.clip(v, lo, hi)) for v in _floats(slice_speeds, len(slice_speeds.split(",")), "--slice-speeds")]
            plots.append(str(figures.fig5e(emap, speeds, plot / "fig5e.png")))
        else:
            warnings.append("Fig. 5D/5E need at least two pitches and two lengths in the map; not drawn")
    if emap.suspect:
        warnings.append(_suspect_text(emap, "built from"))
    summary = {"map": str(out), "tubes": str(tubes), "metric": emap.metric, "axes": emap.axes,
               "n_conditions": int(emap.e_m.size), "e_min_m": float(emap.e_m.min()), "e_max_m": float(emap.e_m.max()),
               "queries": queries, "plots": plots, "warnings": warnings}
    _warn("build-map", warnings)
    if json_out:
        emit_json(summary)
        return
    ax = emap.axes
    console.print(f"error map ({emap.metric}) over pitch {ax['pitch_deg']} °, length {ax['length_m']} m, "
                  f"speed {ax['speed_mm_s']} mm/s → {out}")
    console.print(f"e from {summary['e_min_m'] * 1000:.2f} to {summary['e_max_m'] * 1000:.2f} mm")
    for q in queries:
        console.print(f"e({q['pitch_deg']:g}°, {q['length_m']:g} m, {q['speed_mm_s']:g} mm/s) = {q['e_m'] * 1000:.2f} mm")
    for p in plots:
        console.print(f"plot {p}")


# --------------------------------------------------------------------------- pick-speed

def _suspect_text(emap: ErrorMap, verb: str) -> str:
    c = emap.suspect[0]
    return (f"the map is {verb} {len(emap.suspect)} condition(s) whose e tube-report flagged as not a task error "
            f"(e.g. pitch {c['pitch_deg']:g}°, length {c['length_m']:g} m, speed {c['speed_mm_s']:g} mm/s: "
            "points that do not follow their reference); fix the run before trusting speeds from it")


def _pick_warnings(emap: ErrorMap, picks: list) -> list[str]:
    from ..analysis.summaries import speed_warnings

    return speed_warnings(emap, picks)


@command("pick-speed")
def pick_speed_cmd(
    map_file: Path = typer.Option(..., "--map", help="error map from build-map (or a tubes.parquet)"),
    max_error_mm: float = typer.Option(..., "--max-error-mm", help="the error threshold ē (mm)"),
    pitch_deg: Optional[float] = typer.Option(None, "--pitch-deg", help="θ2 of the configuration"),
    length_m: Optional[float] = typer.Option(None, "--length-m", help="boom length d3 of the configuration"),
    hooks: Optional[Path] = typer.Option(None, "--hooks", help="CSV or TOML of hooks (hook, pitch_deg, length_m): "
                                         "print a Table I style table"),
    extrapolate: bool = typer.Option(False, "--extrapolate", help="allow configurations outside the measured grid"),
    truth: Optional[Path] = typer.Option(None, "--truth", help="with --hooks: a twin's s* beside the map's (simulated)"),
    reps: int = typer.Option(2, "--reps", help="with --truth: simulated trials per hook and speed"),
    spec: Optional[Path] = typer.Option(None, "--spec", help="with --truth: grid spec for the path and controller "
                                        "(e.g. fit-plant's TRUTH_grid.toml with the fitted [controller])"),
    json_out: bool = JsonOpt,
):
    """The largest speed s* with e ≤ ē at every speed up to it (paper eq. 12); exit 1 if no measured speed is safe."""
    import numpy as np
    from rich.table import Table

    from ..experiments.error_map import ErrorMap
    from ..experiments.speed import pick_speed, pick_speeds, read_hooks

    if truth is not None:  # each hook simulated with the twin at the map's speeds (cli/speed_twin.py)
        from .speed_twin import pick_speed_twin

        return pick_speed_twin(map_file, max_error_mm, hooks, truth, reps, json_out, spec)
    checks.positive("--max-error-mm", max_error_mm, "mm")
    checks.number("--pitch-deg", pitch_deg, unit="°")
    checks.positive("--length-m", length_m, "m")
    checks.input_file("--hooks", hooks, "hooks file")
    emap = ErrorMap.load(map_file)
    e_bar = max_error_mm / 1000.0
    if hooks is not None:
        table = pick_speeds(emap, read_hooks(hooks), e_bar, extrapolate=extrapolate)
        unsafe = table[~table["safe"]]
        warnings = _pick_warnings(emap, [p for p in table.itertuples()])
        _warn("pick-speed", [w for w in warnings if "fastest measured" not in w])  # that one the table shows
        if json_out:
            emit_json({"map": str(map_file), "max_error_m": e_bar, "hooks": table.to_dict("records"),
                       "warnings": warnings})
        else:
            t = Table(title=f"speed per hook for ē = {max_error_mm:g} mm ({emap.metric} map)")
            for col in ("hook", "θ2 (°)", "d3 (m)", "s* (mm/s)", "e (mm)", "limited by"):
                t.add_column(col, justify="right")
            for r in table.to_dict("records"):
                t.add_row(r["hook"], f"{r['pitch_deg']:g}", f"{r['length_m']:g}",
                          "—" if r["speed_mm_s"] is None or not np.isfinite(r["speed_mm_s"]) else f"{r['speed_mm_s']:.1f}",
                          "—" if r["predicted_e_m"] is None or not np.isfinite(r["predicted_e_m"]) else f"{r['predicted_e_m'] * 1000:.1f}",
                          r["limited_by"])
            console.print(t)
        if len(unsafe):
            err_console.print(f"longreach pick-speed: no measured speed is safe at hook(s) {', '.join(unsafe['hook'])} "
                              f"(e at the slowest speed exceeds {max_error_mm:g} mm)", markup=False, soft_wrap=True)
            raise typer.Exit(1)
        return
    if pitch_deg is None or length_m is None:
        raise DataError("give --pitch-deg and --length-m (or --hooks FILE)")
    pick = pick_speed(emap, pitch_deg, length_m, e_bar, extrapolate=extrapolate)
    warnings = _pick_warnings(emap, [pick])
    _warn("pick-speed", [w for w in warnings if "fastest measured" not in w])  # that one the summary says
    if json_out:
        emit_json({"map": str(map_file), **pick.as_dict(), "warnings": warnings})
    elif pick.safe:
        why = "e reaches ē" if pick.limited_by == "error" else "the fastest measured speed (e stays below ē)"
        console.print(f"s* = {pick.speed_mm_s:.1f} mm/s at θ2 = {pitch_deg:g}°, d3 = {length_m:g} m: predicted "
                      f"e = {pick.predicted_e_m * 1000:.2f} mm ≤ {max_error_mm:g} mm (limited by {why})")
    if not pick.safe:
        err_console.print(f"longreach pick-speed: no measured speed is safe: e = {pick.e_slowest_m * 1000:.2f} mm at the "
                          f"slowest speed {emap.speed_mm_s.min():g} mm/s exceeds {max_error_mm:g} mm", markup=False,
                          soft_wrap=True)
        raise typer.Exit(1)


# --------------------------------------------------------------------------- compare-maps

@command("compare-maps")
def compare_maps_cmd(
    before: Path = typer.Argument(..., help="error map (or tubes.parquet) before"),
    after: Path = typer.Argument(..., help="error map (or tubes.parquet) after"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write one before/after/ratio PNG per pitch here"),
    extrapolate: bool = typer.Option(False, "--extrapolate", help="evaluate AFTER outside its grid"),
    json_out: bool = JsonOpt,
):
    """Two error maps side by side per condition (BEFORE's grid) with the ratio after/before."""
    from rich.console import Console

    from ..experiments.error_map import ErrorMap, compare_maps, comparison_summary
    from .tables import speed_length_table

    checks.output_dir("--plot", plot)
    mb, ma = ErrorMap.load(before), ErrorMap.load(after)
    warnings = []
    if mb.metric != ma.metric:
        warnings.append(f"the maps use different metrics ({mb.metric} vs {ma.metric})")
    cmp = compare_maps(mb, ma, extrapolate=extrapolate)
    dropped = mb.e_m.size - len(cmp)
    if dropped:
        warnings.append(f"{dropped} condition(s) of BEFORE lie outside AFTER's grid and are left out")
    plots = []
    if plot:
        from ..experiments import figures

        plot.mkdir(parents=True, exist_ok=True)
        if len(mb.length_m) > 1 and len(mb.speed_mm_s) > 1:
            for p in mb.pitch_deg:
                plots.append(str(figures.compare_figure(mb, ma, p, plot / f"compare_pitch{p:g}.png")))
        else:
            warnings.append("the before map needs two lengths and two speeds for a plot")
    stats = comparison_summary(cmp)
    med_b, med_a = stats["median_before_m"], stats["median_after_m"]
    summary = {"before": str(before), "after": str(after), "metric": mb.metric,
               "conditions": cmp.to_dict("records"), **stats, "plots": plots, "warnings": warnings}
    _warn("compare-maps", warnings)
    if json_out:
        emit_json(summary)
        return

    def cell(r) -> str:
        mark = " !" if r["worse_than_spread"] else ""
        return f"{r['e_before_m'] * 1000:.2f}→{r['e_after_m'] * 1000:.2f} ×{r['ratio']:.2f}{mark}"

    for p in sorted(cmp["pitch_deg"].unique()):
        Console(width=max(console.width, 130)).print(speed_length_table(
            cmp, p, f"e (mm) before → after, and after/before, at pitch {p:g}°", cell))
    console.print(f"median e {med_b * 1000:.2f} → {med_a * 1000:.2f} mm (median ratio {summary['median_ratio']:.2f}); "
                  f"{summary['n_worse_than_spread']} condition(s) worse by more than the run-to-run spread (marked !)")
    for p in plots:
        console.print(f"plot {p}")
