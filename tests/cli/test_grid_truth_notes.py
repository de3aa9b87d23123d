"""run-grid --truth with a twin that records the speeds its robot's laps really ran: run-grid drives
the spec's speeds (the commanded ones) and says so, where compare-grid and pick-speed --truth drive the
recorded ones; a truth without the table gets no such note."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from longreach.cli import app

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()

TINY = """
[grid]
pitch_deg = [0]
length_m = [0.6]
speed_mm_s = [80]
repetitions = 1
[path]
size_m = 0.04
[trial]
hold_s = 0.5
"""


@pytest.mark.parametrize("twin, noted", [("giraf_twin.toml", True), ("giraf_twin_r4.toml", False)])
def test_run_grid_says_it_drives_the_commanded_speeds_of_a_twin_with_a_drive_table(tmp_path, twin, noted):
    from longreach.drivers.sim.truth import load_truth

    truth = ROOT / "experiments" / twin
    assert (load_truth(truth).drive_speeds is not None) == noted  # the shipped twins: round 5 has the table
    (tmp_path / "tiny.toml").write_text(TINY)
    res = runner.invoke(app, ["run-grid", "--spec", str(tmp_path / "tiny.toml"), "--truth", str(truth),
                              "--out", str(tmp_path / "run"), "--json"])
    assert res.exit_code == 0, res.output
    assert ("drives the spec's speeds as commanded" in res.stderr) == noted
