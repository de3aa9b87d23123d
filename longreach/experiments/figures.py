"""The paper's Fig. 5 panels (and the before/after map comparison), matplotlib Agg.

5A  one condition: its repetitions' trajectories over the reference, the task tube
    drawn as the spheres' outlines (seen along the reference plane's normal)
5B  the tubes of every condition at one pitch, boom length across × speed up
5C  isolines of the interpolated e over length × speed at one pitch
5D  e over the workspace quarter circle (pitch × length) at one speed
5E  the same slice at two speeds (17 and 80 mm/s in the paper), one colour scale

Every function writes one PNG and returns its path; distances are shown in mm.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.colors import LinearSegmentedColormap, Normalize, TwoSlopeNorm  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from ..io import atomic_path  # noqa: E402
from .error_map import ErrorMap  # noqa: E402
from .tube import path_frame  # noqa: E402

# the authors' palette: low error teal → high error pink
ERROR_CMAP = LinearSegmentedColormap.from_list(
    "task_error", ["lightseagreen", "greenyellow", "orange", "orangered", "firebrick", "deeppink"], N=256)


def _save(fig, path: Path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return path


def _vmax_mm(values_m) -> float:
    v = np.nanmax(np.asarray(values_m, float)) * 1000.0
    return float(max(5.0, np.ceil(v / 5.0) * 5.0))


def _plane_coords(reference: np.ndarray):
    c, u, v = path_frame(reference)
    return lambda p: (((p - c) @ u) * 1000.0, ((p - c) @ v) * 1000.0)


def _draw_tube(ax, reference, radii, trajectories, color, lw=0.5, alpha_tube=0.25):
    to2d = _plane_coords(reference)
    gx, gy = to2d(reference)
    circles = [Circle((x, y), r * 1000.0) for x, y, r in zip(gx, gy, radii) if np.isfinite(r)]
    ax.add_collection(PatchCollection(circles, facecolor=color, edgecolor="none", alpha=alpha_tube, zorder=1))
    for traj in trajectories:
        tx, ty = to2d(traj)
        ax.plot(tx, ty, color=color, lw=lw, alpha=0.9, zorder=2, rasterized=True)
    ax.plot(np.r_[gx, gx[:1]], np.r_[gy, gy[:1]], color="black", lw=1.0, zorder=3)
    ax.set_aspect("equal")


def fig5a(reference, radii, trajectories, title: str, path, e_m: float | None = None) -> Path:
    """Trajectories of one condition over the reference, with its task tube."""
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    colors = plt.cm.tab10(np.arange(len(trajectories)) % 10)
    to2d = _plane_coords(reference)
    gx, gy = to2d(reference)
    circles = [Circle((x, y), r * 1000.0) for x, y, r in zip(gx, gy, radii) if np.isfinite(r)]
    ax.add_collection(PatchCollection(circles, facecolor="tab:red", edgecolor="tab:red", linewidth=0.3,
                                      alpha=0.12, zorder=1))
    for k, traj in enumerate(trajectories):
        tx, ty = to2d(traj)
        ax.plot(tx, ty, color=colors[k], lw=0.8, alpha=0.9, zorder=2, label=f"rep {k}", rasterized=True)
    ax.plot(np.r_[gx, gx[:1]], np.r_[gy, gy[:1]], color="black", lw=1.6, zorder=3, label="reference")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("in-plane u (mm, from the reference centre)")
    ax.set_ylabel("in-plane v (mm)")
    sub = f"\ntask tube (max distance per reference point) shaded; e = {e_m * 1000:.2f} mm" if e_m is not None else ""
    ax.set_title(title + sub, fontsize=10)
    ax.legend(fontsize=7, loc="upper right", ncol=2, framealpha=0.8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def fig5b(cells: dict, lengths, speeds, pitch_deg: float, path, metric: str = "point95") -> Path:
    """The grid of tubes at one pitch. ``cells[(length, speed)] = (reference, radii,
    trajectories, e_m)``; length increases to the right, speed upward."""
    lengths, speeds = list(lengths), list(speeds)
    es = [c[3] for c in cells.values()]
    norm = Normalize(0.0, _vmax_mm(es))
    fig, axes = plt.subplots(len(speeds), len(lengths), figsize=(2.1 * len(lengths) + 1.2, 2.1 * len(speeds) + 0.6),
                             squeeze=False)
    # one common view: the largest extent of any cell
    span = 0.0
    for ref, radii, trajs, _ in cells.values():
        to2d = _plane_coords(ref)
        for t in trajs:
            x, y = to2d(t)
            if len(x):
                span = max(span, np.abs(x).max(), np.abs(y).max())
        gx, gy = to2d(ref)
        span = max(span, (np.hypot(gx, gy) + np.nan_to_num(radii) * 1000).max())
    for i, s in enumerate(speeds):
        for j, L in enumerate(lengths):
            ax = axes[len(speeds) - 1 - i, j]
            ax.set_xticks([])
            ax.set_yticks([])
            cell = cells.get((L, s))
            if cell is None:
                ax.set_facecolor("0.95")
                continue
            ref, radii, trajs, e = cell
            color = ERROR_CMAP(norm(e * 1000.0))
            _draw_tube(ax, ref, radii, trajs, color, lw=0.4)
            ax.set_xlim(-span, span)
            ax.set_ylim(-span, span)
            ax.text(0.03, 0.97, f"{e * 1000:.1f} mm", transform=ax.transAxes, va="top", fontsize=7)
            if i == 0:
                ax.set_xlabel(f"{L:g} m")
            if j == 0:
                ax.set_ylabel(f"{s:g} mm/s")
    sm = plt.cm.ScalarMappable(norm=norm, cmap=ERROR_CMAP)
    fig.colorbar(sm, ax=axes, fraction=0.025, pad=0.02, label=f"task error e ({metric}, mm)")
    fig.suptitle(f"Task tubes at pitch {pitch_deg:g}°: boom length → (columns), task speed ↑ (rows); "
                 f"view ±{span:.0f} mm", fontsize=11)
    return _save(fig, path)


def fig5c(emap: ErrorMap, pitch_deg: float, path, levels_mm=None) -> Path:
    """Isolines of e over length × speed at one pitch, measured nodes marked."""
    L = np.linspace(emap.length_m.min(), emap.length_m.max(), 120)
    S = np.linspace(emap.speed_mm_s.min(), emap.speed_mm_s.max(), 120)
    LL, SS = np.meshgrid(L, S)
    E = emap(np.full(LL.shape, pitch_deg), LL, SS) * 1000.0
    vmax = _vmax_mm(E / 1000.0)          # this pitch's own scale: the figure shows one pitch
    fig, ax = plt.subplots(figsize=(7.2, 5.4))
    cf = ax.contourf(LL, SS, E, levels=np.linspace(0, vmax, 21), cmap=ERROR_CMAP, alpha=0.75)
    levels = levels_mm or [lv for lv in (2.5, 5, 7.5, 10, 15, 20, 25, 30, 40, 50, 60, 80) if E.min() < lv < E.max()]
    if levels:
        cs = ax.contour(LL, SS, E, levels=levels, colors="0.25", linewidths=0.9)
        ax.clabel(cs, fmt="%g mm", fontsize=8)
    ML, MS = np.meshgrid(emap.length_m, emap.speed_mm_s)
    ax.scatter(ML, MS, s=10, c="black", zorder=3)
    fig.colorbar(cf, ax=ax, label=f"task error e ({emap.metric}, mm)", ticks=np.linspace(0, vmax, 6))
    ax.set_xlabel("boom length d3 (m)")
    ax.set_ylabel("task speed s (mm/s)")
    ax.set_title(f"Interpolated task error at pitch {pitch_deg:g}° (trilinear map; dots: measured)", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def _quarter(ax, emap: ErrorMap, speed: float, norm, hooks=None):
    th = np.radians(np.linspace(emap.pitch_deg.min(), emap.pitch_deg.max(), 91))
    r = np.linspace(emap.length_m.min(), emap.length_m.max(), 80)
    T, R = np.meshgrid(th, r)
    E = emap(np.degrees(T), R, np.full(T.shape, speed)) * 1000.0
    X, Y = R * np.cos(T), R * np.sin(T)
    mesh = ax.pcolormesh(X, Y, E, shading="gouraud", cmap=ERROR_CMAP, norm=norm)
    levels = [lv for lv in (5, 10, 15, 20, 30, 40, 50, 75) if E.min() < lv < E.max()]
    if levels:
        cs = ax.contour(X, Y, E, levels=levels, colors="0.2", linewidths=0.8)
        ax.clabel(cs, fmt="%g mm", fontsize=7)
    for lv in emap.pitch_deg:
        a = np.radians(lv)
        ax.plot([r[0] * np.cos(a), r[-1] * np.cos(a)], [r[0] * np.sin(a), r[-1] * np.sin(a)], color="k", lw=0.6, ls=":")
    if hooks is not None:
        for h in hooks:
            a = np.radians(h["pitch_deg"])
            ax.plot(h["length_m"] * np.cos(a), h["length_m"] * np.sin(a), "k^", ms=6)
            ax.annotate(str(h["hook"]), (h["length_m"] * np.cos(a), h["length_m"] * np.sin(a)),
                        textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlim(0, r[-1] * 1.05)
    ax.set_ylim(0, r[-1] * 1.05)
    ax.set_xlabel("horizontal reach d3·cos θ2 (m)")
    ax.set_ylabel("height d3·sin θ2 (m)")
    ax.set_title(f"s = {speed:g} mm/s", fontsize=10)
    return mesh


def fig5d(emap: ErrorMap, speed_mm_s: float, path, hooks=None) -> Path:
    """e over the quarter-circle workspace slice (pitch × length) at one speed."""
    norm = Normalize(0.0, _vmax_mm(emap.e_m))
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    mesh = _quarter(ax, emap, speed_mm_s, norm, hooks)
    fig.colorbar(mesh, ax=ax, label=f"task error e ({emap.metric}, mm)")
    ax.set_title(f"Task error over the workspace slice, s = {speed_mm_s:g} mm/s\n(dotted: measured pitches)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def fig5e(emap: ErrorMap, speeds_mm_s, path) -> Path:
    """The workspace slice at several speeds, one colour scale."""
    norm = Normalize(0.0, _vmax_mm(emap.e_m))
    fig, axes = plt.subplots(1, len(speeds_mm_s), figsize=(5.2 * len(speeds_mm_s) + 1, 5.0), squeeze=False)
    mesh = None
    for ax, s in zip(axes[0], speeds_mm_s):
        mesh = _quarter(ax, emap, s, norm)
    fig.colorbar(mesh, ax=axes[0].tolist(), label=f"task error e ({emap.metric}, mm)", fraction=0.03)
    fig.suptitle("Task error slices, slow vs fast", fontsize=11)
    return _save(fig, path)


def compare_figure(before: ErrorMap, after: ErrorMap, pitch_deg: float, path, names=("before", "after")) -> Path:
    """Two maps' isolines at one pitch and their ratio (after / before)."""
    L = np.linspace(before.length_m.min(), before.length_m.max(), 100)
    S = np.linspace(before.speed_mm_s.min(), before.speed_mm_s.max(), 100)
    LL, SS = np.meshgrid(L, S)
    P = np.full(LL.shape, pitch_deg)
    Eb = before(P, LL, SS) * 1000.0
    Ea = after(P, LL, SS, extrapolate=True) * 1000.0
    vmax = max(_vmax_mm(Eb / 1000.0), _vmax_mm(Ea / 1000.0))
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8), layout="constrained")
    for ax, E, name in ((axes[0], Eb, names[0]), (axes[1], Ea, names[1])):
        cf = ax.contourf(LL, SS, E, levels=np.linspace(0, vmax, 21), cmap=ERROR_CMAP)
        levels = [lv for lv in (5, 10, 15, 20, 30, 40, 50) if E.min() < lv < E.max()]
        if levels:
            ax.clabel(ax.contour(LL, SS, E, levels=levels, colors="0.2", linewidths=0.8), fmt="%g mm", fontsize=7)
        ax.set_title(f"{name}: e at pitch {pitch_deg:g}°")
        ax.set_xlabel("boom length (m)")
        ax.set_ylabel("speed (mm/s)")
    fig.colorbar(cf, ax=axes[:2].tolist(), label="task error e (mm)", fraction=0.03, ticks=np.linspace(0, vmax, 6))
    ratio = Ea / Eb
    lo, hi = min(np.nanmin(ratio), 0.99), max(np.nanmax(ratio), 1.01)
    rm = axes[2].pcolormesh(LL, SS, ratio, shading="auto", cmap="RdBu_r", norm=TwoSlopeNorm(1.0, lo, hi))
    cs = axes[2].contour(LL, SS, ratio, levels=[0.5, 2 / 3, 1.0, 1.5], colors="k", linewidths=0.7)
    axes[2].clabel(cs, fmt="%.2f", fontsize=7)
    fig.colorbar(rm, ax=axes[2], label=f"ratio {names[1]} / {names[0]} (< 1: smaller error)")
    axes[2].set_title("ratio")
    axes[2].set_xlabel("boom length (m)")
    axes[2].set_ylabel("speed (mm/s)")
    return _save(fig, path)
