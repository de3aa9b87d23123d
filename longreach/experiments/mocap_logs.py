"""Trajectory log readers: the authors' converted CSVs, raw NatNet logs, Motive CSV exports.

See :mod:`longreach.experiments.importers` for the formats.
"""

from __future__ import annotations

import csv
import io
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError
from ..kinematics.rotation import matrix_from_quat
from .defaults import FORMATS  # noqa: F401  (beside the CLI, which shows them)

log = logging.getLogger(__name__)
from .import_mapping import Mapping

NATNET_COLUMNS = ["timestamp", "rigid_body_id", "x", "y", "z", "qx", "qy", "qz", "qw"]


# --------------------------------------------------------------------------- readers

def detect_format(path: Path) -> str:
    with open(path, "r", encoding="utf-8-sig", errors="replace") as fh:
        first = fh.readline().strip()
    if not first:
        raise DataError(f"{path}: the file is empty")
    low = first.lower().replace(" ", "")
    if low.startswith("formatversion"):
        return "motive"
    if low.startswith("timestamp,rigid_body_id"):
        return "natnet"
    cells = first.split(",")
    try:
        [float(c) for c in cells]
    except ValueError:
        raise DataError(f"{path}: unknown log format (first line '{first[:60]}'); expected a headerless x,y,z "
                        "CSV, a NatNet log (timestamp,rigid_body_id,x,y,z,qx,qy,qz,qw) or a Motive CSV export") from None
    if len(cells) != 3:
        raise DataError(f"{path}: a converted trajectory needs 3 columns x,y,z (m); line 1 has {len(cells)}")
    return "converted"


def read_converted(path: Path, rate_hz: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(t_s, xyz, n_nan_dropped) of a headerless x,y,z CSV."""
    try:
        df = pd.read_csv(path, header=None, skip_blank_lines=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise DataError(f"{path}: cannot be read as x,y,z rows: {str(exc).splitlines()[0]}") from None
    if df.shape[1] != 3:
        raise DataError(f"{path}: a converted trajectory needs 3 columns x,y,z (m); found {df.shape[1]}")
    vals = df.apply(pd.to_numeric, errors="coerce")
    bad = vals.isna() & df.notna()
    if bad.to_numpy().any():
        r, c = np.argwhere(bad.to_numpy())[0]
        raise DataError(f"{path}: row {r + 1}, column {c + 1}: '{df.iat[r, c]}' is not a number")
    xyz = vals.to_numpy(float)
    inf = np.flatnonzero(np.isinf(xyz).any(axis=1))
    if inf.size:  # an occlusion is an empty or NaN cell; an infinite coordinate is a broken file
        raise DataError(f"{path}: row {int(inf[0]) + 1}: an infinite coordinate (an occluded sample is empty or NaN)")
    t = np.arange(len(xyz)) / rate_hz
    ok = np.isfinite(xyz).all(axis=1)
    return t[ok], xyz[ok], int((~ok).sum())


def _transform(mapping: Mapping) -> np.ndarray:
    C = np.eye(4)
    C[:3, :3] = mapping.rotation
    C[:3, 3] = mapping.translation_m
    return C


def to_task_frame(p_tool: np.ndarray, frame_pos: np.ndarray | None, frame_quat_xyzw: np.ndarray | None,
                  C: np.ndarray) -> np.ndarray:
    """p_task = C · inv(T_frame) · p_tool, batched (T_frame None: p_task = C · p_tool)."""
    p = np.asarray(p_tool, dtype=float)
    if frame_pos is not None:
        R = matrix_from_quat(frame_quat_xyzw, normalise=True)        # (n, 3, 3), frame → world
        p = np.einsum("nji,nj->ni", R, p - frame_pos)                 # inv(T) p = Rᵀ (p − t)
    return p @ C[:3, :3].T + C[:3, 3]


def read_natnet(path: Path, mapping: Mapping) -> tuple[np.ndarray, np.ndarray, int]:
    """(t_s, xyz in the task frame, n_dropped) of a raw NatNet log."""
    cfg = mapping.natnet
    if "tool_id" not in cfg or "frame_id" not in cfg:
        raise ConfigError(f"{mapping.path}: [natnet] needs tool_id and frame_id (rigid body IDs) to read {path.name}")
    tool, frame = int(cfg["tool_id"]), int(cfg["frame_id"])
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise DataError(f"{path}: cannot be read as a NatNet log: {str(exc).splitlines()[0]}") from None
    missing = [c for c in NATNET_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(f"{path}: NatNet log lacks column(s) {', '.join(missing)}")
    for c in NATNET_COLUMNS:
        df[c] = pd.to_numeric(df[c], errors="coerce")
    ids = df["rigid_body_id"].to_numpy()
    for b, what in ((tool, "tool_id"), (frame, "frame_id")):
        if not (ids == b).any():
            raise DataError(f"{path}: no samples of rigid body {b} ({what} in {mapping.path}); "
                            f"bodies present: {', '.join(str(int(i)) for i in np.unique(ids[np.isfinite(ids)]))}")
    # Occluded samples (NaN pose) are dropped before pairing and counted.
    bad = ~np.isfinite(df[["timestamp", "x", "y", "z", "qx", "qy", "qz", "qw"]].to_numpy()).all(axis=1)
    n_bad = int((bad & (ids == tool)).sum())
    df = df[~bad].reset_index(drop=True)
    ids = df["rigid_body_id"].to_numpy()
    n = len(df)
    idx = np.arange(n)
    # The authors' pairing: a tool sample waits for the next frame sample; a later
    # tool sample before that frame sample replaces it; a frame sample with no
    # waiting tool sample is unused.
    last_tool = np.maximum.accumulate(np.where(ids == tool, idx, -1))
    last_frame = np.maximum.accumulate(np.where(ids == frame, idx, -1))
    frames = np.flatnonzero(ids == frame)
    cand = np.where(frames > 0, last_tool[np.maximum(frames - 1, 0)], -1)
    prev_frame = np.where(frames > 0, last_frame[np.maximum(frames - 1, 0)], -1)
    use = cand > prev_frame
    frames, tools = frames[use], cand[use]
    a = df.loc[tools, ["x", "y", "z"]].to_numpy(float)
    fp = df.loc[frames, ["x", "y", "z"]].to_numpy(float)
    fq = df.loc[frames, ["qx", "qy", "qz", "qw"]].to_numpy(float)
    if len(a) == 0:
        return np.zeros(0), np.zeros((0, 3)), n_bad
    xyz = to_task_frame(a, fp, fq, _transform(mapping))
    t = df.loc[tools, "timestamp"].to_numpy(float)
    return t - t[0], xyz, n_bad


def read_motive(path: Path, mapping: Mapping) -> tuple[np.ndarray, np.ndarray, int]:
    """(t_s, xyz in the task frame, n_occluded_dropped) of a Motive CSV export."""
    cfg = mapping.motive
    if "tool" not in cfg:
        raise ConfigError(f"{mapping.path}: [motive] needs tool = \"<rigid body name or ID>\" to read {path.name}")
    with open(path, newline="", encoding="utf-8-sig") as fh:
        text = fh.read()
    rows = list(csv.reader(io.StringIO(text)))
    meta_row = rows[0]
    meta = {meta_row[i].strip(): meta_row[i + 1].strip() for i in range(0, len(meta_row) - 1, 2)}
    rot_type = meta.get("Rotation Type", "Quaternion")
    if rot_type.lower() != "quaternion":
        raise DataError(f"{path}: Rotation Type is '{rot_type}'; export from Motive with Rotation Type = Quaternion")
    unit = meta.get("Length Units", "Meters").lower()
    scale = {"meters": 1.0, "meter": 1.0, "m": 1.0, "millimeters": 1e-3, "millimeter": 1e-3, "mm": 1e-3,
             "centimeters": 1e-2, "centimeter": 1e-2, "cm": 1e-2}.get(unit)
    if scale is None:
        raise DataError(f"{path}: unknown Length Units '{meta.get('Length Units')}'")
    col_row = next((i for i, r in enumerate(rows) if r and r[0].strip() == "Frame"), None)
    if col_row is None or col_row < 3:
        raise DataError(f"{path}: no 'Frame,Time…' column header line found; is this a Motive CSV export with header?")
    header = [r for r in rows[1:col_row] if any(c.strip() for c in r)]
    labelled = {r[1].strip(): r for r in header if len(r) > 1 and r[1].strip() in ("Type", "Name", "ID")}
    if len(labelled) == 3:
        types, names, ids_ = labelled["Type"], labelled["Name"], labelled["ID"]
    elif len(header) >= 4:
        types, names, ids_ = header[-4], header[-3], header[-2]
    else:
        raise DataError(f"{path}: the Motive header should have Type, Name, ID and Rotation/Position rows")
    props, labels = rows[col_row - 1], rows[col_row]
    ncol = len(labels)

    def cell(r, i):
        return r[i].strip() if i < len(r) else ""

    def body_columns(which: str) -> dict[str, int]:
        want = str(which)
        cols = {}
        for i in range(2, ncol):
            if cell(types, i) != "Rigid Body":
                continue
            if cell(names, i) != want and cell(ids_, i) != want:
                continue
            key = f"{cell(props, i)}:{cell(labels, i)}"
            cols.setdefault(key, i)
        need = ["Rotation:X", "Rotation:Y", "Rotation:Z", "Rotation:W", "Position:X", "Position:Y", "Position:Z"]
        if not cols:
            bodies = sorted({cell(names, i) for i in range(2, ncol) if cell(types, i) == "Rigid Body"})
            raise DataError(f"{path}: no rigid body '{want}' (bodies: {', '.join(bodies) or 'none'})")
        miss = [k for k in need if k not in cols]
        if miss:
            raise DataError(f"{path}: rigid body '{want}' lacks column(s) {', '.join(miss)}")
        return {k: cols[k] for k in need}

    tool_cols = body_columns(cfg["tool"])
    frame_cols = body_columns(cfg["frame"]) if cfg.get("frame") not in (None, "") else None
    time_col = next((i for i in range(ncol) if cell(labels, i).lower().startswith("time")), None)
    data = pd.read_csv(io.StringIO(text), skiprows=col_row + 1, header=None, skip_blank_lines=True)
    data = data.apply(pd.to_numeric, errors="coerce").to_numpy(float)
    if data.shape[1] < ncol:
        data = np.hstack([data, np.full((len(data), ncol - data.shape[1]), np.nan)])

    def take(cols, keys):
        return data[:, [cols[k] for k in keys]]

    p_tool = take(tool_cols, ["Position:X", "Position:Y", "Position:Z"]) * scale
    used = [p_tool]
    fp = fq = None
    if frame_cols:
        fp = take(frame_cols, ["Position:X", "Position:Y", "Position:Z"]) * scale
        fq = take(frame_cols, ["Rotation:X", "Rotation:Y", "Rotation:Z", "Rotation:W"])
        used += [fp, fq]
    t = data[:, time_col] if time_col is not None else np.arange(len(data)) / float(meta.get("Export Frame Rate", mapping.rate_hz))
    ok = np.isfinite(np.hstack(used)).all(axis=1) & np.isfinite(t)
    n_bad = int((~ok).sum())
    if not ok.any():
        return np.zeros(0), np.zeros((0, 3)), n_bad
    xyz = to_task_frame(p_tool[ok], None if fp is None else fp[ok], None if fq is None else fq[ok], _transform(mapping))
    return t[ok] - t[ok][0], xyz, n_bad


MAX_POSITION_M = 20.0  # no tip of a long-reach arm is this far from the task frame: larger is mm


def read_log(path: Path, mapping: Mapping, fmt: str | None = None) -> tuple[np.ndarray, np.ndarray, int, str]:
    fmt = fmt or detect_format(path)
    if fmt not in FORMATS:
        raise DataError(f"format '{fmt}' must be one of {', '.join(FORMATS)}")
    try:
        if fmt == "converted":
            t, xyz, n = read_converted(path, mapping.rate_hz)
        elif fmt == "natnet":
            t, xyz, n = read_natnet(path, mapping)
        else:
            t, xyz, n = read_motive(path, mapping)
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text (a byte 0x{exc.object[exc.start]:02x}); "
                        "a trajectory log is a text CSV") from None
    far = np.flatnonzero(np.abs(xyz).max(axis=1) > MAX_POSITION_M) if len(xyz) else []
    if len(far):  # positions in mm under a format that says metres: every error would be 1000x
        raise DataError(f"{path}: sample {int(far[0]) + 1} lies {np.abs(xyz[far[0]]).max():g} m from the task frame's "
                        f"origin (more than {MAX_POSITION_M:g} m); the positions look like mm: convert them to metres")
    return t, xyz, n, fmt

