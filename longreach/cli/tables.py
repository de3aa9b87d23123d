"""Rich tables several commands print (rich is imported when one is drawn: `longreach --help` stays cheap)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from rich.table import Table


def speed_length_table(cells, pitch: float, title: str, cell: Callable) -> "Table":
    """One pitch of a condition table as a grid: a row per length, a column per speed, each cell
    ``cell(row)`` of that condition's row ("" where the grid has no such condition)."""
    import numpy as np
    from rich.table import Table

    sub = cells[np.isclose(cells["pitch_deg"], pitch)]
    t = Table(title=title)
    t.add_column("L (m) \\ s (mm/s)", no_wrap=True)
    speeds = sorted(sub["speed_mm_s"].unique())
    for s in speeds:
        t.add_column(f"{s:g}", justify="right", no_wrap=True)
    for L in sorted(sub["length_m"].unique()):
        row = []
        for s in speeds:
            r = sub[np.isclose(sub["length_m"], L) & np.isclose(sub["speed_mm_s"], s)]
            row.append("" if r.empty else cell(r.iloc[0]))
        t.add_row(f"{L:g}", *row)
    return t
