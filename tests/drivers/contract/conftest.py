"""The driver contract suite (python-can's idea): the same tests over every backend.

The toy backend is registered the way a lab would register its own: a distribution's
``entry_points.txt`` (group ``longreach.backends``) in a dist-info folder on ``sys.path``,
its module in a test package (``toy_pkg/longreach_toy.py``). Nothing in longreach names it.
"""

from __future__ import annotations

import faulthandler
import sys
from pathlib import Path

import pytest

from longreach.robot import Robot

HERE = Path(__file__).resolve().parent
HANG_S = 90

#: how each backend is opened for the suite (every backend that runs without real devices)
OPEN = {
    "sim": {"truth": "rigid"},
    # the shared 2-core test machine is no real-time box; the camera/mocap have their own tests
    "emulated": {"camera": None, "mocap": False, "watchdog_periods": 1000, "priority": "normal"},
    "toy": {},
}
NEEDS_DEVICES = {"hardware"}  # opened, but enable() needs the robot (tests/drivers/hardware)


def install_toy(where: Path) -> None:
    """A dist-info folder for a distribution ``longreach-toy`` with the ``toy`` entry point."""
    info = where / "longreach_toy-0.1.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: longreach-toy\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[longreach.backends]\ntoy = longreach_toy:ToyRobot\n")


@pytest.fixture(scope="session", autouse=True)
def toy_installed(tmp_path_factory):
    site = tmp_path_factory.mktemp("site")
    install_toy(site)
    sys.path[:0] = [str(site), str(HERE / "toy_pkg")]
    yield site
    for p in (str(site), str(HERE / "toy_pkg")):
        if p in sys.path:
            sys.path.remove(p)


@pytest.fixture(autouse=True)
def _never_hang():
    faulthandler.dump_traceback_later(HANG_S, exit=True, file=sys.stderr)
    yield
    faulthandler.cancel_dump_traceback_later()


@pytest.fixture(scope="session")
def robot(robot_file):
    return Robot.load(robot_file)
