"""The dynamic model against measurements: ``compare-grid`` and ``fit-plant``.
Parse, call ``longreach.analysis.gridcompare`` / ``plantfit``, print."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from ..errors import ConfigError, DataError
from .app import command, console, emit_json, err_console, split_names
from .options import JsonOpt


def _warn(cmd: str, warnings: list[str]) -> None:
    for w in warnings:
        err_console.print(f"longreach {cmd}: warning: {w}", markup=False, highlight=False, soft_wrap=True)


def _model_grid(model: Optional[Path], measured, reps: int, seed: int, spec: Optional[Path], effects_file):
    """A RUN directory as it is, or a truth file (None: the default truth) simulated on the measured conditions."""
    from ..analysis.gridcompare import load_grid, simulate_conditions

    if model is not None and model.is_dir():
        return load_grid(model)
    if model is not None and not model.is_file():
        raise ConfigError(f"--model {model}: neither a RUN directory nor a truth file")
    if reps < 1:
        raise ConfigError(f"--reps must be >= 1, not {reps}")
    truth = _truth(model, effects_file)
    return simulate_conditions(truth, measured.trials, repetitions=reps, seed=seed, spec=spec)


def _truth(path: Optional[Path], effects_file):
    from ..drivers.sim.dynamics import load_plant_effects_file
    from ..drivers.sim.truth import load_truth

    if effects_file:
        load_plant_effects_file(effects_file)
    return load_truth(path)


def _cells_table(cells, pitch: float, title: str) -> Table:
    sub = cells[np.isclose(cells["pitch_deg"], pitch)]
    t = Table(title=title)
    t.add_column("L (m) \\ s (mm/s)", no_wrap=True)
    speeds = sorted(sub["speed_mm_s"].unique())
    for s in speeds:
        t.add_column(f"{s:g}", justify="right", no_wrap=True)
    for L in sorted(sub["length_m"].unique()):
        row = []
        for s in speeds:
            r = sub[np.isclose(sub["length_m"], L) & np.isclose(sub["speed_mm_s"], s)]
            if r.empty:
                row.append("")
                continue
            r = r.iloc[0]
            mark = " *" if abs(r["ratio"] - 1) > 0.25 else ""
            row.append(f"{r['pred_point95_m'] * 1000:.1f} / {r['meas_point95_m'] * 1000:.1f}{mark}")
        t.add_row(f"{L:g}", *row)
    return t


@command("compare-grid")
def compare_grid_cmd(
    measured: Path = typer.Argument(..., help="measured RUN (import-trials or run-grid --backend hardware)"),
    model: Optional[Path] = typer.Option(None, "--model", help="simulated RUN directory, or a truth TOML simulated "
                                         "on the measured run's conditions (default: the built-in truth)"),
    reps: int = typer.Option(2, "--reps", help="repetitions per condition when simulating a truth"),
    seed: int = typer.Option(0, "--seed", help="run seed when simulating a truth"),
    spec: Optional[Path] = typer.Option(None, "--spec", help="grid spec for the path, timing and controller "
                                        "(default experiments/grid_375.toml)"),
    effects_file: Optional[Path] = typer.Option(None, "--effects-file", help="Python file of user plant effects"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write measured/predicted/ratio maps per pitch here"),
    out: Optional[Path] = typer.Option(None, "--out", help="write the comparison (JSON, SI units) here"),
    json_out: bool = JsonOpt,
):
    """A simulated grid against a measured one: task error and trajectory features per condition."""
    from ..analysis.gridcompare import compare_grids, load_grid, plot_grid_comparison

    meas = load_grid(measured)
    sim = _model_grid(model, meas, reps, seed, spec, effects_file)
    cmp = compare_grids(meas, sim)
    payload = cmp.to_dict()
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
    for p in plots:
        console.print(f"plot {p}")
    if out:
        console.print(f"→ {out}")
