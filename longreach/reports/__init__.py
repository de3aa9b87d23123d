"""Plain-text and HTML renderings of results: the text the commands print, without a terminal.

``Printer`` collects what a command would print to its rich console (tables included) and
gives it back as plain text (no colour, no markup); ``html_table`` writes a table of
records as HTML for notebooks (``_repr_html_`` of ``longreach.results``).
"""

from __future__ import annotations

import html
import io
import math
from typing import Iterable, Sequence

WIDTH = 100  # characters: a notebook cell or a terminal, the tables wrap beyond it


class Printer:
    """A rich console writing into a string: ``print`` as the CLI's ``console.print``, ``text()`` at the end."""

    def __init__(self, width: int = WIDTH):
        from rich.console import Console

        self._buf = io.StringIO()
        self.console = Console(file=self._buf, width=width, color_system=None, force_terminal=False,
                               force_jupyter=False, legacy_windows=False, highlight=False, soft_wrap=False)

    def print(self, *objects, **kwargs) -> None:
        self.console.print(*objects, **kwargs)

    def text(self) -> str:
        return "\n".join(line.rstrip() for line in self._buf.getvalue().rstrip("\n").splitlines())


def table(title: str | None, columns: Sequence[str]):
    """A rich Table with these columns (the CLI's look)."""
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=None if title is None else escape(title))
    for col in columns:
        t.add_column(escape(col))  # "mean [mm]" is a unit, not a rich style
    return t


def _cell(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return "–" if not math.isfinite(value) else f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_cell(v) for v in value) + "]"
    return str(value)


def html_table(rows: Iterable[dict] | Iterable[Sequence], columns: Sequence[str], caption: str | None = None,
               keys: Sequence[str] | None = None) -> str:
    """An HTML table of ``rows`` (dicts read by ``keys``, default ``columns``; or sequences), escaped."""
    keys = list(keys or columns)
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in columns)
    body = []
    for r in rows:
        cells = [r.get(k) for k in keys] if isinstance(r, dict) else list(r)
        body.append("<tr>" + "".join(f"<td>{html.escape(_cell(c))}</td>" for c in cells) + "</tr>")
    cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def html_lines(lines: Iterable[str]) -> str:
    """Paragraph lines (warnings, verdicts) as escaped HTML."""
    return "".join(f"<p>{html.escape(str(s))}</p>" for s in lines if s)


def mm(x: float | None, unit: str = "m") -> str:
    """A residual in report units: mm for metres, % for relative errors, – for none."""
    if x is None or not math.isfinite(x):
        return "–"
    return f"{x * 1e3:.3f} mm" if unit == "m" else f"{x * 100:.2f} %"
