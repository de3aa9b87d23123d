"""Bad input to every command ends the same way: exit 2, one line on stderr naming the
file, row, column or option, no traceback, and nothing written or touched.

Each case is a command line with placeholders: {D} a folder of prepared files (good and
bad, shared by the module and checked unchanged after every case), {T} the case's own
empty folder, {G} the authors' data, {X} the repository's experiments/ folder. ``pre``
lists files made in {T} before the run (a user's files: they must survive untouched).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cli_cases import DEFL, IMG, MAP, PROC, REC, TRUTH, invoke, run_refused





@pytest.fixture(scope="module")
def D(world, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("inputs")
    proc = world.G / "grid" / "processed"
    files = [proc / f"0722_length_{L}in_speed_{s}X_CONVERTED.csv" for L in (24, 36) for s in (2, 4)]
    res = invoke(["import-trials", *files, "--mapping", world.X / "giraf_grid.toml", "--out", d / "RUN", "--json"])
    assert res.exit_code == 0, res.output
    assert invoke(["tube-report", d / "RUN", "--json"]).exit_code == 0
    assert invoke(["build-map", d / "RUN" / "tubes.parquet", "--json"]).exit_code == 0
    # a RUN whose samples file is cut short (a copy interrupted, a full disk)
    shutil.copytree(d / "RUN", d / "RUNTRUNC")
    sample = sorted((d / "RUNTRUNC" / "samples").glob("*.parquet"))[0]
    sample.write_bytes(sample.read_bytes()[:300])
    (d / "RUNEMPTY").mkdir()
    # a measured run without the conditions a truth needs; two runs of different robots (run.toml)
    shutil.copytree(d / "RUN", d / "RUNNOSPEED")
    tr = pd.read_parquet(d / "RUNNOSPEED" / "trials.parquet")
    tr.loc[1, "speed_mm_s"] = np.nan
    tr.to_parquet(d / "RUNNOSPEED" / "trials.parquet")
    for n in (1, 2):
        shutil.copytree(d / "RUN", d / f"RUNROBOT{n}")
        (d / f"RUNROBOT{n}" / "run.toml").write_text(f'[robot]\npath = "robot{n}.toml"\nsha256 = "{n:064d}"\n')
    (d / "ramp_boom.csv").write_text("timestamp,d3_pos,d3_real\n" + "".join(f"{0.02 * i},{0.01 * i},{0.01 * i}\n"
                                                                            for i in range(50)))
    (d / "adir").mkdir()
    (d / "adir.csv").mkdir()
    (d / "adir.parquet").mkdir()
    (d / "adir.toml").mkdir()
    (d / "afile.txt").write_text("a file, not a folder\n")
    (d / "empty.csv").write_bytes(b"")
    (d / "header.csv").write_text("Boom Extension (mm),Applied Force (N),Endpoint Height (mm),Deflection (mm)\n")
    (d / "binary.csv").write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8)))
    (d / "text.csv").write_text("this is a letter, not a table\nDear colleague\n\x00\x01\n")
    (d / "text.png").write_text("not an image\n")
    (d / "truncated.parquet").write_bytes((d / "RUN" / "tubes.parquet").read_bytes()[:200])
    defl = pd.read_csv(world.G / "cantilever_deflection" / "deflection_test_040425.csv")
    bad = defl.copy()
    bad.iloc[5, 3] = np.nan
    bad.to_csv(d / "nan_defl.csv", index=False)
    defl.rename(columns={"Boom Extension (mm)": "Boom Extension (furlong)"}).to_csv(d / "units_defl.csv", index=False)
    defl.drop(columns=["Deflection (mm)"]).to_csv(d / "missing_defl.csv", index=False)
    grid = pd.read_csv(world.X / "giraf_published_errors.csv")
    neg = grid.copy()
    neg.loc[7, "e_mm"] = -2.0
    neg.to_csv(d / "neg_tubes.csv", index=False)
    nan = grid.copy()
    nan.loc[3, "e_mm"] = np.nan
    nan.to_csv(d / "nan_tubes.csv", index=False)
    grid.drop(index=[4]).to_csv(d / "gap_tubes.csv", index=False)
    grid.drop(columns=["e_mm"]).to_csv(d / "noe_tubes.csv", index=False)
    grid.to_csv(d / "tubes.csv", index=False)
    (d / "hooks_bad.csv").write_text("hook,pitch_deg,length_m\n1,abc,1.2\n")
    spec = (world.X / "grid_375.toml").read_text()
    (d / "fast_grid.toml").write_text(re.sub(r"(?m)^speed_mm_s = \[[^\]]*\]", "speed_mm_s = [17.0, 1e9]", spec))
    assert "1e9" in (d / "fast_grid.toml").read_text()
    truth = (world.X / "hidden_shoulder.toml").read_text()
    (d / "negEI.toml").write_text(truth.replace("EI = 107.554", "EI = -107.554").replace("EI = 108.78", "EI = -108.78"))
    assert invoke(["simulate", "poses", world.X / "hidden_shoulder.toml", "--out", d / "poses.csv"]).exit_code == 0
    # plans (longreach design --out): deflection conditions and poses, each bad in one way
    (d / "plan_empty.csv").write_text("length_m,load_n,pitch_deg\n")
    (d / "plan_dup.csv").write_text("length_m,load_n,pitch_deg\n0.5,2,0\n1.0,2,0\n0.5,2,0\n")
    (d / "plan_long.csv").write_text("length_m,load_n,pitch_deg\n0.5,2,0\n9.0,2,0\n")
    (d / "plan_cols.csv").write_text("boom_m,force_n\n0.5,2\n")
    joints = "pose_id,theta1_rad,theta2_rad,d3_m,theta4_rad,theta5_rad,theta6_rad,load_n\n"
    (d / "pplan_empty.csv").write_text(joints)
    (d / "pplan_dup.csv").write_text(joints + "0,0,0.5,1.2,0,0,0,2\n1,0,0.5,1.2,0,0,0,2\n")
    (d / "pplan_out.csv").write_text(joints + "0,0,0.5,1.2,0,0,0,2\n1,0,2.5,1.2,0,0,0,2\n")
    (d / "pplan_cols.csv").write_text("pose_id,theta2_rad,load_n\n0,0.5,2\n")
    return d





# (id, command line, text the error line must name, files a user has in {T})
CASES = [
    # ---- calibrate-ei
    ("ei-missing", ["calibrate-ei", "{T}/nope.csv"], "nope.csv", []),
    ("ei-empty", ["calibrate-ei", "{D}/empty.csv"], "empty.csv", []),
    ("ei-header-only", ["calibrate-ei", "{D}/header.csv"], "header.csv", []),
    ("ei-binary", ["calibrate-ei", "{D}/binary.csv"], "binary.csv", []),
    ("ei-text", ["calibrate-ei", "{D}/text.csv"], "text.csv", []),
    ("ei-nan", ["calibrate-ei", "{D}/nan_defl.csv"], "row", []),
    ("ei-units", ["calibrate-ei", "{D}/units_defl.csv"], "furlong", []),
    ("ei-missing-column", ["calibrate-ei", "{D}/missing_defl.csv"], "deflection_m", []),
    ("ei-data-is-dir", ["calibrate-ei", "{D}/adir"], "adir", []),
    ("ei-truncated-parquet", ["calibrate-ei", "{D}/truncated.parquet"], "truncated.parquet", []),
    ("ei-tip-nan", ["calibrate-ei", DEFL, "--tip-mass-kg", "nan"], "--tip-mass-kg", []),
    ("ei-tip-neg", ["calibrate-ei", DEFL, "--tip-mass-kg", "-1"], "--tip-mass-kg", []),
    ("ei-tip-inf", ["calibrate-ei", DEFL, "--tip-mass-kg", "inf"], "--tip-mass-kg", []),
    ("ei-rho-zero", ["calibrate-ei", DEFL, "--rho-kg-m", "0"], "--rho-kg-m", []),
    ("ei-rho-nan", ["calibrate-ei", DEFL, "--rho-kg-m", "nan"], "--rho-kg-m", []),
    ("ei-effect-unknown", ["calibrate-ei", DEFL, "--effects", "nosuch_effect"], "nosuch_effect", []),
    ("ei-plot-is-file", ["calibrate-ei", DEFL, "--plot", "{D}/afile.txt"], "--plot", []),
    ("ei-save-not-toml", ["calibrate-ei", DEFL, "--save", "{T}/cal.txt"], "--save", []),
    ("ei-save-is-dir", ["calibrate-ei", DEFL, "--save", "{D}/adir.toml"], "--save", []),
    ("ei-robot-missing", ["calibrate-ei", DEFL, "--robot", "{T}/nope.toml"], "nope.toml", []),
    # ---- fit-vibration
    ("vib-missing", ["fit-vibration", "{T}/nope.csv"], "nope.csv", []),
    ("vib-empty", ["fit-vibration", "{D}/empty.csv"], "empty.csv", []),
    ("vib-binary", ["fit-vibration", "{D}/binary.csv"], "binary.csv", []),
    ("vib-header-only", ["fit-vibration", "{D}/header.csv"], "header.csv", []),
    ("vib-window-word", ["fit-vibration", REC, "--window", "sometimes"], "--window", []),
    ("vib-window-nan", ["fit-vibration", REC, "--window", "nan:5"], "--window", []),
    ("vib-window-backwards", ["fit-vibration", REC, "--window", "5:1"], "--window", []),
    ("vib-tip-nan", ["fit-vibration", REC, "--tip-mass-kg", "nan"], "--tip-mass-kg", []),
    ("vib-rho-neg", ["fit-vibration", REC, "--rho-kg-m", "-0.1"], "--rho-kg-m", []),
    ("vib-length-neg", ["fit-vibration", REC, "--length-m", "-1"], "--length-m", []),
    ("vib-length-inf", ["fit-vibration", REC, "--length-m", "inf"], "--length-m", []),
    ("vib-out-suffix", ["fit-vibration", REC, "--out", "{T}/f.txt"], "--out", []),
    ("vib-out-exists", ["fit-vibration", REC, "--out", "{T}/precious.csv"], "--overwrite", ["precious.csv"]),
    ("vib-out-is-dir", ["fit-vibration", REC, "--out", "{D}/adir.csv"], "--out", []),
    ("vib-plot-is-file", ["fit-vibration", REC, "--plot", "{D}/afile.txt"], "--plot", []),
    ("vib-save-not-toml", ["fit-vibration", REC, "--save", "{T}/cal.txt"], "--save", []),
    # ---- calibrate-camera
    ("cam-missing", ["calibrate-camera", "{T}/nope.png"], "nope.png", []),
    ("cam-square-zero", ["calibrate-camera", IMG, "--square-mm", "0"], "--square-mm", []),
    ("cam-square-nan", ["calibrate-camera", IMG, "--square-mm", "nan"], "--square-mm", []),
    ("cam-board", ["calibrate-camera", IMG, "--board", "8"], "--board", []),
    ("cam-save-not-toml", ["calibrate-camera", IMG, "--save", "{T}/cam.txt"], "--save", []),
    ("cam-not-image", ["calibrate-camera", "{D}/text.png"], "text.png", []),
    ("cam-save-is-dir", ["calibrate-camera", IMG, "--save", "{D}/adir.toml"], "--save", []),
    ("cam-save-unreadable", ["calibrate-camera", IMG, "--save", "{T}/precious.toml"], "precious.toml",
     ["precious.toml"]),
    ("dia-save-unreadable", ["diagnose", DEFL, "--save", "{T}/precious.toml"], "precious.toml", ["precious.toml"]),
    # ---- compare
    ("cmp-missing", ["compare", "{T}/nope.csv"], "nope.csv", []),
    ("cmp-empty", ["compare", "{D}/empty.csv"], "empty.csv", []),
    ("cmp-binary", ["compare", "{D}/binary.csv"], "binary.csv", []),
    ("cmp-nan", ["compare", "{D}/nan_defl.csv"], "row", []),
    ("cmp-model-missing", ["compare", DEFL, "--model", "{T}/nope.toml"], "--model", []),
    ("cmp-tip-nan", ["compare", DEFL, "--tip-mass-kg", "nan"], "--tip-mass-kg", []),
    ("cmp-rho-zero", ["compare", DEFL, "--rho-kg-m", "0"], "--rho-kg-m", []),
    ("cmp-plot-is-file", ["compare", DEFL, "--plot", "{D}/afile.txt"], "--plot", []),
    ("cmp-plot-under-file", ["compare", DEFL, "--plot", "{D}/afile.txt/figs"], "--plot", []),
    # ---- diagnose
    ("dia-missing", ["diagnose", "{T}/nope.csv"], "nope.csv", []),
    ("dia-binary", ["diagnose", "{D}/binary.csv"], "binary.csv", []),
    ("dia-folds", ["diagnose", DEFL, "--folds", "1"], "--folds", []),
    ("dia-bic-nan", ["diagnose", DEFL, "--min-delta-bic", "nan"], "--min-delta-bic", []),
    ("dia-model-missing", ["diagnose", DEFL, "--model", "{T}/nope.toml"], "--model", []),
    ("dia-save-not-toml", ["diagnose", DEFL, "--save", "{T}/cal.txt"], "--save", []),
    ("dia-save-is-dir", ["diagnose", DEFL, "--save", "{D}/adir.toml"], "--save", []),
    ("dia-tip-inf", ["diagnose", DEFL, "--tip-mass-kg", "inf"], "--tip-mass-kg", []),
    ("dia-candidate-unknown", ["diagnose", DEFL, "--candidates", "nosuch_effect"], "nosuch_effect", []),
    ("dia-plot-is-file", ["diagnose", DEFL, "--plot", "{D}/afile.txt"], "--plot", []),
    ("dia-poses-truncated", ["diagnose", "{D}/truncated.parquet"], "truncated.parquet", []),
    # ---- history
    ("hist-missing", ["history", "{T}/nope.toml"], "nope.toml", []),
    ("hist-none", ["history", "{T}/precious.toml"], "precious.toml", ["precious.toml"]),
    # ---- loop
    ("loop-truth-missing", ["loop", "--truth", "{T}/nope.toml", "--out", "{T}/L"], "nope.toml", []),
    ("loop-out-is-file", ["loop", "--truth", TRUTH, "--out", "{D}/afile.txt"], "--out", []),
    ("loop-out-not-empty", ["loop", "--truth", TRUTH, "--out", "{T}/L"], "--out", ["L/precious.txt"]),
    ("loop-workers-zero", ["loop", "--truth", TRUTH, "--out", "{T}/L", "--workers", "0"], "--workers", []),
    ("loop-noise-neg", ["loop", "--truth", TRUTH, "--out", "{T}/L", "--noise-mm", "-1"], "--noise-mm", []),
    ("loop-spec-missing", ["loop", "--truth", TRUTH, "--out", "{T}/L", "--spec", "{T}/nope.toml"], "nope.toml", []),
    ("loop-model-missing", ["loop", "--truth", TRUTH, "--out", "{T}/L", "--model", "{T}/nope.toml"], "--model", []),
    # ---- import-trials
    ("imp-missing", ["import-trials", "{T}/nope.csv", "--mapping", "{X}/giraf_grid.toml", "--out", "{T}/R"],
     "nope.csv", []),
    ("imp-empty", ["import-trials", "{D}/empty.csv", "--mapping", "{X}/giraf_grid.toml", "--out", "{T}/R"],
     "empty.csv", []),
    ("imp-binary", ["import-trials", "{D}/binary.csv", "--mapping", "{X}/giraf_grid.toml", "--out", "{T}/R"],
     "binary.csv", []),
    ("imp-text", ["import-trials", "{D}/text.csv", "--mapping", "{X}/giraf_grid.toml", "--out", "{T}/R"],
     "text.csv", []),
    ("imp-mapping-missing", ["import-trials", PROC, "--mapping", "{T}/nope.toml", "--out", "{T}/R"], "nope.toml", []),
    ("imp-out-is-file", ["import-trials", PROC, "--mapping", "{X}/giraf_grid.toml", "--out", "{D}/afile.txt"],
     "--out", []),
    ("imp-format", ["import-trials", PROC, "--mapping", "{X}/giraf_grid.toml", "--out", "{T}/R", "--format", "xls"],
     "--format", []),
    ("imp-min-points", ["import-trials", PROC, "--mapping", "{X}/giraf_grid.toml", "--out", "{T}/R",
                        "--min-points", "0"], "--min-points", []),
    ("imp-out-not-empty", ["import-trials", PROC, "--mapping", "{X}/giraf_grid.toml", "--out", "{T}/R"], "R",
     ["R/precious.txt"]),
    # ---- tube-report
    ("tube-missing", ["tube-report", "{T}/nope"], "nope", []),
    ("tube-run-is-file", ["tube-report", "{D}/afile.txt"], "afile.txt", []),
    ("tube-run-empty", ["tube-report", "{D}/RUNEMPTY"], "RUNEMPTY", []),
    ("tube-truncated-sample", ["tube-report", "{D}/RUNTRUNC", "--out", "{T}/t.parquet"], "RUNTRUNC", []),
    ("tube-metric", ["tube-report", "{D}/RUN", "--metric", "rms", "--out", "{T}/t.parquet"], "--metric", []),
    ("tube-plane", ["tube-report", "{D}/RUN", "--square-m", "0.1", "--plane", "ab", "--out", "{T}/t.parquet"],
     "--plane", []),
    ("tube-align", ["tube-report", "{D}/RUN", "--align", "best", "--out", "{T}/t.parquet"], "--align", []),
    ("tube-square-zero", ["tube-report", "{D}/RUN", "--square-m", "0", "--out", "{T}/t.parquet"], "--square-m", []),
    ("tube-square-nan", ["tube-report", "{D}/RUN", "--square-m", "nan", "--out", "{T}/t.parquet"], "--square-m", []),
    ("tube-square-neg", ["tube-report", "{D}/RUN", "--square-m", "-0.1", "--out", "{T}/t.parquet"], "--square-m", []),
    ("tube-center-two", ["tube-report", "{D}/RUN", "--square-m", "0.1", "--center-m", "1,2", "--out",
                         "{T}/t.parquet"], "--center-m", []),
    ("tube-center-nan", ["tube-report", "{D}/RUN", "--square-m", "0.1", "--center-m", "nan,0,0", "--out",
                         "{T}/t.parquet"], "--center-m", []),
    ("tube-out-exists", ["tube-report", "{D}/RUN", "--out", "{T}/precious.parquet"], "--overwrite",
     ["precious.parquet"]),
    ("tube-out-is-dir", ["tube-report", "{D}/RUN", "--out", "{D}/adir.parquet"], "--out", []),
    ("tube-out-under-file", ["tube-report", "{D}/RUN", "--out", "{D}/afile.txt/t.parquet"], "--out", []),
    ("tube-out-suffix", ["tube-report", "{D}/RUN", "--out", "{T}/t.csv"], "--out", []),
    ("tube-min-points", ["tube-report", "{D}/RUN", "--min-points", "0", "--out", "{T}/t.parquet"], "--min-points", []),
    ("tube-min-points-type", ["tube-report", "{D}/RUN", "--min-points", "many"], "--min-points", []),
    ("tube-reference-missing", ["tube-report", "{D}/RUN", "--reference", "{T}/nope.csv", "--out", "{T}/t.parquet"],
     "--reference", []),
    ("tube-reference-empty", ["tube-report", "{D}/RUN", "--reference", "{D}/empty.csv", "--out", "{T}/t.parquet"],
     "empty.csv", []),
    ("tube-plot-is-file", ["tube-report", "{D}/RUN", "--plot", "{D}/afile.txt", "--out", "{T}/t.parquet"],
     "--plot", []),
    ("tube-plot-condition", ["tube-report", "{D}/RUN", "--plot", "{T}/figs", "--plot-condition", "0,0.6",
                             "--out", "{T}/t.parquet"], "--plot-condition", []),
    ("tube-plot-pitch-nan", ["tube-report", "{D}/RUN", "--plot", "{T}/figs", "--plot-pitch-deg", "nan",
                             "--out", "{T}/t.parquet"], "--plot-pitch-deg", []),
    ("tube-default-out-users", ["tube-report", "{T}/R"], "--overwrite",
     ["R/trials.parquet=copy:{D}/RUN/trials.parquet", "R/tubes.parquet"]),
    # ---- build-map
    ("map-missing", ["build-map", "{T}/nope.parquet"], "nope.parquet", []),
    ("map-empty", ["build-map", "{D}/empty.csv", "--out", "{T}/m.parquet"], "empty.csv", []),
    ("map-binary", ["build-map", "{D}/binary.csv", "--out", "{T}/m.parquet"], "binary.csv", []),
    ("map-truncated", ["build-map", "{D}/truncated.parquet", "--out", "{T}/m.parquet"], "truncated.parquet", []),
    ("map-negative-e", ["build-map", "{D}/neg_tubes.csv", "--out", "{T}/m.parquet"], "negative", []),
    ("map-nan-e", ["build-map", "{D}/nan_tubes.csv", "--out", "{T}/m.parquet"], "nan_tubes.csv", []),
    ("map-gap", ["build-map", "{D}/gap_tubes.csv", "--out", "{T}/m.parquet"], "grid", []),
    ("map-no-e", ["build-map", "{D}/noe_tubes.csv", "--out", "{T}/m.parquet"], "e_m", []),
    ("map-out-exists", ["build-map", "{D}/tubes.csv", "--out", "{T}/precious.parquet"], "--overwrite",
     ["precious.parquet"]),
    ("map-out-is-dir", ["build-map", "{D}/tubes.csv", "--out", "{D}/adir.parquet"], "--out", []),
    ("map-out-suffix", ["build-map", "{D}/tubes.csv", "--out", "{T}/m.csv"], "--out", []),
    ("map-default-out-users", ["build-map", "{T}/tubes.csv"], "--overwrite",
     ["tubes.csv=copy:{D}/tubes.csv", "error_map.parquet"]),
    ("map-speed-neg", ["build-map", "{D}/tubes.csv", "--out", "{T}/m.parquet", "--speed-mm-s", "-5"],
     "--speed-mm-s", []),
    ("map-speed-nan", ["build-map", "{D}/tubes.csv", "--out", "{T}/m.parquet", "--speed-mm-s", "nan"],
     "--speed-mm-s", []),
    ("map-slice-speeds", ["build-map", "{D}/tubes.csv", "--out", "{T}/m.parquet", "--slice-speeds", "a,b"],
     "--slice-speeds", []),
    ("map-at-two", ["build-map", "{D}/tubes.csv", "--out", "{T}/m.parquet", "--at", "0,0.6"], "--at", []),
    ("map-at-outside", ["build-map", "{D}/tubes.csv", "--out", "{T}/m.parquet", "--at", "0,0.6,500"],
     "--extrapolate", []),
    ("map-at-nan", ["build-map", "{D}/tubes.csv", "--out", "{T}/m.parquet", "--at", "0,nan,50"], "--at", []),
    ("map-hooks-missing", ["build-map", "{D}/tubes.csv", "--out", "{T}/m.parquet", "--hooks", "{T}/nope.csv"],
     "--hooks", []),
    ("map-plot-is-file", ["build-map", "{D}/tubes.csv", "--out", "{T}/m.parquet", "--plot", "{D}/afile.txt"],
     "--plot", []),
    # ---- pick-speed
    ("pick-map-missing", ["pick-speed", "--map", "{T}/nope.parquet", "--max-error-mm", "10", "--pitch-deg", "0",
                          "--length-m", "0.7"], "nope.parquet", []),
    ("pick-map-binary", ["pick-speed", "--map", "{D}/binary.csv", "--max-error-mm", "10", "--pitch-deg", "0",
                         "--length-m", "0.7"], "binary.csv", []),
    ("pick-map-truncated", ["pick-speed", "--map", "{D}/truncated.parquet", "--max-error-mm", "10",
                            "--pitch-deg", "0", "--length-m", "0.7"], "truncated.parquet", []),
    ("pick-ebar-zero", ["pick-speed", "--map", MAP, "--max-error-mm", "0", "--pitch-deg", "0", "--length-m", "0.7"],
     "--max-error-mm", []),
    ("pick-ebar-nan", ["pick-speed", "--map", MAP, "--max-error-mm", "nan", "--pitch-deg", "0", "--length-m", "0.7"],
     "--max-error-mm", []),
    ("pick-ebar-neg", ["pick-speed", "--map", MAP, "--max-error-mm", "-3", "--pitch-deg", "0", "--length-m", "0.7"],
     "--max-error-mm", []),
    ("pick-pitch-nan", ["pick-speed", "--map", MAP, "--max-error-mm", "10", "--pitch-deg", "nan", "--length-m", "0.7"],
     "--pitch-deg", []),
    ("pick-length-neg", ["pick-speed", "--map", MAP, "--max-error-mm", "10", "--pitch-deg", "0", "--length-m", "-1"],
     "--length-m", []),
    ("pick-no-config", ["pick-speed", "--map", MAP, "--max-error-mm", "10"], "--pitch-deg", []),
    ("pick-outside", ["pick-speed", "--map", MAP, "--max-error-mm", "10", "--pitch-deg", "45", "--length-m", "0.7"],
     "--extrapolate", []),
    ("pick-hooks-missing", ["pick-speed", "--map", MAP, "--max-error-mm", "10", "--hooks", "{T}/nope.csv"],
     "--hooks", []),
    ("pick-hooks-bad", ["pick-speed", "--map", MAP, "--max-error-mm", "10", "--hooks", "{D}/hooks_bad.csv"],
     "hooks_bad.csv", []),
    ("pick-ebar-type", ["pick-speed", "--map", MAP, "--max-error-mm", "ten"], "--max-error-mm", []),
    # ---- design
    ("design-data-missing", ["design", "{T}/nope.csv", "--n", "4", "--out", "{T}/plan.csv"], "nope.csv", []),
    ("design-n-zero", ["design", "{G}/cantilever_deflection/deflection_test_040425.csv", "--n", "0",
                       "--out", "{T}/plan.csv"], "--n", []),
    ("design-between-unknown", ["design", "{G}/cantilever_deflection/deflection_test_040425.csv", "--n", "4",
                                "--between", "shear,warp_drive", "--out", "{T}/plan.csv"], "warp_drive", []),
    ("design-out-is-dir", ["design", "{G}/cantilever_deflection/deflection_test_040425.csv", "--n", "4",
                           "--out", "{D}/adir.csv"], "--out", []),
    ("design-out-exists", ["design", "{G}/cantilever_deflection/deflection_test_040425.csv", "--n", "4",
                           "--out", "{T}/plan.csv"], "--overwrite", ["plan.csv"]),
    ("design-a-plan-as-data", ["design", "{D}/plan_dup.csv", "--n", "4", "--out", "{T}/plan.csv"], "plan_dup.csv",
     []),
    ("design-moment-zero", ["design", "{G}/cantilever_deflection/deflection_test_040425.csv", "--n", "4",
                            "--max-moment-nm", "0", "--out", "{T}/plan.csv"], "--max-moment-nm", []),
    ("design-poses-length", ["design", "{D}/poses.csv", "--n", "4", "--min-length-m", "0.5", "--out",
                             "{T}/plan.csv"], "--min-length-m", []),
    # ---- design-grid (the plan's own checks: tests/analysis/test_design_grid.py)
    ("design-grid-run-missing", ["design-grid", "{T}/NORUN", "--between", "a.toml,b.toml", "--n", "2", "--out",
                                 "{T}/plan.toml"], "NORUN", []),
    ("design-grid-n-zero", ["design-grid", "{T}/NORUN", "--between", "a.toml,b.toml", "--n", "0", "--out",
                            "{T}/plan.toml"], "--n", []),
    ("design-grid-out-csv", ["design-grid", "{T}/NORUN", "--between", "a.toml,b.toml", "--n", "2", "--out",
                             "{T}/plan.csv"], "--out", []),
    # ---- bad plans: simulate --at, measure-poses --plan
    ("simd-at-empty", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--at", "{D}/plan_empty.csv"],
     "plan_empty.csv", []),
    ("simd-at-dup", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--at", "{D}/plan_dup.csv"],
     "row 4 repeats", []),
    ("simd-at-outside", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--at", "{D}/plan_long.csv"],
     "length_m", []),
    ("simd-at-columns", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--at", "{D}/plan_cols.csv"],
     "length_m", []),
    ("simd-at-and-design", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--at", "{D}/plan_dup.csv",
                            "--design", "{D}/plan_dup.csv"], "--at", []),
    ("simv-at-dup", ["simulate", "vibration", TRUTH, "--out", "{T}/s.csv", "--at", "{D}/plan_dup.csv"],
     "repeats", []),
    ("simv-at-outside", ["simulate", "vibration", TRUTH, "--out", "{T}/s.csv", "--at", "{D}/plan_long.csv"],
     "length_m", []),
    ("simp-at-dup", ["simulate", "poses", TRUTH, "--out", "{T}/s.csv", "--at", "{D}/pplan_dup.csv"], "repeats", []),
    ("simp-at-outside", ["simulate", "poses", TRUTH, "--out", "{T}/s.csv", "--at", "{D}/pplan_out.csv"],
     "theta2_rad", []),
    ("simp-at-toml", ["simulate", "poses", TRUTH, "--out", "{T}/s.csv", "--at", TRUTH], "a pose plan is a table", []),
    ("mp-plan-missing", ["measure-poses", "--out", "{T}/p.csv", "--plan", "{T}/nope.csv"], "--plan", []),
    ("mp-plan-empty", ["measure-poses", "--out", "{T}/p.csv", "--plan", "{D}/pplan_empty.csv"], "pplan_empty.csv",
     []),
    ("mp-plan-dup", ["measure-poses", "--out", "{T}/p.csv", "--plan", "{D}/pplan_dup.csv"], "repeats", []),
    ("mp-plan-outside", ["measure-poses", "--out", "{T}/p.csv", "--plan", "{D}/pplan_out.csv"], "theta2_rad", []),
    ("mp-plan-columns", ["measure-poses", "--out", "{T}/p.csv", "--plan", "{D}/pplan_cols.csv"], "theta1", []),
    ("mp-plan-and-design", ["measure-poses", "--out", "{T}/p.csv", "--plan", "{D}/pplan_dup.csv", "--design",
                            "{D}/pplan_dup.csv"], "--plan", []),
    # ---- compare-grid
    ("cgrid-missing", ["compare-grid", "{T}/nope"], "nope", []),
    ("cgrid-not-a-run", ["compare-grid", "{D}/RUNEMPTY"], "RUNEMPTY", []),
    ("cgrid-model-missing", ["compare-grid", "{D}/RUN", "--model", "{T}/nope.toml"], "nope.toml", []),
    ("cgrid-reps-zero", ["compare-grid", "{D}/RUN", "--reps", "0"], "--reps", []),
    ("cgrid-plot-is-file", ["compare-grid", "{D}/RUN", "--plot", "{D}/afile.txt"], "--plot", []),
    ("cgrid-no-speed", ["compare-grid", "{D}/RUNNOSPEED"], "speed_mm_s", []),
    ("cgrid-two-robots", ["compare-grid", "{D}/RUNROBOT1", "--model", "{D}/RUNROBOT2"], "different robots", []),
    ("fitplant-no-speed", ["fit-plant", "{D}/RUNNOSPEED", "--out", "{T}/twin.toml"], "speed_mm_s", []),
    ("fitplant-two-robots", ["fit-plant", "{D}/RUNROBOT1", "{D}/RUNROBOT2", "--out", "{T}/twin.toml"],
     "different robots", []),
    # ---- fit-blossoming
    ("blossom-missing", ["fit-blossoming", "{T}/nope.csv"], "nope.csv", []),
    ("blossom-columns", ["fit-blossoming", "{D}/tubes.csv", "--out", "{T}/b.toml"], "d3_real", []),
    ("blossom-no-cycles", ["fit-blossoming", "{D}/ramp_boom.csv", "--out", "{T}/b.toml"], "turning points", []),
    ("blossom-out-suffix", ["fit-blossoming", "{D}/ramp_boom.csv", "--out", "{T}/b.csv"], "--out", []),
    ("speed-truth-no-hooks", ["pick-speed", "--map", MAP, "--max-error-mm", "15", "--truth", TRUTH], "--hooks", []),
    ("speed-truth-missing", ["pick-speed", "--map", MAP, "--max-error-mm", "15", "--hooks", "{X}/giraf_hooks.csv",
                             "--truth", "{T}/nope.toml"], "nope.toml", []),
    # ---- fit-plant
    ("fitplant-missing", ["fit-plant", "{T}/nope", "--out", "{T}/twin.toml"], "nope", []),
    ("fitplant-not-a-run", ["fit-plant", "{D}/RUNEMPTY", "--out", "{T}/twin.toml"], "RUNEMPTY", []),
    ("fitplant-out-not-toml", ["fit-plant", "{D}/RUN", "--out", "{T}/twin.csv"], "--out", []),
    ("fitplant-unknown-param", ["fit-plant", "{D}/RUN", "--out", "{T}/twin.toml", "--params", "warp.drive"],
     "warp", []),
    ("fitplant-reps-zero", ["fit-plant", "{D}/RUN", "--out", "{T}/twin.toml", "--reps", "0"], "--reps", []),
    # ---- compare-maps
    ("cmaps-before-missing", ["compare-maps", "{T}/nope.parquet", MAP], "nope.parquet", []),
    ("cmaps-after-binary", ["compare-maps", MAP, "{D}/binary.csv"], "binary.csv", []),
    ("cmaps-negative", ["compare-maps", MAP, "{D}/neg_tubes.csv"], "negative", []),
    ("cmaps-plot-is-file", ["compare-maps", MAP, MAP, "--plot", "{D}/afile.txt"], "--plot", []),
    # ---- run-grid
    ("grid-model-missing", ["run-grid", "--out", "{T}/R", "--model", "{T}/nope.toml"], "--model", []),
    ("grid-truth-missing", ["run-grid", "--out", "{T}/R", "--truth", "{T}/nope.toml"], "--truth", []),
    ("grid-spec-missing", ["run-grid", "--out", "{T}/R", "--spec", "{T}/nope.toml"], "--spec", []),
    ("grid-robot-missing", ["run-grid", "--out", "{T}/R", "--robot", "{T}/nope.toml"], "--robot", []),
    ("grid-workers-zero", ["run-grid", "--out", "{T}/R", "--workers", "0"], "--workers", []),
    ("grid-limit-neg", ["run-grid", "--out", "{T}/R", "--limit", "-1"], "--limit", []),
    ("grid-out-is-file", ["run-grid", "--out", "{D}/afile.txt"], "--out", []),
    ("grid-out-missing", ["run-grid"], "--out", []),
    ("grid-on-fault", ["run-grid", "--out", "{T}/R", "--on-fault", "retry"], "--on-fault", []),
    ("grid-option-form", ["run-grid", "--out", "{T}/R", "--option", "novalue"], "--option", []),
    ("grid-seed-type", ["run-grid", "--out", "{T}/R", "--seed", "x"], "--seed", []),
    ("grid-speed-huge", ["run-grid", "--out", "{T}/R", "--spec", "{D}/fast_grid.toml"], "velocity limit", []),
    # ---- boom-test
    ("boom-speed-huge", ["boom-test", "--speed-mm-s", "1e9"], "velocity limit", []),
    ("boom-speed-zero", ["boom-test", "--speed-mm-s", "0"], "--speed-mm-s", []),
    ("boom-speed-nan", ["boom-test", "--speed-mm-s", "nan"], "--speed-mm-s", []),
    ("boom-gain-unknown", ["boom-test", "--gain", "warp=1"], "warp", []),
    ("boom-gain-nan", ["boom-test", "--gain", "kp_task=nan"], "--gain", []),
    ("boom-laps-zero", ["boom-test", "--laps", "0"], "--laps", []),
    ("boom-length-neg", ["boom-test", "--length-m", "-1"], "--length-m", []),
    ("boom-pi", ["boom-test", "--pi", "maybe"], "--pi", []),
    ("boom-out-exists", ["boom-test", "--out", "{T}/precious.parquet"], "--overwrite", ["precious.parquet"]),
    ("boom-out-is-dir", ["boom-test", "--out", "{D}/adir.parquet"], "--out", []),
    ("boom-model-missing", ["boom-test", "--model", "{T}/nope.toml"], "--model", []),
    ("boom-plot-is-file", ["boom-test", "--plot", "{D}/afile.txt"], "--plot", []),
    # ---- route
    ("route-primitive-missing", ["route", "--primitive", "{T}/nope.csv"], "nope.csv", []),
    ("route-map-missing", ["route", "--map", "{T}/nope.parquet"], "--map", []),
    ("route-ebar-zero", ["route", "--max-error-mm", "0"], "--max-error-mm", []),
    ("route-hooks-missing", ["route", "--hooks", "{T}/nope.toml"], "--hooks", []),
    ("route-out-is-file", ["route", "--out", "{D}/afile.txt"], "--out", []),
    ("route-out-not-empty", ["route", "--out", "{T}/R"], "--out", ["R/precious.txt"]),
    ("route-plot-is-file", ["route", "--plot", "{D}/afile.txt"], "--plot", []),
    # a RUN of the toolkit's is replaced only with --overwrite; a user's folder never, even with it
    ("route-out-own-run", ["route", "--out", "{T}/R"], "--overwrite",
     ["R/.longreach-run=copy:{D}/RUN/.longreach-run", "R/trials.parquet=copy:{D}/RUN/trials.parquet"]),
    ("route-out-users-overwrite", ["route", "--out", "{T}/R", "--overwrite"], "never replaced", ["R/precious.txt"]),
    # ---- doctor
    ("doctor-robot-missing", ["doctor", "--robot", "{T}/nope.toml"], "nope.toml", []),
    # ---- measure-poses
    ("mp-out-suffix", ["measure-poses", "--out", "{T}/p.txt"], "p.txt", []),
    ("mp-out-exists", ["measure-poses", "--out", "{T}/precious.csv"], "--overwrite", ["precious.csv"]),
    ("mp-out-is-dir", ["measure-poses", "--out", "{D}/adir.csv"], "--out", []),
    ("mp-on-fault", ["measure-poses", "--out", "{T}/p.csv", "--on-fault", "retry"], "--on-fault", []),
    ("mp-record-zero", ["measure-poses", "--out", "{T}/p.csv", "--record-s", "0"], "record_s", []),
    ("mp-record-inf", ["measure-poses", "--out", "{T}/p.csv", "--record-s", "inf"], "--record-s", []),
    ("mp-settle-nan", ["measure-poses", "--out", "{T}/p.csv", "--settle-timeout-s", "nan"], "--settle-timeout-s", []),
    ("mp-design-missing", ["measure-poses", "--out", "{T}/p.csv", "--design", "{T}/nope.toml"], "--design", []),
    # ---- simulate deflection / vibration / poses
    ("simd-truth-missing", ["simulate", "deflection", "{T}/nope.toml", "--out", "{T}/s.csv"], "nope.toml", []),
    ("simd-no-truth", ["simulate", "deflection", "--out", "{T}/s.csv"], "truth", []),
    ("simd-no-out", ["simulate", "deflection", TRUTH], "--out", []),
    ("simd-noise-neg", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--noise-mm", "-1"], "--noise-mm", []),
    ("simd-noise-nan", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--noise-mm", "nan"],
     "--noise-mm", []),
    ("simd-resolution-neg", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--resolution-mm", "-1"],
     "--resolution-mm", []),
    ("simd-out-suffix", ["simulate", "deflection", TRUTH, "--out", "{T}/s.txt"], "s.txt", []),
    ("simd-out-exists", ["simulate", "deflection", TRUTH, "--out", "{T}/precious.csv"], "--overwrite",
     ["precious.csv"]),
    ("simd-out-is-dir", ["simulate", "deflection", TRUTH, "--out", "{D}/adir.csv"], "--out", []),
    ("simd-negative-EI", ["simulate", "deflection", "{D}/negEI.toml", "--out", "{T}/s.csv"], "EI", []),
    ("simd-design-missing", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--design", "{T}/nope.toml"],
     "nope.toml", []),
    ("simd-seed-type", ["simulate", "deflection", TRUTH, "--out", "{T}/s.csv", "--seed", "1.5"], "--seed", []),
    ("simv-noise-neg", ["simulate", "vibration", TRUTH, "--out", "{T}/s.csv", "--noise-rel", "-1"], "--noise-rel", []),
    ("simv-zeta", ["simulate", "vibration", TRUTH, "--out", "{T}/s.csv", "--zeta", "2"], "--zeta", []),
    ("simv-out-exists", ["simulate", "vibration", TRUTH, "--out", "{T}/precious.csv"], "--overwrite",
     ["precious.csv"]),
    ("simv-negative-EI", ["simulate", "vibration", "{D}/negEI.toml", "--out", "{T}/s.csv"], "EI", []),
    ("simp-noise-nan", ["simulate", "poses", TRUTH, "--out", "{T}/s.csv", "--noise-mm", "nan"], "--noise-mm", []),
    ("simp-out-exists", ["simulate", "poses", TRUTH, "--out", "{T}/precious.csv"], "--overwrite", ["precious.csv"]),
    ("simp-truth-missing", ["simulate", "poses", "{T}/nope.toml", "--out", "{T}/s.csv"], "nope.toml", []),
    ("simp-negative-EI", ["simulate", "poses", "{D}/negEI.toml", "--out", "{T}/s.csv"], "EI", []),
    # ---- the command line itself
    ("unknown-command", ["calibrate-everything"], "calibrate-everything", []),
    ("unknown-option", ["build-map", "{D}/tubes.csv", "--colour", "red"], "--colour", []),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_written(case, D, world, tmp_path):
    _, argv, needle, pre = case
    T = tmp_path / "case"
    T.mkdir()
    run_refused(argv, needle, pre, D, world, T)


def test_the_suite_reaches_every_command():
    """Every command of ``longreach --help`` (and each simulate subcommand) has cases here."""
    import typer

    from longreach.cli import app

    commands = list(typer.main.get_command(app).commands)  # every registered command
    assert len(commands) >= 18
    covered = {c[1][0] for c in CASES} | {" ".join(c[1][:2]) for c in CASES if c[1][0] == "simulate"}
    missing = [c for c in commands if c not in covered]
    assert not missing, missing
    assert {"simulate deflection", "simulate vibration", "simulate poses"} <= covered
    assert len(CASES) >= 110
