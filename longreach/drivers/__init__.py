"""Robot backends behind one interface (see ``base``): ``sim`` (default) and ``hardware``.

The names below are imported from ``base`` on first use (``longreach._lazy``)."""

from .._lazy import lazy_exports

__all__ = ["BACKENDS", "JointState", "RobotDriver", "Sensors", "open_robot"]
__getattr__, __dir__ = lazy_exports(__name__, dict.fromkeys(__all__, ".base"))
