"""What the system refuses on the way — a full disk, a RUN folder another process filled while
this one wrote its own — is one line naming the path, exit 2, no traceback, and no output
(not even a temporary one) left behind."""

import errno
import os
from pathlib import Path

from typer.testing import CliRunner

from longreach.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]


def one_line(res, *words):
    assert res.exit_code == 2, (res.exit_code, res.output)
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.output, res.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    from longreach.io import files

    def full(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))

    monkeypatch.setattr(files.os, "replace", full)
    res = runner.invoke(app, ["simulate", "deflection", str(ROOT / "experiments" / "hidden_shoulder.toml"),
                              "--out", str(tmp_path / "d.csv")])
    one_line(res, "d.csv", "No space left on device")
    assert list(tmp_path.iterdir()) == []  # the temporary file went too


def test_a_run_folder_filled_meanwhile_is_one_line(tmp_path, monkeypatch):
    import numpy as np

    from longreach.experiments import trials
    from longreach.experiments.tube import square_path

    real = os.replace
    out = tmp_path / "R"

    def raced(src, dst):  # another process made R and wrote into it since the checks
        if Path(dst) == out:
            out.mkdir()
            (out / "theirs.txt").write_text("another process's file\n")
            raise OSError(errno.ENOTEMPTY, os.strerror(errno.ENOTEMPTY), str(src), None, str(dst))
        return real(src, dst)

    ref = square_path(0.1, [0, 0, 0], "xy", 200)
    np.savetxt(tmp_path / "goal.csv", ref, delimiter=",")
    (tmp_path / "m.toml").write_text('[speed_x]\nmm_s = { "2" = 17.0 }\n[[patterns]]\n'
                                     'pattern = "{day}_length_{length_in}in_speed_{speed_x}X_CONVERTED"\n'
                                     'pitch_deg = 0.0\nreference = "goal.csv"\n')
    log = tmp_path / "0722_length_24in_speed_2X_CONVERTED.csv"
    np.savetxt(log, ref[np.arange(600) % 200], delimiter=",")
    monkeypatch.setattr(trials.os, "replace", raced)
    res = runner.invoke(app, ["import-trials", str(log), "--mapping", str(tmp_path / "m.toml"), "--out", str(out)])
    one_line(res, "Directory not empty")
    assert sorted(p.name for p in out.iterdir()) == ["theirs.txt"]  # theirs, untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["R", "goal.csv", "m.toml", log.name])
