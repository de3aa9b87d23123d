"""fit_vibration on the authors' step records (README: cantilever 39.1 %, + joint_compliance 9.7 %)."""

from __future__ import annotations

import pytest

import longreach as lr
from longreach.errors import ConfigError

pytestmark = pytest.mark.realdata


def test_step_records(giraf):
    from matplotlib.figure import Figure

    records = sorted((giraf / "resonance_step_velocity").glob("*_trial1.csv"))
    r = lr.fit_vibration(records, window="full", length_offset_m=0.265, effects="joint_compliance")
    d = r.to_dict()
    assert [m["effects"] for m in d["comparison"]] == [[], ["joint_compliance"]]
    assert d["comparison"][0]["rms_rel"] == pytest.approx(0.391, abs=5e-4)
    assert d["model"]["rms_rel"] == pytest.approx(0.097, abs=5e-4)
    assert len(r.frequencies) == len(records) and set(r.frequencies.columns) >= {"length_m", "f_hz", "zeta"}
    text = r.report()
    assert "the chosen effects cut the cantilever's relative RMS error 4.0×" in text
    assert "cantilever + joint_compliance" in r._repr_html_()
    fig = r.plot()
    curves = [ln.get_label() for ln in fig.axes[0].lines if ln.get_label().startswith("cantilever")]
    assert isinstance(fig, Figure) and curves == ["cantilever", "cantilever + joint_compliance"]  # one per model
    assert "\n" not in repr(r) and "9.7%" in repr(r)


def test_bad_window_and_no_records():
    with pytest.raises(ConfigError):
        lr.fit_vibration([])
    with pytest.raises(Exception, match="window"):
        lr.fit_vibration(["x.csv"], window="later")
