"""Tables with units in their column names.

Canonical columns carry their unit (``length_m``, ``load_n``, ``pitch_deg``). Readers
also accept lab-sheet headers with the unit in parentheses (``Boom Extension (mm)``)
and unit-suffixed names in other units (``length_mm``), converting to SI. A column
whose unit is given but unknown is an error naming the column.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import DataError
from .files import atomic_path

# unit as written (lower case) → (canonical suffix, factor to that suffix)
UNITS: dict[str, tuple[str, float]] = {
    "m": ("m", 1.0), "mm": ("m", 1e-3), "cm": ("m", 1e-2), "in": ("m", 0.0254),
    "inch": ("m", 0.0254), "ft": ("m", 0.3048),
    "n": ("n", 1.0), "kn": ("n", 1e3), "mn": ("n", 1e-3),
    "deg": ("deg", 1.0), "degree": ("deg", 1.0), "degrees": ("deg", 1.0),
    "rad": ("rad", 1.0), "mrad": ("rad", 1e-3),
    "s": ("s", 1.0), "sec": ("s", 1.0), "ms": ("s", 1e-3), "us": ("s", 1e-6),
    "hz": ("hz", 1.0), "khz": ("hz", 1e3),
    "kg": ("kg", 1.0), "g": ("kg", 1e-3),
    "mm/s": ("mm_s", 1.0), "mm_s": ("mm_s", 1.0), "m/s": ("mm_s", 1e3), "m_s": ("mm_s", 1e3),
    "m/s2": ("m_s2", 1.0), "m/s^2": ("m_s2", 1.0), "m_s2": ("m_s2", 1.0),
    "nm2": ("nm2", 1.0), "n*m^2": ("nm2", 1.0), "n m^2": ("nm2", 1.0),
}

# words used in lab sheets → canonical quantity name
ALIASES: dict[str, str] = {
    "boom_extension": "length", "extension": "length", "boom_length": "length",
    "cantilever_length": "length", "length": "length", "l": "length",
    "applied_force": "load", "force": "load", "applied_load": "load", "load": "load",
    "deflection": "deflection", "tip_deflection": "deflection",
    "pitch": "pitch", "pitch_angle": "pitch", "theta2": "pitch",
    "endpoint_height": "height", "height": "height",
    "rotation": "rotation", "tip_rotation": "rotation",
    "time": "t", "t": "t", "timestamp": "t",
    "frequency": "f", "freq": "f", "f": "f", "natural_frequency": "f",
    "tip_mass": "tip_mass", "mass": "tip_mass",
    "speed": "speed",
}

_PAREN = re.compile(r"^\s*(?P<name>.*?)\s*[\(\[](?P<unit>[^\)\]]*)[\)\]]\s*$")


def _snake(text: str) -> str:
    return re.sub(r"[^0-9a-z]+", "_", text.strip().lower()).strip("_")


def canonical_column(header: str, source: str = "") -> tuple[str, float]:
    """Map one header to (canonical name, factor). Unknown plain names pass through."""
    m = _PAREN.match(str(header))
    if m:
        name, unit = _snake(m.group("name")), m.group("unit").strip().lower().replace(" ", "")
        if unit not in UNITS:
            raise DataError(
                f"{source}: column '{header}': unknown unit '{m.group('unit')}' "
                f"(known: {', '.join(sorted({u for u in UNITS if '/' not in u}))})"
            )
        suffix, factor = UNITS[unit]
        return f"{ALIASES.get(name, name)}_{suffix}", factor
    snake = _snake(str(header))
    # unit-suffixed names: longest known unit suffix wins (length_mm, speed_mm_s)
    for unit in sorted(UNITS, key=len, reverse=True):
        u = unit.replace("/", "_")
        if snake.endswith("_" + u) and len(snake) > len(u) + 1:
            base = snake[: -len(u) - 1]
            suffix, factor = UNITS[unit]
            return f"{ALIASES.get(base, base)}_{suffix}", factor
    return snake, 1.0


PARQUET_SUFFIXES = (".parquet", ".pq")  # a table file with one of these is parquet, any other CSV


def data_file(path: str | os.PathLike, missing: str = "no such file") -> Path:
    """``path`` as a ``Path`` naming an existing file; else ``DataError("{path}: {missing}")``."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: {missing}")
    return path


def read_table(path: str | os.PathLike, header: bool = True) -> pd.DataFrame:
    """Read a CSV or parquet table and bring its columns to canonical names and SI."""
    path = data_file(path)
    try:
        if path.suffix.lower() in PARQUET_SUFFIXES:
            df = pd.read_parquet(path)
        else:
            df = pd.read_csv(path, header=0 if header else None, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: the file is empty") from None
    except (pd.errors.ParserError, UnicodeDecodeError, pa.ArrowInvalid, OSError) as exc:
        raise DataError(f"{path}: cannot be read as a table: {str(exc).splitlines()[0]}") from None
    if len(df) == 0:
        raise DataError(f"{path}: the file has a header but no rows")
    if not header:
        return df
    _refuse_repeated_headers(df, path)
    renamed = {}
    for col in df.columns:
        name, factor = canonical_column(col, str(path))
        if name in renamed.values():
            raise DataError(f"{path}: column '{col}' duplicates another column's quantity '{name}'")
        renamed[col] = name
        if factor != 1.0:
            df[col] = _numeric(df[col], path, col) * factor
    return df.rename(columns=renamed)


def _refuse_repeated_headers(df: pd.DataFrame, path: Path) -> None:
    """pandas reads a CSV header ``length_m,length_m`` as ``length_m, length_m.1``: the
    second column would be dropped unseen; which one is the data is the user's to say."""
    mangled = [c for c in df.columns if isinstance(c, str) and (m := re.fullmatch(r"(.+)\.\d+", c))
               and m.group(1) in df.columns]
    if not mangled or path.suffix.lower() in PARQUET_SUFFIXES:
        return
    raw = [str(c).strip() for c in pd.read_csv(path, header=None, nrows=1, dtype=str).iloc[0]]
    seen = set()
    for name in raw:
        if name in seen:
            raise DataError(f"{path}: column '{name}' appears twice in the header; keep one")
        seen.add(name)


def _numeric(series: pd.Series, path, col) -> pd.Series:
    values = pd.to_numeric(series, errors="coerce")
    bad = values.isna() & series.notna()
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        raise DataError(f"{path}: column '{col}', row {row + 2}: '{series.iloc[row]}' is not a number")
    return values


def require_columns(df: pd.DataFrame, path, required: dict[str, str], finite: bool = True) -> None:
    """Check that columns exist (``{column: what it is}``), are numeric and have no NaN."""
    for col, what in required.items():
        if col not in df.columns:
            raise DataError(
                f"{path}: missing column '{col}' ({what}); columns present: {', '.join(map(str, df.columns))}"
            )
        values = _numeric(df[col], path, col)
        if finite:
            nan = ~np.isfinite(values.to_numpy(dtype=float))
            if nan.any():
                row = int(np.flatnonzero(nan)[0])
                raise DataError(f"{path}: column '{col}' has {int(nan.sum())} NaN/empty value(s), first at row {row + 2}")
        df[col] = values.astype(float)


def write_parquet(df: pd.DataFrame, path: str | os.PathLike, provenance: dict | None = None,
                  units: dict[str, str] | None = None) -> None:
    """Write ``df`` atomically with units and provenance in the schema metadata."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"longreach"] = json.dumps({"provenance": provenance or {}, "units": units or {}}).encode()
    table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_parquet_meta(path: str | os.PathLike) -> dict:
    """The longreach metadata block of a parquet file ({} when absent)."""
    meta = pq.read_schema(path).metadata or {}
    raw = meta.get(b"longreach")
    return json.loads(raw) if raw else {}


def write_table(df: pd.DataFrame, path: str | os.PathLike, provenance: dict | None = None,
                units: dict[str, str] | None = None) -> Path:
    """Write ``df`` atomically as parquet (with units and provenance) or CSV, by the suffix."""
    from ..errors import ConfigError

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in PARQUET_SUFFIXES:
        write_parquet(df, path, provenance=provenance, units={c: u for c, u in (units or {}).items() if c in df})
    elif suffix == ".csv":
        with atomic_path(path) as tmp:
            df.to_csv(tmp, index=False, float_format="%.10g")
    else:
        raise ConfigError(f"{path}: unknown output format '{path.suffix}' (use .csv or .parquet)")
    return path
