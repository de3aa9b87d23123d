"""The condition grid compare-grid and compare-maps print (cli.tables.speed_length_table)."""

import pandas as pd
from rich.console import Console

from longreach.cli.tables import speed_length_table


def _text(table) -> str:
    console = Console(width=200, record=True, color_system=None)
    console.print(table)
    return console.export_text()


def test_a_row_per_length_a_column_per_speed_of_one_pitch_only():
    cells = pd.DataFrame({"pitch_deg": [0.0, 0.0, 0.0, 90.0], "length_m": [0.5, 0.5, 1.8, 0.5],
                          "speed_mm_s": [40.0, 80.0, 40.0, 40.0], "e": [1.0, 2.0, 3.0, 99.0]})
    t = speed_length_table(cells, 0.0, "pitch 0°", lambda r: f"e{r['e']:g}")
    assert [c.header for c in t.columns] == ["L (m) \\ s (mm/s)", "40", "80"]
    assert list(t.columns[0].cells) == ["0.5", "1.8"]
    assert list(t.columns[1].cells) == ["e1", "e3"] and list(t.columns[2].cells) == ["e2", ""]  # 1.8 m at 80: none
    text = _text(t)
    assert "pitch 0°" in text and "e99" not in text  # the other pitch's cell is not shown


def test_a_pitch_matches_within_rounding():
    cells = pd.DataFrame({"pitch_deg": [45.0 + 1e-12], "length_m": [1.0], "speed_mm_s": [10.0], "e": [7.0]})
    t = speed_length_table(cells, 45.0, "", lambda r: f"{r['e']:g}")
    assert list(t.columns[1].cells) == ["7"]
