"""--resume reads the RUN's run.toml through its schema: a broken one is one line naming the
file and the key, exit 2, and nothing in the RUN is touched."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.errors import ConfigError
from longreach.experiments.grid import GridSpec, run_grid
from longreach.io import load_toml
from longreach.io.schema import validate

runner = CliRunner()
TINY = {"grid": {"pitch_deg": [0], "length_m": [0.6, 0.9], "speed_mm_s": [80]},
        "path": {"size_m": 0.04}, "trial": {"hold_s": 0.5}}


@pytest.fixture(scope="module")
def started(tmp_path_factory):
    d = tmp_path_factory.mktemp("runfile")
    run_grid(GridSpec.from_dict(TINY, "tiny"), d / "RUN", seed=2, limit=1)
    return d / "RUN"


def test_the_run_toml_a_run_writes_passes_its_schema(started):
    cfg = load_toml(started / "run.toml")
    assert validate("run", cfg, started / "run.toml") is cfg
    assert cfg["backend"] == "sim" and cfg["truth"] == {"path": "", "sha256": ""}  # the sim's file option
    assert "truth" not in cfg["backend_options"]


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace("seed = 2", 'seed = "two"'), r"run\.toml: .*seed.*whole number"),
    (lambda t: t.replace('backend = "sim"\n', ""), r"run\.toml: .*backend"),
    (lambda t: t.replace("seed = 2", "seed = 2\nsurprise = 3"), r"run\.toml: .*surprise"),
    (lambda t: t.replace("speed_mm_s = [\n    80", "speed_mm_s = [\n    -80"), r"run\.toml: .*speed_mm_s"),
])
def test_a_broken_run_toml_is_one_line(started, tmp_path, edit, match):
    import shutil

    run = tmp_path / "RUN"
    shutil.copytree(started, run)
    path = run / "run.toml"
    path.write_text(edit(path.read_text()))
    before = sorted((p.name, p.stat().st_size) for p in run.rglob("*"))
    with pytest.raises(ConfigError, match=match) as exc:
        run_grid(GridSpec.from_dict(TINY, "tiny"), run, seed=2, resume=True)
    assert "\n" not in str(exc.value)
    assert sorted((p.name, p.stat().st_size) for p in run.rglob("*")) == before  # nothing touched


def test_a_broken_run_toml_on_the_command_line(started, tmp_path):
    import shutil

    run = tmp_path / "RUN"
    shutil.copytree(started, run)
    (run / "run.toml").write_text((run / "run.toml").read_text().replace("seed = 2", "seed = 2.5"))
    spec = tmp_path / "grid.toml"
    spec.write_text('[grid]\npitch_deg = [0]\nlength_m = [0.6, 0.9]\nspeed_mm_s = [80]\n'
                    '[path]\nsize_m = 0.04\n[trial]\nhold_s = 0.5\n')
    res = runner.invoke(app, ["run-grid", "--spec", str(spec), "--out", str(run), "--seed", "2", "--resume"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "run.toml" in lines[0] and "seed" in lines[0], lines
