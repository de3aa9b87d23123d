"""Adding a backend is one module plus an entry point: ``run-grid --backend toy`` runs it,
with no edit in experiments/ or cli/ (issue 12's acceptance)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.experiments import trials as trials_io

runner = CliRunner()

GRID = '''
[grid]
pitch_deg = [0]
length_m = [0.6, 0.8]
speed_mm_s = [80]
[path]
size_m = 0.04
[trial]
hold_s = 0.5
'''


@pytest.fixture
def spec(tmp_path):
    p = tmp_path / "grid.toml"
    p.write_text(GRID)
    return p


def test_run_grid_on_the_toy_backend(tmp_path, spec):
    out = tmp_path / "RUN"
    res = runner.invoke(app, ["run-grid", "--spec", str(spec), "--out", str(out), "--backend", "toy",
                              "--option", "gain=1.0", "--json"])
    assert res.exit_code == 0, res.output
    payload = json.loads(res.stdout)
    assert payload["backend"] == "toy" and payload["n_run"] == 2 and payload["n_ok"] == 2, payload
    trials, samples = trials_io.read_run(out)
    assert set(trials["backend"]) == {"toy"} and set(trials["status"]) == {"ok"}
    assert set(samples["source"]) == {"mocap"} and len(samples) > 100
    # a rigid robot with perfect joints, tracked on its own camera: the 40 mm square within 5 mm (RMS)
    assert trials["rms_camera_error_m"].max() < 5e-3 and (trials["camera_frames"] > 100).all()
    # the toy takes its own options; the sim's are noted and left out, unknown ones refused
    res = runner.invoke(app, ["run-grid", "--spec", str(spec), "--out", str(tmp_path / "R2"), "--backend", "toy",
                              "--option", "camera_latency_s=0.1", "--limit", "1"])
    assert res.exit_code == 0, res.output
    assert "option 'camera_latency_s' is for backend sim" in res.stderr
    res = runner.invoke(app, ["run-grid", "--spec", str(spec), "--out", str(tmp_path / "R3"), "--backend", "toy",
                              "--option", "gian=1.0"])
    assert res.exit_code == 2 and "gian: no backend knows them (backend 'toy' takes: gain, period_s)" in res.stderr


def test_the_toy_cannot_change_the_design_and_says_so(tmp_path, spec):
    text = GRID.replace("speed_mm_s = [80]", "speed_mm_s = [80]\nEI_scale = [0.5]")
    spec.write_text(text)
    res = runner.invoke(app, ["run-grid", "--spec", str(spec), "--out", str(tmp_path / "RUN"), "--backend", "toy"])
    assert res.exit_code == 2, res.output
    assert "backend 'toy' cannot change the robot's design (EI_scale)" in res.stderr
    assert not (tmp_path / "RUN").exists()


def test_an_unknown_backend_on_the_command_line(tmp_path, spec):
    res = runner.invoke(app, ["run-grid", "--spec", str(spec), "--out", str(tmp_path / "RUN"), "--backend", "nope"])
    assert res.exit_code == 2
    line = res.stderr.strip()
    assert "\n" not in line and "unknown backend 'nope' (available: sim, emulated, hardware, toy)" in line


def test_the_production_hardware_driver_does_not_import_the_emulators():
    code = ("import sys, longreach.drivers.hardware.robot as r; "
            "print(sorted(m for m in sys.modules if 'emulators' in m))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    src = (__import__("longreach.drivers.hardware.robot", fromlist=["x"]).__file__)
    assert "emulators" not in "".join(line for line in open(src) if line.lstrip().startswith(("import", "from")))
