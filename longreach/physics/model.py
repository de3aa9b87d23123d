"""The boom model: a base plus named effects, and its TOML schema.

One schema serves calibrations (what the controller believes) and truth files
(what the simulator's plant really does)::

    [static]                      # tip deflection model
    base = "gravity_bending"
    rho_kg_m = 0.188
    end_mass_kg = 0.5
    g_m_s2 = 9.81
    effects_files = []            # user effect files this model needs (relative to the TOML);
                                  # named only: they run with --effects-file or --trust-effects
    [static.effects.gravity_bending]
    EI = 91.246                   # N*m^2
    [static.effects.shoulder_compliance]
    k = 1500.0                    # N*m/rad
    [static.ci95]                 # optional, written by fits
    "gravity_bending.EI" = [90.1, 92.4]

    [vibration]                   # first bending mode, same layout, base "cantilever"

Any other top-level tables (``[plant]`` in a truth file, ``[fit]``) are kept as they are.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..io import save_toml
from ..robot_defaults import default
from .builtin import builtin_registry
from .effects import Effect, Registry, load_effects_file, load_entry_points

BASES = {"static": "gravity_bending", "vibration": "cantilever"}
MAX_END_MASS_PER_RHO_M = 300.0  # m: the vibration model's end-mass ceiling over ρ (100× a 3 m boom's mass)


class Conditions:
    """What an effect sees: ``L, F, w, c, s, EI, M, rho, g, load, pitch`` (SI); in a vibration
    model the base also sees ``root_c``/``J_h``, the root's compliance and hub inertia."""

    __slots__ = ("L", "F", "w", "c", "s", "EI", "M", "rho", "g", "load", "pitch", "root_c", "J_h")

    def __init__(self, **kw):
        for k in self.__slots__:
            setattr(self, k, kw.get(k))


_DEFAULT_REGISTRY: Registry | None = None

# Which user code may run. A data file (calibration, truth) received from someone else must
# never execute code on load, so effects files load only when the *user* names them: on the
# command line (--effects-file FILE: `use_effects_files`), as an installed entry point, or
# with --trust-effects (the files the TOMLs name). The CLI sets this once per command; the
# environment variables carry it into the worker processes of run-grid.
ENV_EFFECTS_FILES = "LONGREACH_EFFECTS_FILES"
ENV_TRUST_EFFECTS = "LONGREACH_TRUST_EFFECTS"


def default_registry() -> Registry:
    """Built-ins plus installed entry-point effects (loaded once)."""
    global _DEFAULT_REGISTRY
    if _DEFAULT_REGISTRY is None:
        reg = builtin_registry()
        load_entry_points(reg)
        _DEFAULT_REGISTRY = reg
    return _DEFAULT_REGISTRY


def use_effects_files(files=(), trust_named: bool = False) -> None:
    """The user's choice for this process (and its workers): the effects files named on the
    command line, and whether the files a model TOML names may run (``--trust-effects``).
    Replaces any earlier choice; ``use_effects_files()`` returns to the safe default."""
    files = [str(Path(f)) for f in files or []]
    for f in files:  # fail now, with the option's file named, not inside a worker
        load_effects_file(f, default_registry().copy())
    if files:
        os.environ[ENV_EFFECTS_FILES] = os.pathsep.join(str(Path(f).resolve()) for f in files)
    else:
        os.environ.pop(ENV_EFFECTS_FILES, None)
    if trust_named:
        os.environ[ENV_TRUST_EFFECTS] = "1"
    else:
        os.environ.pop(ENV_TRUST_EFFECTS, None)


def session_effects_files() -> list[str]:
    """The effects files the user named for this process (``use_effects_files``)."""
    text = os.environ.get(ENV_EFFECTS_FILES, "")
    return [f for f in text.split(os.pathsep) if f]


def trusting_named_effects() -> bool:
    return os.environ.get(ENV_TRUST_EFFECTS, "") == "1"


def make_registry(effects_files: list | None = None) -> Registry:
    """A registry with the built-ins, entry points, the files the user named for this
    process and the given user effect files."""
    reg = default_registry().copy()
    for f in [*session_effects_files(), *(effects_files or [])]:
        if not _has_file(reg, f):
            load_effects_file(f, reg)
    return reg


def session_registry() -> Registry:
    """The registry a model built without one uses: built-ins, entry points and the files the
    user named for this process (so that e.g. loop's diagnose sees an --effects-file effect)."""
    return make_registry() if session_effects_files() else default_registry()


def _has_file(reg: Registry, f) -> bool:
    path = str(Path(f).resolve())
    return any(e.source not in ("built-in",) and _resolved(e.source) == path for e in reg.effects.values())


def _resolved(source: str) -> str:
    try:
        return str(Path(source).resolve())
    except (OSError, ValueError):
        return source


@dataclass
class BoomModel:
    """Base + ordered effects with their parameter values (SI)."""

    kind: str = "static"
    params: dict[str, dict[str, float]] = field(default_factory=dict)
    # a model that names no boom has the default robot file's (robot_defaults)
    rho: float = field(default_factory=lambda: default("rho_kg_m"))
    end_mass: float = field(default_factory=lambda: default("end_mass_kg"))
    g: float = field(default_factory=lambda: default("g_m_s2"))
    registry: Registry = field(default_factory=session_registry, repr=False)
    ci95: dict[str, list[float]] = field(default_factory=dict)
    effects_files: list[str] = field(default_factory=list)

    def __post_init__(self):
        if self.kind not in BASES:
            raise ConfigError(f"model kind must be 'static' or 'vibration', not '{self.kind}'")
        base = BASES[self.kind]
        if base not in self.params:
            self.params = {base: {"EI": default("EI_Nm2")}, **self.params}
        for name, values in self.params.items():
            eff = self.registry.get(name, self.kind)
            if name != base and eff.stage == "base":
                raise ConfigError(f"effect '{name}' is a base model; only '{base}' may be the base of a {self.kind} model")
            missing = set(eff.param_names) - set(values)
            if missing:
                self.params[name] = {**eff.defaults(), **values}
            extra = set(values) - set(eff.param_names)
            if extra:
                raise ConfigError(f"effect '{name}' has no parameter(s) {sorted(extra)}; it has {list(eff.param_names)}")

    # -- structure ------------------------------------------------------------------
    @property
    def base(self) -> str:
        return BASES[self.kind]

    @property
    def effects(self) -> list[str]:
        """The non-base effects, in the order they were added."""
        return [n for n in self.params if n != self.base]

    @property
    def EI(self) -> float:
        return float(self.params[self.base]["EI"])

    def effect(self, name: str) -> Effect:
        return self.registry.get(name, self.kind)

    def copy(self) -> "BoomModel":
        new = copy.copy(self)
        new.params = {k: dict(v) for k, v in self.params.items()}
        new.ci95 = dict(self.ci95)
        new.effects_files = list(self.effects_files)
        return new

    def with_effect(self, name: str, values: dict | None = None) -> "BoomModel":
        new = self.copy()
        eff = self.registry.get(name, self.kind)
        new.params[name] = {**eff.defaults(), **(values or {})}
        return new

    def without_effect(self, name: str) -> "BoomModel":
        new = self.copy()
        new.params.pop(name, None)
        return new

    def free_parameters(self) -> list[tuple[str, str]]:
        """(effect, param) pairs in order: the base's first."""
        return [(e, p) for e in self.params for p in self.effect(e).param_names]

    def get(self, effect: str, param: str) -> float:
        return float(self.params[effect][param])

    def set(self, effect: str, param: str, value: float) -> None:
        self.params[effect][param] = float(value)

    # -- physics ----------------------------------------------------------------------
    def _staged(self, stage: str):
        for name, values in self.params.items():
            eff = self.effect(name)
            if eff.stage == stage:
                yield eff, values

    def conditions(self, length_m, load_n=0.0, pitch_rad=0.0) -> Conditions:
        """What the effects see before any of them acts (a static model's view)."""
        L = np.asarray(length_m, dtype=float)
        load = np.asarray(load_n, dtype=float)
        pitch = np.asarray(pitch_rad, dtype=float)
        return Conditions(L=L, F=self.end_mass * self.g + load, w=self.rho * self.g, c=np.cos(pitch),
                          s=np.sin(pitch), EI=self.EI, M=self.end_mass, rho=self.rho, g=self.g,
                          load=load, pitch=pitch)

    def staged_conditions(self, length_m, load_n=0.0, pitch_rad=0.0, end_mass_kg=None,
                          through: str = "load") -> Conditions:
        """What the base sees: the conditions after the length stage and (``through="load"``) the
        load stage. The one pipeline :meth:`deflection`, :meth:`frequency` and the analyses share.

        A static model's load effect returns the tip force F; a vibration model's returns the
        tip force too, and its end mass is F/g (``end_mass_kg`` replaces the model's; a vibration
        model sees no load and no pitch).
        """
        if self.kind == "static":
            b = self.conditions(length_m, load_n, pitch_rad)
        else:
            L = np.asarray(length_m, dtype=float)
            M = np.asarray(self.end_mass if end_mass_kg is None else end_mass_kg, dtype=float)
            b = Conditions(L=L, F=M * self.g, w=self.rho * self.g, c=1.0, s=0.0, EI=self.EI, M=M, rho=self.rho,
                           g=self.g, load=0.0, pitch=0.0)
        for eff, p in self._staged("length"):
            b.L = np.asarray(eff(b, **p), dtype=float)
        if through == "length":
            return b
        for eff, p in self._staged("load"):
            b.F = np.asarray(eff(b, **p), dtype=float)
            if self.kind == "vibration":
                # beyond a hundred times the boom's whole mass at its longest, an end mass is no longer a boom
                # robot's: the model is undefined there (a fit that wanders towards the massless-boom limit
                # M → ∞, EI → ∞ stops at this wall instead of walking the valley for thousands of steps)
                b.M = np.where(b.F / self.g <= MAX_END_MASS_PER_RHO_M * self.rho, b.F / self.g, np.nan)
        return b

    def end_load(self, length_m) -> np.ndarray:
        """The tip weight (N) with no added load after the length and load stages: F (static) or M·g
        (vibration); negative means a load effect made the end mass negative."""
        b = self.staged_conditions(length_m, 0.0, 0.0)
        L = np.asarray(length_m, dtype=float)
        value = b.F if self.kind == "static" else np.asarray(b.M) * self.g
        return np.broadcast_to(np.asarray(value, dtype=float), L.shape)

    def deflection(self, length_m, load_n=0.0, pitch_rad=0.0) -> tuple[np.ndarray, np.ndarray]:
        """Tip deflection δ (m, downward) and rotation φ (rad) at cantilever length L."""
        if self.kind != "static":
            raise ConfigError("deflection() needs a static model")
        b = self.staged_conditions(length_m, load_n, pitch_rad)
        base = self.effect(self.base)
        delta, phi = base(b, **self.params[self.base])
        delta = np.asarray(delta, dtype=float)
        phi = np.asarray(phi, dtype=float)
        for eff, p in self._staged("scale"):
            f = np.asarray(eff(b, **p), dtype=float)
            delta, phi = delta * f, phi * f
        for eff, p in self._staged("add"):
            out = eff(b, **p)
            if isinstance(out, tuple):
                d, r = out
            else:
                d, r = out, 0.0
            delta = delta + np.asarray(d, dtype=float)
            phi = phi + np.asarray(r, dtype=float)
        shape = np.broadcast_shapes(np.shape(length_m), np.shape(load_n), np.shape(pitch_rad))
        return np.broadcast_to(delta, shape).astype(float), np.broadcast_to(phi, shape).astype(float)

    def frequency(self, length_m, end_mass_kg=None) -> np.ndarray:
        """First bending-mode natural frequency f_n (Hz) at free length L."""
        if self.kind != "vibration":
            raise ConfigError("frequency() needs a vibration model")
        L = np.asarray(length_m, dtype=float)
        M = np.asarray(self.end_mass if end_mass_kg is None else end_mass_kg, dtype=float)
        b = self.staged_conditions(L, end_mass_kg=M)
        b.root_c, b.J_h = 0.0, 0.0  # the root: compliance and hub inertia that the base's eigenproblem sees
        for eff, p in self._staged("root"):
            c, J = eff(b, **p)
            b.root_c, b.J_h = b.root_c + np.asarray(c, dtype=float), b.J_h + np.asarray(J, dtype=float)
        inv_w2 = np.asarray(self.effect(self.base)(b, **self.params[self.base]), dtype=float)
        for eff, p in self._staged("flex"):
            inv_w2 = inv_w2 + np.asarray(eff(b, **p), dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.broadcast_to(1.0 / (2 * np.pi * np.sqrt(inv_w2)), np.broadcast_shapes(L.shape, M.shape)).astype(float)

    # -- files --------------------------------------------------------------------------
    def to_dict(self) -> dict:
        out = {
            "base": self.base,
            "rho_kg_m": self.rho,
            "end_mass_kg": self.end_mass,
            "g_m_s2": self.g,
            "effects": {k: dict(v) for k, v in self.params.items()},
        }
        if self.effects_files:
            out["effects_files"] = list(self.effects_files)
        if self.ci95:
            out["ci95"] = {k: [float(x) for x in v] for k, v in self.ci95.items()}
        return out

    @classmethod
    def from_dict(cls, kind: str, data: dict, registry: Registry | None = None, where: str = "",
                  base_dir: Path | None = None, trust_effects: bool | None = None) -> "BoomModel":
        """A model from its TOML table. The ``effects_files`` the table names are *not* run
        unless ``trust_effects`` (default: the process's ``--trust-effects``); an effect that
        is not registered is then an error that says which file to pass with --effects-file."""
        named = [str((base_dir / f) if base_dir and not Path(f).is_absolute() else f)
                 for f in data.get("effects_files", [])]
        reg = registry if registry is not None else make_registry()
        trust = trusting_named_effects() if trust_effects is None else trust_effects
        if trust:
            reg = reg.copy()
            for f in named:
                if not _has_file(reg, f):
                    load_effects_file(f, reg)
        base = data.get("base", BASES[kind])
        if base != BASES[kind]:
            raise ConfigError(f"{where}: [{kind}] base must be '{BASES[kind]}', not '{base}'")
        effects = data.get("effects", {})
        if not isinstance(effects, dict):
            raise ConfigError(f"{where}: [{kind}.effects] must be a table of effect tables")
        for name in effects:
            _check_registered(reg, kind, name, named, where)
        try:
            params = {name: {k: float(v) for k, v in (vals or {}).items()} for name, vals in effects.items()}
            for name, vals in params.items():
                _check_values(reg.get(name, kind), vals, f"{where}: [{kind}.effects.{name}]")
            return cls(kind=kind, params=params, rho=float(data.get("rho_kg_m", default("rho_kg_m"))),
                       end_mass=float(data.get("end_mass_kg", default("end_mass_kg"))),
                       g=float(data.get("g_m_s2", default("g_m_s2"))),
                       registry=reg, ci95={k: list(v) for k, v in data.get("ci95", {}).items()},
                       effects_files=list(data.get("effects_files", [])))
        except ConfigError as exc:
            text = str(exc)
            raise ConfigError(text if where and text.startswith(f"{where}:") else f"{where}: {text}") from None
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: [{kind}] {exc}") from None

    @classmethod
    def from_robot(cls, robot, kind: str = "static", effects=(), effects_files=(), end_mass_kg: float | None = None,
                   rho_kg_m: float | None = None) -> "BoomModel":
        """The start model of ``kind`` from a robot description: its boom (EI, ρ, end mass, g)
        and nothing else, the named ``effects`` added at their defaults (naming the base is
        harmless: it keeps the robot's EI), user effects from ``effects_files``."""
        if kind not in BASES:
            raise ConfigError(f"model kind must be 'static' or 'vibration', not '{kind}'")
        files = [str(f) for f in effects_files or []]
        model = cls(kind=kind, params={BASES[kind]: {"EI": robot.EI_Nm2}},
                    rho=robot.rho_kg_m if rho_kg_m is None else float(rho_kg_m),
                    end_mass=robot.end_mass_kg if end_mass_kg is None else float(end_mass_kg),
                    g=robot.g, registry=make_registry(files), effects_files=files)
        for name in effects or ():
            if name != BASES[kind] and name not in model.params:
                model = model.with_effect(name)
        return model

    def describe(self) -> dict:
        """{effect: {param: value}} for JSON."""
        return {k: dict(v) for k, v in self.params.items()}


def _check_registered(reg: Registry, kind: str, name: str, named: list[str], where: str) -> None:
    if name in reg.names(kind):
        return
    if named:
        files = " ".join(named)
        raise ConfigError(f"{where}: [{kind}.effects] {name}: effect not registered; this file names the "
                          f"effects file(s) {', '.join(named)}, which a data file never runs by itself: pass "
                          f"--effects-file {files} (or --trust-effects to run the files it names)")
    from ..io.schema import nearest

    raise ConfigError(f"{where}: [{kind}.effects] {name}: unknown {kind} effect"
                      f"{nearest(name, reg.names(kind))} (available: {', '.join(reg.names(kind))}); "
                      "user effects come from --effects-file FILE.py")


def _check_values(eff, values: dict, where: str) -> None:
    """A parameter from a file must be a number the effect can use: not NaN, within its bounds,
    a stiffness (fitted as a compliance) > 0 (∞ = no compliance is allowed)."""
    import math

    from ..io.schema import nearest

    for key, v in values.items():
        if key not in eff.param_names:
            raise ConfigError(f"{where} {key}: unknown parameter of {eff.name}{nearest(key, eff.param_names)} "
                              f"(it has: {', '.join(eff.param_names) or 'none'})")
        p = eff.param(key)
        inverse = p.scale == "inverse"
        if math.isnan(v) or (math.isinf(v) and not (inverse and v > 0)):
            raise ConfigError(f"{where} {key}: must be a finite number, not {v}")
        if inverse and p.lower >= 0 and not v > 0:
            raise ConfigError(f"{where} {key}: must be > 0 {p.unit}, not {v:g}")
        if not p.lower <= v <= p.upper:
            raise ConfigError(f"{where} {key}: must be within [{p.lower:g}, {p.upper:g}] {p.unit}, not {v:g}")


def load_model_file(path: str | os.PathLike, registry: Registry | None = None,
                    trust_effects: bool | None = None) -> dict:
    """Read a calibration/truth TOML: {'static': BoomModel|None, 'vibration': …, 'raw': dict}.

    The file is checked against its schema (``longreach.io.schema``, kind 'model'); the
    effects files it names run only with ``trust_effects`` (see ``BoomModel.from_dict``)."""
    from ..io.schema import load_checked

    path = Path(path)
    data = load_checked(path, "model")
    out = {"raw": data, "static": None, "vibration": None}
    for kind in BASES:
        if kind in data:
            out[kind] = BoomModel.from_dict(kind, data[kind], registry, where=str(path), base_dir=path.parent,
                                            trust_effects=trust_effects)
    if out["static"] is None and out["vibration"] is None:
        raise ConfigError(f"{path}: has neither a [static] nor a [vibration] model table")
    return out


def load_static_model(path, registry=None) -> BoomModel:
    m = load_model_file(path, registry)["static"]
    if m is None:
        raise ConfigError(f"{path}: has no [static] model table (a deflection model)")
    return m


def save_model(path: str | os.PathLike, model: BoomModel, extra: dict | None = None, header: str = "") -> None:
    """Write ``model`` into its [static]/[vibration] table, keeping the file's other tables."""
    from ..io.schema import load_checked

    path = Path(path)
    # an existing file is checked first: its other tables are kept, so a typo in them is named
    # now rather than carried into the new calibration
    data = load_checked(path, "model") if path.is_file() else {}
    data[model.kind] = model.to_dict()
    for k, v in (extra or {}).items():
        data[k] = v
    save_toml(path, data, header=header or "longreach model (calibration / truth file); SI units")
