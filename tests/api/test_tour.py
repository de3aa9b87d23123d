"""examples/api_tour.py runs (in this process, as a notebook would), and its results behave:
the authors' numbers, report/_repr_html_/plot/to_dict of every result, the CLI's diagnose text."""

from __future__ import annotations

import os
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
TOUR = ROOT / "examples" / "api_tour.py"
pytestmark = [pytest.mark.realdata, pytest.mark.slow]


@pytest.fixture(scope="module")
def tour(giraf, tmp_path_factory):
    out = tmp_path_factory.mktemp("tour")
    argv, env = sys.argv, os.environ.get("LONGREACH_GIRAF")
    sys.argv, os.environ["LONGREACH_GIRAF"] = [str(TOUR), str(out)], str(giraf)
    try:
        ns = runpy.run_path(str(TOUR), run_name="__main__")
    finally:
        sys.argv = argv
        if env is None:
            os.environ.pop("LONGREACH_GIRAF", None)
        else:
            os.environ["LONGREACH_GIRAF"] = env
    ns["OUT_DIR"] = out
    return ns


def test_tour_runs_and_writes_its_figure(tour):
    png = tour["OUT_DIR"] / "api_tour.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(tour["fig"].axes) >= 4  # four panels drawn into the caller's axes (+ a colour bar)


def test_calibration_is_the_papers(tour):
    assert tour["cal"].EI_Nm2 == pytest.approx(91.246, abs=5e-4)
    assert tour["summary"]["EI_Nm2"] == tour["cal"].EI_Nm2


def test_diagnosis_result(tour, giraf):
    """docs/explain.md: the authors' file, base model 6.35 → 1.72 mm (CV 2.06 mm) with two effects."""
    from matplotlib.figure import Figure

    d = tour["diag"]
    assert d.selected == ["precurvature", "shear"]
    body = d.to_dict()
    assert body["rms_before_m"] == pytest.approx(6.349e-3, abs=5e-6)
    assert body["rms_after_m"] == pytest.approx(1.716e-3, abs=5e-6)
    assert body["cv_rms_after_m"] == pytest.approx(2.061e-3, abs=5e-6)
    assert body["adequate"] is False and body["verdict"] == "inadequate"
    text = repr(d)
    assert "\n" not in text and len(text) < 200 and "DataFrame" not in text
    html = d._repr_html_()
    assert html.count("<table>") == 2 and "shoulder_compliance" in html and "verdict" in html
    fig = d.plot()
    assert isinstance(fig, Figure)
    y = fig.axes[0].lines[0].get_ydata()
    np.testing.assert_allclose(y, [s["rms_m"] * 1e3 for s in body["steps"]])
    sheet = giraf / "cantilever_deflection" / "deflection_test_040425.csv"
    out = subprocess.run([sys.executable, "-m", "longreach", "diagnose", str(sheet), "--tip-mass-kg", "0.025484",
                          "--rho-kg-m", "0.188"], capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "COLUMNS": "100"}, timeout=900)
    assert out.returncode == 0, out.stderr
    cli = "\n".join(line.rstrip() for line in out.stdout.rstrip("\n").splitlines())
    assert d.report() == cli  # the same text the command prints


def test_grid_tubes_and_speed(tour):
    grid, tubes, speed = tour["grid"], tour["tubes"], tour["speed"]
    g = grid.to_dict()
    assert (g["n_trials"], g["n_run"], g["n_ok"], g["n_failed"]) == (2, 2, 2, 0)
    assert g["motion_s"] > 0 and g["real_time_factor"] == pytest.approx(g["motion_s"] / g["wall_s"])
    trials, samples = grid.trials()
    assert sorted(trials["speed_mm_s"]) == [17, 80] and samples["trial_id"].nunique() == 2
    conds = pd.DataFrame(tubes.to_dict()["conditions"]).sort_values("speed_mm_s")
    e17, e80 = conds["e_m"].to_numpy(float)
    assert 0 < e17 < e80 < 0.1  # faster is worse (the paper's Fig. 5), both below the 0.15 m divergence limit
    # eq. 12 on a two-speed map: linear in s between the two measured speeds
    want = 17 + (0.004 - e17) / (e80 - e17) * (80 - 17) if e17 <= 0.004 < e80 else None
    got = speed.to_dict()["speed_mm_s"]
    assert (got is None and want is None) or got == pytest.approx(want, rel=1e-9)
    for r in (grid, tubes, speed):
        assert "\n" not in repr(r) and ("<table>" in r._repr_html_() or "<p>" in r._repr_html_())
        assert r.report().strip()
        assert r.plot().axes


def test_pick_speed_per_hook_from_a_dataframe(tour):
    import longreach as lr

    hooks = pd.DataFrame({"hook": ["A", "B"], "pitch_deg": [0.0, 0.0], "length_m": [0.6, 0.6]})
    r = lr.pick_speed(tour["tubes"], 0.004, hooks=hooks)
    table = r.to_dict()["hooks"]
    assert [h["hook"] for h in table] == ["A", "B"]
    assert table[0]["speed_mm_s"] == pytest.approx(tour["speed"].speed_mm_s)
    assert "speed per hook" in r.report() and r.plot().axes


def test_bad_run_arguments_are_one_line_errors(tour, tmp_path):
    import longreach as lr
    from longreach.errors import ConfigError, DataError

    with pytest.raises(DataError, match="hooks: missing column"):
        lr.pick_speed(tour["tubes"], 0.004, hooks=pd.DataFrame({"pitch_deg": [0.0]}))
    with pytest.raises(ConfigError, match="pitch_deg and length_m"):
        lr.pick_speed(tour["tubes"], 0.004)
    with pytest.raises(ConfigError, match="max_error_m"):
        lr.pick_speed(tour["tubes"], -1.0, pitch_deg=0, length_m=0.6)
    with pytest.raises(ConfigError, match="metric"):
        lr.tube_report(tour["grid"], metric="p99")
    with pytest.raises(DataError, match="no such RUN"):
        lr.tube_report(tmp_path / "nothing")
    with pytest.raises(ConfigError, match="unknown \\[grid\\] key"):
        lr.grid_spec(pitches=[0])
    assert not (tmp_path / "nothing").exists()


def test_diagnose_takes_the_lab_sheet_as_a_dataframe(tour, giraf):
    import longreach as lr

    sheet = pd.read_csv(giraf / "cantilever_deflection" / "deflection_test_040425.csv")
    d = lr.diagnose(sheet, tip_mass_kg=0.025484, rho_kg_m=0.188)
    assert d.selected == tour["diag"].selected
    assert d.to_dict()["rms_after_m"] == pytest.approx(tour["diag"].to_dict()["rms_after_m"], rel=1e-9)
    assert d.report().startswith("diagnose <DataFrame>: 53 measurements")
