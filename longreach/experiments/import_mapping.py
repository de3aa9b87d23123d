"""The import mapping (``experiments/giraf_grid.toml``): file-name patterns, cases, references.

See :mod:`longreach.experiments.importers` for the mapping's layout.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DataError
from ..io.schema import load_checked
from ..io.tables import UNITS
from .tube import load_reference, square_path

log = logging.getLogger(__name__)

SNAP_TOLERANCE = 0.05   # a parsed condition snaps to a nominal [snap] value within 5 %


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
            _check_case_geometry(c, str(p["pattern"]), src)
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


def _check_case_geometry(case: dict, pattern: str, src: str) -> None:
    """A case's experiment geometry: ``task_rotation_deg`` (the in-plane turn about task z that
    puts the boom on task +x, the toolkit's convention) and ``board_wrist_deg`` (the wrist with
    which the simulator's camera faces this experiment's board)."""
    where = f"{src}: a case of pattern '{pattern}'"
    if "task_rotation_deg" in case:
        v = case["task_rotation_deg"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{where}: task_rotation_deg must be a number (degrees about task z)")
    if "board_wrist_deg" in case:
        w = case["board_wrist_deg"]
        if (not isinstance(w, list) or len(w) != 3
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in w)):
            raise ConfigError(f"{where}: board_wrist_deg must be three numbers (the wrist joints, deg)")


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
            geometry = {k: case[k] for k in ("task_rotation_deg", "board_wrist_deg") if k in case}
        else:
            geometry = {}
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
        out["task_rotation_deg"] = float(geometry.get("task_rotation_deg", 0.0))
        out["board_wrist_deg"] = [float(x) for x in geometry["board_wrist_deg"]] if "board_wrist_deg" in geometry \
            else None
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

