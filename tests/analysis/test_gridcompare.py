"""compare-grid: trajectory features with known answers, a model that misses a known trend,
the authors' grid against itself, and bad input (one line, exit 2, nothing written)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.analysis.gridcompare import (GridData, compare_grids, load_grid, monotone_agreement,
                                            trial_features)
from longreach.cli import app
from longreach.experiments.tube import square_path

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
MAPPING = ROOT / "experiments" / "giraf_grid.toml"
REF = square_path(0.1, (0.0, 0.0, -0.278), "xy", 200)


def lagged_lap(speed, tau, dt=1e-3, osc=(0.0, 1.0), laps=1.0):
    """A first-order lag τ behind a point running the reference square at ``speed`` (settled on
    a previous lap), plus an optional oscillation across the path (amplitude m, frequency Hz)."""
    per = 0.4
    T = per / speed
    t = np.arange(-T, laps * T, dt)
    s = np.mod(t * speed, per)
    k = np.floor(s / 0.1).astype(int)
    f = (s - 0.1 * k) / 0.1
    c = np.array([[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05], [-0.05, -0.05]])
    r = c[k] + (c[k + 1] - c[k]) * f[:, None]
    p = np.empty_like(r)
    p[0] = r[0]
    a = 1 - np.exp(-dt / tau)
    for i in range(1, len(r)):
        p[i] = p[i - 1] + a * (r[i] - p[i - 1])
    keep = t >= 0
    p, t = p[keep], t[keep]
    amp, fq = osc
    if amp:
        # across the side being run: a point on the ±x sides moves in x, on ±y sides in y
        on_x = np.abs(p[:, 0]) > np.abs(p[:, 1])
        w = amp * np.sin(2 * np.pi * fq * t)
        p[on_x, 0] += w[on_x] * np.sign(p[on_x, 0])
        p[~on_x, 1] += w[~on_x] * np.sign(p[~on_x, 1])
    xyz = np.column_stack([p, np.full(len(p), -0.278)])
    return t, xyz


@pytest.mark.parametrize("tau", [0.05, 0.2])
def test_lag_feature_recovers_a_first_order_lag(tau):
    t, xyz = lagged_lap(0.05, tau)
    f = trial_features(xyz, t, REF, 0.05)
    assert f["lag_s"] == pytest.approx(tau, rel=0.1)
    # a lag rounds the corners inward: nothing goes outside the square
    assert f["corner_overshoot_m"] < 1e-4
    # the clock-free estimate (time spread evenly over the lap) agrees where the clock is regular
    g = trial_features(xyz, None, REF, 0.05)
    assert g["lag_s"] == pytest.approx(f["lag_s"], rel=1e-9)


def test_oscillation_amplitude_and_frequency():
    t, xyz = lagged_lap(0.05, 0.02, osc=(0.002, 3.0))
    f = trial_features(xyz, t, REF, 0.05)
    assert f["osc_freq_hz"] == pytest.approx(3.0, abs=0.2)
    assert f["osc_amp_m"] == pytest.approx(0.002, rel=0.25)
    quiet = trial_features(lagged_lap(0.05, 0.02)[1], None, REF, 0.05)
    assert quiet["osc_amp_m"] < 0.3 * f["osc_amp_m"]


def test_too_few_points_give_no_features():
    t, xyz = lagged_lap(0.05, 0.05)
    f = trial_features(xyz[:20], t[:20], REF, 0.05)
    assert all(np.isnan(v) for v in f.values())


def synthetic_grid(gain_fn, source, seed=0):
    """Trials whose error across the path (a lag) grows as gain_fn(L, v): a known structure."""
    rng = np.random.default_rng(seed)
    rows, samples = [], []
    for L in (0.6, 0.9, 1.2, 1.5, 1.8):
        for v in (50.0, 80.0):
            for rep in range(2):
                tid = f"L{L}_s{v}_r{rep}"
                tau = gain_fn(L, v)
                t, xyz = lagged_lap(v / 1000, tau, dt=1 / 120)
                xyz = xyz + rng.normal(0, 2e-4, xyz.shape)
                rows.append({"trial_id": tid, "pitch_deg": 0.0, "length_m": L, "speed_mm_s": v, "rep": rep,
                             "status": "ok", "reference_id": "square"})
                samples.append(pd.DataFrame({"trial_id": tid, "t_s": t, "x_m": xyz[:, 0], "y_m": xyz[:, 1],
                                             "z_m": xyz[:, 2]}))
    return GridData(pd.DataFrame(rows), pd.concat(samples, ignore_index=True), {"square": REF}, source)


def test_a_model_missing_the_length_trend_is_caught():
    measured = synthetic_grid(lambda L, v: 0.05 + 0.1 * L, "measured")
    model = synthetic_grid(lambda L, v: 0.11, "model", seed=1)   # right at 0.6 m, flat in length
    cmp = compare_grids(measured, model)
    c = cmp.cells
    worst = c.iloc[0]
    assert worst["length_m"] == 1.8 and worst["ratio"] < 0.75   # worst first: the long boom
    short = c[c["length_m"] == 0.6]
    assert np.all(np.abs(short["ratio"] - 1) < 0.25)
    assert any("under-predicts the task error at large length_m" in f for f in cmp.findings)
    # the lag feature says why: the model's corner cut is the same at every length
    long_ = c[c["length_m"] == 1.8]
    assert np.all(long_["meas_lag_s"] > 1.4 * long_["pred_lag_s"])
    mono = monotone_agreement(c)
    along = mono["by_axis"]["length_m"]
    assert along["pairs"] == 8   # the measured error rises with length everywhere …
    assert along["agree"] < 8    # … a flat model only where its noise happens to (fixed seeds)
    assert monotone_agreement(c, "meas_point95_m")["fraction"] == 1.0


@pytest.fixture(scope="module")
def giraf_run(giraf, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("giraf_cmp")
    files = sorted(str(p) for p in (giraf / "grid" / "processed").glob("*.csv"))
    res = runner.invoke(app, ["import-trials", *files, "--mapping", str(MAPPING), "--out", str(tmp / "RUN")])
    assert res.exit_code == 0, res.output
    return tmp / "RUN"


def test_the_authors_grid_against_itself(giraf_run, tmp_path):
    out = tmp_path / "cmp.json"
    res = runner.invoke(app, ["compare-grid", str(giraf_run), "--model", str(giraf_run), "--out", str(out),
                              "--plot", str(tmp_path / "plots"), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["summary"]["n_cells"] == 50 and d["summary"]["within_25pct"] == 50
    assert d["summary"]["log_ratio_rms"] == pytest.approx(0.0, abs=1e-12)
    assert not any("predicts" in f for f in d["findings"])
    assert "inferred" in d["time_basis"]["measured"]   # CONVERTED files: no clock, said so
    cell = next(c for c in d["conditions"] if c["pitch_deg"] == 90 and c["length_m"] == 1.8 and c["speed_mm_s"] == 80)
    assert cell["meas_point95_m"] == pytest.approx(0.09073, abs=5e-5)   # the data README's number
    for f in ("lag_s", "osc_amp_m", "err_axis_rms_m", "err_across_rms_m", "mean_offset_m", "corner_overshoot_m"):
        assert np.isfinite(cell[f"meas_{f}"])
    assert json.loads(out.read_text())["summary"] == d["summary"]
    assert len(list((tmp_path / "plots").glob("compare_grid_pitch*.png"))) == 2


def test_bad_input_is_one_line_and_exit_2(tmp_path, giraf_run):
    res = runner.invoke(app, ["compare-grid", str(tmp_path / "nope")])
    assert res.exit_code == 2 and "no such RUN" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["compare-grid", str(giraf_run), "--model", str(tmp_path / "missing.toml"),
                              "--out", str(tmp_path / "o.json")])
    assert res.exit_code == 2 and "missing.toml" in res.output and len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "o.json").exists()
    res = runner.invoke(app, ["compare-grid", str(giraf_run), "--reps", "0"])
    assert res.exit_code == 2 and "--reps" in res.output


def test_split_finding_names_errors_on_different_task_axes():
    from longreach.analysis.gridcompare import _split_findings

    rows = []
    for p, (mx, my, px, py) in ((0.0, (1.0, 2.0, 1.0, 2.1)), (90.0, (3.0, 1.0, 1.0, 2.0))):
        for L in (0.6, 1.2, 1.8):
            rows.append({"pitch_deg": p, "length_m": L, "speed_mm_s": 50.0, "meas_err_axis_rms_m": mx * L,
                         "meas_err_across_rms_m": my * L, "pred_err_axis_rms_m": px * L,
                         "pred_err_across_rms_m": py * L})
    out = _split_findings(pd.DataFrame(rows))
    assert len(out) == 1 and out[0].startswith("at pitch 90° the measured error lies more along task x (x/y RMS ×3.00)")
    assert "the model's more along task y (×0.50)" in out[0]


def _world_up_in_task(raw_log):
    """The mocap world's up (OptiTrack: +y) in the authors' tag frame: p_task = C·inv(T_table)·p_world,
    the data README's conversion (C and T_table's mean rotation from the raw NatNet log)."""
    from scipy.spatial.transform import Rotation

    d = pd.read_csv(raw_log)
    table = d[d["rigid_body_id"] == 10][["qx", "qy", "qz", "qw"]].to_numpy()
    R = Rotation.from_quat(table).mean().as_matrix()
    C = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    return C @ R.T @ np.array([0.0, 1.0, 0.0])


def test_the_boards_geometry_read_from_the_raw_logs_is_the_mappings(giraf):
    """0° (0722): world up is task −z, the board lay flat under the camera (its square runs on yaw
    and boom); 90° (0723): up is task +y, the vertical boom runs along the authors' +y. The
    mapping's task_rotation_deg turns that onto +x (the toolkit's boom axis), and its
    board_wrist_deg makes the simulator's camera look straight down at 0°."""
    from longreach.drivers.sim.robot import DEFAULT_Q
    from longreach.experiments.import_mapping import load_mapping, parse_name
    from longreach.experiments.importers import _rot_z
    from longreach.kinematics.fk import fk_frames
    from longreach.robot import Robot

    raw = giraf / "grid" / "raw_optitrack"
    mapping = load_mapping(MAPPING)
    up0 = _world_up_in_task(raw / "0722_length_48in_speed_6X.csv")
    up90 = _world_up_in_task(raw / "0723_length_48in_speed_6X_vert.csv")
    assert up0 @ np.array([0, 0, -1.0]) > 0.99 and up90 @ np.array([0, 1.0, 0]) > 0.99
    c90 = parse_name(mapping, raw / "0723_length_48in_speed_6X_vert.csv")
    assert (_rot_z(c90["task_rotation_deg"]) @ up90) @ np.array([1.0, 0, 0]) > 0.99
    c0 = parse_name(mapping, raw / "0722_length_48in_speed_6X.csv")
    assert c0["task_rotation_deg"] == 0.0 and c90["board_wrist_deg"] is None
    robot = Robot.load(None)
    for wrist, cam_z in ((c0["board_wrist_deg"], [0, 0, -1.0]), (np.degrees(DEFAULT_Q[3:]), [0, -1.0, 0])):
        q = np.array(DEFAULT_Q, float)[None]
        q[0, 3:] = np.radians(wrist)
        F = fk_frames(robot, q)
        assert F[0, -1, :3, 2] @ np.array(cam_z) > 0.999   # flat board below / the default board beside
        assert F[0, robot.boom_joint, :3, 2] @ np.array([1.0, 0, 0]) > 0.999   # the level boom along base x


def test_turning_the_90_degree_frame_keeps_the_task_errors(giraf, tmp_path):
    from longreach.analysis.gridcompare import condition_errors
    from longreach.experiments.import_mapping import load_mapping
    from longreach.experiments.importers import import_files

    f = giraf / "grid" / "processed" / "0723_length_72in_speed_10X_vert_CONVERTED.csv"
    out = {}
    for name, text in (("turned", MAPPING.read_text()),
                       ("authors", MAPPING.read_text().replace("task_rotation_deg = -90.0", ""))):
        (tmp_path / f"{name}.toml").write_text(text.replace("../../shared", str(giraf.parents[1])))
        res = import_files([f], load_mapping(tmp_path / f"{name}.toml"))
        out[name] = res
    a, b = out["turned"], out["authors"]
    xa, xb = a.samples[["x_m", "y_m", "z_m"]].to_numpy(), b.samples[["x_m", "y_m", "z_m"]].to_numpy()
    assert np.allclose(xa, np.c_[xb[:, 1], -xb[:, 0], xb[:, 2]])   # (x, y) → (y, −x): a −90° turn
    ea, _ = condition_errors(GridData(a.trials, a.samples, a.references, "t", "inferred"))
    eb, _ = condition_errors(GridData(b.trials, b.samples, b.references, "a", "inferred"))
    assert ea["point95_m"].iloc[0] == pytest.approx(eb["point95_m"].iloc[0], rel=1e-12)
    assert ea["point95_m"].iloc[0] == pytest.approx(0.09073, abs=5e-5)   # the data README's number


def test_a_truth_that_names_its_laps_runs_them_continuously_unless_a_spec_is_given(tmp_path):
    """[experiment] laps = 2 (the fitted grid's runs were continuous laps): compare-grid, fit-plant and
    pick-speed --truth simulate it going round twice per trial (one more lap of 0.4 m at 80 mm/s); a spec
    given explicitly keeps its own [path] laps."""
    import pandas as pd

    from longreach.analysis.gridcompare import DEFAULT_GRID, simulate_conditions, truth_laps
    from longreach.drivers.sim.truth import load_truth

    f = tmp_path / "t.toml"
    f.write_text("[experiment]\nlaps = 2\n")
    two = load_truth(f)
    assert two.laps == 2
    cond = pd.DataFrame([(0.0, 0.9, 80.0)], columns=["pitch_deg", "length_m", "speed_mm_s"])
    n = {}
    for name, truth, spec in (("one", None, None), ("two", two, None), ("spec", two, DEFAULT_GRID)):
        d = simulate_conditions(truth, cond, repetitions=1, seed=3, spec=spec, laps=truth_laps(truth, spec))
        n[name] = float(d.samples["t_s"].max() - d.samples["t_s"].min())
    lap_s = 0.4 / 0.08
    assert n["two"] - n["one"] == pytest.approx(lap_s, rel=0.02)
    assert n["spec"] == pytest.approx(n["one"], rel=1e-9)


def test_a_truth_that_names_its_laps_speeds_drives_them_and_keeps_the_commanded_label(tmp_path):
    """[experiment.drive_speed_mm_s] (the speeds the fitted grid's laps really ran), with drive=True
    (compare-grid, fit-plant, pick-speed --truth): a condition commanded
    at 80 mm/s at 90° runs at 96 mm/s, so its lap of 0.4 m takes 0.4/0.096 s instead of 0.4/0.08 s, and
    its trial keeps speed_mm_s = 80 (the driven speed beside it); between tabulated pitches and speeds the
    ratio driven/commanded is interpolated linearly, beyond them held."""
    from longreach.analysis.gridcompare import simulate_conditions
    from longreach.drivers.sim.truth import driven_speed, load_truth

    f = tmp_path / "t.toml"
    f.write_text('[experiment.drive_speed_mm_s]\ncommanded = [40.0, 80.0]\n"0" = [40.0, 80.0]\n'
                 '"90" = [44.0, 96.0]\n')
    tr = load_truth(f)
    drive = tr.drive_speeds
    assert driven_speed(drive, 90.0, 80.0) == pytest.approx(96.0)
    assert driven_speed(drive, 90.0, 60.0) == pytest.approx(60.0 * 1.15)    # ratios 1.1 and 1.2, halfway
    assert driven_speed(drive, 45.0, 80.0) == pytest.approx(80.0 * 1.1)     # halfway between 1.0 and 1.2
    assert driven_speed(drive, 90.0, 17.0) == pytest.approx(17.0 * 1.1)     # below the table: held
    assert driven_speed(None, 90.0, 80.0) == 80.0
    cond = pd.DataFrame([(90.0, 0.9, 80.0), (0.0, 0.9, 80.0)], columns=["pitch_deg", "length_m", "speed_mm_s"])
    d = simulate_conditions(tr, cond, repetitions=1, seed=3, drive=True)
    plain = simulate_conditions(None, cond, repetitions=1, seed=3)
    # without drive (design-grid's rival truths: the spec's commanded speeds) the table is not used
    assert simulate_conditions(tr, cond, repetitions=1, seed=3).trials["speed_mm_s"].tolist() == \
        plain.trials["speed_mm_s"].tolist() and "drive_speed_mm_s" not in plain.trials
    assert sorted(d.trials["speed_mm_s"]) == [80.0, 80.0]
    by = d.trials.set_index("pitch_deg")
    assert by.loc[90.0, "drive_speed_mm_s"] == pytest.approx(96.0)
    assert by.loc[0.0, "drive_speed_mm_s"] == pytest.approx(80.0)

    def span(data, pitch):
        tid = data.trials.set_index("pitch_deg").loc[pitch, "trial_id"]
        t = data.samples.loc[data.samples["trial_id"] == tid, "t_s"]
        return float(t.max() - t.min())
    # the lap is shorter by 0.4/0.08 − 0.4/0.096 s; the hold before it is the same
    assert span(plain, 90.0) - span(d, 90.0) == pytest.approx(0.4 / 0.08 - 0.4 / 0.096, rel=0.03)
    assert span(plain, 0.0) == pytest.approx(span(d, 0.0), abs=0.02)


@pytest.mark.parametrize("table", ['commanded = [40.0, 80.0]\n"90" = [44.0]\n',
                                   'commanded = [40.0, 80.0]\n"90" = [96.0, 44.0]\n',
                                   'commanded = [40.0, 80.0]\n"90" = [0.0, 44.0]\n',
                                   '"90" = [40.0, 80.0]\n',
                                   'commanded = [40.0, 80.0]\n"vertical" = [40.0, 80.0]\n',
                                   'commanded = [40.0, 80.0]\n"nan" = [40.0, 80.0]\n'])
def test_a_bad_drive_speed_table_is_a_one_line_config_error(tmp_path, table):
    from longreach.drivers.sim.truth import load_truth
    from longreach.errors import ConfigError

    f = tmp_path / "t.toml"
    f.write_text("[experiment.drive_speed_mm_s]\n" + table)
    with pytest.raises(ConfigError, match="drive_speed_mm_s") as e:
        load_truth(f)
    assert "\n" not in str(e.value)
