"""The speeds a twin implies: ``pick-speed --truth``.

Each hook's pitch and length simulated at the map's speeds with a truth file (a fitted
twin), e(s) its task error there, and s* by the map's own rule (``experiments.speed``),
so the twin's s* stands beside the measured map's on equal terms.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import DataError
from ..experiments.speed import pick_on_curve
from .gridcompare import condition_errors, simulate_conditions


def twin_speeds(truth, hooks: pd.DataFrame, speeds, max_error_m: float, metric: str = "point95",
                repetitions: int = 2, seed: int = 0, spec=None) -> pd.DataFrame:
    """s* per hook from a truth (a fitted twin): each hook's pitch and length simulated at ``speeds``
    (``repetitions`` trials each, the grid's path and controller), e(s) = the condition's ``metric``,
    then the same rule as the map (``pick_on_curve``). Columns: hook, the pick, ``e_by_speed_m``."""
    if metric not in ("point95", "tube95"):
        raise DataError(f"the map's metric '{metric}' cannot be simulated (point95 or tube95)")
    if not np.isfinite(max_error_m) or max_error_m <= 0:
        raise DataError(f"the error threshold must be a positive number of metres (got {max_error_m})")
    speeds = sorted(float(v) for v in speeds)
    cond = pd.DataFrame([{"pitch_deg": h["pitch_deg"], "length_m": h["length_m"], "speed_mm_s": v}
                         for h in hooks.to_dict("records") for v in speeds])
    data = simulate_conditions(truth, cond, repetitions=repetitions, seed=seed, spec=spec)
    errs, _ = condition_errors(data)
    rows = []
    for h in hooks.to_dict("records"):
        sub = errs[np.isclose(errs["pitch_deg"], h["pitch_deg"]) & np.isclose(errs["length_m"], h["length_m"])]
        sub = sub.sort_values("speed_mm_s")
        e = sub[f"{metric}_m"].to_numpy(float)
        if len(sub) != len(speeds) or not np.isfinite(e).all():
            raise DataError(f"hook {h['hook']}: the twin's trials at pitch {h['pitch_deg']:g}°, length "
                            f"{h['length_m']:g} m did not all give a task error (failed or diverged trials)")
        pick = pick_on_curve(speeds, e, h["pitch_deg"], h["length_m"], max_error_m)
        rows.append({"hook": h["hook"], **pick.as_dict(), "e_by_speed_m": dict(zip(speeds, e.tolist()))})
    return pd.DataFrame(rows)
