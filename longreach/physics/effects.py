"""Physical effects: small named functions with units, and the registry that holds them.

An effect is a plain function whose keyword arguments after the first are its
parameters; the ``@effect`` decorator attaches units, defaults, bounds and the
stage at which it acts. Built-in effects and a user's effects look exactly alike::

    from longreach import effect

    @effect(params={"k_w": ("N*m/rad", 50.0)})
    def wrist_sag(c, k_w):
        \"\"\"Wrist compliance: the gripper's weight tilts the last link.\"\"\"
        return c.c * c.F * 0.133**2 / k_w

Stages (the order they act in a model):

static:    ``length`` (returns the new L) → ``load`` (returns the new F) →
           base bending → ``scale`` (returns a factor on the bending terms) →
           ``add`` (returns δ or (δ, φ) to add)
vibration: ``length`` → ``load`` (returns the new tip force F; the end mass is F/g) →
           ``root`` (returns (compliance, hub inertia) added to the root the base's
           Euler–Bernoulli eigenproblem is solved on) → base → ``flex`` (returns a 1/ω²
           term that adds to the base's: springs in series)
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import inspect
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from ..errors import ConfigError

STATIC_STAGES = ("base", "length", "load", "scale", "add")
VIBRATION_STAGES = ("base", "length", "load", "root", "flex")


@dataclass(frozen=True)
class Param:
    """One effect parameter: unit, default (start value), bounds and fit scale.

    ``scale="inverse"`` fits 1/value (a compliance for a stiffness): the model is
    then usually linear in the fitted number, the fit converges from 'no effect'
    (1/value = 0), and the confidence interval of a stiffness may honestly reach ∞.
    """

    name: str
    unit: str
    default: float
    lower: float = -math.inf
    upper: float = math.inf
    scale: str = "linear"
    doc: str = ""
    plausible_min: float = -math.inf  # below this the value is unphysical (warned about)

    def __post_init__(self):
        if self.scale not in ("linear", "inverse"):
            raise ConfigError(f"parameter {self.name}: scale must be 'linear' or 'inverse'")


@dataclass(frozen=True)
class Effect:
    """A named physical effect: ``fn(c, **params)`` acting at ``stage``."""

    name: str
    kinds: tuple[str, ...]
    stage: str
    params: tuple[Param, ...]
    fn: Callable
    doc: str
    source: str = "built-in"
    hint: str = ""  # which measurements separate this effect from others

    def __call__(self, c, **params):
        return self.fn(c, **params)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise ConfigError(f"effect '{self.name}' has no parameter '{name}' (it has: {', '.join(self.param_names) or 'none'})")

    def defaults(self) -> dict[str, float]:
        return {p.name: p.default for p in self.params}

    def describe(self) -> dict:
        return {
            "effect": self.name, "kinds": list(self.kinds), "stage": self.stage, "doc": self.doc,
            "source": self.source,
            "params": {p.name: {"unit": p.unit, "default": p.default, "lower": p.lower, "upper": p.upper}
                       for p in self.params},
        }


def _as_param(name: str, spec) -> Param:
    if isinstance(spec, Param):
        return spec
    if isinstance(spec, dict):
        return Param(name=name, **spec)
    spec = tuple(spec)
    if len(spec) == 2:
        unit, default = spec
        return Param(name, unit, float(default))
    if len(spec) == 4:
        unit, default, lo, hi = spec
        return Param(name, unit, float(default), float(lo), float(hi))
    raise ConfigError(f"parameter {name}: give (unit, default) or (unit, default, lower, upper)")


def effect(fn: Callable | None = None, *, params: dict | None = None, kind: str | Iterable[str] = "static",
           stage: str = "add", name: str | None = None, hint: str = "", scale: dict | None = None):
    """Turn a function ``fn(c, **params)`` into an :class:`Effect`.

    ``params`` maps each parameter to ``(unit, default)`` or
    ``(unit, default, lower, upper)`` or a :class:`Param`; parameters not listed
    are taken from the signature's defaults with unit '1'.
    """

    def make(f: Callable) -> Effect:
        kinds = (kind,) if isinstance(kind, str) else tuple(kind)
        for k in kinds:
            stages = STATIC_STAGES if k == "static" else VIBRATION_STAGES if k == "vibration" else None
            if stages is None:
                raise ConfigError(f"effect {f.__name__}: kind must be 'static' or 'vibration', not '{k}'")
            if stage not in stages:
                raise ConfigError(f"effect {f.__name__}: stage '{stage}' is not one of {stages} for kind '{k}'")
        sig = inspect.signature(f)
        names = list(sig.parameters)[1:]
        spec = dict(params or {})
        plist = []
        for n in names:
            if n in spec:
                p = _as_param(n, spec[n])
            else:
                default = sig.parameters[n].default
                if default is inspect.Parameter.empty:
                    raise ConfigError(f"effect {f.__name__}: parameter '{n}' needs a unit and default in params=")
                p = Param(n, "1", float(default))
            if scale and n in scale:
                p = Param(p.name, p.unit, p.default, p.lower, p.upper, scale[n], p.doc, p.plausible_min)
            plist.append(p)
        unknown = set(spec) - set(names)
        if unknown:
            raise ConfigError(f"effect {f.__name__}: params {sorted(unknown)} are not arguments of the function")
        doc = inspect.getdoc(f) or ""
        return Effect(name=name or f.__name__, kinds=kinds, stage=stage, params=tuple(plist), fn=f,
                      doc=doc.splitlines()[0] if doc else "", source=getattr(f, "__module__", "user"), hint=hint)

    return make(fn) if fn is not None else make


@dataclass
class Registry:
    """Effects by name; built-ins first, then entry points and files the user loads."""

    effects: dict[str, Effect] = field(default_factory=dict)

    def register(self, eff: Effect, replace: bool = False) -> Effect:
        if eff.name in self.effects and not replace and self.effects[eff.name] is not eff:
            old = self.effects[eff.name]
            if old.source == "built-in":
                raise ConfigError(f"effect '{eff.name}' from {eff.source} clashes with the built-in effect of that name; rename it")
        self.effects[eff.name] = eff
        return eff

    def get(self, name: str, kind: str | None = None) -> Effect:
        eff = self.effects.get(name)
        if eff is None or (kind and kind not in eff.kinds):
            from ..io.schema import nearest

            avail = ", ".join(self.names(kind))
            raise ConfigError(f"unknown {kind + ' ' if kind else ''}effect '{name}'{nearest(name, self.names(kind))} "
                              f"(available: {avail}); "
                              "user effects come from --effects-file FILE.py")
        return eff

    def names(self, kind: str | None = None) -> list[str]:
        return [n for n, e in self.effects.items() if kind is None or kind in e.kinds]

    def copy(self) -> "Registry":
        return Registry(dict(self.effects))


_LOADED: dict[tuple, list[Effect]] = {}  # (resolved path, mtime, size) → its effects: a file runs once


def import_user_file(path: Path, prefix: str):
    """Import a user's Python file (named on the command line) as a module; its import
    error is a one-line ConfigError naming the file."""
    mod_name = f"{prefix}_{abs(hash(str(path.resolve())))}"
    spec = importlib.util.spec_from_file_location(mod_name, path)
    if spec is None or spec.loader is None:  # no .py suffix: importlib knows no loader for it
        raise ConfigError(f"{path}: an effects file is a Python file (.py)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module
    try:
        spec.loader.exec_module(module)
    except ConfigError:
        raise
    except Exception as exc:  # a user's file: report its error in one line
        raise ConfigError(f"{path}: the effects file failed to import: {type(exc).__name__}: {exc}") from None
    return module


def load_effects_file(path: str | os.PathLike, registry: Registry) -> list[Effect]:
    """Import a user's Python file and register every Effect defined in it.

    This runs the file's code: call it only for files the user named (``--effects-file``,
    ``--trust-effects``), never for a path read from a data file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such effects file")
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key in _LOADED:
        for eff in _LOADED[key]:
            registry.register(eff)
        return list(_LOADED[key])
    module = import_user_file(path, "longreach_user_effects")
    found = []
    for value in vars(module).values():
        if isinstance(value, Effect) and value not in found:
            found.append(value)
    if not found:
        raise ConfigError(f"{path}: defines no effect (decorate a function with @longreach.effect)")
    for eff in found:
        object.__setattr__(eff, "source", str(path))
        registry.register(eff)
    _LOADED[key] = list(found)
    return found


def load_entry_points(registry: Registry, group: str = "longreach.effects") -> list[Effect]:
    found = []
    for ep in importlib.metadata.entry_points(group=group):
        try:
            obj = ep.load()
        except Exception as exc:  # a broken plug-in must not break the toolkit
            import logging

            logging.getLogger(__name__).warning("effect entry point %s failed to load: %s", ep.name, exc)
            continue
        objs = [obj] if isinstance(obj, Effect) else [v for v in vars(obj).values() if isinstance(v, Effect)]
        for eff in objs:
            registry.register(eff)
            found.append(eff)
    return found
