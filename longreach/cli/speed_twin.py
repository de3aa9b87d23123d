"""``pick-speed --truth``: each hook's s* from a simulated twin beside the measured map's."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
from rich.console import Console
from rich.table import Table

from ..errors import ConfigError
from . import checks
from .app import console, emit_json, err_console


def pick_speed_twin(map_file: Path, max_error_mm: float, hooks: Optional[Path], truth: Path, reps: int,
                    json_out: bool, spec: Optional[Path] = None) -> None:
    from ..drivers.sim.truth import load_truth
    from ..experiments.error_map import ErrorMap
    from ..analysis.twinspeed import twin_speeds
    from ..experiments.speed import pick_speeds, read_hooks

    checks.positive("--max-error-mm", max_error_mm, "mm")
    checks.number("--reps", reps, ge=1)
    if hooks is None:
        raise ConfigError("--truth needs --hooks FILE (the configurations to simulate)")
    checks.input_file("--hooks", hooks, "hooks file")
    checks.input_file("--truth", truth, "truth file")
    spec = checks.input_file("--spec", spec, "grid spec") or spec
    emap = ErrorMap.load(map_file)
    table = read_hooks(hooks)
    tr = load_truth(truth)  # a bad truth is refused before anything is simulated
    e_bar = max_error_mm / 1000.0
    meas = pick_speeds(emap, table, e_bar, extrapolate=True)
    gs = None
    if spec is not None:  # a bad spec is refused before anything is simulated
        from ..experiments.grid import GridSpec

        gs = GridSpec.load(spec)
    twin = twin_speeds(tr, table, emap.speed_mm_s, e_bar, metric=emap.metric, repetitions=reps, spec=gs,
                       grid=(emap.pitch_deg, emap.length_m))
    rows = []
    for m, t in zip(meas.to_dict("records"), twin.to_dict("records")):
        sm, st = m["speed_mm_s"], t["speed_mm_s"]
        rel = (st / sm - 1) if sm and st and np.isfinite(sm) and np.isfinite(st) else None
        rows.append({"hook": m["hook"], "pitch_deg": m["pitch_deg"], "length_m": m["length_m"],
                     "map_speed_mm_s": sm, "map_limited_by": m["limited_by"], "twin_speed_mm_s": st,
                     "twin_limited_by": t["limited_by"], "twin_vs_map": rel, "twin_e_by_speed_m": t["e_by_speed_m"],
                     "twin_speed_cautious_mm_s": t["speed_cautious_mm_s"], "twin_speed_bold_mm_s": t["speed_bold_mm_s"],
                     "unsafe_side": bool(st is not None and np.isfinite(st)
                                         and (sm is None or not np.isfinite(sm) or st > sm))})
    within = sum(1 for r in rows if r["twin_vs_map"] is not None and abs(r["twin_vs_map"]) <= 0.15)
    if json_out:
        emit_json({"map": str(map_file), "truth": str(truth), "max_error_m": e_bar, "reps": reps,
                   "hooks": rows, "within_15pct": within,
                   "twin_source": "map" if tr.boards else "hooks", "twin_log_ratio_rms": tr.log_ratio_rms,
                   "warnings": _unsafe_warnings(rows, tr.log_ratio_rms)})
        return
    t = Table(title=f"s* per hook for ē = {max_error_mm:g} mm: measured map ({emap.metric}) and twin ({truth.name}, "
                    f"{reps} trials per speed)")
    for col in ("hook", "θ2 (°)", "d3 (m)", "s* map (mm/s)", "s* twin (mm/s)", "twin s* range (e·e^±σ)",
                "twin/map − 1", "twin e (mm) at "
                + ", ".join(f"{v:g}" for v in emap.speed_mm_s) + " mm/s"):
        t.add_column(col, justify="right")
    fmt = (lambda v: "—" if v is None or not np.isfinite(v) else f"{v:.1f}")
    for r in rows:
        t.add_row(r["hook"], f"{r['pitch_deg']:g}", f"{r['length_m']:g}", fmt(r["map_speed_mm_s"]),
                  fmt(r["twin_speed_mm_s"]), "unknown" if tr.log_ratio_rms is None else
                  f"{fmt(r['twin_speed_cautious_mm_s'])} … {fmt(r['twin_speed_bold_mm_s'])}",
                  "—" if r["twin_vs_map"] is None else f"{r['twin_vs_map'] * 100:+.0f} %",
                  ", ".join(f"{v * 1000:.1f}" for v in r["twin_e_by_speed_m"].values()))
    Console(width=max(console.width, 150)).print(t)
    console.print(f"twin within ±15 % of the map's s*: {within}/{len(rows)} hooks")
    if tr.boards:
        console.print("the twin names the boards it was fitted on: its s* is from its own grid on those boards "
                      "(the map's pitches and lengths), interpolated to the hooks like the measured map")
    for w in _unsafe_warnings(rows, tr.log_ratio_rms):
        err_console.print(f"longreach pick-speed: warning: {w}", markup=False, soft_wrap=True)
    outside = [r["hook"] for r in rows if r["map_limited_by"] == "grid"]
    if outside:
        err_console.print(f"longreach pick-speed: note: the map's s* is its fastest speed at hook(s) {', '.join(outside)}",
                          markup=False, soft_wrap=True)


def _unsafe_warnings(rows, sigma) -> list[str]:
    """A twin's s* above the measured map's is on the unsafe side: never shown without its uncertainty."""
    out = []
    fmt = (lambda v: "none safe" if v is None or not np.isfinite(v) else f"{v:.1f} mm/s")
    for r in rows:
        if not r["unsafe_side"]:
            continue
        spread = ("its error spread is unknown (the truth records no [experiment] log_ratio_rms: not a fitted "
                  "twin, or fitted before it was recorded)") if sigma is None else (
            f"its errors are off by a log-ratio RMS of {sigma:.2f} on the grid it was fitted on; with its error "
            f"×e^{sigma:.2f} its s* is {fmt(r['twin_speed_cautious_mm_s'])}")
        cautious, measured = r.get("twin_speed_cautious_mm_s"), r["map_speed_mm_s"]
        if (sigma is not None and cautious is not None and measured is not None and np.isfinite(cautious)
                and np.isfinite(measured) and cautious > measured):
            spread += ", still above the measured map's: take the map's s* here"
        out.append(f"hook {r['hook']}: the twin's s* ({fmt(r['twin_speed_mm_s'])}) is above the measured map's "
                   f"({fmt(r['map_speed_mm_s'])}), the unsafe side; {spread}")
    return out
