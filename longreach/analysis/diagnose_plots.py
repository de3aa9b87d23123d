"""Figures of a diagnosis: the error falling step by step, the ranking, residuals before/after."""

from __future__ import annotations

import math

import numpy as np

from .diagnosis import Diagnosis


def plot_diagnosis(diag: Diagnosis, out_dir, stem: str = "diagnose") -> list:
    """The error falling step by step (RMS and CV RMS), the first ranking, residuals before/after."""
    from pathlib import Path

    from ..plotting import new_figure, save_figure
    from .compare import compare, plot_comparison

    out_dir = Path(out_dir)
    scale, unit = (1e3, "mm") if diag.data.unit == "m" else (100.0, "%")
    fig, axes = new_figure(ncols=2)
    ax = axes[0][0]
    labels = ["start"] + [f"+ {s.added}" + (f" + {s.together_with}" if s.together_with else "")
                          for s in diag.steps[:-1]]
    x = np.arange(len(diag.steps))
    ax.plot(x, [s.result.rms * scale for s in diag.steps], "o-", label="RMS (in sample)")
    cv = [s.cv_rms * scale if s.cv_rms is not None else np.nan for s in diag.steps]
    if np.isfinite(cv).any():
        ax.plot(x, cv, "s--", label="CV RMS (lengths held out)")
    ax.set_xticks(x, labels[: len(x)] if len(labels) >= len(x) else labels + [""] * (len(x) - len(labels)),
                  rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(f"RMS residual [{unit}]")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title(f"the error falling: {diag.rms_before * scale:.3g} → {diag.rms_after * scale:.3g} {unit}")
    ax = axes[0][1]
    ranked = [c for c in diag.ranking if math.isfinite(c.delta_bic)]
    colours = ["C2" if c.eligible and c.delta_bic >= diag.threshold else "C7" if c.eligible else "C3" for c in ranked]
    ax.barh([c.effect for c in ranked][::-1], [c.delta_bic for c in ranked][::-1], color=colours[::-1])
    ax.axvline(diag.threshold, color="k", lw=0.8, ls="--", label=f"ΔBIC = {diag.threshold:g}")
    ax.set_xlabel("ΔBIC against the start model (higher = explains more)")
    ax.set_title("each candidate alone (red: implausible)")
    ax.legend(fontsize=8)
    paths = [save_figure(fig, out_dir / f"{stem}_steps.png")]
    cmp = compare(diag.data, [("start", diag.start.model), ("selected", diag.model)])
    paths += plot_comparison(cmp, out_dir, stem=stem)
    return paths
