"""Backends by name (python-can's ``can/interfaces/__init__.py``): name → driver class.

``BACKENDS`` holds the built-in backends as ``"module:Class"`` (imported only when asked
for, so a missing vendor SDK never breaks the rest); another package adds one without
editing longreach through the entry-point group ``longreach.backends``::

    [project.entry-points."longreach.backends"]
    mylab = "mylab.robot:MyLabRobot"   # a RobotDriver subclass

``register(name, target)`` does the same at run time (a class or ``"module:Class"``).
A built-in name wins over an entry point of the same name.

Options (``run-grid --option KEY=VALUE``, ``--truth``): ``parse_options`` turns the
command line's ``KEY=VALUE`` into a dict; ``route_options`` gives a backend only the
options it knows (``RobotDriver.option_names``), names the backends that know the rest
(left out, reported), and refuses an option no backend knows. ``resolve`` and
``open_robot`` follow a backend's ``backend_for(options)``: ``hardware`` with
``emulate=true`` runs as ``emulated``.
"""

from __future__ import annotations

import importlib
import logging

from ..errors import ConfigError

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "longreach.backends"

BACKENDS: dict[str, object] = {
    "sim": "longreach.drivers.sim:SimRobot",
    "emulated": "longreach.drivers.emulated:EmulatedRobot",
    "hardware": "longreach.drivers.hardware:HardwareRobot",
}

#: set by the runner itself, never by ``--option``
RUNNER_OPTIONS = frozenset({"batch", "design", "robot"})


def register(name: str, target) -> None:
    """Register a backend: a ``RobotDriver`` subclass or ``"module:Class"``."""
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"a backend name must be non-empty text, not {name!r}")
    BACKENDS[name] = target


def _entry_points() -> dict:
    from importlib.metadata import entry_points

    try:
        eps = entry_points(group=ENTRY_POINT_GROUP)
    except Exception as exc:  # a broken installed distribution must not break every backend
        log.warning("reading the %s entry points failed: %s", ENTRY_POINT_GROUP, exc)
        return {}
    return {ep.name: ep for ep in eps}


def backend_names() -> list[str]:
    """Every backend name: the built-ins, then those of the entry points (sorted)."""
    return [*BACKENDS, *sorted(set(_entry_points()) - set(BACKENDS))]


def _load(name: str, target):
    if isinstance(target, str):
        module, _, attr = target.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except ImportError as exc:
            raise ConfigError(f"backend '{name}' cannot be loaded: {exc}") from None
        except AttributeError:
            raise ConfigError(f"backend '{name}': {module} has no {attr}") from None
    if hasattr(target, "load"):  # an entry point
        try:
            return target.load()
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"backend '{name}' (entry point {target.value}) cannot be loaded: {exc}") from None
    return target


def driver_class(name: str):
    """The driver class registered as ``name`` (a ``ConfigError`` listing the known names)."""
    from .base import RobotDriver

    target = BACKENDS.get(name)
    if target is None:
        target = _entry_points().get(name)
    if target is None:
        raise ConfigError(f"unknown backend '{name}' (available: {', '.join(backend_names())})")
    cls = _load(name, target)
    if not (isinstance(cls, type) and issubclass(cls, RobotDriver)):
        raise ConfigError(f"backend '{name}': {cls!r} is not a RobotDriver subclass")
    return cls


def resolve(name: str, options: dict | None = None) -> tuple[str, type, dict]:
    """(backend name, class, options) that will run ``name`` with ``options``, following
    ``backend_for`` (``hardware`` + ``emulate=true`` → ``emulated``, without ``emulate``)."""
    options = dict(options or {})
    cls = driver_class(name)
    seen = {name}
    while (other := cls.backend_for(options)) is not None and other not in seen:
        seen.add(other)
        name, cls = other, driver_class(other)
        known = cls.option_names()
        if known is not None:
            options = {k: v for k, v in options.items() if k in known}
    return name, cls, options


def open_robot(backend: str, robot, **options):
    """Make the driver registered as ``backend`` (not yet enabled: use ``with``)."""
    _, cls, options = resolve(backend, options)
    return cls(robot, **options)


def option_names(backend: str) -> frozenset | None:
    """The options ``backend`` takes (None: it takes any keyword)."""
    names = driver_class(backend).option_names()
    return None if names is None else frozenset(names)


def parse_options(items) -> dict:
    """``["KEY=VALUE", …]`` (``--option``, repeatable) → {KEY: value}: true/false a bool,
    a number a float, ``a,b,c`` a list of floats, anything else the text."""
    out = {}
    for item in items or []:
        key, sep, value = str(item).partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--option '{item}' must look like KEY=VALUE (sim: a [plant] field of the truth "
                              f"file; hardware: e.g. emulate=true, can_channel=can1)")
        if key.strip() in out:  # two values for one option: which one the run used would be a guess
            raise ConfigError(f"--option {key.strip()} is given twice; give it once")
        v = value.strip()
        if v.lower() in ("true", "false"):
            out[key.strip()] = v.lower() == "true"
            continue
        try:
            out[key.strip()] = [float(x) for x in v.strip("[]").split(",")] if "," in v else float(v)
        except ValueError:
            out[key.strip()] = v
    return out


def _owners(key: str, backend: str) -> list[str]:
    owners = []
    for other in backend_names():
        if other == backend:
            continue
        try:
            names = option_names(other)
        except ConfigError:  # a backend whose SDK is missing knows nothing here
            continue
        if names is not None and key in names:
            owners.append(other)
    return owners


def route_options(backend: str, options: dict | None) -> tuple[dict, dict]:
    """Split ``options`` into (those ``backend`` knows, {option: [backends that know it]}).

    An option that no registered backend knows is a ``ConfigError`` naming it and what
    ``backend`` knows; options the runner sets itself (``batch``, ``design``) are refused.
    """
    options = dict(options or {})
    reserved = sorted(set(options) & RUNNER_OPTIONS)
    if reserved:
        raise ConfigError(f"backend option(s) {', '.join(reserved)} are set by the runner, not by --option")
    mine_names = option_names(backend)
    mine, others, unknown = {}, {}, []
    for key, value in options.items():
        if mine_names is None or key in mine_names:
            mine[key] = value
        elif owners := _owners(key, backend):
            others[key] = owners
        else:
            unknown.append(key)
    if unknown:
        known = "any" if mine_names is None else ", ".join(sorted(mine_names - RUNNER_OPTIONS))
        raise ConfigError(f"backend option(s) {', '.join(unknown)}: no backend knows them "
                          f"(backend '{backend}' takes: {known})")
    if others:  # returned, and told once by the caller (run-grid's note, the JSON's ignored_options): the
        # command checks the options before its bar and the runner again, so a warning here came twice
        log.info("backend '%s': ignoring option(s) of other backends: %s", backend,
                    ", ".join(f"{k} ({'/'.join(v)})" for k, v in others.items()))
    return mine, others
