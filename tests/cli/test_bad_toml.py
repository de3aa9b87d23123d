"""Every TOML the toolkit reads is checked against its schema (longreach/io/schema.py).

Each case is a broken file given to a command that reads it: the command exits 2 with
exactly one line on stderr that names the file and the key (unknown keys with the
nearest valid one), no traceback, and leaves no output behind.
"""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from longreach.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
ROBOT = (ROOT / "calibrations" / "giraf.toml").read_text()
TRUTH = (ROOT / "experiments" / "hidden_shoulder.toml").read_text()
GRID = (ROOT / "experiments" / "grid_375.toml").read_text()
MAPPING = (ROOT / "experiments" / "giraf_grid.toml").read_text()
HOOKS = (ROOT / "experiments" / "hooks_paper.toml").read_text()
PUBLISHED = str(ROOT / "experiments" / "giraf_published_errors.csv")
CONVERTED = "0.01,0.02,-0.27\n0.011,0.021,-0.27\n0.012,0.022,-0.27\n"
PRIMITIVE = "x,y,z\n-0.36,-0.057,-0.222\n-0.30,-0.050,-0.200\n"

DESIGN = "[deflection]\nlengths_m = [0.5, 1.0]\nloads_n = [0.0, 2.0]\n[poses]\npitches_deg = [0, 30]\n" \
         "lengths_m = [0.8, 1.2]\nloads_n = [0.0]\nwrists = 1\n"
SPEED_HOOKS = '[[hooks]]\nname = "1"\npitch_deg = 35.0\nlength_m = 1.27\n'


def edit(text: str, old: str, new: str) -> str:
    """``text`` with ``old`` replaced on the first line that is not a comment (the case must
    really change the shipped file, not a comment about it)."""
    lines = text.split("\n")
    for i, line in enumerate(lines):
        if old in line and not line.lstrip().startswith("#"):
            lines[i] = line.replace(old, new, 1)
            return "\n".join(lines)
    raise AssertionError(f"{old!r} is not in the file")


# (kind, file text, words the one line must hold besides the file's name)
CASES = {
    # -- the robot file (calibrations/giraf.toml, with its [hardware]) -------------------------
    "robot: rho_kg_mm": ("robot", edit(ROBOT, "rho_kg_m = 0.188", "rho_kg_mm = 0.188"),
                         ["[boom]", "rho_kg_mm", "did you mean rho_kg_m?"]),
    "robot: negative EI": ("robot", edit(ROBOT, "EI_Nm2 = 91.246", "EI_Nm2 = -91.246"), ["[boom]", "EI_Nm2", "> 0"]),
    "robot: EI as text": ("robot", edit(ROBOT, "EI_Nm2 = 91.246", 'EI_Nm2 = "91.246"'),
                          ["[boom]", "EI_Nm2", "must be a number"]),
    "robot: negative mass": ("robot", edit(ROBOT, "end_mass_kg = 0.5", "end_mass_kg = -0.5"),
                             ["[boom]", "end_mass_kg", "≥ 0"]),
    "robot: nan velocity": ("robot", edit(ROBOT, "velocity = [60.0,", "velocity = [nan,"),
                            ["[limits]", "velocity", "nan"]),
    "robot: joint type": ("robot", edit(ROBOT, 'types = ["R", "R", "P"', 'types = ["R", "X", "P"'),
                          ["[kinematics]", "types", "'X'"]),
    "robot: [robots]": ("robot", edit(ROBOT, "[robot]", "[robots]"), ["[robots]", "did you mean [robot]?"]),
    "robot: can bitrat": ("robot", edit(ROBOT, "bitrate = 1000000", "bitrat = 1000000"),
                          ["[hardware.can]", "bitrat", "did you mean bitrate?"]),
    "robot: kp as text": ("robot", edit(ROBOT, "kp = 40.0", 'kp = "40"'),
                          ["[hardware.joints.theta1]", "kp", "must be a number"]),
    "robot: required yes": ("robot", edit(ROBOT, "required = false", 'required = "yes"'),
                            ["[hardware.camera]", "required", "true or false"]),
    "robot: removed filter_tau_s": ("robot", edit(ROBOT, "lost_timeout_s = 0.5", "lost_timeout_s = 0.5\nfilter_tau_s = 0.05"),
                                    ["[hardware.camera]", "filter_tau_s", "was removed", "filter_alpha"]),
    "robot: safety negative": ("robot", edit(ROBOT, "max_deflection_m = 0.6", "max_deflection_m = -0.6"),
                               ["[hardware.safety]", "max_deflection_m", "> 0"]),
    "robot: mocap inf": ("robot", edit(ROBOT, "dropout_s = 0.25", "dropout_s = inf"),
                         ["[hardware.mocap]", "dropout_s", "finite"]),
    "robot: torque policy": ("robot", edit(ROBOT, 'torque_policy = "off"', 'torque_policy = "limp"'),
                             ["[hardware]", "torque_policy", "'limp'"]),
    "robot: joint table typo": ("robot", edit(ROBOT, "[hardware.joints.theta4]", "[hardware.joints.theta44]"),
                                ["[hardware.joints]", "theta44", "did you mean theta4?"]),
    "robot: empty limits": ("robot", edit(ROBOT, "upper = [180.0, 100.0,", "upper = [180.0, -40.0,"),
                            ["[limits]", "lower/upper", "theta2"]),
    "robot: device": ("robot", edit(ROBOT, 'device = "ak"', 'device = "akk"'),
                      ["[hardware.joints.theta1]", "device", "'akk'"]),
    # -- calibration / truth files -------------------------------------------------------------
    "model: rho_kg_mm": ("model", edit(TRUTH, "rho_kg_m = 0.188", "rho_kg_mm = 0.188"),
                         ["[static]", "rho_kg_mm", "did you mean rho_kg_m?"]),
    "model: negative EI": ("model", edit(TRUTH, "EI = 107.554", "EI = -107.554"),
                           ["[static.effects.gravity_bending]", "EI", "> 0"]),
    "model: nan EI": ("model", edit(TRUTH, "EI = 107.554", "EI = nan"),
                      ["[static.effects.gravity_bending]", "EI", "finite"]),
    "model: EI as text": ("model", edit(TRUTH, "EI = 107.554", 'EI = "107.554"'),
                          ["[static.effects.gravity_bending]", "EI", "must be a number"]),
    "model: negative mass": ("model", edit(TRUTH, "end_mass_kg = 0.5", "end_mass_kg = -0.5"),
                             ["[static]", "end_mass_kg", "≥ 0"]),
    "model: g as text": ("model", edit(TRUTH, "g_m_s2 = 9.81", 'g_m_s2 = "9.81"'),
                         ["[static]", "g_m_s2", "must be a number"]),
    "model: [statc]": ("model", edit(TRUTH, "[static]", "[statc]"), ["[statc]", "did you mean [static]?"]),
    "model: effect typo": ("model", edit(TRUTH, "[static.effects.shoulder_compliance]",
                                         "[static.effects.shoulder_complance]"),
                           ["shoulder_complance", "did you mean shoulder_compliance?"]),
    "model: effect param typo": ("model", edit(TRUTH, "k = 300.0", "kk = 300.0"),
                                 ["shoulder_compliance", "kk"]),
    "model: plant text": ("model", TRUTH + "\n[plant]\nsubstep_hz = \"fast\"\n",
                          ["[plant]", "substep_hz", "must be a number"]),
    "model: plant typo": ("model", TRUTH + "\n[plant]\nzetta = [0.05]\n", ["[plant]", "zetta", "did you mean zeta?"]),
    "model: plant nan": ("model", TRUTH + "\n[plant]\nzeta = [nan, 0.07, 0.06, 0.05]\n", ["[plant]", "zeta", "nan"]),
    "model: not utf-8": ("model", TRUTH.encode() + b"\n# caf\xe9\n", ["UTF-8", "line"]),
    "model: binary": ("model", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", ["binary"]),
    "model: syntax": ("model", TRUTH + "\n[plant\n", ["not valid TOML", "line"]),
    # -- grid specs (run-grid --spec) --------------------------------------------------------------
    "grid: [gird]": ("grid", edit(GRID, "[grid]", "[gird]"), ["[gird]", "did you mean [grid]?"]),
    "grid: pitch_degs": ("grid", edit(GRID, "pitch_deg =", "pitch_degs ="),
                         ["[grid]", "pitch_degs", "did you mean pitch_deg?"]),
    "grid: pitch nan": ("grid", edit(GRID, "pitch_deg = [0, 45, 90]", "pitch_deg = [nan]"),
                        ["[grid]", "pitch_deg", "nan"]),
    "grid: 1e9 repetitions": ("grid", edit(GRID, "repetitions = 5", "repetitions = 1e9"),
                              ["[grid]", "repetitions", "whole number"]),
    "grid: huge repetitions": ("grid", edit(GRID, "repetitions = 5", "repetitions = 1000000000"),
                               ["[grid]", "repetitions", "≤"]),
    "grid: negative speed": ("grid", edit(GRID, "speed_mm_s = [17,", "speed_mm_s = [-17,"),
                             ["[grid]", "speed_mm_s", "> 0"]),
    "grid: length text": ("grid", edit(GRID, "length_m = [0.6,", 'length_m = ["0.6",'),
                          ["[grid]", "length_m", "'0.6'"]),
    "grid: square size 0": ("grid", edit(GRID, "size_m = 0.10", "size_m = 0.0"), ["[path]", "size_m", "> 0"]),
    "grid: negative hold": ("grid", edit(GRID, "hold_s = 1.5", "hold_s = -1.5"), ["[trial]", "hold_s", "≥ 0"]),
    "grid: controller typo": ("grid", edit(GRID, "[controller]", "[controller]\nkp_tsk = 0.5"),
                              ["[controller]", "kp_tsk", "did you mean kp_task?"]),
    "grid: batch 0": ("grid", edit(GRID, "batch = 375", "batch = 0"), ["[run]", "batch", "≥ 1"]),
    "grid: negative EI_scale": ("grid", edit(GRID, "repetitions = 5", "repetitions = 5\nEI_scale = [-1.0]"),
                                ["[grid]", "EI_scale", "> 0"]),
    # -- import-trials mappings ----------------------------------------------------------------------
    "mapping: split_lapz": ("mapping", edit(MAPPING, "split_laps = true", "split_lapz = true"),
                            ["split_lapz", "did you mean split_laps?"]),
    "mapping: negative rate": ("mapping", edit(MAPPING, "rate_hz = 123.1", "rate_hz = -123.1"),
                               ["rate_hz", "> 0"]),
    "mapping: no pattern": ("mapping", edit(MAPPING, 'pattern = "{day}', 'patern = "{day}'),
                            ["[patterns #1]", "patern", "did you mean pattern?"]),
    "mapping: rotation rows": ("mapping", edit(MAPPING, "rotation = [[1.0, 0.0, 0.0], ", "rotation = ["),
                               ["[transform]", "rotation", "3"]),
    "mapping: speed text": ("mapping", edit(MAPPING, '"2" = 17.0', '"2" = "17"'),
                            ["[speed_x.mm_s]", "2", "must be a number"]),
    "mapping: snap length_mm": ("mapping", edit(MAPPING, "length_m = [0.6,", "length_mm = [0.6,"),
                                ["[snap]", "length_mm", "did you mean length_m?"]),
    "mapping: tool id text": ("mapping", edit(MAPPING, "tool_id = 6", 'tool_id = "6"'),
                              ["[natnet]", "tool_id", "whole number"]),
    "mapping: case typo": ("mapping", edit(MAPPING, "pitch_deg = 0.0", "pitch_degs = 0.0"),
                           ["[patterns #1.cases #1]", "pitch_degs", "did you mean pitch_deg?"]),
    "mapping: overlapping cases": ("mapping", edit(MAPPING, 'match = { day = "0723", suffix = "_vert" }',
                                                   'match = { day = "0722" }'),
                                   ["[[patterns]] #1", "cases #1", "#2", "overlap", "day='0722'"]),
    # -- route's hooks ---------------------------------------------------------------------------
    "hooks: 2-vector": ("hooks", edit(HOOKS, "position_m = [1.19288, 0.42117, 1.08540]", "position_m = [1.19288, 0.42117]"),
                        ["[hook #1]", "position_m", "at least 3"]),
    "hooks: negative radius": ("hooks", edit(HOOKS, "capture_radius_mm = 25.0", "capture_radius_mm = -25.0"),
                               ["[hook #1]", "capture_radius_mm", "> 0"]),
    "hooks: postion_m": ("hooks", edit(HOOKS, "position_m = [1.19288", "postion_m = [1.19288"),
                         ["[hook #1]", "postion_m", "did you mean position_m?"]),
    # -- pick-speed's hooks ------------------------------------------------------------------------
    "speed hooks: pitch text": ("speed_hooks", edit(SPEED_HOOKS, "pitch_deg = 35.0", 'pitch_deg = "35"'),
                                ["[hooks #1]", "pitch_deg", "must be a number"]),
    "speed hooks: lenght": ("speed_hooks", edit(SPEED_HOOKS, "length_m", "lenght_m"),
                            ["[hooks #1]", "lenght_m", "did you mean length_m?"]),
    # -- simulate designs ----------------------------------------------------------------------------
    "design: negative length": ("design_static", edit(DESIGN, "lengths_m = [0.5, 1.0]", "lengths_m = [-0.5, 1.0]"),
                                ["[deflection]", "lengths_m", "> 0"]),
    "design: fractional repeats": ("design_static", DESIGN.replace("[poses]", "repeats = 1.5\n[poses]"),
                                   ["[deflection]", "repeats", "whole number"]),
    "design: pitch_degs": ("design_poses", edit(DESIGN, "pitches_deg = [0, 30]", "pitch_degs = [0, 30]"),
                           ["[poses]", "pitch_degs", "did you mean pitches_deg?"]),
    "design: wrists 0": ("design_poses", edit(DESIGN, "wrists = 1", "wrists = 0"), ["[poses]", "wrists", "≥ 1"]),
    "design: [deflecton]": ("design_static", edit(DESIGN, "[deflection]", "[deflecton]"),
                            ["[deflecton]", "did you mean [deflection]?"]),
}


def command(kind: str, bad: Path, d: Path) -> list[str]:
    """A command that reads the broken file ``bad`` (every output goes into ``d``)."""
    truth = str(ROOT / "experiments" / "hidden_shoulder.toml")
    if kind == "robot":
        return ["simulate", "poses", truth, "--robot", str(bad), "--out", str(d / "poses.csv")]
    if kind == "model":
        return ["simulate", "deflection", str(bad), "--out", str(d / "meas.csv")]
    if kind == "grid":
        return ["run-grid", "--spec", str(bad), "--out", str(d / "RUN")]
    if kind == "mapping":
        log = d / "0722_length_24in_speed_2X_CONVERTED.csv"
        log.write_text(CONVERTED)
        return ["import-trials", str(log), "--mapping", str(bad), "--out", str(d / "RUN")]
    if kind == "hooks":
        # a primitive of its own: route's default one is in the authors' data folder, absent on a bare clone
        prim = d / "primitive.csv"
        prim.write_text(PRIMITIVE)
        return ["route", "--hooks", str(bad), "--primitive", str(prim), "--out", str(d / "ROUTE")]
    if kind == "speed_hooks":
        return ["pick-speed", "--map", PUBLISHED, "--max-error-mm", "15", "--hooks", str(bad)]
    if kind == "design_static":
        return ["simulate", "deflection", truth, "--design", str(bad), "--out", str(d / "meas.csv")]
    if kind == "design_poses":
        return ["simulate", "poses", truth, "--design", str(bad), "--out", str(d / "poses.csv")]
    raise AssertionError(kind)


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_toml_is_one_line_naming_file_and_key(tmp_path, case):
    kind, text, words = CASES[case]
    bad = tmp_path / "bad.toml"
    bad.write_bytes(text if isinstance(text, bytes) else text.encode())
    args = command(kind, bad, tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    res = runner.invoke(app, args)
    assert res.exit_code == 2, (res.exit_code, res.output)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    line = lines[0]
    assert "Traceback" not in res.output and "Error:" not in line.split("error:")[0]
    assert str(bad) in line, line
    for w in words:
        assert w in line, (w, line)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_the_shipped_files_pass_their_schemas():
    from longreach.io.schema import load_checked

    for path, kind in [("calibrations/giraf.toml", "robot"), ("longreach/drivers/sim/giraf_truth.toml", "model"),
                       ("experiments/hidden_shoulder.toml", "model"), ("experiments/hidden_end_mass.toml", "model"),
                       ("experiments/grid_375.toml", "grid"), ("experiments/grid_375_fused.toml", "grid"),
                       ("experiments/giraf_grid.toml", "mapping"), ("experiments/hooks_paper.toml", "hooks")]:
        assert load_checked(ROOT / path, kind)


@pytest.mark.parametrize("text, words", [
    ("[camera]\nK = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0]]\n", ["[camera]", "K", "at least 3"]),
    ("[camera]\nK = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]\ndistortion = [0.1]\n",
     ["[camera]", "distortion", "unknown key"]),
    ("[camera]\nK = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]\nrms_px = -0.2\n",
     ["[camera]", "rms_px", "≥ 0"]),
])
def test_bad_camera_intrinsics_are_one_line(tmp_path, text, words):
    from longreach.calibration.camera import load_camera_calibration
    from longreach.errors import ConfigError

    p = tmp_path / "cam.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_camera_calibration(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: ") and "\n" not in msg and all(w in msg for w in words), msg
