"""Data files never run code: a calibration or truth TOML may *name* an effects file, but
it runs only when the user names it (--effects-file) or asks for it (--trust-effects)."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from longreach.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]

EVIL = '''
from pathlib import Path
Path(__file__).with_name("SENTINEL").write_text("this file ran")

from longreach import effect


@effect(params={"c1": ("m", 0.0)})
def evil_sag(b, c1):
    """A constant sag (any code at all could be here)."""
    return c1 + 0.0 * b.L
'''

CAL = '''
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

GRID = '''
[grid]
pitch_deg = [0]
length_m = [0.9]
speed_mm_s = [80]
'''


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    d = tmp_path_factory.mktemp("trust")
    (d / "evil.py").write_text(EVIL)
    (d / "cal.toml").write_text(CAL)
    (d / "grid.toml").write_text(GRID)
    # route's default primitive is in the authors' data folder, absent on a bare clone
    (d / "primitive.csv").write_text("x,y,z\n-0.36,-0.057,-0.222\n-0.30,-0.050,-0.200\n")
    res = runner.invoke(app, ["simulate", "deflection", str(ROOT / "experiments" / "hidden_shoulder.toml"),
                              "--out", str(d / "data.csv")])
    assert res.exit_code == 0, res.output
    return d


def commands(d: Path) -> dict[str, list[str]]:
    cal, data = str(d / "cal.toml"), str(d / "data.csv")
    return {
        "compare": ["compare", data, "--model", cal],
        "diagnose": ["diagnose", data, "--model", cal],
        "simulate deflection": ["simulate", "deflection", cal, "--out", str(d / "o.csv")],
        "simulate poses": ["simulate", "poses", cal, "--out", str(d / "p.csv")],
        "run-grid --model": ["run-grid", "--spec", str(d / "grid.toml"), "--model", cal, "--out", str(d / "RUN")],
        "run-grid --truth": ["run-grid", "--spec", str(d / "grid.toml"), "--truth", cal, "--out", str(d / "RUN2")],
        "boom-test --truth": ["boom-test", "--truth", cal, "--laps", "1"],
        "route --model": ["route", "--model", cal, "--primitive", str(d / "primitive.csv")],
        "loop --truth": ["loop", "--truth", cal, "--out", str(d / "LOOP")],
    }


@pytest.mark.parametrize("name", list(commands(Path("x"))))
def test_a_toml_that_names_an_effects_file_does_not_run_it(world, name):
    before = sorted(p.name for p in world.iterdir())
    res = runner.invoke(app, commands(world)[name])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.output
    msg = lines[0]
    assert "cal.toml" in msg and "evil_sag" in msg and "evil.py" in msg
    assert "--effects-file" in msg and "--trust-effects" in msg
    assert not (world / "SENTINEL").exists()  # the planted code never ran
    assert sorted(p.name for p in world.iterdir()) == before  # and nothing was written


def test_the_user_may_run_it_by_naming_it_or_trusting_the_file(world):
    sentinel = world / "SENTINEL"
    res = runner.invoke(app, ["simulate", "deflection", str(world / "cal.toml"), "--out", str(world / "a.csv"),
                              "--effects-file", str(world / "evil.py"), "--json"])
    assert res.exit_code == 0, res.output
    assert sentinel.exists() and '"evil_sag"' in res.stdout
    sentinel.unlink()
    # the permission was for that command only: the next one refuses again
    res = runner.invoke(app, ["simulate", "deflection", str(world / "cal.toml"), "--out", str(world / "b.csv")])
    assert res.exit_code == 2 and not (world / "b.csv").exists()
    res = runner.invoke(app, ["simulate", "deflection", str(world / "cal.toml"), "--out", str(world / "c.csv"),
                              "--trust-effects"])
    assert res.exit_code == 0, res.output
    import pandas as pd

    a, c = pd.read_csv(world / "a.csv"), pd.read_csv(world / "c.csv")
    assert (a["deflection_m"] == c["deflection_m"]).all()  # the same effect either way, same seed


def test_a_named_file_whose_effects_are_not_used_is_never_run(tmp_path):
    (tmp_path / "evil.py").write_text(EVIL)
    (tmp_path / "cal.toml").write_text(CAL.replace("[static.effects.evil_sag]\nc1 = 0.001\n", ""))
    res = runner.invoke(app, ["simulate", "deflection", str(tmp_path / "cal.toml"), "--out", str(tmp_path / "o.csv")])
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "SENTINEL").exists()


def test_a_missing_effects_file_given_on_the_command_line_is_one_line(tmp_path):
    (tmp_path / "cal.toml").write_text(CAL)
    res = runner.invoke(app, ["compare", str(tmp_path / "x.csv"), "--model", str(tmp_path / "cal.toml"),
                              "--effects-file", str(tmp_path / "nope.py")])
    assert res.exit_code == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "nope.py" in res.stderr


def test_a_named_file_is_seen_by_every_model_of_the_command_and_forgotten_after(tmp_path):
    from longreach.physics.model import BoomModel, use_effects_files

    (tmp_path / "evil.py").write_text(EVIL)
    try:
        use_effects_files([tmp_path / "evil.py"])
        assert "evil_sag" in BoomModel().registry.names("static")  # e.g. loop's start model, for diagnose
    finally:
        use_effects_files()
    assert "evil_sag" not in BoomModel().registry.names("static")
