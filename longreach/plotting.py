"""Shared matplotlib set-up: consistent style, atomic PNG saving.

Importing this module leaves matplotlib's backend alone (a notebook keeps its own); the
command line chooses the headless Agg backend itself (``longreach.cli.main``).
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib.pyplot as plt

from .io.files import atomic_path


def new_figure(ncols: int = 1, nrows: int = 1, size=(5.5, 4.0)):
    fig, axes = plt.subplots(nrows, ncols, figsize=(size[0] * ncols, size[1] * nrows), squeeze=False)
    return fig, axes


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Save ``fig`` as PNG atomically and close it; returns the path."""
    path = Path(path)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path
