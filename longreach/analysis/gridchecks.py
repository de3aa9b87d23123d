"""What compare-grid and fit-plant refuse or state before they simulate anything.

* a measured run whose trials lack a condition a truth needs (pitch, length, speed:
  missing column, NaN, a length or speed ≤ 0) is an error naming the run, the column and
  the first trial;
* runs from different robots (their ``run.toml`` names robot descriptions with different
  contents) are an error: one plant cannot be fitted to two robots. A RUN that states no
  robot (``import-trials``) is taken as the robot the others name;
* conditions whose trials are all too short for the trajectory features (too few laps or
  samples) are stated: they are compared and fitted on the task error alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataError
from .gridcompare import FEATURES, KEYS


def check_conditions(data, where: str) -> None:
    """Every trial names a finite pitch and a positive length and speed."""
    tr = data.trials
    for col in KEYS:
        if col not in tr.columns:
            raise DataError(f"{where}: the trials have no '{col}' column: a truth is simulated on each trial's "
                            f"{', '.join(KEYS)}")
        vals = np.asarray(pd_numeric(tr[col]), float)
        bad = ~np.isfinite(vals) | ((vals <= 0) if col != "pitch_deg" else False)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataError(f"{where}: trial {tr['trial_id'].iloc[i]} has {col} = {tr[col].iloc[i]} "
                            f"({int(bad.sum())} trial(s) without a usable {col}); a truth needs every trial's "
                            f"{', '.join(KEYS)}")


def pd_numeric(series):
    import pandas as pd

    return pd.to_numeric(series, errors="coerce")


def run_robot(run_dir) -> tuple[str, str] | None:
    """(path, sha256) of the robot description a RUN's ``run.toml`` names, or None."""
    f = Path(run_dir) / "run.toml"
    if not f.is_file():
        return None
    from ..io import load_toml

    robot = load_toml(f).get("robot") or {}
    if not isinstance(robot, dict) or not robot.get("sha256"):
        return None
    return str(robot.get("path", "")), str(robot["sha256"])


def check_same_robot(runs) -> None:
    """Refuse runs whose run.toml files name robot descriptions with different contents."""
    seen: dict[str, str] = {}
    for run in runs:
        r = run_robot(run)
        if r is not None:
            seen.setdefault(r[1], f"{run} (robot {r[0] or 'built-in'})")
    if len(seen) > 1:
        a, b = list(seen.values())[:2]
        raise DataError(f"the runs come from different robots: {a} and {b}; give runs of one robot")


def feature_exclusions(cells, what: str = "fitted") -> list[str]:
    """A statement for the conditions that have a task error but no trajectory features."""
    if cells.empty:
        return []
    cols = [c for c in cells.columns if c in FEATURES]
    none = ~np.isfinite(cells[cols].to_numpy(float)).any(axis=1) if cols else np.ones(len(cells), bool)
    if not none.any():
        return []
    r = cells[none].iloc[0]
    return [f"{int(none.sum())} condition(s) have no trajectory features (every trial too short: too few laps "
            f"or samples; e.g. pitch {r['pitch_deg']:g}°, length {r['length_m']:g} m, speed {r['speed_mm_s']:g} "
            f"mm/s): {what} on the task error alone there"]
