"""Vibration records (SPEC §4): reading one accelerometer record, its boom length and cleaning."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError, FitError
from ..io import read_table, require_columns
from .ringdown import N_PARAMS

# a length in a file name: 42p6in, 150cm, 1.2m, 1p2m, 600mm ('p' is the decimal point)
_LENGTH_IN_NAME = re.compile(r"(?<![0-9.])(\d+(?:[p.]\d+)?)(mm|cm|in|m)(?![a-z0-9])")
_NAME_UNITS = {"mm": 1e-3, "cm": 1e-2, "in": 0.0254, "m": 1.0}
ACCEL_PREFIXES = ("accel", "acc_")


def length_from_name(path: str | os.PathLike) -> tuple[float, str] | None:
    """Boom length (m) written in a file name (``boom_42p6in_trial1`` → 1.08204), with the token."""
    stem = Path(path).stem.lower()
    hits = {(m.group(0), float(m.group(1).replace("p", ".")) * _NAME_UNITS[m.group(2)])
            for m in _LENGTH_IN_NAME.finditer(stem)}
    values = {round(v, 9) for _, v in hits}
    if not hits:
        return None
    if len(values) > 1:
        raise DataError(f"{path}: the file name holds more than one length ({', '.join(sorted(t for t, _ in hits))}); "
                        "give --length-m")
    token, value = sorted(hits)[0]
    return value, token


@dataclass
class VibrationRecord:
    """One accelerometer record, cleaned: strictly increasing time, raw samples (SI).

    ``t_s`` and ``accel`` (n × k, columns ``axes``) after merging repeated timestamps
    (averaged) and dropping stale repeats (an IMU re-logging its previous reading
    under a new timestamp); ``pitch_rad`` when the record has ``pitch_pos``.
    """

    source: str
    t_s: np.ndarray
    accel: np.ndarray
    axes: list[str]
    pitch_rad: np.ndarray | None
    length_m: float  # free length used by the model: nominal + offset
    length_nominal_m: float
    length_source: str
    n_raw: int
    n_merged: int = 0  # rows merged into another with the same timestamp
    n_stale: int = 0  # stale repeated readings dropped
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return Path(self.source).name

    def uniform(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Resample to a uniform grid at the median sample interval: (t, accel, dt)."""
        t = self.t_s
        dt = float(np.median(np.diff(t)))
        n = int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
        grid = t[0] + dt * np.arange(n)
        acc = np.column_stack([np.interp(grid, t, self.accel[:, j]) for j in range(self.accel.shape[1])])
        return grid, acc, dt


def _merge_and_clean(t: np.ndarray, acc: np.ndarray, pitch: np.ndarray | None):
    """Average rows sharing a timestamp; drop stale repeats (≤ 2 identical readings in a row)."""
    uniq, inv, counts = np.unique(t, return_inverse=True, return_counts=True)
    n_merged = int(len(t) - len(uniq))
    if n_merged:
        acc = np.column_stack([np.bincount(inv, weights=acc[:, j]) / counts for j in range(acc.shape[1])])
        pitch = None if pitch is None else np.bincount(inv, weights=pitch) / counts
        t = uniq
    same = np.r_[False, np.all(np.diff(acc, axis=0) == 0, axis=1)]
    # a long run of identical readings is a genuinely constant (quantised) signal, not a stale read
    drop = same.copy()
    run_start = None
    for i in range(len(same) + 1):
        if i < len(same) and same[i]:
            run_start = i if run_start is None else run_start
        elif run_start is not None:
            if i - run_start > 2:
                drop[run_start:i] = False
            run_start = None
    keep = ~drop
    return t[keep], acc[keep], (None if pitch is None else pitch[keep]), n_merged, int(drop.sum())


def read_record(path: str | os.PathLike, length_m: float | None = None, length_offset_m: float = 0.0) -> VibrationRecord:
    """Read one vibration record (SPEC §4): ``t_s``/``t`` + ``accel_*`` [+ ``pitch_pos``, ``length_m``].

    The boom length comes from ``length_m`` (the --length-m option), else a
    ``length_m`` column, else the file name (``42p6in``, ``150cm``, ``1.2m``); the
    model's free length is that plus ``length_offset_m``.
    """
    path = Path(path)
    df = read_table(path)
    tcol = next((c for c in ("t_s", "t") if c in df.columns), None)
    if tcol is None:
        raise DataError(f"{path}: missing column 't_s' (time in seconds; 't' is accepted too); "
                        f"columns present: {', '.join(map(str, df.columns))}")
    axes = [c for c in df.columns if str(c).startswith(ACCEL_PREFIXES)]
    if not axes:
        raise DataError(f"{path}: missing acceleration column(s) 'accel_x', 'accel_y', … (m/s²); "
                        f"columns present: {', '.join(map(str, df.columns))}")
    need = {tcol: "time in seconds", **{a: "acceleration (m/s²)" for a in axes}}
    pcol = next((c for c in ("pitch_pos", "pitch_rad") if c in df.columns), None)
    if pcol:
        need[pcol] = "pitch joint position (rad)"
    require_columns(df, path, need)
    t = df[tcol].to_numpy(float)
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise DataError(f"{path}: column '{tcol}', row {i + 2}: time goes backwards ({t[i]:.6g} s after "
                        f"{t[i - 1]:.6g} s); the record must be in time order")
    acc = df[axes].to_numpy(float)
    pitch = df[pcol].to_numpy(float) if pcol else None

    if length_m is not None:
        nominal, source = float(length_m), "--length-m"
    elif "length_m" in df.columns:
        require_columns(df, path, {"length_m": "boom length"})
        vals = df["length_m"].to_numpy(float)
        if not np.allclose(vals, vals[0], rtol=1e-9, atol=1e-12):
            raise DataError(f"{path}: column 'length_m' changes within the record ({vals.min():g}…{vals.max():g} m); "
                            "one record is one boom length")
        nominal, source = float(vals[0]), "column length_m"
    else:
        found = length_from_name(path)
        if found is None:
            raise DataError(f"{path}: no boom length known: give --length-m, add a 'length_m' column, or name the "
                            "file with it (boom_42p6in.csv, boom_150cm.csv, rec_1.2m.csv)")
        nominal, source = found[0], f"file name '{found[1]}'"
    free = nominal + float(length_offset_m)
    if not np.isfinite(free) or free <= 0:
        raise DataError(f"{path}: boom length {nominal:g} m + offset {length_offset_m:g} m = {free:g} m is not positive")

    n_raw = len(t)
    t, acc, pitch, n_merged, n_stale = _merge_and_clean(t, acc, pitch)
    if len(t) <= N_PARAMS:
        raise FitError(f"{path}: column '{tcol}' holds {len(t)} distinct sample time(s), fewer than the "
                       f"{N_PARAMS + 1} a damped sinusoid ({N_PARAMS} parameters) needs")
    rec = VibrationRecord(str(path), t, acc, axes, pitch, free, nominal, source, n_raw, n_merged, n_stale)
    dt = np.diff(t)
    gap = float(dt.max() / np.median(dt))
    if gap > 10:
        rec.notes.append(f"the longest gap in '{tcol}' is {dt.max():.3g} s ({gap:.0f}× the median interval); "
                         "it is bridged by linear interpolation")
    # a few merged stamps and stale readings are routine (counted in the result); many are worth a note
    if n_merged > 0.01 * n_raw:
        rec.notes.append(f"{n_merged} of {n_raw} rows repeat a timestamp; they were averaged into their twin")
    if n_stale > 0.01 * n_raw:
        rec.notes.append(f"{n_stale} of {n_raw} readings are stale repeats of the previous one; dropped")
    return rec

