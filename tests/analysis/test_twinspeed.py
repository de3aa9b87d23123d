"""pick-speed --truth: each hook's s* from a simulated twin beside the measured map's."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.cli import app
from longreach.analysis.twinspeed import twin_speeds
from longreach.experiments.speed import pick_on_curve


def test_pick_on_curve_known_answers():
    s = [17.0, 33.0, 50.0]
    p = pick_on_curve(s, [0.005, 0.010, 0.020], 0, 1, 0.015)      # crosses halfway from 33 to 50
    assert p.speed_mm_s == pytest.approx(41.5) and p.limited_by == "error"
    p = pick_on_curve(s, [0.005, 0.020, 0.008], 0, 1, 0.015)      # never jumps past a violation
    assert p.speed_mm_s == pytest.approx(17 + 16 * (10 / 15)) and p.limited_by == "error"
    assert pick_on_curve(s, [0.001, 0.002, 0.003], 0, 1, 0.015).limited_by == "grid"
    assert not pick_on_curve(s, [0.02, 0.03, 0.04], 0, 1, 0.015).safe


def test_twin_speeds_follow_the_simulated_errors():
    hooks = pd.DataFrame({"hook": ["a"], "pitch_deg": [0.0], "length_m": [0.9]})
    speeds = [17.0, 80.0]
    out = twin_speeds(None, hooks, speeds, 1.0, repetitions=1).iloc[0]   # ē of 1 m: never reached
    e = list(out["e_by_speed_m"].values())
    assert len(e) == 2 and 0 < e[0] < e[1] < 0.1  # the default plant's error grows with speed
    assert out["limited_by"] == "grid" and out["speed_mm_s"] == 80.0
    # an ē halfway between: s* halfway, by the map's rule on the twin's curve
    assert pick_on_curve(speeds, e, 0, 0.9, 0.5 * (e[0] + e[1])).speed_mm_s == pytest.approx(48.5, rel=1e-6)


def test_cli_truth_needs_hooks(tmp_path):
    res = CliRunner().invoke(app, ["pick-speed", "--map", "x.parquet", "--max-error-mm", "15", "--truth",
                                   "experiments/giraf_twin.toml"])
    assert res.exit_code == 2 and "--hooks" in res.output


def test_cli_bad_spec_is_refused_before_anything_is_simulated(tmp_path):
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    hooks = tmp_path / "hooks.csv"
    hooks.write_text("hook,pitch_deg,length_m\n1,0,0.9\n")
    bad = tmp_path / "bad_grid.toml"
    bad.write_text("[controller]\nfeedforward = 'half'\n")
    for spec, words in ((tmp_path / "nope.toml", "--spec"), (bad, "bad_grid.toml")):
        res = CliRunner().invoke(app, ["pick-speed", "--map", str(root / "experiments" / "giraf_published_errors.csv"),
                                       "--max-error-mm", "15", "--hooks", str(hooks), "--truth",
                                       str(root / "experiments" / "giraf_twin.toml"), "--spec", str(spec)])
        assert res.exit_code == 2, res.output
        assert words in res.output and len(res.output.strip().splitlines()) == 1, res.output


def test_a_twin_that_names_its_boards_gives_the_s_star_of_its_own_map(tmp_path):
    """[experiment] boards: the twin's grid on those boards (the map's pitches and lengths), interpolated
    to the hook by the map's rule — at a grid node e(s) is that simulated condition's own task error."""
    from longreach.analysis.gridcompare import condition_errors, simulate_conditions
    from longreach.drivers.sim.truth import load_truth

    f = tmp_path / "twin.toml"
    f.write_text('[experiment.boards]\n"0" = [0.0, -90.0, 0.0]\n[plant.effects.yaw_spring]\ncompliance_rad_Nm = 0.02\n')
    twin = load_truth(f)
    speeds = [17.0, 80.0]
    hooks = pd.DataFrame({"hook": ["node", "between"], "pitch_deg": [0.0, 45.0], "length_m": [0.9, 0.75]})
    out = twin_speeds(twin, hooks, speeds, 1.0, repetitions=1, grid=([0.0, 90.0], [0.6, 0.9]))
    cond = pd.DataFrame([(0.0, 0.9, v, "0,-90,0") for v in speeds],
                        columns=["pitch_deg", "length_m", "speed_mm_s", "board_wrist_deg"])
    e, _ = condition_errors(simulate_conditions(twin, cond, repetitions=1))
    assert list(out.iloc[0]["e_by_speed_m"].values()) == pytest.approx(e.sort_values("speed_mm_s")["point95_m"].tolist(),
                                                                        rel=1e-9)
    assert out.iloc[1]["limited_by"] == "grid" and len(out.iloc[1]["e_by_speed_m"]) == 2
    # without the grid (or without boards) each hook is simulated where it is, as before
    direct = twin_speeds(twin, hooks.iloc[[0]], speeds, 1.0, repetitions=1).iloc[0]
    assert list(direct["e_by_speed_m"].values()) != pytest.approx(list(out.iloc[0]["e_by_speed_m"].values()), rel=1e-3)


def test_a_twin_records_its_error_spread_and_its_s_star_range_follows_it(tmp_path):
    """[experiment] log_ratio_rms σ: each hook's s* is also picked on e(s)·e^σ (cautious) and e(s)·e^−σ
    (bold). On the default plant's curve, known by the map's rule: the cautious s* is where e·e^σ
    crosses ē, i.e. where e crosses ē·e^−σ."""
    from longreach.drivers.sim.truth import load_truth

    f = tmp_path / "twin.toml"
    f.write_text("[experiment]\nlog_ratio_rms = 0.2\n")
    twin = load_truth(f)
    assert twin.log_ratio_rms == 0.2
    hooks = pd.DataFrame({"hook": ["a"], "pitch_deg": [0.0], "length_m": [0.9]})
    speeds = [17.0, 50.0, 80.0]
    plain = twin_speeds(None, hooks, speeds, 1.0, repetitions=1).iloc[0]
    e = np.asarray(list(plain["e_by_speed_m"].values()))
    e_bar = float(np.sqrt(e[0] * e[1]))          # between the two slower speeds
    out = twin_speeds(twin, hooks, speeds, e_bar, repetitions=1).iloc[0]
    assert plain["speed_cautious_mm_s"] is None and plain["log_ratio_rms"] is None   # no spread recorded
    assert out["speed_cautious_mm_s"] == pytest.approx(
        pick_on_curve(speeds, e, 0, 0.9, e_bar * np.exp(-0.2)).speed_mm_s, rel=1e-9)
    assert out["speed_bold_mm_s"] == pytest.approx(pick_on_curve(speeds, e, 0, 0.9, e_bar * np.exp(0.2)).speed_mm_s,
                                                   rel=1e-9)
    assert out["speed_cautious_mm_s"] < out["speed_mm_s"] < out["speed_bold_mm_s"]


@pytest.mark.parametrize("bad", ["laps = 0", "laps = 2.5", "log_ratio_rms = -1", 'log_ratio_rms = "x"'])
def test_bad_experiment_laps_or_spread_is_refused(tmp_path, bad):
    from longreach.drivers.sim.truth import load_truth
    from longreach.errors import ConfigError

    f = tmp_path / "t.toml"
    f.write_text(f"[experiment]\n{bad}\n")
    with pytest.raises(ConfigError, match=r"\[experiment\]"):
        load_truth(f)


def test_an_unsafe_side_s_star_is_never_shown_without_its_spread(tmp_path):
    """A twin s* above the measured map's is on the unsafe side: pick-speed --truth warns with σ's s*."""
    from longreach.cli.speed_twin import _unsafe_warnings

    row = {"hook": "1", "map_speed_mm_s": 45.5, "twin_speed_mm_s": 60.1, "twin_speed_cautious_mm_s": 41.0,
           "unsafe_side": True}
    (w,) = _unsafe_warnings([row], 0.27)
    assert "unsafe side" in w and "41.0 mm/s" in w and "0.27" in w
    (w,) = _unsafe_warnings([row], None)
    assert "unsafe side" in w and "unknown" in w
    assert _unsafe_warnings([{**row, "unsafe_side": False}], 0.27) == []
    assert "take the map's s*" not in _unsafe_warnings([row], 0.27)[0]
    (w,) = _unsafe_warnings([{**row, "twin_speed_cautious_mm_s": 48.0}], 0.27)   # even the cautious one is fast
    assert "48.0 mm/s" in w and "still above the measured map's: take the map's s* here" in w
