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

import csv
import io
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError
from ..io.schema import load_checked
from ..io.tables import UNITS
from ..kinematics.rotation import matrix_from_quat
from .defaults import FORMATS  # beside the CLI, which shows them
from .tube import DEFAULT_MIN_POINTS, check_reference, load_reference, path_frame, square_path

log = logging.getLogger(__name__)

NATNET_COLUMNS = ["timestamp", "rigid_body_id", "x", "y", "z", "qx", "qy", "qz", "qw"]
SNAP_TOLERANCE = 0.05   # a parsed condition snaps to a nominal [snap] value within 5 %
FULL_LAP = 0.99   # fraction of the path a lap must cover to count as a full repetition


# --------------------------------------------------------------------------- mapping

@dataclass
class Pattern:
    text: str
    regex: re.Pattern
    fields: list[str]
    constants: dict
    reference: object
    cases: list[dict]


@dataclass
class Mapping:
    path: Path | None
    patterns: list[Pattern]
    rate_hz: float = 120.0
    split_laps: bool = True
    strip_suffixes: list[str] = field(default_factory=list)
    speed_x_table: dict[str, float] | None = None
    speed_x_scale: float | None = None
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    natnet: dict = field(default_factory=dict)
    motive: dict = field(default_factory=dict)
    backend: str = "import"
    snap: dict[str, list[float]] = field(default_factory=dict)

    @property
    def base(self) -> Path:
        return self.path.parent if self.path else Path.cwd()


_FIELD = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")
_NUMERIC = re.compile(r"^(pitch_deg|pitch_rad|speed_mm_s|speed_x|length_[a-z]+)$")
CONSTANT_KEYS = ("pitch_deg", "length_m", "speed_mm_s")


def compile_pattern(text: str, source: str) -> tuple[re.Pattern, list[str]]:
    parts, fields, pos = [], [], 0
    for m in _FIELD.finditer(text):
        parts.append(re.escape(text[pos:m.start()]))
        name = m.group(1)
        if name in fields:
            raise ConfigError(f"{source}: pattern '{text}' names field {{{name}}} twice")
        fields.append(name)
        parts.append(f"(?P<{name}>[0-9]+(?:[.p][0-9]+)?)" if _NUMERIC.match(name) else f"(?P<{name}>.*?)")
        pos = m.end()
    parts.append(re.escape(text[pos:]))
    if not fields:
        raise ConfigError(f"{source}: pattern '{text}' has no {{field}}")
    return re.compile("".join(parts) + r"\Z"), fields


def load_mapping(path) -> Mapping:
    """Read and check a mapping TOML (see the module docstring)."""
    path = Path(path)
    doc = load_checked(path, "mapping")
    src = str(path)
    raw_patterns = doc.get("patterns", [])
    if isinstance(raw_patterns, dict):
        raw_patterns = [raw_patterns]
    if not raw_patterns:
        raise ConfigError(f"{src}: no [[patterns]] (each needs pattern = \"...{{field}}...\")")
    patterns = []
    for k, p in enumerate(raw_patterns):
        if "pattern" not in p:
            raise ConfigError(f"{src}: [[patterns]] #{k + 1} has no 'pattern'")
        regex, fields = compile_pattern(str(p["pattern"]), src)
        cases = list(p.get("cases", []))
        for c in cases:
            if not isinstance(c.get("match", {}), dict):
                raise ConfigError(f"{src}: a case of pattern '{p['pattern']}' has a 'match' that is not a table")
            unknown = set(c.get("match", {})) - set(fields)
            if unknown:
                raise ConfigError(f"{src}: a case of pattern '{p['pattern']}' matches unknown field(s) "
                                  f"{', '.join(sorted(unknown))} (fields: {', '.join(fields)})")
        _check_disjoint(cases, str(p["pattern"]), k, src)
        patterns.append(Pattern(text=str(p["pattern"]), regex=regex, fields=fields,
                                constants={k2: p[k2] for k2 in CONSTANT_KEYS if k2 in p},
                                reference=p.get("reference"), cases=cases))
    sx = doc.get("speed_x", {})
    table = {str(k): float(v) for k, v in sx.get("mm_s", {}).items()} or None
    scale = float(sx["mm_s_per_x"]) if "mm_s_per_x" in sx else None
    tr = doc.get("transform", {})
    rot = np.asarray(tr.get("rotation", np.eye(3)), dtype=float)
    trans = np.asarray(tr.get("translation_m", [0.0, 0.0, 0.0]), dtype=float)
    if rot.shape != (3, 3) or trans.shape != (3,):
        raise ConfigError(f"{src}: [transform] needs rotation = 3 rows of 3 and translation_m = 3 numbers")
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
        raise ConfigError(f"{src}: [transform] rotation is not a proper rotation matrix (orthonormal, det +1)")
    rate = float(doc.get("rate_hz", 120.0))
    if rate <= 0:
        raise ConfigError(f"{src}: rate_hz must be > 0")
    return Mapping(path=path, patterns=patterns, rate_hz=rate, split_laps=bool(doc.get("split_laps", True)),
                   strip_suffixes=[str(s) for s in doc.get("strip_suffixes", [])],
                   speed_x_table=table, speed_x_scale=scale, rotation=rot, translation_m=trans,
                   natnet=dict(doc.get("natnet", {})), motive=dict(doc.get("motive", {})),
                   backend=str(doc.get("backend", "import")), snap=_load_snap(doc.get("snap", {}), src))


def _show_match(match: dict) -> str:
    return "{ " + ", ".join(f"{k} = '{v}'" for k, v in match.items()) + " }" if match else "{ } (every name)"


def _check_disjoint(cases: list[dict], pattern: str, index: int, src: str) -> None:
    """Two cases of one pattern must never both match a name: the first would win and the
    second's constants (pitch, the goal square) be silently lost — written in the other
    order, the authors' 45°/90° files got the other day's square and 300 mm errors. Two
    cases overlap unless some field they both name has different values in them."""
    for i, a in enumerate(cases):
        for j in range(i + 1, len(cases)):
            b = cases[j]
            ma = {k: str(v) for k, v in a.get("match", {}).items()}
            mb = {k: str(v) for k, v in b.get("match", {}).items()}
            if any(ma[k] != mb[k] for k in set(ma) & set(mb)):
                continue
            both = {**ma, **mb}
            name = ", ".join(f"{k}='{v}'" for k, v in both.items()) or "any value"
            free = sorted(set(mb) - set(ma)) or sorted(set(ma) - set(mb))
            fix = (f"give case #{i + 1 if set(mb) - set(ma) else j + 1} its own {free[0]} so that they are disjoint"
                   if free else "remove one of them")
            raise ConfigError(f"{src}: [[patterns]] #{index + 1} ('{pattern}'): cases #{i + 1} (match "
                              f"{_show_match(ma)}) and #{j + 1} (match {_show_match(mb)}) overlap: a name with "
                              f"{name} matches both, and which applies would depend on their order; {fix}")


def _load_snap(raw: dict, src: str) -> dict[str, list[float]]:
    out = {}
    for k, v in raw.items():
        if k not in CONSTANT_KEYS:
            raise ConfigError(f"{src}: [snap] key '{k}' must be one of {', '.join(CONSTANT_KEYS)}")
        try:
            out[k] = sorted(float(x) for x in v)
        except (TypeError, ValueError):
            raise ConfigError(f"{src}: [snap] {k} must be a list of numbers") from None
    return out


def _number(text: str) -> float:
    return float(text.replace("p", "."))


def parse_name(mapping: Mapping, file: Path) -> dict:
    """Conditions and reference of one file from its name → {pitch_deg, length_m,
    speed_mm_s, reference, fields}."""
    stem = file.name.rsplit(".", 1)[0] if "." in file.name else file.name
    for s in mapping.strip_suffixes:
        if s and stem.endswith(s):
            stem = stem[: -len(s)]
    tried = []
    for p in mapping.patterns:
        m = p.regex.match(stem)
        tried.append(p.text)
        if not m:
            continue
        fields = m.groupdict()
        out = dict(p.constants)
        reference = p.reference
        if p.cases:
            case = next((c for c in p.cases if all(fields.get(k) == str(v) for k, v in c.get("match", {}).items())), None)
            if case is None:
                shown = ", ".join(f"{k}='{v}'" for k, v in fields.items())
                raise DataError(f"{file}: its name matches pattern '{p.text}' ({shown}) but no case of the mapping "
                                f"{mapping.path} covers it; add a [[patterns.cases]] for it")
            out.update({k: case[k] for k in CONSTANT_KEYS if k in case})
            reference = case.get("reference", reference)
        for name, value in fields.items():
            if name == "pitch_deg":
                out["pitch_deg"] = _number(value)
            elif name == "pitch_rad":
                out["pitch_deg"] = float(np.degrees(_number(value)))
            elif name == "speed_mm_s":
                out["speed_mm_s"] = _number(value)
            elif name == "speed_x":
                out["speed_mm_s"] = _speed_from_x(mapping, value, file)
            elif name.startswith("length_"):
                unit = name[len("length_"):]
                if unit not in UNITS or UNITS[unit][0] != "m":
                    raise ConfigError(f"{mapping.path}: field {{{name}}}: unknown length unit '{unit}' (use in, mm, cm, m)")
                out["length_m"] = _number(value) * UNITS[unit][1]
        missing = [k for k in CONSTANT_KEYS if k not in out]
        if missing:
            raise ConfigError(f"{mapping.path}: pattern '{p.text}' gives no {', '.join(missing)} for {file.name} "
                              "(name it in the pattern or set it in the pattern or a case)")
        out = {k: float(out[k]) for k in CONSTANT_KEYS}
        out["parsed"] = dict(out)
        for k, grid in mapping.snap.items():
            near = min(grid, key=lambda g: abs(g - out[k]))
            if abs(near - out[k]) > SNAP_TOLERANCE * max(abs(near), 1e-12):
                raise DataError(f"{file}: {k} = {out[k]:g} parsed from the name is not within "
                                f"{SNAP_TOLERANCE:.0%} of any [snap] value of {mapping.path} ({', '.join(map(str, grid))})")
            out[k] = near
        out["reference"] = reference
        out["fields"] = fields
        return out
    raise DataError(f"{file}: the name '{stem}' matches no pattern of the mapping {mapping.path} "
                    f"(patterns: {'; '.join(tried)}); rename the file or add a pattern")


def _speed_from_x(mapping: Mapping, value: str, file: Path) -> float:
    if mapping.speed_x_table is not None:
        key = value.replace("p", ".")
        for k, v in mapping.speed_x_table.items():
            if _number(k) == _number(key):
                return v
        raise DataError(f"{file}: speed multiplier {value}X is not in [speed_x] mm_s of {mapping.path} "
                        f"(known: {', '.join(mapping.speed_x_table)})")
    if mapping.speed_x_scale is not None:
        return _number(value) * mapping.speed_x_scale
    raise ConfigError(f"{mapping.path}: the pattern has {{speed_x}} but there is no [speed_x] mm_s table or mm_s_per_x")


def resolve_reference(mapping: Mapping, spec, for_file: Path) -> tuple[str, np.ndarray] | None:
    """(reference_id, N×3 points) from a mapping's reference entry, or None."""
    if spec is None:
        return None
    if isinstance(spec, str):
        p = Path(spec)
        if not p.is_absolute():
            p = mapping.base / p
        if not p.is_file():
            raise ConfigError(f"{mapping.path}: reference '{spec}' for {for_file.name} not found "
                              f"(looked at {p}; paths are relative to the mapping file)")
        return _safe_id(p.stem), load_reference(p)
    if isinstance(spec, dict) and "square_m" in spec:
        side = float(spec["square_m"])
        center = spec.get("center_m")
        if center is None or len(center) != 3:
            raise ConfigError(f"{mapping.path}: a square reference needs center_m = [x, y, z]")
        plane = str(spec.get("plane", "xy"))
        n = int(spec.get("n_points", 200))
        pts = square_path(side, center, plane, n)
        rid = _safe_id(spec.get("id", f"square_{side * 1000:g}mm_{plane}"))
        return rid, pts
    raise ConfigError(f"{mapping.path}: reference must be a file path or {{ square_m = …, center_m = […] }}")


def _safe_id(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._+=-]+", "_", str(text)).strip("_") or "reference"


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


def read_log(path: Path, mapping: Mapping, fmt: str | None = None) -> tuple[np.ndarray, np.ndarray, int, str]:
    fmt = fmt or detect_format(path)
    if fmt not in FORMATS:
        raise DataError(f"format '{fmt}' must be one of {', '.join(FORMATS)}")
    if fmt == "converted":
        t, xyz, n = read_converted(path, mapping.rate_hz)
    elif fmt == "natnet":
        t, xyz, n = read_natnet(path, mapping)
    else:
        t, xyz, n = read_motive(path, mapping)
    return t, xyz, n, fmt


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
