"""Commands of this area: ``run-grid`` and ``boom-test``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Literal, Optional

import typer

from ..resources import resource

from .app import DEFAULT_ROBOT, app, command, console, emit_json, err_console  # noqa: F401
from .options import EffectsFileOpt, OverwriteOpt, TrustEffectsOpt, use_effects

DEFAULT_GRID = resource("experiments/grid_375.toml")  # shipped with the package
EXIT_STOPPED = 1  # --on-fault stop ended the run early (bad input stays 2)


def _parse_options(items: list[str]) -> dict:
    """``--option KEY=VALUE`` items → {KEY: value} (``drivers.registry.parse_options``)."""
    from ..drivers.registry import parse_options

    return parse_options(items)


def _parse_gains(items: list[str]) -> dict:
    """boom-test --gain KEY=NUMBER → controller settings (names checked by ControlGains)."""
    import math

    from ..control.task import ControlGains
    from ..errors import ConfigError

    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        try:
            out[key.strip()] = float(value) if sep else float("nan")
        except ValueError:
            out[key.strip()] = float("nan")
        if not sep or not math.isfinite(out[key.strip()]):
            raise ConfigError(f"--gain '{item}' must look like KEY=NUMBER (a controller setting, e.g. feedforward=0.25)")
    ControlGains().updated(**out)  # unknown names: one line naming them
    return out


def _note_drive_table(backend: str, truth: Optional[Path]) -> None:
    """A twin that records the speeds its robot's laps really ran is driven at them by compare-grid and
    pick-speed --truth; run-grid drives the spec's speeds, so it says so rather than differ silently."""
    if backend != "sim" or truth is None:
        return
    from ..drivers.sim.truth import load_truth

    if load_truth(truth).drive_speeds is not None:
        err_console.print(f"longreach run-grid: note: {truth} records the speeds its robot's laps really ran "
                          "([experiment.drive_speed_mm_s]); run-grid drives the spec's speeds as commanded "
                          "(compare-grid and pick-speed --truth drive the recorded ones)",
                          markup=False, highlight=False, soft_wrap=True)


def _check_truth(backend: str, truth: Optional[Path]) -> Optional[Path]:
    """--truth must exist for a backend that reads it (the sim); another backend ignores it.
    Returns the file (a shipped truth named bare resolved to its path, so run.toml records it)."""
    from ..drivers.registry import option_names
    from . import checks

    known = option_names(backend)
    if truth is not None and (known is None or "truth" in known):
        return checks.input_file("--truth", truth, "truth file")
    return truth


@command("run-grid")
def run_grid_cmd(
    spec: Path = typer.Option(DEFAULT_GRID, "--spec", show_default="shipped grid_375.toml", help="grid spec TOML (default experiments/grid_375.toml)"),
    out: Path = typer.Option(..., "--out", help="RUN directory (trials.parquet, samples/, references/, run.toml)"),
    backend: str = typer.Option("sim", "--backend", help="robot backend: sim (default), emulated, hardware, "
                                 "or one a package registers (entry points longreach.backends)"),
    truth: Optional[Path] = typer.Option(None, "--truth", help="sim: truth file (what the plant really is; "
                                         "default the paper's robot)"),
    model: Optional[Path] = typer.Option(None, "--model", help="calibration the controller believes "
                                         "(default: the robot description's boom)"),
    robot_file: Path = typer.Option(DEFAULT_ROBOT, "--robot", show_default="shipped giraf.toml", help="robot description TOML"),
    seed: int = typer.Option(0, "--seed", min=0, help="run seed; each trial's seed derives from it and the trial id"),
    resume: bool = typer.Option(False, "--resume", help="finish an interrupted run: only missing trials run"),
    workers: int = typer.Option(1, "--workers", help="local worker processes"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address tcp://HOST:PORT"),
    option: list[str] = typer.Option([], "--option", help="backend option KEY=VALUE, repeatable (sim: a [plant] "
                                     "field; hardware: emulate=true, can_channel=…); each goes only to the "
                                     "backend that knows it"),
    limit: Optional[int] = typer.Option(None, "--limit", help="run at most this many of the missing trials"),
    on_fault: Literal["continue", "stop"] = typer.Option("continue", "--on-fault", help="after a failed trial (a fault): continue "
                                 "(default) or stop the run, keeping every finished trial"),
    effects_file: Optional[list[Path]] = EffectsFileOpt,
    trust_effects: bool = TrustEffectsOpt,
    json_out: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Run the trial grid on a backend, resumable, on local processes or a Dask cluster."""
    from ..errors import ConfigError
    from ..experiments.grid import GridInterrupted, GridSpec, check_runner_options

    use_effects(effects_file, trust_effects)
    if on_fault not in ("continue", "stop"):
        raise ConfigError(f"--on-fault must be 'continue' or 'stop', not '{on_fault}'")
    from . import checks

    checks.input_file("--spec", spec, "grid spec")
    checks.input_file("--model", model, "calibration file")
    truth = _check_truth(backend, truth)
    checks.input_file("--robot", robot_file, "robot description")
    checks.output_dir("--out", out)
    _note_drive_table(backend, truth)
    check_runner_options(workers, limit)  # before the progress bar is drawn
    gs = GridSpec.load(spec)
    from ..experiments.speed import check_grid_speeds

    check_grid_speeds(gs, robot_file, model)  # a speed the joints cannot reach would record a standstill
    opts = _parse_options(option)
    from ..drivers.registry import route_options

    route_options(backend, {**opts, **({"truth": str(truth)} if truth is not None else {})})  # before the bar
    t0 = time.perf_counter()
    try:
        res = _run_with_bar(gs, out, json_out, seed=seed, backend=backend, robot_file=robot_file, model_file=model,
                            truth=truth, resume=resume, workers=workers, scheduler=scheduler, backend_options=opts,
                            limit=limit, on_fault=on_fault)
    except GridInterrupted as exc:  # one line saying what was kept, exit 130 (as any Ctrl-C; 143 SIGTERM)
        from ..io.stops import outcome

        err_console.print(f"longreach run-grid: {exc.message()}", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(outcome()[1]) from None
    wall = time.perf_counter() - t0
    payload = {"run_dir": str(res.run_dir), "n_trials": res.n_trials, "n_run": res.n_run,
               "n_skipped": res.n_skipped, "n_ok": res.n_ok, "n_failed": res.n_failed,
               "motion_s": res.motion_s, "wall_s": wall, "real_time_factor": res.motion_s / wall if wall else None,
               "seed": seed, "backend": backend, "workers": workers, "scheduler": scheduler, "on_fault": on_fault,
               "stopped": res.stopped, "ignored_options": res.ignored_options,
               "failed_trials": _failed_trials(res.run_dir) if res.n_failed else []}
    stop_msg = ""
    if res.stopped:
        stop_msg = (f"run stopped (--on-fault stop): trial {res.stopped['trial_id']} failed: {res.stopped['reason']}; "
                    f"the {res.n_run} finished trial(s) are kept in {res.run_dir}; after fixing the fault, "
                    f"finish the grid with --resume (a trial the devices faulted in runs again)")
    if json_out:
        emit_json(payload)
    else:
        for key, owners in res.ignored_options.items():
            err_console.print(f"longreach run-grid: note: option '{key}' is for backend {'/'.join(owners)}, "
                              f"not {backend}: ignored", markup=False, highlight=False)
        console.print(f"{res.n_run} trial(s) run ({res.n_ok} ok, {res.n_failed} failed), {res.n_skipped} already "
                      f"done, of {res.n_trials}; {res.motion_s:.0f} s of robot motion in {wall:.1f} s "
                      f"({payload['real_time_factor']:.3g}x real time) → {res.run_dir}")
    if res.stopped:
        err_console.print(f"longreach run-grid: {stop_msg}", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(EXIT_STOPPED)


def _failed_trials(run_dir) -> list[dict]:
    """Every failed trial of the RUN with why, and what the devices reported (``fault``): the
    JSON says which trials a fault took, not only how many."""
    from ..experiments import trials as trials_io

    trials, _ = trials_io.read_run(run_dir, columns=[])
    bad = trials[trials["status"] != "ok"]
    fault = bad["fault"].fillna("").astype(str) if "fault" in bad else [""] * len(bad)
    return [{"trial_id": str(t), "status": str(s), "reason": str(r), "fault": str(f)}
            for t, s, r, f in zip(bad["trial_id"], bad["status"], bad["reason"].fillna("").astype(str), fault)]


def _run_with_bar(gs, out, json_out: bool, **kwargs):
    """run_grid, drawing a progress bar of finished trials unless the output is JSON."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from ..experiments.grid import run_grid

    if json_out:
        return run_grid(gs, out, **kwargs)
    # the bar follows robot motion (smooth between finished trials, a fair ETA), the text the trials
    cols = [TextColumn("[bold]run-grid"), BarColumn(), TextColumn("{task.fields[trials]} trials"),
            TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()]
    # drawn from the callback (at most 10 times a second), not by a refresh thread: local workers
    # then fork from a process of one thread (gridexec.start_method), already imported
    with Progress(*cols, console=console, transient=False, auto_refresh=False) as bar:
        task = bar.add_task("trials", total=None, trials="0/?")
        drawn = [0.0]

        def progress(done, total, motion, motion_total):
            bar.update(task, completed=motion, total=motion_total or None, trials=f"{done}/{total}")
            now = time.monotonic()
            if now - drawn[0] >= 0.1 or done == total:
                drawn[0] = now
                bar.refresh()

        return run_grid(gs, out, progress=progress, **kwargs)


@command("boom-test")
def boom_test_cmd(
    pi: Literal["on", "off"] = typer.Option("on", "--pi", help="the boom's PI loop on the encoder wheel: on or off"),
    backend: str = typer.Option("sim", "--backend", help="robot backend"),
    truth: Optional[Path] = typer.Option(None, "--truth", help="sim: truth file"),
    model: Optional[Path] = typer.Option(None, "--model", help="calibration the controller believes"),
    robot_file: Path = typer.Option(DEFAULT_ROBOT, "--robot", show_default="shipped giraf.toml", help="robot description TOML"),
    pitch_deg: float = typer.Option(0.0, "--pitch-deg", help="pitch of the square"),
    length_m: float = typer.Option(0.9, "--length-m", help="boom coordinate d3 at the square's centre"),
    speed_mm_s: float = typer.Option(33.0, "--speed-mm-s", help="task speed"),
    laps: int = typer.Option(6, "--laps", help="square cycles"),
    seed: int = typer.Option(0, "--seed", min=0),
    plot: Optional[Path] = typer.Option(None, "--plot", help="directory for the commanded vs real boom figure"),
    out: Optional[Path] = typer.Option(None, "--out", help="write the boom log (parquet: t_s, d3_pos, d3_real…)"),
    option: list[str] = typer.Option([], "--option", help="backend option KEY=VALUE, repeatable (as for run-grid)"),
    gain: list[str] = typer.Option([], "--gain", help="controller setting KEY=NUMBER, repeatable (e.g. "
                                   "feedforward=0.25, the authors' *_25ff log; kp_task=1.0)"),
    effects_file: Optional[list[Path]] = EffectsFileOpt,
    trust_effects: bool = TrustEffectsOpt,
    overwrite: bool = OverwriteOpt,
    json_out: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """The blossoming experiment: commanded (spool) vs real (encoder wheel) boom during square cycles."""
    from ..errors import ConfigError
    from ..experiments.boomtest import boom_test

    use_effects(effects_file, trust_effects)
    if pi not in ("on", "off"):
        raise ConfigError(f"--pi must be 'on' or 'off', not '{pi}'")
    from . import checks

    checks.number("--pitch-deg", pitch_deg, unit="°")
    checks.positive("--length-m", length_m, "m")
    checks.positive("--speed-mm-s", speed_mm_s, "mm/s")
    from ..experiments.speed import check_slowest

    check_slowest(speed_mm_s, "--speed-mm-s")
    checks.number("--laps", laps, ge=1)
    truth = _check_truth(backend, truth)
    checks.input_file("--model", model, "calibration file")
    checks.input_file("--robot", robot_file, "robot description")
    checks.output_file("--out", out, overwrite, suffixes=(".parquet", ".pq"))
    checks.output_dir("--plot", plot)
    res = boom_test(pi=pi == "on", backend=backend, truth=truth, model_file=model, robot_file=robot_file,
                    pitch_deg=pitch_deg, length_m=length_m, speed_mm_s=speed_mm_s, laps=laps, seed=seed,
                    backend_options=_parse_options(option), gains=_parse_gains(gain))
    files = []
    if out is not None:
        from ..io import provenance, write_parquet

        write_parquet(res.log, out, provenance=provenance([p for p in (truth, model) if p], pi=pi, laps=laps),
                      units={"t_s": "s", "d3_pos": "m", "d3_real": "m", "d3_ref": "m"})
        files.append(str(out))
    if plot is not None:
        from ..experiments.boomtest import plot_boom_test

        files.append(str(plot_boom_test(res, plot)))
    payload = {"pi": pi, **res.metrics(), "files": files}
    if json_out:
        emit_json(payload)
    else:
        m = res.metrics()
        console.print(f"boom-test --pi {pi}: status {m['status']}; spool swing {m['cmd_swing_m'] * 1e3:.0f} mm, real "
                      f"swing {m['real_swing_m'] * 1e3:.0f} mm (ratio {m['ratio']:.2f}), lag {m['lag_s']:.2f} s; "
                      f"real boom vs wanted: RMS {m['boom_rms_error_m'] * 1e3:.1f} mm; task p95 "
                      f"{m['task_p95_m'] * 1e3:.1f} mm" + (f"; wrote {', '.join(files)}" if files else ""))
