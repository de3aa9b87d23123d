"""An adversarial user at every command: files of the wrong kind, unit mix-ups, huge and
negative numbers, conflicting options, outputs that exist, sit under a file or in a folder
that cannot be written. Each ends the same way: exit 2, one line on stderr naming the
problem, no traceback, nothing written or touched (tests/cli/test_bad_input.py has the
first sweep; these are the cases it did not reach, most of them bugs when written).

Each case is a command line with placeholders: {D} a folder of prepared inputs (checked
unchanged after every case), {T} the case's own folder, {G} the authors' data, {X} the
repository's experiments/. ``pre`` makes a user's files in {T} first: ``NAME`` (a text
file), ``NAME=copy:SRC`` or ``NAME=tree:SRC`` (a copy of a file or a folder).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from longreach.cli import app

from cli_cases import DEFL, IMG, MAP, PROC, REC, TRUTH, X, invoke, run_refused


TINY = """[grid]
pitch_deg = [0]
length_m = [0.6]
speed_mm_s = [{speed}]
repetitions = 1
[path]
kind = "square"
size_m = 0.04
[trial]
hold_s = 0.2
"""




@pytest.fixture(scope="module")
def D(world, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("fuzz")
    proc = world.G / "grid" / "processed"
    files = [proc / f"0722_length_{L}in_speed_{s}X_CONVERTED.csv" for L in (24, 36) for s in (2, 4)]
    res = invoke(["import-trials", *files, "--mapping", world.X / "giraf_grid.toml", "--out", d / "RUN"])
    assert res.exit_code == 0, res.output
    assert invoke(["tube-report", d / "RUN"]).exit_code == 0
    assert invoke(["build-map", d / "RUN" / "tubes.parquet"]).exit_code == 0
    (d / "afile.txt").write_text("a file, not a folder\n")
    (d / "adir").mkdir()
    (d / "adir.toml").mkdir()
    png = world.G / "camera_calibration" / "20250709_142646_253409.png"
    for name in ("png.csv", "png.parquet", "png.toml"):
        shutil.copy(png, d / name)
    # deflection tables: the authors' file in SI, then bad in one way each
    raw = pd.read_csv(world.G / "cantilever_deflection" / "deflection_test_040425.csv")
    si = pd.DataFrame({"length_m": raw["Boom Extension (mm)"] / 1e3, "load_n": raw["Applied Force (N)"],
                       "deflection_m": raw["Deflection (mm)"] / 1e3})
    si.assign(pitch_rad=45.0).to_csv(d / "pitch_rad_in_deg.csv", index=False)
    si.assign(pitch_deg=1e6).to_csv(d / "pitch_huge.csv", index=False)
    si.assign(length_m=si["length_m"] * 1e3, deflection_m=si["deflection_m"] * 1e3).to_csv(d / "mm_as_m.csv",
                                                                                            index=False)
    (d / "dup_cols.csv").write_text("length_m,length_m,deflection_m\n0.5,0.5,0.001\n0.6,0.6,0.002\n0.7,0.7,0.003\n")
    text = (world.G / "cantilever_deflection" / "deflection_test_040425.csv").read_text()
    (d / "latin1.csv").write_bytes(text.replace("Deflection (mm)", "Deflection (mm) \u00e9").encode("latin-1"))
    (d / "utf16.csv").write_bytes(si.to_csv(index=False).encode("utf-16"))
    # converted trajectory logs (the mapping parses conditions from the name), each bad in one way
    log = (proc / "0722_length_24in_speed_2X_CONVERTED.csv").read_text().splitlines()
    conv = d / "conv"
    conv.mkdir()
    (conv / "0722_length_36in_speed_2X_CONVERTED.csv").write_text(
        "\n".join(",".join(f"{float(v) * 1e3:.6f}" for v in line.split(",")) for line in log) + "\n")  # mm
    (conv / "0722_length_48in_speed_2X_CONVERTED.csv").write_text("\n".join(log[:5] + ["inf,0,0"] + log[5:]) + "\n")
    (conv / "0722_length_60in_speed_2X_CONVERTED.csv").write_bytes(("\n".join(log[:50]) + "\ncaf\xe9,1,2\n")
                                                                    .encode("latin-1"))
    (d / "tiny.toml").write_text(TINY.format(speed=80))
    (d / "slow.toml").write_text(TINY.format(speed=0.05))  # m/s written as mm/s
    return d




MAPPING = "{X}/giraf_grid.toml"
GOAL = "{G}/grid/goals/0722_OPTIMAL_SQUARE.csv"
TWINS = "{X}/giraf_twin.toml,{X}/giraf_twin_ff.toml"
OWN_RUN_WITH_NOTES = ["R=tree:{D}/RUN", "R/notes.txt"]

# (id, command line, text the one error line must hold, files a user has in {T})
CASES = [
    # ---- unit mix-ups and values that do not fit their column
    ("ei-pitch-rad-in-degrees", ["calibrate-ei", "{D}/pitch_rad_in_deg.csv"], "look like degrees", []),
    ("ei-pitch-huge", ["calibrate-ei", "{D}/pitch_huge.csv"], "pitch_deg", []),
    ("cmp-pitch-huge", ["compare", "{D}/pitch_huge.csv"], "pitch_deg", []),
    ("ei-mm-as-m", ["calibrate-ei", "{D}/mm_as_m.csv"], "look like mm", []),
    ("vib-length-mm", ["fit-vibration", REC, "--length-m", "500"], "--length-m", []),
    ("vib-length-huge", ["fit-vibration", REC, "--length-m", "1e300"], "--length-m", []),
    ("tube-square-mm", ["tube-report", "{D}/RUN", "--square-m", "100", "--out", "{T}/t.parquet"], "--square-m", []),
    ("tube-square-huge", ["tube-report", "{D}/RUN", "--square-m", "1e300", "--out", "{T}/t.parquet"], "--square-m", []),
    ("tube-reference-of-deflections", ["tube-report", "{D}/RUN", "--reference", "{D}/mm_as_m.csv", "--out",
                                       "{T}/t.parquet"], "x,y,z", []),
    ("imp-log-in-mm", ["import-trials", "{D}/conv/0722_length_36in_speed_2X_CONVERTED.csv", "--mapping", MAPPING,
                       "--out", "{T}/R"], "look like mm", []),
    ("imp-log-inf", ["import-trials", "{D}/conv/0722_length_48in_speed_2X_CONVERTED.csv", "--mapping", MAPPING,
                     "--out", "{T}/R"], "infinite", []),
    ("grid-speed-in-m-s", ["run-grid", "--spec", "{D}/slow.toml", "--out", "{T}/R"], "mm/s", []),
    ("boom-speed-in-m-s", ["boom-test", "--speed-mm-s", "0.05"], "--speed-mm-s", []),
    ("loop-speed-in-m-s", ["loop", "--truth", TRUTH, "--out", "{T}/L", "--spec", "{D}/slow.toml"], "mm/s", []),
    ("dgrid-speed-in-m-s", ["design-grid", "{D}/RUN", "--between", TWINS, "--n", "2", "--speeds-mm-s", "0.01",
                            "--out", "{T}/plan.toml"], "--speeds-mm-s", []),
    ("vib-record-twice", ["fit-vibration", REC, REC, "--save", "{T}/v.toml"], "twice", []),
    ("pick-length-mm", ["pick-speed", "--map", MAP, "--max-error-mm", "10", "--pitch-deg", "0", "--length-m", "700"],
     "700", []),
    ("boom-length-mm", ["boom-test", "--length-m", "900"], "d3", []),
    # ---- files of the wrong kind, not UTF-8, a header naming a column twice
    ("ei-png-as-csv", ["calibrate-ei", "{D}/png.csv"], "png.csv", []),
    ("ei-png-as-parquet", ["calibrate-ei", "{D}/png.parquet"], "png.parquet", []),
    ("ei-latin1", ["calibrate-ei", "{D}/latin1.csv"], "latin1.csv", []),
    ("ei-utf16", ["calibrate-ei", "{D}/utf16.csv"], "utf16.csv", []),
    ("ei-column-twice", ["calibrate-ei", "{D}/dup_cols.csv"], "appears twice", []),
    ("design-column-twice", ["design", "{D}/dup_cols.csv", "--n", "3", "--out", "{T}/p.csv"], "appears twice", []),
    ("imp-log-latin1", ["import-trials", "{D}/conv/0722_length_60in_speed_2X_CONVERTED.csv", "--mapping", MAPPING,
                        "--out", "{T}/R"], "UTF-8", []),
    ("grid-spec-png", ["run-grid", "--out", "{T}/R", "--spec", "{D}/png.toml"], "png.toml", []),
    ("grid-truth-png", ["run-grid", "--out", "{T}/R", "--truth", "{D}/png.toml"], "png.toml", []),
    ("grid-spec-is-a-truth", ["run-grid", "--spec", TRUTH, "--out", "{T}/R"], "[static]", []),
    ("grid-robot-is-a-truth", ["run-grid", "--robot", TRUTH, "--spec", "{D}/tiny.toml", "--out", "{T}/R"],
     "[static]", []),
    ("imp-mapping-is-a-spec", ["import-trials", PROC, "--mapping", "{D}/tiny.toml", "--out", "{T}/R"], "[grid]", []),
    ("cgrid-model-png", ["compare-grid", "{D}/RUN", "--model", "{D}/png.csv"], "png.csv", []),
    ("cmaps-png", ["compare-maps", "{D}/png.parquet", MAP], "png.parquet", []),
    ("pick-hooks-png", ["pick-speed", "--map", MAP, "--max-error-mm", "10", "--hooks", "{D}/png.csv"], "png.csv", []),
    ("route-primitive-png", ["route", "--primitive", "{D}/png.csv", "--out", "{T}/R"], "png.csv", []),
    ("mp-plan-png", ["measure-poses", "--out", "{T}/p.csv", "--plan", "{D}/png.csv"], "png.csv", []),
    ("ei-effects-file-png", ["calibrate-ei", DEFL, "--effects-file", "{D}/png.csv"], "png.csv", []),
    # ---- huge, negative and impossible numbers
    ("simd-seed-negative", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--seed", "-1"], "--seed", []),
    ("simp-seed-negative", ["simulate", "poses", TRUTH, "--out", "{T}/s.csv", "--seed", "-1"], "--seed", []),
    ("route-seed-negative", ["route", "--seed", "-1", "--out", "{T}/R"], "--seed", []),
    ("mp-seed-negative", ["measure-poses", "--out", "{T}/p.csv", "--seed", "-1"], "--seed", []),
    ("grid-seed-negative", ["run-grid", "--spec", "{D}/tiny.toml", "--out", "{T}/R", "--seed", "-1"], "--seed", []),
    ("loop-seed-negative", ["loop", "--truth", TRUTH, "--out", "{T}/L", "--seed", "-1"], "--seed", []),
    ("cam-board-huge", ["calibrate-camera", IMG, "--board", "100000x100000"], "--board", []),
    ("mp-record-huge", ["measure-poses", "--out", "{T}/p.csv", "--record-s", "1e300"], "--record-s", []),
    ("mp-settle-huge", ["measure-poses", "--out", "{T}/p.csv", "--settle-timeout-s", "1e300"], "--settle-timeout-s",
     []),
    ("design-n-huge", ["design", DEFL, "--n", "1000000000000", "--out", "{T}/p.csv"], "--n", []),
    ("dgrid-n-huge", ["design-grid", "{D}/RUN", "--between", TWINS, "--n", "100000000000", "--out", "{T}/plan.toml"],
     "--n", []),
    ("cgrid-reps-huge", ["compare-grid", "{D}/RUN", "--reps", "1000000000"], "repetitions", []),
    ("boom-laps-huge", ["boom-test", "--laps", "100000000"], "laps", []),
    ("fitplant-max-iter-negative", ["fit-plant", "{D}/RUN", "--out", "{T}/t.toml", "--max-iter", "-5"], "--max-iter",
     []),
    # ---- conflicting or useless options
    ("tube-reference-and-square", ["tube-report", "{D}/RUN", "--reference", GOAL, "--square-m", "0.1", "--out",
                                   "{T}/t.parquet"], "--reference", []),
    ("tube-plot-condition-without-plot", ["tube-report", "{D}/RUN", "--plot-condition", "0,0.6,17", "--out",
                                          "{T}/t.parquet"], "--plot", []),
    ("tube-plot-pitch-without-plot", ["tube-report", "{D}/RUN", "--plot-pitch-deg", "0", "--out", "{T}/t.parquet"],
     "--plot", []),
    ("tube-center-without-square", ["tube-report", "{D}/RUN", "--center-m", "0,0,0", "--out", "{T}/t.parquet"],
     "--square-m", []),
    ("grid-option-twice", ["run-grid", "--spec", "{D}/tiny.toml", "--out", "{T}/R", "--option", "seed=1", "--option",
                           "seed=2"], "twice", []),
    ("grid-scheduler-no-port", ["run-grid", "--spec", "{D}/tiny.toml", "--out", "{T}/R", "--scheduler", "nowhere"],
     "nowhere", []),
    ("fitplant-scheduler-http", ["fit-plant", "{D}/RUN", "--out", "{T}/t.toml", "--scheduler", "http://nowhere"],
     "http://nowhere", []),
    ("design-limits-inverted", ["design", DEFL, "--n", "3", "--min-length-m", "1.5", "--max-length-m", "0.5", "--out",
                                "{T}/p.csv"], "--max-length-m", []),
    ("dgrid-one-rival", ["design-grid", "{D}/RUN", "--between", "{X}/giraf_twin.toml", "--n", "2", "--out",
                         "{T}/plan.toml"], "--between", []),
    ("dia-two-kinds-of-data", ["diagnose", DEFL, "{T}/poses.csv"], "cannot be combined",
     ["poses.csv=copy:{D}/poses.csv"]),
    # ---- outputs: under a file, a folder, a user's file (never replaced, checked before the work)
    ("fitplant-out-users-file", ["fit-plant", "{D}/RUN", "--out", "{T}/twin.toml"], "never replaced", ["twin.toml"]),
    ("fitplant-history-users-file", ["fit-plant", "{D}/RUN", "--out", "{T}/twin.toml"], "history",
     ["twin.history.parquet"]),
    ("fitplant-grid-spec-users-file", ["fit-plant", "{D}/RUN", "--out", "{T}/twin.toml", "--params",
                                       "controller.kp_task"], "twin_grid.toml", ["twin_grid.toml"]),
    ("fitplant-out-under-file", ["fit-plant", "{D}/RUN", "--out", "{D}/afile.txt/t.toml"], "afile.txt", []),
    ("fitplant-out-is-dir", ["fit-plant", "{D}/RUN", "--out", "{D}/adir.toml"], "folder", []),
    ("dia-write-effect-users-file", ["diagnose", DEFL, "--write-effect", "{T}/term.py"], "never replaced",
     ["term.py"]),
    ("dia-write-effect-under-file", ["diagnose", DEFL, "--write-effect", "{D}/afile.txt/term.py"], "afile.txt", []),
    ("imp-overwrite-own-run-holding-notes", ["import-trials", PROC, "--mapping", MAPPING, "--out", "{T}/R",
                                             "--overwrite"], "notes.txt", OWN_RUN_WITH_NOTES),
    ("route-overwrite-own-run-holding-notes", ["route", "--out", "{T}/R", "--overwrite"], "notes.txt",
     OWN_RUN_WITH_NOTES),
    ("dgrid-out-exists", ["design-grid", "{D}/RUN", "--between", TWINS, "--n", "2", "--out", "{T}/plan.toml"],
     "--overwrite", ["plan.toml"]),
    ("blossom-out-exists", ["fit-blossoming", "{G}/deployer_blossoming/boom_log_20250721_163320_noPID.csv", "--out",
                            "{T}/b.toml"], "--overwrite", ["b.toml"]),
    ("ei-save-users-toml", ["calibrate-ei", DEFL, "--save", "{T}/c.toml"], "c.toml", ["c.toml"]),
]


@pytest.fixture(scope="module")
def poses(D):
    assert invoke(["simulate", "poses", X / "hidden_shoulder.toml", "--out", D / "poses.csv"]).exit_code == 0


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_written(case, D, poses, world, tmp_path):
    _, argv, needle, pre = case
    T = tmp_path / "case"
    T.mkdir()
    run_refused(argv, needle, pre, D, world, T)


def test_overwrite_still_replaces_a_run_that_holds_only_its_own_files(D, world, tmp_path):
    """The other side of the refusal: a RUN with nothing of the user's in it is replaced."""
    out = tmp_path / "R"
    shutil.copytree(D / "RUN", out)  # trials, samples, references, tubes, error map: all the RUN's own
    res = invoke(["import-trials", world.G / "grid" / "processed" / "0722_length_24in_speed_2X_CONVERTED.csv",
                  "--mapping", world.X / "giraf_grid.toml", "--out", out, "--overwrite", "--json"])
    assert res.exit_code == 0, res.output
    assert not (out / "tubes.parquet").exists()  # the old RUN's derived tables went with it
    assert len(pd.read_parquet(out / "trials.parquet")) < len(pd.read_parquet(D / "RUN" / "trials.parquet"))


# ---- a folder that cannot be written --------------------------------------------------------------

WRITERS = [
    ("calibrate-ei --save", ["calibrate-ei", DEFL, "--save", "{R}/c.toml"], "--save"),
    ("calibrate-ei --plot", ["calibrate-ei", DEFL, "--plot", "{R}/figs"], "--plot"),
    ("fit-vibration --out", ["fit-vibration", REC, "--out", "{R}/f.csv"], "--out"),
    ("diagnose --save", ["diagnose", DEFL, "--save", "{R}/c.toml"], "--save"),
    ("diagnose --write-effect", ["diagnose", DEFL, "--write-effect", "{R}/term.py"], "--write-effect"),
    ("simulate deflection", ["simulate", "deflection", TRUTH, "--out", "{R}/s.csv"], "--out"),
    ("import-trials", ["import-trials", PROC, "--mapping", MAPPING, "--out", "{R}/RUN"], "--out"),
    ("tube-report --out", ["tube-report", "{D}/RUN", "--out", "{R}/t.parquet"], "--out"),
    # the table would be written first, then the figures fail: both are checked before the work
    ("tube-report --plot", ["tube-report", "{D}/RUN", "--out", "{T}/t.parquet", "--plot", "{R}/figs"], "--plot"),
    ("build-map", ["build-map", "{D}/RUN/tubes.parquet", "--out", "{R}/m.parquet"], "--out"),
    ("run-grid", ["run-grid", "--spec", "{D}/tiny.toml", "--out", "{R}/RUN"], "--out"),
    ("boom-test", ["boom-test", "--laps", "1", "--out", "{R}/b.parquet"], "--out"),
    ("route", ["route", "--out", "{R}/ROUTE"], "--out"),
    ("measure-poses", ["measure-poses", "--out", "{R}/p.csv"], "--out"),
    ("loop", ["loop", "--truth", TRUTH, "--out", "{R}/L"], "--out"),
    ("compare-grid", ["compare-grid", "{D}/RUN", "--out", "{R}/c.json"], "--out"),
    ("fit-plant", ["fit-plant", "{D}/RUN", "--out", "{R}/twin.toml"], "--out"),
    ("design-grid", ["design-grid", "{D}/RUN", "--between", TWINS, "--n", "2", "--out", "{R}/plan.toml"], "--out"),
]


@pytest.fixture
def locked(tmp_path):
    """A folder nobody may write: immutable for root (which permissions do not stop), 0500 else."""
    ro = tmp_path / "locked"
    ro.mkdir()
    if os.geteuid() == 0:
        if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(ro)], capture_output=True).returncode:
            pytest.skip("root, and the filesystem cannot make a folder immutable (chattr +i)")
        try:
            yield ro
        finally:
            subprocess.run(["chattr", "-i", str(ro)], capture_output=True)
    else:
        ro.chmod(0o500)
        try:
            yield ro
        finally:
            ro.chmod(0o700)


@pytest.mark.parametrize("case", WRITERS, ids=[c[0] for c in WRITERS])
def test_a_folder_that_cannot_be_written_is_refused_before_the_work(case, locked, D, world, tmp_path):
    _, argv, option = case
    T = tmp_path / "case"
    T.mkdir()
    argv = [a.replace("{R}", str(locked)) for a in argv]
    err = run_refused(argv, option, [], D, world, T)
    assert "cannot write" in err and str(locked) in err, err
    assert not any(locked.iterdir())


def test_the_suite_reaches_the_commands_that_write(D):
    import typer

    commands = set(typer.main.get_command(app).commands)
    covered = {c[1][0] for c in CASES} | {w[1][0] for w in WRITERS}
    # history, doctor, compare-maps, pick-speed write nothing; calibrate-camera needs 3 chessboard views
    assert commands - covered <= {"history", "doctor", "calibrate-camera", "compare", "compare-maps", "pick-speed",
                                  "simulate"}, sorted(commands - covered)
    assert len(CASES) >= 60 and np.all([len(c) == 4 for c in CASES])
