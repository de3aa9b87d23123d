"""longreach.calibrate_ei on the authors' cantilever test: the paper's EI, the CLI's text."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import longreach as lr
from longreach.errors import ConfigError, DataError, LongreachError

ROOT = Path(__file__).resolve().parents[2]
CAP_KG, RHO = 0.025484, 0.188  # the authors' end cap and boom density (README, calibrate-ei)
pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def sheet(giraf) -> Path:
    return giraf / "cantilever_deflection" / "deflection_test_040425.csv"


@pytest.fixture(scope="module")
def cal(sheet):
    return lr.calibrate_ei(sheet, tip_mass_kg=CAP_KG, rho_kg_m=RHO)


def test_one_liner_reproduces_the_papers_ei(sheet):
    """The acceptance's one-liner, in a fresh interpreter: EI = 91.246 N·m² and RMS 6.35 mm."""
    code = (f"import longreach as lr; r = lr.calibrate_ei({str(sheet)!r}, tip_mass_kg={CAP_KG}, rho_kg_m={RHO}); "
            "print(r.report()); print('EI=%.3f RMS=%.2f' % (r.EI_Nm2, r.rms_m * 1e3))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "EI=91.246 RMS=6.35" in out.stdout
    assert "gravity_bending.EI │ 91.2463" in out.stdout
    assert "RMS residual 6.349 mm over 53 measurements" in out.stdout


def test_values_and_summary(cal):
    assert cal.EI_Nm2 == pytest.approx(91.246, abs=5e-4)
    assert cal.rms_m == pytest.approx(6.35e-3, abs=5e-6)
    lo, hi = cal.EI_ci95_Nm2
    assert lo < 91.246 < hi and hi - lo < 5  # the README's [89.56, 93.00]
    d = cal.to_dict()
    assert d["n"] == 53 and d["effects"] == {"gravity_bending": {"EI": pytest.approx(cal.EI_Nm2)}}
    assert d["by_condition"][0]["variable"] == "load_n" and d["by_condition"][0]["mean"] == pytest.approx(9.04e-3,
                                                                                                        abs=5e-6)


def test_report_is_the_text_the_cli_prints(cal, sheet):
    """report() is calibrate-ei's summary, character for character (at the same width)."""
    env = {**os.environ, "COLUMNS": "100"}
    out = subprocess.run([sys.executable, "-m", "longreach", "calibrate-ei", str(sheet), "--tip-mass-kg", str(CAP_KG),
                          "--rho-kg-m", str(RHO)], capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    cli = "\n".join(line.rstrip() for line in out.stdout.rstrip("\n").splitlines())
    assert cal.report().replace(str(sheet), "DATA") == cli.replace(str(sheet), "DATA")


def test_a_dataframe_gives_the_same_fit(cal, sheet):
    """The lab sheet as a DataFrame (headers with units in mm) is the same data as the file."""
    r = lr.calibrate_ei(pd.read_csv(sheet), tip_mass_kg=CAP_KG, rho_kg_m=RHO)
    assert r.EI_Nm2 == pytest.approx(cal.EI_Nm2, rel=1e-12)
    assert r.rms_m == pytest.approx(cal.rms_m, rel=1e-12)


def test_repr_html_plot(cal):
    from matplotlib.figure import Figure

    text = repr(cal)
    assert "\n" not in text and len(text) < 200 and "EI=91.246" in text
    html = cal._repr_html_()
    assert html.count("<table>") == 2 and "gravity_bending.EI" in html and "load_n" in html
    fig = cal.plot()
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert len(ax.collections[0].get_offsets()) == 53  # every measurement drawn
    mine = Figure()
    target = mine.add_subplot()
    assert cal.plot(ax=target) is mine  # drawn into the caller's axes, their figure returned


def test_effects_are_fitted_with_the_base(sheet):
    r = lr.calibrate_ei(sheet, effects="precurvature", tip_mass_kg=CAP_KG, rho_kg_m=RHO)
    assert "precurvature" in r.to_dict()["effects"]
    assert r.rms_m < 6.35e-3  # one more parameter cannot fit worse


@pytest.mark.parametrize("kwargs, word", [({"tip_mass_kg": -1}, "tip_mass_kg"), ({"rho_kg_m": 0}, "rho_kg_m"),
                                          ({"noise_mm": float("nan")}, "noise_mm"),
                                          ({"effects": "no_such_effect"}, "no_such_effect")])
def test_bad_arguments_are_one_line_errors(sheet, kwargs, word):
    with pytest.raises(LongreachError) as exc:
        lr.calibrate_ei(sheet, **kwargs)
    assert word in str(exc.value) and "\n" not in str(exc.value)


def test_bad_data(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        lr.calibrate_ei(tmp_path / "missing.csv")
    with pytest.raises(DataError, match="deflection_m"):
        lr.calibrate_ei(pd.DataFrame({"length_m": [1.0, 2.0], "f_hz": [3.0, 1.0]}))
    with pytest.raises(ConfigError):
        lr.start_model("sideways")
