"""measurements_from_frame: the authors' lab sheet is deflection data; anything else a one-line DataError."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from longreach.analysis.measurements import measurements_from_frame, read_measurements
from longreach.errors import DataError


def test_lab_sheet_is_recognised_as_deflections(giraf):
    path = giraf / "cantilever_deflection" / "deflection_test_040425.csv"
    raw = pd.read_csv(path)
    m = measurements_from_frame(raw)
    assert m.kind == "static" and len(m) == len(raw) == 53
    # the sheet's mm are metres here, as the file reader makes them
    np.testing.assert_allclose(m.frame["length_m"], raw["Boom Extension (mm)"] / 1000)
    np.testing.assert_allclose(m.frame["deflection_m"], raw["Deflection (mm)"] / 1000)
    np.testing.assert_allclose(m.frame["load_n"], raw["Applied Force (N)"])
    assert (m.frame["pitch_deg"] == 0).all()
    f = read_measurements(path)
    np.testing.assert_allclose(m.targets(), f.targets())
    assert raw.columns[0] == "Boom Extension (mm)"  # the caller's frame is not changed


def test_unrecognisable_frame_names_the_expected_columns():
    with pytest.raises(DataError) as exc:
        measurements_from_frame(pd.DataFrame({"time": [0.0, 1.0], "volts": [1.0, 2.0]}), source="scope.csv")
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("scope.csv:")
    for col in ("deflection_m", "f_hz", "x_m", "time, volts"):
        assert col in msg


def test_frequency_frame_without_length_is_a_data_error():
    with pytest.raises(DataError, match="length_m"):
        measurements_from_frame(pd.DataFrame({"f_hz": [3.0, 2.0]}))
    m = measurements_from_frame(pd.DataFrame({"length_m": [1.0, 2.0], "Frequency (Hz)": [3.0, 1.0]}))
    assert m.kind == "vibration" and m.measured.tolist() == [3.0, 1.0]


def test_unknown_unit_and_mm_values_are_refused():
    with pytest.raises(DataError, match="unknown unit"):
        measurements_from_frame(pd.DataFrame({"Boom Extension (furlong)": [1.0], "Deflection (mm)": [1.0]}))
    with pytest.raises(DataError, match="look like mm"):  # mm under a metres header
        measurements_from_frame(pd.DataFrame({"length_m": [257.0, 502.0], "deflection_m": [1.0, 3.0]}))
    with pytest.raises(DataError, match="unknown measurement kind"):
        measurements_from_frame(pd.DataFrame({"length_m": [1.0]}), kind="thermal")
