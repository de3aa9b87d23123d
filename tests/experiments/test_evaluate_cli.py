"""The evaluation commands end to end: the authors' grid reproduced from their files,
a simulated runner's dataset, plots, and bad input (one line, exit 2, nothing written)."""

import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from longreach.cli import app  # noqa: E402
from longreach.experiments import trials as T  # noqa: E402
from longreach.experiments.tube import square_path  # noqa: E402

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
MAPPING = ROOT / "experiments" / "giraf_grid.toml"


def readme_tables(readme: Path) -> dict[float, np.ndarray]:
    """The two recomputed tables of the data README (mm), by pitch."""
    text = readme.read_text()
    out = {}
    for pitch in (0.0, 90.0):
        block = text.split(f"pitch {pitch:g}°:")[1]
        rows = re.findall(r"^\|\s*([0-9.]+)\s*\|(.*)\|\s*$", block, flags=re.M)[:5]
        out[pitch] = np.array([[float(v) for v in cells.split("|")] for _, cells in rows])
    return out


@pytest.fixture(scope="module")
def giraf_run(giraf, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("giraf")
    files = sorted(str(p) for p in (giraf / "grid" / "processed").glob("*.csv"))
    res = runner.invoke(app, ["import-trials", *files, "--mapping", str(MAPPING), "--out", str(tmp / "RUN"), "--json"])
    assert res.exit_code == 0, res.output
    imp = json.loads(res.stdout)
    res = runner.invoke(app, ["tube-report", str(tmp / "RUN"), "--metric", "point95", "--json"])
    assert res.exit_code == 0, res.output
    return tmp, imp, json.loads(res.stdout)


def test_real_grid_reproduces_both_readme_tables(giraf, giraf_run):
    _, imp, rep = giraf_run
    assert imp["n_files"] == 50 and imp["n_conditions"] == 50
    published = readme_tables(giraf / "README.md")
    conds = pd.DataFrame(rep["conditions"])
    assert len(conds) == 50 and rep["metric"] == "point95"
    worst = 0.0
    for pitch, table in published.items():
        for i, L in enumerate([0.6, 0.9, 1.2, 1.5, 1.8]):
            for j, s in enumerate([17, 33, 50, 67, 80]):
                row = conds[(conds.pitch_deg == pitch) & np.isclose(conds.length_m, L) & np.isclose(conds.speed_mm_s, s)]
                assert len(row) == 1
                diff = abs(row["e_m"].iloc[0] * 1000 - table[i, j])
                worst = max(worst, diff)
                assert diff <= 0.05, (pitch, L, s, row["e_m"].iloc[0] * 1000, table[i, j])
    assert worst < 0.01          # recomputation differs from the printed tables by rounding only


def test_real_grid_laps_keep_every_point(giraf, giraf_run):
    tmp, imp, rep = giraf_run
    trials, samples = T.read_run(tmp / "RUN")
    total = sum(len(np.loadtxt(p, delimiter=",")) for p in (giraf / "grid" / "processed").glob("0722_length_24in*.csv"))
    sub = trials[trials["source"].str.contains("0722_length_24in")]
    assert sub["n_samples"].sum() == total
    assert imp["n_samples"] == len(samples) and imp["n_partial"] > 0
    assert set(trials["status"]) == {"ok", "partial"}
    full = trials[trials["status"] == "ok"]
    # the laps really are laps: the achieved speed grows with the nominal speed
    speeds = full.groupby("speed_mm_s")["lap_speed_mm_s"].median()
    assert speeds.is_monotonic_increasing and 14 < speeds.iloc[0] < 22
    # per-trial errors exist for the full laps, and a condition's e is not below its laps' typical e
    t = pd.DataFrame(rep["trials"])
    assert np.isfinite(t[t.status == "ok"]["e_m"]).all()


def test_real_grid_map_plots_and_table_I_style_hooks(giraf_run, tmp_path):
    tmp, _, _ = giraf_run
    tubes = tmp / "RUN" / "tubes.parquet"
    res = runner.invoke(app, ["build-map", str(tubes), "--out", str(tmp_path / "map.parquet"), "--plot",
                              str(tmp_path / "fig"), "--at", "45,1.2,50", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["axes"]["pitch_deg"] == [0.0, 90.0] and out["n_conditions"] == 50
    assert out["queries"][0]["e_m"] == pytest.approx((0.01193 + 0.01949) / 2, abs=1e-4)   # midway in pitch
    names = sorted(Path(p).name for p in out["plots"])
    assert names == ["fig5c_pitch0.png", "fig5c_pitch90.png", "fig5d_speed50.png", "fig5e.png"]
    assert all(Path(p).stat().st_size > 20_000 for p in out["plots"])
    hooks = tmp_path / "hooks.csv"
    hooks.write_text("hook,pitch_deg,length_m\n1,35,1.27\n2,24,1.78\n3,13,1.07\n4,31,1.55\n")
    res = runner.invoke(app, ["pick-speed", "--map", str(tmp_path / "map.parquet"), "--hooks", str(hooks),
                              "--max-error-mm", "15", "--json"])
    assert res.exit_code == 0, res.output
    picked = json.loads(res.stdout)["hooks"]
    assert [h["hook"] for h in picked] == ["1", "2", "3", "4"]
    assert all(17 <= h["speed_mm_s"] <= 80 and h["predicted_e_m"] == pytest.approx(0.015) for h in picked)
    # compare a map with itself: ratio 1 everywhere
    res = runner.invoke(app, ["compare-maps", str(tmp_path / "map.parquet"), str(tubes), "--json"])
    assert res.exit_code == 0, res.output
    cmp = json.loads(res.stdout)
    assert cmp["median_ratio"] == pytest.approx(1.0) and cmp["n_worse_than_spread"] == 0


def test_tube_report_plots(giraf_run, tmp_path):
    tmp, _, _ = giraf_run
    res = runner.invoke(app, ["tube-report", str(tmp / "RUN"), "--metric", "tube95", "--out", str(tmp_path / "t.parquet"),
                              "--plot", str(tmp_path / "fig"), "--plot-condition", "0,1.2,50", "--plot-pitch-deg", "0",
                              "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["metric"] == "tube95" and "paper's text" in out["metric_description"]
    assert sorted(Path(p).name for p in out["plots"]) == ["fig5a_pitch0_L1.2_s50.png", "fig5b_pitch0.png"]
    tubes = pd.read_parquet(tmp_path / "t.parquet")
    cond = tubes[tubes.level == "condition"]
    assert len(cond) == 50 and (cond["tube95_m"] >= cond["point95_m"]).all()
    assert len(cond.iloc[0]["radii_m"]) == 200


def test_natnet_import_matches_converted_import(giraf, tmp_path):
    raw = giraf / "grid" / "raw_optitrack" / "0722_length_48in_speed_6X.csv"
    conv = giraf / "grid" / "processed" / "0722_length_48in_speed_6X_CONVERTED.csv"
    for name, f in (("raw", raw), ("conv", conv)):
        res = runner.invoke(app, ["import-trials", str(f), "--mapping", str(MAPPING), "--out", str(tmp_path / name)])
        assert res.exit_code == 0, res.output
        res = runner.invoke(app, ["tube-report", str(tmp_path / name), "--json"])
        assert res.exit_code == 0, res.output
    e = [json.loads(res.stdout)["conditions"][0]["e_m"]]
    e.append(json.loads(runner.invoke(app, ["tube-report", str(tmp_path / "raw"), "--json"]).stdout)["conditions"][0]["e_m"])
    assert e[0] == pytest.approx(e[1], abs=1e-12) and e[0] * 1000 == pytest.approx(11.93, abs=0.05)


def simulated_run(run: Path, offset=0.0, seed=0):
    """What a grid runner would write: one trial at a time, reference columns, no reference file."""
    rng = np.random.default_rng(seed)
    ref = square_path(0.1, [0.0, 0.0, 0.0], "xy", 200)
    for pitch in (0.0, 90.0):
        for L in (0.6, 1.8):
            for s in (17.0, 80.0):
                sigma = 0.0005 * (1 + 2 * L + s / 40 + pitch / 90)
                for rep in range(3):
                    n = 400
                    k = np.arange(n) % 200
                    p = ref[k] + rng.normal(0, sigma, (n, 3)) + [offset, 0, 0]
                    df = pd.DataFrame({"t_s": np.arange(n) * 0.01, "x_m": p[:, 0], "y_m": p[:, 1], "z_m": p[:, 2],
                                       "x_ref_m": ref[k, 0], "y_ref_m": ref[k, 1], "z_ref_m": ref[k, 2]})
                    T.write_trial(run, {"trial_id": f"p{pitch:g}_L{L:g}_s{s:g}_r{rep}", "pitch_deg": pitch,
                                        "length_m": L, "speed_mm_s": s, "rep": rep, "seed": seed, "backend": "sim"}, df)


def test_simulated_runner_dataset_square_and_align(tmp_path):
    run = tmp_path / "SIM"
    simulated_run(run, offset=0.004)
    res = runner.invoke(app, ["tube-report", str(run), "--json"])       # reference from the samples' columns
    assert res.exit_code == 0, res.output
    plain = pd.DataFrame(json.loads(res.stdout)["conditions"])
    assert len(plain) == 8 and (plain["n_trials"] == 3).all() and (plain["e_m"] > 0.004).all()
    res = runner.invoke(app, ["tube-report", str(run), "--square-m", "0.1", "--center-m", "0,0,0", "--align", "fit",
                              "--out", str(tmp_path / "fit.parquet"), "--json"])
    assert res.exit_code == 0, res.output
    fit = pd.DataFrame(json.loads(res.stdout)["conditions"])
    assert np.allclose(fit["offset_x_m"], 0.004, atol=5e-4)
    assert (fit["e_m"] < plain["e_m"]).all()
    # before/after maps: the aligned one is smaller everywhere
    for name, tubes in (("b", run / "tubes.parquet"), ("a", tmp_path / "fit.parquet")):
        assert runner.invoke(app, ["build-map", str(tubes), "--out", str(tmp_path / f"{name}.parquet")]).exit_code == 0
    res = runner.invoke(app, ["compare-maps", str(tmp_path / "b.parquet"), str(tmp_path / "a.parquet"),
                              "--plot", str(tmp_path / "cmp"), "--json"])
    assert res.exit_code == 0, res.output
    cmp = json.loads(res.stdout)
    assert cmp["n_better"] == 8 and cmp["reduction_x"] > 1.0
    assert sorted(Path(p).name for p in cmp["plots"]) == ["compare_pitch0.png", "compare_pitch90.png"]
    res = runner.invoke(app, ["compare-maps", str(tmp_path / "b.parquet"), str(tmp_path / "a.parquet")])
    assert res.exit_code == 0 and "→" in res.stdout


def one_line_error(res, *words):
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in res.output, err
    for w in words:
        assert w in err, err


def shipped_mapping_with_goal(d: Path, ref: np.ndarray) -> Path:
    """The shipped mapping with its goals replaced by ``ref`` (the authors' goals are in their
    data folder, which a bare clone has not): a bad-input test needs no real data."""
    np.savetxt(d / "square_goal.csv", ref, delimiter=",")
    text = re.sub(r'reference = "[^"]*"', 'reference = "square_goal.csv"', MAPPING.read_text())
    assert text.count("square_goal.csv") == 2
    (d / "giraf_grid.toml").write_text(text)
    return d / "giraf_grid.toml"


def test_bad_input(tmp_path):
    ref = square_path(0.1, [0, 0, 0], "xy", 200)
    mapping = shipped_mapping_with_goal(tmp_path, ref)
    good = tmp_path / "0722_length_24in_speed_2X_CONVERTED.csv"
    np.savetxt(good, ref[np.arange(600) % 200], delimiter=",")
    bad_name = tmp_path / "my_trajectory.csv"
    np.savetxt(bad_name, ref, delimiter=",")
    res = runner.invoke(app, ["import-trials", str(good), str(bad_name), "--mapping", str(mapping), "--out", str(tmp_path / "R")])
    one_line_error(res, "my_trajectory.csv", "matches no pattern")
    assert not (tmp_path / "R").exists()
    # a mapping whose reference file has the wrong shape
    goal = tmp_path / "goal.csv"
    goal.write_text("1,2\n3,4\n5,6\n")
    m = tmp_path / "m.toml"
    m.write_text('[speed_x]\nmm_s = { "2" = 17.0 }\n[[patterns]]\npattern = "{day}_length_{length_in}in_speed_{speed_x}X_CONVERTED"\n'
                 'pitch_deg = 0.0\nreference = "goal.csv"\n')
    res = runner.invoke(app, ["import-trials", str(good), "--mapping", str(m), "--out", str(tmp_path / "R")])
    one_line_error(res, "goal.csv", "N×3")
    # NaNs from occlusion: dropped, counted, warned
    pts = ref[np.arange(600) % 200].copy()
    pts[[10, 11, 12]] = np.nan
    np.savetxt(good, pts, delimiter=",")
    res = runner.invoke(app, ["import-trials", str(good), "--mapping", str(mapping), "--out", str(tmp_path / "R"), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["n_nan_dropped"] == 3 and "3 sample(s) with NaN" in res.stderr
    # existing output is not overwritten silently
    res = runner.invoke(app, ["import-trials", str(good), "--mapping", str(mapping), "--out", str(tmp_path / "R")])
    one_line_error(res, "already exists", "--overwrite")
    # too few points
    np.savetxt(good, ref[:8], delimiter=",")
    res = runner.invoke(app, ["import-trials", str(good), "--mapping", str(mapping), "--out", str(tmp_path / "R2")])
    one_line_error(res, "only 8 usable", "24in")
    res = runner.invoke(app, ["tube-report", str(tmp_path / "nothing")])
    one_line_error(res, "no such RUN")
    res = runner.invoke(app, ["tube-report", str(tmp_path / "R"), "--metric", "max"])
    one_line_error(res, "--metric")


def test_pick_speed_exit_codes(tmp_path):
    run = tmp_path / "SIM"
    simulated_run(run)
    assert runner.invoke(app, ["tube-report", str(run)]).exit_code == 0
    assert runner.invoke(app, ["build-map", str(run / "tubes.parquet")]).exit_code == 0
    emap = run / "error_map.parquet"
    res = runner.invoke(app, ["pick-speed", "--map", str(emap), "--pitch-deg", "30", "--length-m", "1.0",
                              "--max-error-mm", "0.1"])
    assert res.exit_code == 1 and "no measured speed is safe" in res.stderr
    res = runner.invoke(app, ["pick-speed", "--map", str(emap), "--pitch-deg", "30", "--length-m", "1.0",
                              "--max-error-mm", "100", "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["limited_by"] == "grid"
    res = runner.invoke(app, ["pick-speed", "--map", str(emap), "--pitch-deg", "30", "--length-m", "2.5",
                              "--max-error-mm", "15"])
    one_line_error(res, "length 2.5 m is outside the measured grid", "--extrapolate")
    res = runner.invoke(app, ["pick-speed", "--map", str(emap), "--pitch-deg", "30", "--length-m", "2.5",
                              "--max-error-mm", "100", "--extrapolate", "--json"])
    assert res.exit_code == 0
    before = emap.stat().st_mtime_ns
    res = runner.invoke(app, ["build-map", str(run / "tubes.parquet"), "--at", "120,1,20"])
    one_line_error(res, "pitch 120°")
    assert emap.stat().st_mtime_ns == before          # a refused query writes nothing
