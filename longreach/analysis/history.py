"""The model history: how a calibration's error fell across its versions.

Every ``--save`` of ``calibrate-ei`` or ``diagnose`` appends one row to a parquet
file beside the calibration (``cal.toml`` → ``cal.history.parquet``): when, which
command, which data (file and SHA-256), which effects and parameter values, and
the RMS it reached. ``longreach history cal.toml`` prints it.

Columns: ``version`` (1, 2, …), ``time_utc``, ``command``, ``kind`` (static or
vibration), ``data_file``, ``data_sha256``, ``effects`` (comma-separated, without
the base), ``params_json`` ({effect: {param: value}}), ``ci95_json``
({"effect.param": [lo, hi]}), ``n``, ``k``, ``rms`` (in ``rms_unit``: m for
deflection data, relative for frequencies), ``bic``, ``note``.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import math
import os
from pathlib import Path

import pandas as pd

from ..errors import ConfigError, DataError
from ..io import file_sha256, provenance, write_parquet

log = logging.getLogger(__name__)

COLUMNS = ["version", "time_utc", "command", "kind", "data_file", "data_sha256", "effects", "params_json",
           "ci95_json", "n", "k", "rms", "rms_unit", "bic", "note"]
UNITS = {"rms": "see rms_unit", "time_utc": "ISO 8601 UTC"}


def history_path(cal_path: str | os.PathLike) -> Path:
    """``calibrations/mine.toml`` → ``calibrations/mine.history.parquet``."""
    p = Path(cal_path)
    return p.with_name(p.stem + ".history.parquet")


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def append_history(cal_path: str | os.PathLike, result, data_path: str | os.PathLike | None,
                   command: str = "calibrate-ei", note: str = "", rms_unit: str | None = None) -> pd.DataFrame:
    """Append one version (a :class:`~longreach.calibration.fit.FitResult`) to the history of ``cal_path``.

    Returns the whole history. The file is rewritten atomically (never half-written).
    """
    model = result.model
    data_hash, data_file = "", ""
    if data_path is not None:
        data_file = str(data_path)
        if Path(data_path).is_file():
            data_hash = file_sha256(data_path)
    old = read_history(cal_path, missing_ok=True)
    row = {
        "version": int(old["version"].max()) + 1 if len(old) else 1,
        "time_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "kind": model.kind,
        "data_file": data_file,
        "data_sha256": data_hash,
        "effects": ",".join(model.effects),
        "params_json": json.dumps(model.describe()),
        "ci95_json": json.dumps({k: [_finite(v) for v in vals] for k, vals in model.ci95.items()}),
        "n": int(result.n),
        "k": int(result.k),
        "rms": float(result.rms),
        "rms_unit": rms_unit or ("m" if model.kind == "static" else "rel"),
        "bic": float(result.bic),
        "note": note,
    }
    new = pd.concat([old, pd.DataFrame([row], columns=COLUMNS)], ignore_index=True) if len(old) else \
        pd.DataFrame([row], columns=COLUMNS)
    write_parquet(new, history_path(cal_path), provenance=provenance([data_path] if data_path else [],
                                                                       calibration=str(cal_path)),
                  units=UNITS)
    log.info("history of %s: version %d (%s, rms %.4g %s)", cal_path, row["version"], row["effects"] or "base",
             row["rms"], row["rms_unit"])
    return new


def read_history(cal_path: str | os.PathLike, missing_ok: bool = False) -> pd.DataFrame:
    """The history of ``cal_path`` (oldest first); empty if absent and ``missing_ok``."""
    path = history_path(cal_path)
    if not path.is_file():
        if missing_ok:
            return pd.DataFrame(columns=COLUMNS)
        raise ConfigError(f"{cal_path}: no model history ({path.name} is absent); "
                          "`calibrate-ei --save` or `diagnose --save` writes one")
    try:
        df = pd.read_parquet(path)
    except Exception as exc:  # a damaged file: say which and how to recover
        raise DataError(f"{path}: cannot be read as a model history ({type(exc).__name__}); "
                        "move it away to start a new history") from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise DataError(f"{path}: not a longreach model history (missing columns {missing})")
    return df.sort_values("version", kind="stable").reset_index(drop=True)


def history_summary(df: pd.DataFrame) -> list[dict]:
    """One dict per version with the change of RMS from the previous version of the same kind."""
    out = []
    last: dict[str, float] = {}
    for row in df.to_dict("records"):
        prev = last.get(row["kind"])
        rms = float(row["rms"])
        out.append({
            "version": int(row["version"]), "time_utc": row["time_utc"], "command": row["command"],
            "kind": row["kind"], "data_file": row["data_file"], "data_sha256": row["data_sha256"],
            "effects": [e for e in str(row["effects"]).split(",") if e],
            "params": json.loads(row["params_json"]), "n": int(row["n"]), "k": int(row["k"]),
            "rms": rms, "rms_unit": row["rms_unit"], "bic": float(row["bic"]),
            "rms_change": None if prev is None else rms - prev,
            "rms_ratio": None if not prev else rms / prev,
            "note": row["note"],
        })
        last[row["kind"]] = rms
    return out


def append_design_step(cal_path: str | os.PathLike, plan, data: str, plan_path: str | os.PathLike) -> pd.DataFrame:
    """Record a ``design`` step in the history of ``cal_path``: the best rival's fit on the data in
    hand, and in the note the plan written, the rivals and the expected worst-pair ΔBIC."""
    d = plan.to_dict()
    what = {"poses": "poses", "vibration": "records"}.get(d.get("kind"), "readings")
    note = (f"plan {plan_path}: {d['n']} {what} to separate {' | '.join(r['name'] for r in d['rivals'])}; "
            f"worst-pair ΔBIC {d['delta_bic_now']:+.1f} now, expected {d['expected_delta_bic']:+.1f}")
    return append_history(cal_path, plan.rivals[0].fit, data, command="design", note=note,
                          rms_unit="rel" if d.get("kind") == "vibration" else "m")
