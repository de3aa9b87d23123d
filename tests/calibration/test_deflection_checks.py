"""One check of a deflection table serves the file reader and the in-memory frame; each names
the bad row in its own counting (a CSV's line, a frame's row)."""

import pandas as pd
import pytest

from longreach.analysis.measurements import measurements_from_frame
from longreach.calibration.deflection import read_deflection
from longreach.errors import DataError

ROWS = {"length_m": [0.5, -0.4, 1.0], "deflection_m": [0.001, 0.002, 0.004]}


def test_a_non_positive_length_is_named_by_csv_line_in_a_file(tmp_path):
    path = tmp_path / "d.csv"
    pd.DataFrame(ROWS).to_csv(path, index=False)
    with pytest.raises(DataError, match=r"d\.csv: column 'length_m', row 3: length must be positive"):
        read_deflection(path)


def test_a_non_positive_length_is_named_by_frame_row_in_a_frame():
    with pytest.raises(DataError, match=r"<table>: column 'length_m', row 1: length must be positive"):
        measurements_from_frame(pd.DataFrame(ROWS), "static")


def test_both_take_the_same_defaults_and_need_the_same_columns(tmp_path):
    good = {"length_m": [0.5, 1.0], "deflection_m": [0.001, 0.004]}
    path = tmp_path / "g.csv"
    pd.DataFrame(good).to_csv(path, index=False)
    frame = read_deflection(path).frame
    assert (frame["load_n"] == 0).all() and (frame["pitch_deg"] == 0).all()
    with pytest.raises(DataError, match="deflection_m"):
        measurements_from_frame(pd.DataFrame({"length_m": [0.5]}), "static")
