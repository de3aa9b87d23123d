"""The built wheel works with no source checkout: defaults come from the installed package.

The wheel is built from this checkout, installed (without its dependencies, which come from
the test environment's site-packages through a path file) into a fresh virtual environment,
and run from an empty folder far from the checkout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python of a fresh venv holding only the wheel, an empty working folder)."""
    base = tmp_path_factory.mktemp("wheel")
    dist = base / "dist"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)],
                           capture_output=True, text=True)
    if build.returncode != 0:
        pytest.fail(f"the wheel did not build: {build.stderr[-2000:]}")
    wheel = next(dist.glob("longreach-*.whl"))
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--no-compile",
                              "--target", str(site), str(wheel)], capture_output=True, text=True)
    if install.returncode != 0:
        pytest.fail(f"the wheel did not install: {install.stderr[-2000:]}")
    # the dependencies (numpy, typer, …) from this environment; a path line does not run the
    # editable install's finder, so `longreach` can only come from the wheel
    (site / "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = base / "empty"
    work.mkdir()
    return py, work


def _run(installed, *args):
    py, work = installed
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(py), "-m", "longreach", *map(str, args)], cwd=work, env=env,
                          capture_output=True, text=True, timeout=900)


def test_the_package_imported_is_the_wheel(installed):
    py, work = installed
    r = subprocess.run([str(py), "-c", "import longreach, longreach.resources as r; print(longreach.__file__); "
                        "print(r.resource('calibrations/giraf.toml'))"], cwd=work, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    module, robot = r.stdout.split()
    assert not Path(module).is_relative_to(ROOT) and not Path(robot).is_relative_to(ROOT)
    assert Path(robot).is_file()


def test_calibrate_ei_on_the_authors_file_from_an_empty_folder(installed, giraf):
    r = _run(installed, "calibrate-ei", giraf / "cantilever_deflection" / "deflection_test_040425.csv",
             "--tip-mass-kg", "0.025484", "--rho-kg-m", "0.188", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["EI_Nm2"] == pytest.approx(91.246, abs=0.01)  # the paper's EI


def test_run_grid_with_the_shipped_spec_and_route(installed, giraf):
    r = _run(installed, "run-grid", "--out", "run", "--limit", "2", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert (out["n_run"], out["n_ok"], out["n_trials"]) == (2, 2, 375)  # the shipped 375-trial grid
    r = _run(installed, "route", "--primitive", giraf / "cable_routing" / "CLIVE_TRAJ_SMOOTH.csv", "--json")
    assert r.returncode == 0, r.stderr
    hooks = json.loads(r.stdout)["hooks"]
    assert len(hooks) == 4  # the paper's four hooks, from the shipped hooks file


def test_help_shows_no_checkout_path(installed):
    r = _run(installed, "run-grid", "--help")
    assert r.returncode == 0, r.stderr
    assert str(ROOT) not in r.stdout and "site-packages" not in r.stdout
