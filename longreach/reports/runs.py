"""The text of run-grid, tube-report and pick-speed (``cli.grid``, ``cli.evaluate``)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from . import Printer, table


def grid_text(payload: dict) -> str:
    """run-grid's one line: trials run, ok/failed, robot motion against wall time."""
    rtf = payload.get("real_time_factor")
    return (f"{payload['n_run']} trial(s) run ({payload['n_ok']} ok, {payload['n_failed']} failed), "
            f"{payload['n_skipped']} already done, of {payload['n_trials']}; {payload['motion_s']:.0f} s of robot "
            f"motion in {payload['wall_s']:.1f} s ({'–' if rtf is None else f'{rtf:.3g}'}x real time) → "
            f"{payload['run_dir']}")


def condition_grid(rows: pd.DataFrame, pitch: float, value: str, title: str, scale: float = 1000.0,
                   fmt: str = "{:.2f}"):
    """One pitch's conditions as a length × speed table of ``value`` (× ``scale``)."""
    sub = rows[np.isclose(rows["pitch_deg"], pitch)]
    speeds = sorted(sub["speed_mm_s"].unique())
    t = table(title, ["length (m) \\ speed (mm/s)"] + [f"{s:g}" for s in speeds])
    for col in t.columns[1:]:
        col.justify = "right"
    for L in sorted(sub["length_m"].unique()):
        cells = []
        for s in speeds:
            v = sub[np.isclose(sub["length_m"], L) & np.isclose(sub["speed_mm_s"], s)][value]
            cells.append(fmt.format(float(v.iloc[0]) * scale) if len(v) and np.isfinite(v.iloc[0]) else "—")
        t.add_row(f"{L:g}", *cells)
    return t


def tube_text(payload: dict, conditions: pd.DataFrame, n_trials: int) -> str:
    """tube-report's summary: the metric, e per condition (a table per pitch), the count."""
    out = Printer()
    out.print(f"task error e = {payload['metric']}: {payload['metric_description']}", markup=False)
    for p in sorted(conditions["pitch_deg"].unique()):
        out.print(condition_grid(conditions, p, "e_m", f"e (mm) at pitch {p:g}°, over every point of each condition"))
    out.print(f"{n_trials} trials in {len(conditions)} conditions" +
              (f" → {payload['out']}" if payload.get("out") else ""), markup=False)
    for w in payload["warnings"]:
        out.print(f"warning: {w}", markup=False)
    return out.text()


def speed_text(payload: dict, metric: str) -> str:
    """pick-speed's summary: s* at one configuration, or the Table I-style table of hooks."""
    e_bar_mm = payload["max_error_m"] * 1000
    out = Printer()
    if "hooks" in payload:
        t = table(f"speed per hook for ē = {e_bar_mm:g} mm ({metric} map)",
                  ("hook", "θ2 (°)", "d3 (m)", "s* (mm/s)", "e (mm)", "limited by"))
        for r in payload["hooks"]:
            s, e = r["speed_mm_s"], r["predicted_e_m"]
            t.add_row(str(r["hook"]), f"{r['pitch_deg']:g}", f"{r['length_m']:g}",
                      "—" if s is None or not np.isfinite(s) else f"{s:.1f}",
                      "—" if e is None or not np.isfinite(e) else f"{e * 1000:.1f}", r["limited_by"])
        out.print(t)
    elif payload["safe"]:
        why = "e reaches ē" if payload["limited_by"] == "error" else "the fastest measured speed (e stays below ē)"
        out.print(f"s* = {payload['speed_mm_s']:.1f} mm/s at θ2 = {payload['pitch_deg']:g}°, d3 = "
                  f"{payload['length_m']:g} m: predicted e = {payload['predicted_e_m'] * 1000:.2f} mm ≤ "
                  f"{e_bar_mm:g} mm (limited by {why})", markup=False)
    else:
        out.print(f"no measured speed is safe: e = {payload['e_slowest_m'] * 1000:.2f} mm at the slowest speed "
                  f"exceeds {e_bar_mm:g} mm", markup=False)
    for w in payload.get("warnings", []):
        out.print(f"warning: {w}", markup=False)
    return out.text()
