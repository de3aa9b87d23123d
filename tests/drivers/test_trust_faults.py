"""Every device fault is seen where a user looks: the trials table (status, reason, fault) and
run-grid's JSON (n_failed, failed_trials, stopped), on the emulated robot, end to end.

These are the faults tests/drivers/hardware/test_fault_matrix.py does not inject: the
[hardware.safety] limit on boom deflection (the boom model's sag of the commanded pose, with
a limit below the start pose's sag: every trial trips it in its approach), with --on-fault
continue (each trial fails, the run goes on) and --on-fault stop (exit 1, the reason, the
finished trials kept).
"""

from __future__ import annotations

import json
import re
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.experiments import trials as trials_io

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
EMULATED = ["--backend", "hardware", "--option", "emulate=true", "--option", "watchdog_periods=1000"]
SPEC = """[grid]
pitch_deg = [0]
length_m = [0.6]
speed_mm_s = [80]
repetitions = 2
[path]
size_m = 0.03
[trial]
hold_s = 0.3
"""
DEVICE_THREADS = ("ak-emulator", "dynamixel-emulator", "longreach-camera", "fake-natnet", "longreach-watchdog")


@pytest.fixture(autouse=True)
def no_device_left_running():
    yield
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        if not [t.name for t in threading.enumerate() if t.name.startswith(DEVICE_THREADS)]:
            return
        time.sleep(0.05)
    raise AssertionError("device threads still running after the run")


@pytest.fixture
def tight_robot(tmp_path) -> Path:
    """The shipped robot with a boom-deflection limit of 0.3 mm: the start pose of the grid
    (d3 0.6 m, level: the boom model sags ~0.7 mm there) is past it, the power-up pose is not."""
    text = (ROOT / "calibrations" / "giraf.toml").read_text()
    new, n = re.subn(r"(?m)^max_deflection_m = [0-9.]+", "max_deflection_m = 0.0003", text)
    assert n == 1
    p = tmp_path / "tight.toml"
    p.write_text(new)
    return p


def _grid(tmp_path, robot, on_fault):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / f"RUN_{on_fault}"
    res = runner.invoke(app, ["run-grid", *EMULATED, "--robot", str(robot), "--spec", str(spec), "--out", str(out),
                              "--on-fault", on_fault, "--json"])
    return res, out


def test_a_safety_limit_fault_is_in_the_trials_table_and_the_json(tmp_path, tight_robot):
    res, out = _grid(tmp_path, tight_robot, "continue")
    assert res.exit_code == 0, res.output
    payload = json.loads(res.stdout)
    trials, _ = trials_io.read_run(out, columns=[])
    assert payload["n_trials"] == 2 and payload["n_failed"] == 2 and payload["n_ok"] == 0
    assert list(trials["status"]) == ["failed", "failed"]
    for row in trials.itertuples():
        assert "boom deflection" in row.reason and "[hardware.safety]" in row.reason, row.reason
        assert "boom deflection" in row.fault, row.fault  # the devices' report: --resume runs it again
    listed = {t["trial_id"]: t for t in payload["failed_trials"]}
    assert set(listed) == set(trials["trial_id"])
    assert all("boom deflection" in t["fault"] and t["status"] == "failed" for t in listed.values()), listed


def test_on_fault_stop_ends_the_run_at_the_first_safety_fault_and_says_why(tmp_path, tight_robot):
    res, out = _grid(tmp_path, tight_robot, "stop")
    assert res.exit_code == 1, res.output
    payload = json.loads(res.stdout)
    assert payload["stopped"] and "boom deflection" in payload["stopped"]["reason"], payload["stopped"]
    assert payload["n_failed"] == 1 and [t["trial_id"] for t in payload["failed_trials"]] == \
        [payload["stopped"]["trial_id"]]
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "run stopped (--on-fault stop)" in err[0] and "boom deflection" in err[0], err
    trials, _ = trials_io.read_run(out, columns=[])
    assert len(trials) == 1 and trials["fault"].iloc[0]  # the faulted trial is kept, with its fault


def test_a_run_without_faults_lists_none(tmp_path):
    """The other side: on the shipped robot the same grid runs and its JSON lists no failed trial."""
    res, out = _grid(tmp_path, ROOT / "calibrations" / "giraf.toml", "continue")
    assert res.exit_code == 0, res.output
    payload = json.loads(res.stdout)
    assert payload["n_failed"] == 0 and payload["failed_trials"] == [], payload
