"""Robot backends behind one interface (see ``base``), found by name in ``registry``:
``sim`` (default), ``emulated`` (the hardware driver on emulated devices), ``hardware``,
and any a package adds through the ``longreach.backends`` entry points."""

from .base import JointState, RobotDriver, Sensors
from .registry import BACKENDS, open_robot, parse_options, register, route_options

__all__ = ["BACKENDS", "JointState", "RobotDriver", "Sensors", "open_robot", "parse_options", "register",
           "route_options"]
