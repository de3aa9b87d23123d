"""Small promises of the package: its version on the command line, and a notebook's
matplotlib backend left alone on import."""

from __future__ import annotations

import subprocess
import sys

from typer.testing import CliRunner

import longreach
from longreach.cli import app


def test_version_option_prints_the_package_version():
    r = CliRunner().invoke(app, ["--version"])
    assert r.exit_code == 0
    assert r.stdout.strip() == f"longreach {longreach.__version__}"


def test_importing_the_plotting_modules_keeps_the_users_backend():
    code = ("import matplotlib; matplotlib.use('svg'); "
            "import longreach.plotting, longreach.experiments.figures, longreach.calibration.vibration_plots, "
            "longreach.analysis.gridcompare, longreach.experiments.boomtest; "
            "print(matplotlib.get_backend())")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "svg"
