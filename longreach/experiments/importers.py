"""External trajectory logs → the trials dataset (SPEC §4), driven by a TOML mapping.

Three input formats, detected from the first line (or forced with ``format``):

``converted``  the authors' ``*_CONVERTED.csv``: N×3 x,y,z (m) in the task frame, no
               header, no time (time = row / ``rate_hz``).
``natnet``     raw NatNet logs ``timestamp,rigid_body_id,x,y,z,qx,qy,qz,qw`` (scalar-last
               quaternions, metres): the tool body's positions are brought into the task
               frame by p_task = C · inv(T_frame) · p_tool, T_frame the pose of the frame
               body (table / tag board), each tool sample paired with the next frame
               sample, as the authors' converter does.
``motive``     OptiTrack Motive CSV exports: a metadata line (``Rotation Type``, ``Length
               Units``…), a multi-row header (Type / Name / ID / Rotation-Position / X Y Z
               W) and empty cells where a body was occluded. Columns are found by their
               labels, so the quaternion order and unit are read, not assumed.

The mapping (see ``experiments/giraf_grid.toml``)::

    rate_hz = 120.0                  # for files without time
    split_laps = true                # cut a continuous run into laps of the reference
    strip_suffixes = ["_CONVERTED"]  # removed from the file stem before matching

    [speed_x]                        # how a {speed_x} multiplier becomes speed_mm_s
    mm_s = { "2" = 17.0, "4" = 33.0 }   # a table, or: mm_s_per_x = 8.35

    [snap]                           # optional: parsed values → the nominal grid (±5 %)
    length_m = [0.6, 0.9, 1.2]       # the parsed value is kept as length_parsed_m

    [[patterns]]
    pattern = "{day}_length_{length_in}in_speed_{speed_x}X{suffix}"
      [[patterns.cases]]             # optional: constants chosen by the other fields;
      match = { day = "0722", suffix = "" }   # cases must be disjoint (overlaps are an error)
      pitch_deg = 0.0
      reference = "goals/0722.csv"   # relative to the mapping file, or absolute;
                                     # or { square_m = 0.1, center_m = [x, y, z], plane = "xy" }

    [transform]                      # task frame from the frame body (natnet, motive)
    rotation = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    translation_m = [0.0113, 0.0663, -0.037]
    [natnet]
    tool_id = 6
    frame_id = 10
    [motive]
    tool = "gripper"                 # rigid body name or ID
    frame = "table"                  # omit: positions are global, only C is applied

Field names in a pattern say what they are: ``pitch_deg``, ``speed_mm_s``,
``length_<unit>`` (``length_in``, ``length_mm``, ``length_cm``, ``length_m``; ``p`` may
stand for the decimal point, ``42p6``), ``speed_x`` (converted by ``[speed_x]``); any
other field is text that ``cases`` can match on.

Laps: a closed reference path is run several times in one log. The angle of each
sample about the reference's centroid, in its plane and in the direction of the
reference's point order, is unwrapped; its running maximum counts completed laps
from the reference's first point. Every sample lands in exactly one lap; laps that
do not run the whole path (usually the first and last) are kept as their own
repetition with status ``partial`` and the fraction of the path they cover.
"""


from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError
from .import_mapping import (
    CONSTANT_KEYS, SNAP_TOLERANCE, Mapping, Pattern, compile_pattern, load_mapping, parse_name, resolve_reference,
    _safe_id,
)
from .mocap_logs import (
    FORMATS, NATNET_COLUMNS, detect_format, read_converted, read_log, read_motive, read_natnet, to_task_frame,
)
from .tube import DEFAULT_MIN_POINTS, check_reference, path_frame

log = logging.getLogger(__name__)

__all__ = [
    "CONSTANT_KEYS", "FORMATS", "FULL_LAP", "ImportResult", "Mapping", "NATNET_COLUMNS", "Pattern", "SNAP_TOLERANCE",
    "compile_pattern", "detect_format", "import_files", "load_mapping", "parse_name", "read_converted", "read_log",
    "read_motive", "read_natnet", "resolve_reference", "split_laps", "to_task_frame",
]

FULL_LAP = 0.99   # fraction of the path a lap must cover to count as a full repetition


# --------------------------------------------------------------------------- laps

def split_laps(xyz: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cut a continuous run around a closed reference into laps.

    Returns ``lap`` (one lap number per sample, from 0, non-decreasing, every
    sample in exactly one lap) and ``coverage`` (per lap, the fraction of the path
    it runs, 0…1). Laps start at the reference's first point.
    """
    ref = check_reference(reference)
    xyz = np.asarray(xyz, dtype=float)
    if len(xyz) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    c, u, v = path_frame(ref)
    rel = xyz - c
    ang = np.unwrap(np.arctan2(rel @ v, rel @ u))
    a0 = np.arctan2((ref[0] - c) @ v, (ref[0] - c) @ u)
    base = ang[0] - np.mod(ang[0] - a0, 2 * np.pi)        # the start of the lap in progress
    progress = (np.maximum.accumulate(ang) - base) / (2 * np.pi)   # in laps, never decreasing
    k = np.floor(progress).astype(np.int64)
    lap = k - k[0]
    n_laps = int(lap[-1]) + 1
    coverage = np.empty(n_laps)
    for j in range(n_laps):
        p = progress[lap == j] - (k[0] + j)
        lo = 0.0 if j > 0 else p.min()
        hi = 1.0 if j < n_laps - 1 else p.max()
        coverage[j] = float(np.clip(hi - lo, 0.0, 1.0))
    return lap, coverage


# --------------------------------------------------------------------------- import

def _rot_z(deg: float) -> np.ndarray:
    """Rotation about task z by ``deg`` (a mapping case's task_rotation_deg)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class ImportResult:
    trials: pd.DataFrame
    samples: pd.DataFrame
    references: dict[str, np.ndarray]
    files: list[dict]
    warnings: list[str]


def import_files(files: list, mapping: Mapping, fmt: str | None = None,
                 min_points: int = DEFAULT_MIN_POINTS, split: bool | None = None) -> ImportResult:
    """Read every log, parse its conditions, split it into laps → trials + samples.

    All files are checked before anything is returned; any unreadable or unnamed
    file is an error naming it.
    """
    split = mapping.split_laps if split is None else split
    files = [Path(f) for f in files]
    if not files:
        raise DataError("no input files given")
    seen_stems: dict[str, Path] = {}
    references: dict[str, np.ndarray] = {}
    trial_rows, sample_parts, file_rows, warnings = [], [], [], []
    reps: dict[tuple, int] = {}
    for f in sorted(files, key=lambda p: p.name):
        if not f.is_file():
            raise DataError(f"{f}: no such file")
        cond = parse_name(mapping, f)
        stem = _safe_id(f.name.rsplit(".", 1)[0])
        if stem in seen_stems:
            raise DataError(f"{f}: same name as {seen_stems[stem]}; trial ids would collide")
        seen_stems[stem] = f
        t, xyz, n_nan, used_fmt = read_log(f, mapping, fmt)
        if n_nan:
            warnings.append(f"{f.name}: {n_nan} sample(s) with NaN/empty coordinates (occlusion) dropped")
        if len(xyz) < min_points:
            raise DataError(f"{f}: only {len(xyz)} usable sample(s) (at least {min_points} needed for a trial)")
        ref = resolve_reference(mapping, cond["reference"], f)
        if cond["task_rotation_deg"]:
            Rz = _rot_z(cond["task_rotation_deg"])
            xyz = xyz @ Rz.T
            if ref is not None:
                ref = (f"{ref[0]}_rot{cond['task_rotation_deg']:g}", ref[1] @ Rz.T)
        ref_id = ""
        if ref is not None:
            ref_id, pts = ref
            if ref_id in references and not np.array_equal(references[ref_id], pts):
                raise ConfigError(f"{mapping.path}: two different references would both be called '{ref_id}'")
            references[ref_id] = pts
        if split and ref is not None:
            lap, coverage = split_laps(xyz, ref[1])
        else:
            lap, coverage = np.zeros(len(xyz), np.int64), np.ones(1)
        perimeter = float(np.linalg.norm(np.diff(np.vstack([ref[1], ref[1][:1]]), axis=0), axis=1).sum()) if ref else np.nan
        key = (cond["pitch_deg"], cond["length_m"], cond["speed_mm_s"])
        bounds = np.searchsorted(lap, np.arange(len(coverage) + 1))
        for j, cov in enumerate(coverage):
            s, e = bounds[j], bounds[j + 1]
            rep = reps.get(key, 0)
            reps[key] = rep + 1
            partial = split and ref is not None and cov < FULL_LAP
            tid = f"{stem}.r{j}" if len(coverage) > 1 or split else stem
            dur = float(t[e - 1] - t[s]) if e - s > 1 else 0.0
            trial_rows.append({
                "trial_id": tid, "pitch_deg": key[0], "length_m": key[1], "speed_mm_s": key[2],
                "rep": rep, "seed": -1, "backend": mapping.backend, "status": "partial" if partial else "ok",
                "reason": f"partial lap: covers {cov:.0%} of the path" if partial else "",
                "reference_id": ref_id, "n_samples": int(e - s), "source": str(f), "format": used_fmt,
                "length_parsed_m": cond["parsed"]["length_m"], "lap": j, "lap_fraction": float(cov),
                # the speed actually achieved around the path (full laps only)
                "lap_speed_mm_s": perimeter / dur * 1000.0 if (not partial and dur > 0 and split and ref) else np.nan,
                "n_nan_dropped": int(n_nan) if j == 0 else 0,
                "task_rotation_deg": cond["task_rotation_deg"],
                "board_wrist_deg": ",".join(f"{w:g}" for w in cond["board_wrist_deg"]) if cond["board_wrist_deg"] else "",
            })
            sample_parts.append(pd.DataFrame({"trial_id": tid, "t_s": t[s:e], "x_m": xyz[s:e, 0],
                                              "y_m": xyz[s:e, 1], "z_m": xyz[s:e, 2]}))
        file_rows.append({"file": str(f), "format": used_fmt, "pitch_deg": key[0], "length_m": key[1],
                          "speed_mm_s": key[2], "reference_id": ref_id, "n_samples": int(len(xyz)),
                          "n_nan_dropped": int(n_nan), "n_trials": int(len(coverage)),
                          "n_partial": int(sum(c < FULL_LAP for c in coverage)) if split and ref is not None else 0})
    for w in warnings:  # returned to the caller (the CLI prints them); logged for library users
        log.info(w)
    trials = pd.DataFrame(trial_rows)
    samples = pd.concat(sample_parts, ignore_index=True)
    return ImportResult(trials=trials, samples=samples, references=references, files=file_rows, warnings=warnings)
