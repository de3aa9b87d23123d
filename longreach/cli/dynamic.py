"""The dynamic model against measurements: ``compare-grid`` and ``fit-plant``.
Parse, call ``longreach.analysis.gridcompare`` / ``plantfit``, print."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, List, Optional

import typer

from ..errors import ConfigError, DataError
from .app import command, console, emit_json, err_console, split_names
from .options import JsonOpt, OverwriteOpt

if TYPE_CHECKING:  # imported where used: `longreach --help` stays cheap
    from rich.table import Table


def _effects_help() -> str:
    from ..drivers.sim.dynamics import REGISTRY

    return "; ".join(f"{n}: {', '.join(f'{p.name} [{p.unit}]' for p in e.params)}" for n, e in REGISTRY.items())


# filled in when a --help is drawn (cli.help.LAZY): the registry is not imported to parse a command line
EFFECTS_HELP = "{plant_effects}"


def _warn(cmd: str, warnings: list[str]) -> None:
    for w in warnings:
        err_console.print(f"longreach {cmd}: warning: {w}", markup=False, highlight=False, soft_wrap=True)


def _model_grid(model: Optional[Path], measured, reps: int, seed: int, spec: Optional[Path], effects_file):
    """A RUN directory as it is, or a truth file (None: the default truth) simulated on the measured conditions."""
    from ..analysis.gridcompare import load_grid, simulate_conditions, truth_laps

    if model is not None and model.is_dir():
        return load_grid(model)
    if model is not None and not model.is_file():
        raise ConfigError(f"--model {model}: neither a RUN directory nor a truth file")
    if reps < 1:
        raise ConfigError(f"--reps must be >= 1, not {reps}")
    truth = _truth(model, effects_file)
    return simulate_conditions(truth, measured.trials, repetitions=reps, seed=seed, spec=spec,
                               laps=truth_laps(truth, spec), drive=True)


def _truth(path: Optional[Path], effects_file):
    from ..drivers.sim.dynamics import load_plant_effects_file
    from ..drivers.sim.truth import load_truth

    if effects_file:
        load_plant_effects_file(effects_file)
    return load_truth(path)


def _cells_table(cells, pitch: float, title: str) -> Table:
    from .tables import speed_length_table

    def cell(r) -> str:
        mark = " *" if abs(r["ratio"] - 1) > 0.25 else ""
        return f"{r['pred_point95_m'] * 1000:.1f} / {r['meas_point95_m'] * 1000:.1f}{mark}"

    return speed_length_table(cells, pitch, title, cell)


@command("compare-grid")
def compare_grid_cmd(
    measured: Path = typer.Argument(..., help="measured RUN (import-trials or run-grid --backend hardware)"),
    model: Optional[Path] = typer.Option(None, "--model", help="simulated RUN directory, or a truth TOML simulated "
                                         "on the measured run's conditions (default: the built-in truth)"),
    reps: int = typer.Option(2, "--reps", help="repetitions per condition when simulating a truth"),
    seed: int = typer.Option(0, "--seed", min=0, help="run seed when simulating a truth"),
    spec: Optional[Path] = typer.Option(None, "--spec", help="grid spec for the path, timing and controller "
                                        "(default experiments/grid_375.toml)"),
    effects_file: Optional[Path] = typer.Option(None, "--effects-file", help="Python file of user plant effects"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write measured/predicted/ratio maps per pitch here"),
    out: Optional[Path] = typer.Option(None, "--out", help="write the comparison (JSON, SI units) here"),
    overwrite: bool = OverwriteOpt,
    json_out: bool = JsonOpt,
):
    """A simulated grid against a measured one: task error and trajectory features per condition."""
    from rich.console import Console

    from . import checks
    from ..analysis.gridcompare import compare_grids, load_grid, plot_grid_comparison

    checks.number("--reps", reps, ge=1)
    checks.output_dir("--plot", plot)
    checks.output_file("--out", out, overwrite, suffixes=(".json",))
    meas = load_grid(measured)
    from ..analysis.gridchecks import check_conditions, check_same_robot, feature_exclusions

    if model is None or not model.is_dir():
        check_conditions(meas, str(measured))  # a truth is simulated on the measured conditions
    else:
        check_same_robot([measured, model])
    sim = _model_grid(model, meas, reps, seed, spec, effects_file)
    cmp = compare_grids(meas, sim)
    cmp.warnings.extend(feature_exclusions(cmp.cells.rename(columns=lambda c: c.removeprefix("meas_")), "compared"))
    payload = cmp.to_dict()
    from ..analysis.plantform import residual_form

    # where the misfit lives (plantform): one simulation, so a feature is named only when its difference
    # also has one sign over the conditions (fit-plant runs its twin twice for the spread between runs)
    payload["residual_form"] = residual_form(meas, sim)
    plots = [str(p) for p in plot_grid_comparison(cmp, plot)] if plot else []
    payload["plots"] = plots
    if out:
        from ..io import atomic_path

        out.parent.mkdir(parents=True, exist_ok=True)
        from .app import _jsonable

        with atomic_path(out) as tmp:
            Path(tmp).write_text(json.dumps(_jsonable(payload), indent=1))
    _warn("compare-grid", cmp.warnings)
    if json_out:
        emit_json(payload)
        return
    s = payload["summary"]
    console.print(f"task error point95, model / measured (mm; * = outside ±25 %); time basis: "
                  f"measured {cmp.time_basis['measured']}, model {cmp.time_basis['model']}")
    for p in sorted(cmp.cells["pitch_deg"].unique()):
        Console(width=max(console.width, 120)).print(_cells_table(cmp.cells, p, f"pitch {p:g}°"))
    mono = s["monotone"]
    console.print(f"within ±25 %: {s['within_25pct']}/{s['n_cells']} cells; log-ratio RMS {s['log_ratio_rms']:.3f}; "
                  f"rises where the measurement rises: {mono['agree']}/{mono['pairs']} neighbouring pairs")
    for f in cmp.findings:
        console.print(f"- {f}")
    if payload["residual_form"]["text"]:
        console.print(f"where the misfit lives: {payload['residual_form']['text']}", markup=False, highlight=False)
    for p in plots:
        console.print(f"plot {p}")
    if out:
        console.print(f"→ {out}")


def _fit_table(fit) -> Table:
    from rich.table import Table

    t = Table(title="fitted plant parameters (95 % interval from the local sensitivity)")
    for col in ("parameter", "start", "value", "95 % interval", "unit"):
        t.add_column(col, no_wrap=True)
    from ..analysis.plantfit import _param

    for key, v in fit.values.items():
        lo, hi = fit.ci95[key]
        t.add_row(key, f"{fit.start.get(key, float('nan')):.4g}", f"{v:.4g}", f"[{lo:.4g}, {hi:.4g}]", _param(key).unit)
    return t


@command("fit-plant")
def fit_plant_cmd(
    runs: List[Path] = typer.Argument(..., help="measured RUN(s) (import-trials or run-grid --backend hardware)"),
    out: Path = typer.Option(..., "--out", help="truth TOML to write (run-grid --truth, route, loop take it)"),
    params: Optional[str] = typer.Option(None, "--params", help="EFFECT.PARAM,… to fit (default: the base "
                                         "disturbance and its vertical gain, blossoming β, camera latency, the "
                                         "shoulder spring's compliance). Plant effects: "
                                         + EFFECTS_HELP + "; the experiment's visual-servo gains "
                                         "controller.feedforward, controller.kp_task (written to OUT_grid.toml, "
                                         "a grid spec for --spec)"),
    effects: Optional[str] = typer.Option(None, "--effects", help="candidate effects for stepwise selection by "
                                          "ΔBIC (e.g. shoulder_spring,shoulder_backlash,damping_length)"),
    truth: Optional[Path] = typer.Option(None, "--truth", help="start from this truth file (default: the built-in)"),
    effects_file: Optional[Path] = typer.Option(None, "--effects-file", help="Python file of user plant effects"),
    pitches: Optional[str] = typer.Option(None, "--pitch-deg", help="fit only these pitches (comma-separated)"),
    hold_out: Optional[float] = typer.Option(None, "--hold-out-pitch", help="cross-validate: fit without this "
                                             "pitch, then predict it"),
    reps: int = typer.Option(1, "--reps", help="simulated repetitions per condition (common random numbers)"),
    seed: int = typer.Option(0, "--seed", min=0, help="simulation seed"),
    max_evals: int = typer.Option(12, "--max-iter", help="most least-squares iterations"),
    scan: int = typer.Option(5, "--scan", help="grid points per parameter of the coarse pass before the "
                             "least squares (0: none)"),
    spec: Optional[Path] = typer.Option(None, "--spec", help="grid spec for the path, timing and controller"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="simulate on a Dask cluster: tcp://HOST:PORT, "
                                            "or local[:N] for a LocalCluster of N worker processes (same parameters "
                                            "as the local fit; needs longreach[cluster])"),
    json_out: bool = JsonOpt,
):
    """Fit the simulated plant's dynamic effects to measured trials by simulating them."""
    import numpy as np

    from ..analysis import plantfit as pf
    from ..analysis.gridchecks import feature_exclusions
    from ..analysis.simcluster import cluster

    if reps < 1 or max_evals < 1:
        raise ConfigError("--reps and --max-iter must be >= 1")
    if out.suffix != ".toml":
        raise ConfigError(f"--out {out}: the truth file must end in .toml")
    from ..analysis.history import history_path
    from . import checks

    # before the fit (minutes): a fitted truth replaces only a truth fit-plant wrote, never a user's file
    checks.own_or_new("--out", out, "truth file")
    checks.own_or_new("--out", history_path(out), "history file")
    data = _load_runs(runs)
    t0 = _truth(truth, effects_file)
    target = pf.Target.from_data(data)
    _warn("fit-plant", feature_exclusions(target.cells))
    if pitches:
        want = [float(p) for p in split_names(pitches)]
        missing = [p for p in want if not np.isclose(target.cells["pitch_deg"], p).any()]
        if missing:
            raise DataError(f"--pitch-deg {', '.join(f'{p:g}' for p in missing)}: not in the measured run")
        target = target.subset(want)
    keys = split_names(params) or list(pf.DEFAULT_PARAMS)
    for k in keys:
        pf._param(k)
    if any(k.startswith("controller.") for k in keys):  # the fitted [controller] goes beside it: OUT_grid.toml
        checks.own_or_new("--out", out.with_name(out.stem + "_grid.toml"), "grid spec")
    cands = _candidates(effects)
    held = None
    with cluster(scheduler):
        if hold_out is not None:
            fit, held = pf.hold_out(target, t0, keys, hold_out, reps, seed, spec, max_evals)
        elif cands:
            fit = pf.select_effects(target, t0, keys, cands, reps, seed, spec, max_evals)
        else:
            fit = pf.fit_plant(target, t0, keys, reps, seed, spec, max_evals, scan=max(scan, 1),
                               scan_passes=int(scan > 1))
    from ..io.files import ctrl_c_held

    payload = {"out": str(out), "runs": [str(r) for r in runs], **fit.to_dict()}
    with ctrl_c_held():  # the truth, its history's new version and its grid spec: all or none cut off
        pf.save_truth(out, fit, base_file=truth, data_file=None, note=f"fit-plant {' '.join(str(r) for r in runs)}")
        if fit.spec is not None:   # fitted controller settings: a grid spec beside the truth (run-grid --spec)
            from ..io import save_toml

            payload["spec_out"] = str(out.with_name(out.stem + "_grid.toml"))
            save_toml(payload["spec_out"], fit.spec.raw, header="longreach fit-plant: the grid spec with the "
                      f"fitted [controller] settings of the experiment; use with --truth {out.name}")
    if held is not None:
        payload["held_out"] = _held_summary(held, hold_out)
    payload["residual_form"] = _residual_form(fit, target, reps, seed, spec)
    _warn("fit-plant", fit.warnings)
    if json_out:
        emit_json(payload)
        return
    _print_fit(fit, payload.get("held_out"), out)
    if payload["residual_form"]:
        console.print(f"where the misfit lives: {payload['residual_form']['text']}", markup=False, highlight=False)
    if "spec_out" in payload:
        console.print(f"→ {payload['spec_out']} (the fitted [controller]: run-grid/compare-grid --spec)")


def _residual_form(fit, target, reps: int, seed: int, spec) -> Optional[dict]:
    """An inadequate fit: where its misfit lives (plantform), from the fitted twin simulated on the
    measured conditions twice (the fit's seed and the next: the spread between two runs). None when
    the fit is adequate."""
    from ..analysis.gridcompare import simulate_conditions, truth_laps
    from ..analysis.plantform import residual_form

    if fit.summary()["adequacy"]["adequate"]:
        return None
    sp = fit.spec if fit.spec is not None else spec
    twin, again = (simulate_conditions(fit.truth, target.cells, repetitions=reps, seed=s, spec=sp,
                                       laps=truth_laps(fit.truth, sp)) for s in (seed, seed + 1))
    return residual_form(target.data, twin, again)


def _load_runs(runs):
    """The measured runs as one trial set, after the checks a truth fit needs (gridchecks)."""
    from ..analysis.gridchecks import check_conditions, check_same_robot
    from ..analysis.gridcompare import GridData, load_grid

    check_same_robot(runs)
    datas = [load_grid(r) for r in runs]
    for r, d in zip(runs, datas):
        check_conditions(d, str(r))
    if len(datas) == 1:
        return datas[0]
    import pandas as pd

    backends = {str(b) for d in datas for b in d.trials.get("backend", pd.Series(["?"])).unique()}
    data = GridData(pd.concat([d.trials for d in datas], ignore_index=True),
                    pd.concat([d.samples for d in datas], ignore_index=True),
                    {k: v for d in datas for k, v in d.references.items()}, ",".join(str(r) for r in runs),
                    datas[0].time_basis)
    if data.trials["trial_id"].duplicated().any():
        raise DataError("the runs share trial ids: give runs of different trials (one robot, one set-up)")
    if len(backends) > 1:
        err_console.print(f"longreach fit-plant: warning: the runs come from different backends "
                          f"({', '.join(sorted(backends))})", markup=False)
    return data


def _candidates(effects: Optional[str]):
    from ..analysis import plantfit as pf

    if not effects:
        return None
    cands = {}
    for name in split_names(effects):
        if name not in pf.CANDIDATES:
            from ..drivers.sim.dynamics import get

            cands[name] = tuple(f"{name}.{p}" for p in get(name).param_names)
        else:
            cands[name] = pf.CANDIDATES[name]
    return cands


def _held_summary(held, hold_out: float) -> dict:
    import numpy as np

    lr = held["log_ratio"].to_numpy(float)
    ok = np.isfinite(lr)  # a condition whose simulated trials all diverged has no prediction
    return {"pitch_deg": hold_out, "within_25pct": int((np.abs(held["ratio"] - 1) <= 0.25).sum()),
            "within_35pct": int((np.abs(held["ratio"] - 1) <= 0.35).sum()), "n_cells": len(held),
            "n_diverged": int((~ok).sum()),
            "log_ratio_rms": float(np.sqrt(np.mean(lr[ok] ** 2))) if ok.any() else None,
            "conditions": held.to_dict("records")}


def _print_fit(fit, h: Optional[dict], out: Path) -> None:
    console.print(_fit_table(fit))
    s = fit.summary()
    console.print(f"fitted cells within ±25 %: {s['within_25pct']}/{s['n_cells']}, log-ratio RMS "
                  f"{s['log_ratio_rms']:.3f}, {fit.n_evals} simulations; BIC {fit.bic:.1f}")
    for st in fit.steps[1:]:
        cand = ", ".join(f"{k} ΔBIC {v:+.1f}" for k, v in st.get("candidates", {}).items())
        console.print(f"step {st['step']}: {cand} → added {st.get('added') or 'nothing'}")
    if h is not None:
        rms = "n/a" if h["log_ratio_rms"] is None else f"{h['log_ratio_rms']:.3f}"
        console.print(f"held-out pitch {h['pitch_deg']:g}°: within ±25 % {h['within_25pct']}/{h['n_cells']}, ±35 % "
                      f"{h['within_35pct']}/{h['n_cells']}, log-ratio RMS {rms} over the "
                      f"{h['n_cells'] - h['n_diverged']} cells whose simulated trials did not diverge")
    console.print(f"→ {out}")


@command("fit-blossoming")
def fit_blossoming_cmd(
    logs: List[Path] = typer.Argument(..., help="deployer_blossoming logs (timestamp, d3_pos, d3_real) or "
                                      "boom-test --out logs; the blossoming parameters are shared by all"),
    out: Optional[Path] = typer.Option(None, "--out", help="truth TOML to write: the fitted [plant] fields "
                                       "blossom_beta, blossom_slack_m, blossom_tau_s, blossom_shape, blossom_gain, "
                                       "blossom_slip (run-grid --truth, fit-plant --truth take it)"),
    truth: Optional[Path] = typer.Option(None, "--truth", help="base truth file whose other tables --out keeps"),
    hold: List[str] = typer.Option([], "--hold", help="keep a parameter at a value instead of fitting it, "
                                   "NAME=NUMBER, repeatable (beta, slack_m, lag_s, shape, gain, slip; e.g. "
                                   "shape=1 gain=1 slip=0 is the Duhem law alone)"),
    overwrite: bool = OverwriteOpt,
    json_out: bool = JsonOpt,
):
    """Fit the spool's blossoming (slack β, σ_h, its sharpness n, the lag τ_b, the spool's gain g and the
    extension slip κ) to the real boom of the logs: swing ratio and lag."""
    import math

    from rich.table import Table

    from rich.console import Console

    from ..calibration.blossoming import PARAMS, UNITS, fit_blossoming, read_boom_log, save_blossoming_truth
    from . import checks

    held = {}
    for item in hold:
        key, sep, value = item.partition("=")
        try:
            v = float(value)
        except ValueError:
            v = float("nan")
        if not sep or key.strip() not in PARAMS or not math.isfinite(v):
            raise ConfigError(f"--hold '{item}' must look like NAME=NUMBER with NAME one of {', '.join(PARAMS)}")
        held[key.strip()] = v
    checks.input_files("LOGS", logs, "boom log")
    checks.input_file("--truth", truth, "truth file")
    checks.output_file("--out", out, overwrite, suffixes=(".toml",))
    if truth is not None:
        _truth(truth, None)  # a bad base truth is refused before anything is fitted
    fit = fit_blossoming([read_boom_log(p) for p in logs], hold=held)
    if out is not None:
        save_blossoming_truth(out, fit, base_file=truth)
    payload = {"out": str(out) if out else None, **fit.to_dict()}
    if json_out:
        emit_json(payload)
        return
    t = Table(title="blossoming fitted on the logs (95 % interval from the local sensitivity)")
    for col in ("parameter", "unit", "truth plant field", "value", "95 % interval"):
        t.add_column(col, no_wrap=True)
    fields = fit.plant_fields()
    for p, f in zip(PARAMS, fields):
        lo, hi = fit.ci95[p]
        t.add_row(p, UNITS[p], f, f"{fit.values[p]:.4g}", "held" if p in fit.held else f"[{lo:.4g}, {hi:.4g}]")
    console.print(t)
    m = Table(title="swing ratio and lag over the square cycles: log / fitted law on the log's commands")
    for col in ("log", "cycles", "spool (mm)", "real (mm)", "ratio", "lag (s)", "RMS (mm)"):
        m.add_column(col, no_wrap=True)
    for name in fit.logs:
        a, b = fit.measured[name], fit.simulated[name]
        m.add_row(name, str(a["n_cycles"]), f"{a['cmd_swing_m'] * 1e3:.0f}",
                  f"{a['real_swing_m'] * 1e3:.0f} / {b['real_swing_m'] * 1e3:.0f}",
                  f"{a['ratio']:.3f} / {b['ratio']:.3f}", f"{a['lag_s']:.2f} / {b['lag_s']:.2f}",
                  f"{fit.rms_m[name] * 1e3:.1f}")
    Console(width=max(console.width, 150)).print(m)
    console.print(f"verdict: {fit.adequacy['statement']}")
    if out is not None:
        console.print(f"→ {out}")
