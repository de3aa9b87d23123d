"""A clone without the authors' data (../shared/data/giraf absent, as on a bare CI runner):
a command whose default input lives in that folder refuses in one line, exit 2, naming what
is missing and how to give it — no traceback, nothing written."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run(args, cwd: Path, **env):
    e = {**os.environ, **env}
    return subprocess.run([sys.executable, "-m", "longreach", *args], cwd=cwd, env=e, capture_output=True,
                          text=True, timeout=600)


def one_line(res, *words):
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_route_default_primitive_absent(tmp_path):
    absent = tmp_path / "no_giraf"
    res = run(["route", "--out", str(tmp_path / "ROUTE")], tmp_path, LONGREACH_GIRAF=str(absent))
    one_line(res, "CLIVE_TRAJ_SMOOTH.csv", "authors' data", str(absent), "is absent", "LONGREACH_GIRAF", "--primitive")
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no RUN begun


def test_shipped_mapping_whose_goals_are_absent(tmp_path):
    # the shipped mapping names the authors' goal squares relative to itself: beside a folder
    # without ../../shared they are missing, and import-trials says which and where it looked
    mapping = tmp_path / "a" / "b" / "giraf_grid.toml"
    mapping.parent.mkdir(parents=True)
    shutil.copy(ROOT / "experiments" / "giraf_grid.toml", mapping)
    log = tmp_path / "0722_length_24in_speed_2X_CONVERTED.csv"
    log.write_text("".join(f"{0.01 + 1e-4 * i:.6f},0.02,-0.27\n" for i in range(100)))
    res = run(["import-trials", str(log), "--mapping", str(mapping), "--out", str(tmp_path / "RUN")], tmp_path)
    one_line(res, str(mapping), "0722_OPTIMAL_SQUARE.csv", "not found", "relative to the mapping file")
    assert not (tmp_path / "RUN").exists()
