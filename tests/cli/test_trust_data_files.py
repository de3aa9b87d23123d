"""No code runs because a data file names it, at the commands tests/cli/test_effects_trust.py
does not reach: the grid-level commands that read a truth (compare-grid, fit-plant,
design-grid, pick-speed --truth, measure-poses, fit-blossoming), the static ones that read
a calibration some other way (design --model, diagnose --save into it, history), and a RUN
resumed or read back whose run.toml names such a truth.

The planted file writes a marker when imported; every case checks the marker is never
made, and that the command says what to do (name the file with --effects-file or pass
--trust-effects) in one line, exit 2, writing nothing.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from longreach.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
X = ROOT / "experiments"

EVIL = '''
from pathlib import Path
Path(__file__).with_name("SENTINEL").write_text("this file ran")

from longreach import effect


@effect(params={"c1": ("m", 0.0)})
def evil_sag(b, c1):
    """A constant sag (any code at all could be here)."""
    return c1 + 0.0 * b.L
'''

# a truth (and a calibration): the static model uses the planted file's effect
TRUTH = '''
[static]
base = "gravity_bending"
rho_kg_m = 0.188
end_mass_kg = 0.5
effects_files = ["evil.py"]
[static.effects.gravity_bending]
EI = 91.246
[static.effects.evil_sag]
c1 = 0.001
'''


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """The authors' data folder and experiments/, or (a clone without them) the synthetic stand-in."""
    from synthetic_giraf import make_world

    real = Path(os.environ.get("LONGREACH_GIRAF", ROOT.parent / "shared" / "data" / "giraf"))
    if real.is_dir():
        return real, X
    w = make_world(tmp_path_factory.mktemp("world"))
    return w.G, w.X


@pytest.fixture(scope="module")
def world(data, tmp_path_factory):
    giraf, x = data
    d = tmp_path_factory.mktemp("trust_files")
    (d / "evil.py").write_text(EVIL)
    (d / "truth.toml").write_text(TRUTH)
    proc = giraf / "grid" / "processed"
    res = runner.invoke(app, ["import-trials", str(proc / "0722_length_24in_speed_2X_CONVERTED.csv"),
                              "--mapping", str(x / "giraf_grid.toml"), "--out", str(d / "RUN")])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["simulate", "deflection", str(X / "hidden_shoulder.toml"), "--out", str(d / "data.csv")])
    assert res.exit_code == 0, res.output
    # a RUN that was started (and then stopped) with a truth naming the planted file, the user
    # having named it then: its run.toml records that truth
    (d / "grid.toml").write_text("[grid]\npitch_deg = [0]\nlength_m = [0.6]\nspeed_mm_s = [80]\nrepetitions = 2\n"
                                 "[path]\nsize_m = 0.04\n[trial]\nhold_s = 0.2\n")
    res = runner.invoke(app, ["run-grid", "--spec", str(d / "grid.toml"), "--truth", str(d / "truth.toml"),
                              "--out", str(d / "SIMRUN"), "--limit", "1", "--effects-file", str(d / "evil.py")])
    assert res.exit_code == 0, res.output
    (d / "SENTINEL").unlink()  # that run was allowed to: the user named the file on its command line
    return d


def commands(d: Path, g: Path) -> dict[str, list[str]]:
    truth, run = str(d / "truth.toml"), str(d / "RUN")
    return {
        "compare-grid --model": ["compare-grid", run, "--model", truth],
        "fit-plant --truth": ["fit-plant", run, "--truth", truth, "--out", str(d / "twin.toml")],
        "design-grid --between": ["design-grid", run, "--between", f"{truth},{X / 'giraf_twin.toml'}", "--n", "2",
                                  "--out", str(d / "plan.toml")],
        "pick-speed --truth": ["pick-speed", "--map", str(X / "giraf_published_errors.csv"), "--max-error-mm", "15",
                               "--hooks", str(X / "giraf_hooks.csv"), "--truth", truth],
        "measure-poses --truth": ["measure-poses", "--truth", truth, "--out", str(d / "poses.csv")],
        "fit-blossoming --truth": ["fit-blossoming", str(g / "deployer_blossoming" /
                                                        "boom_log_20250721_163320_noPID.csv"), "--truth", truth,
                                   "--out", str(d / "b.toml")],
        "design --model": ["design", str(d / "data.csv"), "--model", truth, "--n", "3", "--out", str(d / "p.csv")],
        "calibrate-ei --robot is not it": ["compare", str(d / "data.csv"), "--model", truth, "--model",
                                           str(X / "hidden_shoulder.toml")],
        "run-grid --resume": ["run-grid", "--spec", str(d / "grid.toml"), "--truth", truth, "--out",
                              str(d / "SIMRUN"), "--resume"],
    }


@pytest.mark.parametrize("name", list(commands(Path("x"), Path("g"))))
def test_a_truth_that_names_a_python_file_never_runs_it(world, data, name):
    before = sorted(p.name for p in world.iterdir())
    res = runner.invoke(app, commands(world, data[0])[name])
    assert not (world / "SENTINEL").exists(), f"{name} ran the file a data file named"
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    assert "evil_sag" in lines[0] and "evil.py" in lines[0] and "--effects-file" in lines[0], lines[0]
    assert sorted(p.name for p in world.iterdir()) == before  # and nothing was written


def test_reading_a_run_back_never_runs_what_its_run_toml_names(world):
    """tube-report, compare-grid and design-grid read a RUN whose run.toml names the truth (and so,
    through it, the planted file): they read the RUN's samples and spec, never the truth's code."""
    for args in (["tube-report", str(world / "SIMRUN"), "--out", str(world / "t.parquet")],
                 ["compare-grid", str(world / "RUN"), "--model", str(world / "SIMRUN")]):
        res = runner.invoke(app, args)
        assert not (world / "SENTINEL").exists(), args
        assert res.exit_code in (0, 2) and "Traceback" not in res.output, res.output
    (world / "t.parquet").unlink(missing_ok=True)


def test_history_of_a_calibration_that_names_a_python_file_reads_only_the_table(world):
    cal = world / "cal.toml"
    cal.write_text(TRUTH)
    res = runner.invoke(app, ["diagnose", str(world / "data.csv"), "--save", str(cal)])
    # --save into it reads the old file as a table (its [fit] notes are kept), never its effects
    assert not (world / "SENTINEL").exists()
    res = runner.invoke(app, ["history", str(cal)])
    assert not (world / "SENTINEL").exists()
    assert res.exit_code in (0, 2) and "Traceback" not in res.output, res.output
