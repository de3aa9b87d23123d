"""``longreach`` command line: one Typer app; each area registers its commands."""

from .app import app

# Importing a module registers its commands on ``app``.
from . import calibrate  # noqa: F401,E402  calibrate-ei
from . import vibration  # noqa: F401,E402  fit-vibration
from . import camera  # noqa: F401,E402  calibrate-camera
from . import simulate  # noqa: F401,E402  simulate deflection, vibration, poses
from . import explain  # noqa: F401,E402  compare, diagnose, history, loop
from . import evaluate  # noqa: F401,E402  import-trials, tube-report, build-map, pick-speed, compare-maps
from . import grid  # noqa: F401,E402  run-grid, boom-test
from . import route  # noqa: F401,E402  route
from . import hardware  # noqa: F401,E402  doctor, measure-poses
from . import dynamic  # noqa: F401,E402  compare-grid, fit-plant
from . import design  # noqa: F401,E402  design
from . import design_grid  # noqa: F401,E402  design-grid


def main() -> None:
    import os

    # figures are files here, never windows: the headless backend unless the user chose one
    os.environ.setdefault("MPLBACKEND", "Agg")
    from ..io.stops import take_sigterm

    take_sigterm()  # a scheduler's SIGTERM stops a command as a Ctrl-C does: finished work kept, exit 143
    if "_LONGREACH_COMPLETE" in os.environ:  # shell completion (docs/architecture.md): typer's
        from typer._completion_classes import completion_init  # classes, without the --install options

        completion_init()
    app()


__all__ = ["app", "main"]
