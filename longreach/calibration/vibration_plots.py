"""Figures of fit-vibration: each record's damped-sinusoid fit, and f_n and ζ against length.

Headless (Agg) and atomic: a figure is written to a temporary file and renamed.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..io import atomic_path  # noqa: E402
from .vibration import FrequencyModelFit, RecordFit  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return path


def _slug(name: str) -> str:
    return re.sub(r"[^0-9A-Za-z_.-]+", "_", Path(name).stem)


def plot_record(rf: RecordFit, path: str | os.PathLike) -> Path:
    """The whole signal with the window shaded, the fit over it, and the residuals."""
    f = rf.fit
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    t, y = rf.t_grid, rf.y
    ax.plot(t, y, lw=0.6, color="0.55", label=f"{rf.axis} (resampled)")
    sel = (t >= rf.t0_s) & (t <= rf.t1_s)
    tw = t[sel]
    ax.plot(tw, f.predict(tw - rf.t0_s), lw=1.2, color="tab:red",
            label=f"fit: f_n = {f.f_hz:.4g} Hz [{f.f_ci95_hz[0]:.4g}, {f.f_ci95_hz[1]:.4g}], "
                  f"ζ = {f.zeta:.3g}, R² = {f.r2:.3f}")
    env = f.amplitude * np.exp(-f.zeta * 2 * np.pi * f.f_hz * (tw - rf.t0_s))
    ax.plot(tw, f.offset + env, "k--", lw=0.7)
    ax.plot(tw, f.offset - env, "k--", lw=0.7)
    for a in (ax, axr):
        a.axvspan(rf.t0_s, rf.t1_s, color="tab:blue", alpha=0.08)
        a.axvline(rf.excitation.t_end_s, color="tab:green", lw=0.8, ls=":")
        a.grid(True, alpha=0.3)
    ax.set_ylabel("acceleration (m/s²)")
    ax.set_title(f"{rf.file}: L = {rf.record.length_m:.4g} m ({rf.window_mode} window "
                 f"{rf.t0_s:.2f}–{rf.t1_s:.2f} s)", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    axr.plot(tw, y[sel] - f.predict(tw - rf.t0_s), lw=0.5, color="tab:purple")
    axr.set_ylabel("residual")
    axr.set_xlabel("t (s, the record's clock)")
    return _save(fig, Path(path))


def plot_frequency_vs_length(fits: list[RecordFit], models: list[FrequencyModelFit],
                             path: str | os.PathLike) -> Path:
    """f_n (with 95% CIs) and ζ against free length, with each fitted model's curve."""
    L = np.array([r.record.length_m for r in fits])
    fhz = np.array([r.fit.f_hz for r in fits])
    lo = np.array([r.fit.f_ci95_hz[0] for r in fits])
    hi = np.array([r.fit.f_ci95_hz[1] for r in fits])
    z = np.array([r.fit.zeta for r in fits])
    zlo = np.array([r.fit.zeta_ci95[0] for r in fits])
    zhi = np.array([r.fit.zeta_ci95[1] for r in fits])
    fig, (ax, axz) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax.errorbar(L, fhz, yerr=[fhz - lo, hi - fhz], fmt="o", color="k", capsize=3, label="measured f_n (95% CI)")
    if len(L):
        grid = np.linspace(0.9 * L.min(), 1.1 * L.max(), 300)
        for m, style in zip(models, ("--", "-", "-.", ":")):
            mass = float(np.median(m.tip_mass_kg))
            name = " + ".join([m.model.base, *m.effects])
            ax.plot(grid, m.predict(grid, mass), style, label=f"{name}: rms {100 * m.rms_rel:.1f}%")
    ax.set_xlabel("free length L (m)")
    ax.set_ylabel("f_n (Hz)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    axz.errorbar(L, z, yerr=[z - zlo, zhi - z], fmt="s", color="tab:blue", capsize=3)
    axz.set_xlabel("free length L (m)")
    axz.set_ylabel("damping ratio ζ")
    axz.grid(True, alpha=0.3)
    return _save(fig, Path(path))


def plot_all(fits: list[RecordFit], models: list[FrequencyModelFit], folder: str | os.PathLike) -> list[Path]:
    folder = Path(folder)
    out, seen = [], set()
    for r in fits:
        slug = _slug(r.file)
        if slug in seen:  # the same file name from two folders
            slug = f"{slug}_{len(seen)}"
        seen.add(slug)
        out.append(plot_record(r, folder / f"{slug}_fit.png"))
    out.append(plot_frequency_vs_length(fits, models, folder / "frequency_vs_length.png"))
    return out
