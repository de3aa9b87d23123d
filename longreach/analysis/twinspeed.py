"""The speeds a twin implies: ``pick-speed --truth``.

Each hook's pitch and length simulated at the map's speeds with a truth file (a fitted
twin), e(s) its task error there, and s* by the map's own rule (``experiments.speed``),
so the twin's s* stands beside the measured map's on equal terms.

A twin fitted on grids whose boards lay differently at each pitch (the authors': flat at
0°, so the square ran on the yaw axis; vertical at 90°) names those boards in its
``[experiment] boards``. Its error at a hook then depends on a board the hook does not
have, so its s* comes the way the measured map's does: the twin's own grid (the map's
pitches and lengths, each pitch on its board, at the map's speeds) interpolated to the
hook by the map's rule — the twin's map beside the measured map.

How far a twin's s* is to be trusted: a fitted twin records its log(predicted/measured) RMS σ on
the grid it was fitted on (``[experiment] log_ratio_rms``). Each hook's s* is also picked on the
twin's e(s)·e^σ (``speed_cautious_mm_s``: the twin under-predicting by one σ, as it does where it
is worst) and e(s)·e^−σ (``speed_bold_mm_s``); the range between them is the s* the twin's own
error spread allows.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import DataError
from ..experiments.speed import pick_on_curve
from .gridcompare import condition_errors, simulate_conditions, truth_laps


def twin_speeds(truth, hooks: pd.DataFrame, speeds, max_error_m: float, metric: str = "point95",
                repetitions: int = 2, seed: int = 0, spec=None, grid=None) -> pd.DataFrame:
    """The hooks' s* (below), with the range the twin's recorded error spread allows (module)."""
    from ..drivers.sim.truth import load_truth

    truth = load_truth(truth)
    out = _twin_speeds(truth, hooks, speeds, max_error_m, metric, repetitions, seed, spec, grid)
    sigma = truth.log_ratio_rms
    speeds = sorted(float(v) for v in speeds)
    for col, k in (("speed_cautious_mm_s", 1.0), ("speed_bold_mm_s", -1.0)):
        out[col] = [None if sigma is None else
                    pick_on_curve(speeds, np.asarray(list(r["e_by_speed_m"].values()), float) * np.exp(k * sigma),
                                  r["pitch_deg"], r["length_m"], max_error_m).speed_mm_s
                    for r in out.to_dict("records")]
    out["log_ratio_rms"] = sigma
    return out


def _twin_speeds(truth, hooks: pd.DataFrame, speeds, max_error_m: float, metric: str = "point95",
                 repetitions: int = 2, seed: int = 0, spec=None, grid=None) -> pd.DataFrame:
    """s* per hook from a truth (a fitted twin): each hook's pitch and length simulated at ``speeds``
    (``repetitions`` trials each, the grid's path and controller), e(s) = the condition's ``metric``,
    then the same rule as the map (``pick_on_curve``). Columns: hook, the pick, ``e_by_speed_m``.
    A truth that names its boards, given ``grid`` = (pitches, lengths) of the map: the twin's map
    (module docstring)."""
    from ..drivers.sim.truth import load_truth

    if metric not in ("point95", "tube95"):
        raise DataError(f"the map's metric '{metric}' cannot be simulated (point95 or tube95)")
    if not np.isfinite(max_error_m) or max_error_m <= 0:
        raise DataError(f"the error threshold must be a positive number of metres (got {max_error_m})")
    speeds = sorted(float(v) for v in speeds)
    truth = load_truth(truth)
    if truth.boards and grid is not None:
        return _twin_map_speeds(truth, hooks, speeds, max_error_m, metric, repetitions, seed, spec, grid)
    cond = pd.DataFrame([{"pitch_deg": h["pitch_deg"], "length_m": h["length_m"], "speed_mm_s": v}
                         for h in hooks.to_dict("records") for v in speeds])
    data = simulate_conditions(truth, cond, repetitions=repetitions, seed=seed, spec=spec, laps=truth_laps(truth, spec),
                                drive=True)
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


def _twin_map_speeds(truth, hooks, speeds, max_error_m, metric, repetitions, seed, spec, grid) -> pd.DataFrame:
    from ..experiments.error_map import ErrorMap
    from ..experiments.speed import pick_speed

    pitches, lengths = (sorted(float(v) for v in g) for g in grid)
    boards = {float(p): ",".join(f"{w:g}" for w in v) for p, v in truth.boards.items()}
    cond = pd.DataFrame([{"pitch_deg": p, "length_m": L, "speed_mm_s": v,
                          "board_wrist_deg": next((b for q, b in boards.items() if np.isclose(q, p)), "")}
                         for p in pitches for L in lengths for v in speeds])
    errs, _ = condition_errors(simulate_conditions(truth, cond, repetitions=repetitions, seed=seed, spec=spec,
                                                   laps=truth_laps(truth, spec), drive=True))
    if not np.isfinite(errs[f"{metric}_m"].to_numpy(float)).all():
        raise DataError("the twin's grid did not give a task error in every condition (failed or diverged trials)")
    emap = ErrorMap.from_table(errs[["pitch_deg", "length_m", "speed_mm_s"]].assign(e_m=errs[f"{metric}_m"]),
                               metric=metric, source="the twin's grid")
    rows = []
    for h in hooks.to_dict("records"):
        pick = pick_speed(emap, h["pitch_deg"], h["length_m"], max_error_m, extrapolate=True)
        e = np.atleast_1d(emap(np.full(len(speeds), h["pitch_deg"]), np.full(len(speeds), h["length_m"]),
                               np.asarray(speeds), extrapolate=True))
        rows.append({"hook": h["hook"], **pick.as_dict(), "e_by_speed_m": dict(zip(speeds, e.tolist())),
                     "source": "the twin's map (its grid on the boards it was fitted on)"})
    return pd.DataFrame(rows)
