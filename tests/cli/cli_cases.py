"""What the bad-input suites share (test_bad_input, test_fuzz_commands): the placeholders'
files, a folder's snapshot, and the one check every refused command line must pass — exit 2,
one line on stderr naming the problem, no traceback, no warning, nothing written or touched.

``pre`` lists files made in the case's folder {T} before the run: ``REL`` (a user's file),
``REL=copy:SRC`` or ``REL=tree:SRC`` (a copy of a file or folder); they must survive untouched.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import warnings
from pathlib import Path

from typer.testing import CliRunner

from longreach.cli import app

ROOT = Path(__file__).resolve().parents[2]
X = ROOT / "experiments"
runner = CliRunner()
USER = "a user's file: keep me\n"

DEFL = "{G}/cantilever_deflection/deflection_test_040425.csv"
REC = "{G}/resonance_drop_impulse/boom_50cm_trial1.csv"
TRUTH = "{X}/hidden_shoulder.toml"
MAP = "{D}/RUN/error_map.parquet"
PROC = "{G}/grid/processed/0722_length_24in_speed_2X_CONVERTED.csv"
IMG = "{G}/camera_calibration/20250709_142646_253409.png"


def invoke(args):
    return runner.invoke(app, [str(a) for a in args])


def snapshot(folder: Path) -> dict:
    """Every entry below ``folder``: kind, size, mtime and content hash (a link is not followed)."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            st = p.lstat()
            out[str(p.relative_to(folder))] = (p.is_dir(), st.st_size, st.st_mtime_ns,
                                               None if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def prepare(T: Path, pre: list[str], subst: dict) -> None:
    for item in pre:
        rel, _, src = item.partition("=")
        p = T / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if src.startswith("copy:"):
            p.write_bytes(Path(src[5:].format(**subst)).read_bytes())
        elif src.startswith("tree:"):
            shutil.copytree(src[5:].format(**subst), p)
        else:
            p.write_text(USER)


def run_refused(argv, needle, pre, D, world, T) -> str:
    """Run one bad command line in {T} and check it is refused cleanly; the error line.
    ``world``: the data folder {G} and experiments folder {X} (the authors' or a synthetic
    stand-in, ``synthetic_giraf``)."""
    subst = {"D": str(D), "T": str(T), "G": str(world.G), "X": str(world.X)}
    if world.synthetic and argv[0] == "route" and "--primitive" not in argv:
        # route's default primitive is a file of the authors' folder: the stand-in's, named
        argv = [*argv, "--primitive", "{G}/cable_routing/CLIVE_TRAJ_SMOOTH.csv"]
    prepare(T, pre, subst)
    before_t, before_d = snapshot(T), snapshot(D)
    with warnings.catch_warnings(record=True) as caught:  # a warning would be more lines on a real stderr
        warnings.simplefilter("always")
        res = runner.invoke(app, [a.format(**subst) for a in argv])
    shown = [w for w in caught if not issubclass(w.category, (DeprecationWarning, PendingDeprecationWarning))]
    assert not shown, [str(w.message) for w in shown]
    err = res.stderr.strip()
    assert "Traceback" not in res.output and not (res.exception and not isinstance(res.exception, SystemExit)), \
        f"{res.exception!r}\n{res.output}"
    assert res.exit_code == 2, res.output
    assert len(err.splitlines()) == 1, err
    assert "error:" in err and needle in err, err
    assert snapshot(T) == before_t, "files written or touched in the case's folder"
    assert snapshot(D) == before_d, "a prepared input was changed"
    return err
