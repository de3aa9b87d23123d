"""Robot backends behind one interface (see ``base``), found by name in ``registry``:
``sim`` (default), ``emulated`` (the hardware driver on emulated devices), ``hardware``,
and any a package adds through the ``longreach.backends`` entry points.

The names below are imported on first use (``longreach._lazy``)."""

from .._lazy import lazy_exports

_BASE = ("JointState", "RobotDriver", "Sensors")
_REGISTRY = ("BACKENDS", "open_robot", "parse_options", "register", "route_options")
__all__ = [*_BASE, *_REGISTRY]
__getattr__, __dir__ = lazy_exports(__name__, {**dict.fromkeys(_BASE, ".base"), **dict.fromkeys(_REGISTRY, ".registry")})
