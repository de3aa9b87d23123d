"""The frequency-measurement table (SPEC §4): reading and writing it.

Frequency measurements (SPEC §4) are what ``fit-vibration --out`` writes and what
``compare``/``diagnose`` read: one row per record, ``length_m`` (free cantilever
length), ``f_hz`` (first-mode natural frequency), optional ``zeta`` (damping
ratio), ``tip_mass_kg`` (mass at the tip during the test; NaN = unknown, use the
model's end mass) and ``file`` (the record it came from). Extra columns (CIs,
windows) are kept.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError
from ..io import atomic_path, read_table, require_columns, write_parquet

FREQUENCY_COLUMNS = ("length_m", "f_hz", "zeta", "tip_mass_kg", "file")
FREQUENCY_UNITS = {"length_m": "m", "f_hz": "Hz", "zeta": "1", "tip_mass_kg": "kg", "t0_s": "s", "t1_s": "s",
                   "f_ci95_lo_hz": "Hz", "f_ci95_hi_hz": "Hz", "zeta_ci95_lo": "1", "zeta_ci95_hi": "1",
                   "r2": "1", "extension_m": "m"}
# The authors' lab sheet (resonance_step_velocity/frequency_data.csv) names its frequency so.
_FREQUENCY_ALIASES = ("sine_fit_freq_hz", "frequency_hz", "natural_frequency_hz", "fn_hz")


def read_frequencies(path: str | os.PathLike) -> pd.DataFrame:
    """Read a frequency-measurement table (CSV or parquet) into canonical columns.

    Returns a DataFrame with at least ``length_m``, ``f_hz``, ``zeta``, ``tip_mass_kg``
    (NaN where the file has none) and ``file`` (the row's record, else this file's
    name). The authors' ``frequency_data.csv`` loads as it is (its ``Sine Fit Freq
    (Hz)`` is taken as ``f_hz``; note its lengths are extensions, not free lengths).
    """
    path = Path(path)
    df = read_table(path)
    if "f_hz" not in df.columns:
        for alias in _FREQUENCY_ALIASES:
            if alias in df.columns:
                df = df.rename(columns={alias: "f_hz"})
                break
    require_columns(df, path, {"length_m": "free boom length", "f_hz": "natural frequency"})
    for col in ("zeta", "tip_mass_kg"):
        if col in df.columns:
            require_columns(df, path, {col: col}, finite=False)
        else:
            df[col] = np.nan
    if "file" not in df.columns:
        df["file"] = path.name
    df["file"] = df["file"].astype(str)
    for col, what in (("length_m", "length"), ("f_hz", "frequency")):
        bad = df[col].to_numpy(float) <= 0
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise DataError(f"{path}: column '{col}', row {row + 2}: {what} must be positive, not {df[col].iloc[row]:g}")
    tm = df["tip_mass_kg"].to_numpy(float)
    if (tm < 0).any():
        row = int(np.flatnonzero(tm < 0)[0])
        raise DataError(f"{path}: column 'tip_mass_kg', row {row + 2}: a mass cannot be negative")
    return df.reset_index(drop=True)


def write_frequencies(frame: pd.DataFrame | list[dict], path: str | os.PathLike,
                      provenance: dict | None = None) -> Path:
    """Write frequency measurements atomically: parquet (units + provenance) or CSV by suffix."""
    path = Path(path)
    df = pd.DataFrame(frame).copy()
    missing = [c for c in ("length_m", "f_hz") if c not in df.columns]
    if missing:
        raise DataError(f"{path}: frequency measurements need columns {missing}")
    for col in ("zeta", "tip_mass_kg"):
        if col not in df.columns:
            df[col] = np.nan
    if "file" not in df.columns:
        df["file"] = ""
    order = [c for c in FREQUENCY_COLUMNS] + [c for c in df.columns if c not in FREQUENCY_COLUMNS]
    df = df[order]
    suffix = path.suffix.lower()
    if suffix in (".parquet", ".pq"):
        write_parquet(df, path, provenance=provenance,
                      units={c: u for c, u in FREQUENCY_UNITS.items() if c in df.columns})
    elif suffix in (".csv", ".txt", ""):
        with atomic_path(path) as tmp:
            df.to_csv(tmp, index=False, float_format="%.10g")
    else:
        raise DataError(f"{path}: unknown output format '{path.suffix}' (use .parquet or .csv)")
    return path

