"""Result objects of runs and their evaluation: ``run_grid``, ``tube_report``, ``pick_speed``
(see ``longreach.results`` for what every result offers)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .reports import html_lines, html_table
from .results import _Result, axes_of, finish_axes


@dataclass(repr=False)
class GridResult(_Result):
    """``run_grid``: the runner's ``GridRunResult`` and run-grid's summary; ``run_dir`` is the RUN folder."""

    result: Any
    summary: dict
    title: str = "run-grid"

    @property
    def run_dir(self) -> Path:
        return Path(self.summary["run_dir"])

    def trials(self):
        """The trials table and the samples of the RUN (``experiments.trials.read_run``)."""
        from .experiments import trials as trials_io

        return trials_io.read_run(self.run_dir)

    def report(self) -> str:
        from .reports.runs import grid_text

        return grid_text(self.summary)

    def _brief(self) -> str:
        s = self.summary
        return (f"{s['n_run']} run ({s['n_ok']} ok, {s['n_failed']} failed) of {s['n_trials']}, "
                f"{s['motion_s']:.0f} s of motion → {s['run_dir']}")

    def _html_body(self) -> str:
        s = self.summary
        keys = ("n_trials", "n_run", "n_ok", "n_failed", "motion_s", "wall_s", "real_time_factor")
        return html_table([s], keys, f"run-grid → {s['run_dir']}") + html_lines([self.report()])

    def plot(self, ax=None):
        """The tip paths of the RUN's trials in the task frame (x, y), one line per trial."""
        fig, ax = axes_of(ax)
        trials, samples = self.trials()
        for tid, g in samples.groupby("trial_id", sort=False):
            row = trials[trials["trial_id"] == tid]
            label = tid if row.empty else (f"{row['pitch_deg'].iloc[0]:g}°, {row['length_m'].iloc[0]:g} m, "
                                           f"{row['speed_mm_s'].iloc[0]:g} mm/s")
            ax.plot(g["x_m"] * 1e3, g["y_m"] * 1e3, lw=0.8, label=label)
        ax.set_aspect("equal", adjustable="datalim")
        n = samples["trial_id"].nunique()
        return finish_axes(fig, ax, "x [mm]", "y [mm]", f"tip paths of {n} trial(s)", legend=7 if n <= 10 else None)


@dataclass(repr=False)
class TubeResult(_Result):
    """``tube_report``: the ``experiments.tube.TubeReport`` (per condition and per trial) and the summary."""

    tubes: Any
    summary: dict
    title: str = "tube-report"

    @property
    def conditions(self):
        """One row per condition: pitch_deg, length_m, speed_mm_s, e_m (m), n_trials, spread_m …"""
        return self.tubes.conditions

    def error_map(self):
        """The trilinear error map e(θ2, d3, s) of these conditions (paper eq. 11; ``build-map``)."""
        from .experiments.error_map import ErrorMap

        return ErrorMap.from_table(self.tubes.conditions, metric=self.tubes.metric, source=self.summary["run"])

    def report(self) -> str:
        from .reports.runs import tube_text

        return tube_text(self.summary, self.tubes.conditions, len(self.tubes.trials))

    def _brief(self) -> str:
        c = self.tubes.conditions
        e = c["e_m"].to_numpy(float)
        span = f"e {np.nanmin(e) * 1e3:.2f}–{np.nanmax(e) * 1e3:.2f} mm" if np.isfinite(e).any() else "no e"
        return (f"{len(self.tubes.trials)} trial(s), {len(c)} condition(s), metric "
                f"{self.tubes.metric!r}, {span}")

    def _html_body(self) -> str:
        rows = [{**r, "e_mm": r["e_m"] * 1e3} for r in self.summary["conditions"]]
        return (html_lines([f"task error e = {self.summary['metric']}: {self.summary['metric_description']}"])
                + html_table(rows, ("pitch (°)", "length (m)", "speed (mm/s)", "e (mm)", "trials", "status"),
                             "task error per condition", keys=("pitch_deg", "length_m", "speed_mm_s", "e_mm",
                                                                "n_trials", "status"))
                + html_lines([f"warning: {w}" for w in self.summary["warnings"]]))

    def plot(self, ax=None):
        """Task error e against speed, one line per (pitch, length) condition."""
        fig, ax = axes_of(ax)
        c = self.tubes.conditions
        for (p, L), g in c.groupby(["pitch_deg", "length_m"]):
            g = g.sort_values("speed_mm_s")
            ax.plot(g["speed_mm_s"], g["e_m"] * 1e3, "o-", ms=4, label=f"{p:g}°, {L:g} m")
        return finish_axes(fig, ax, "speed s [mm/s]", f"task error e ({self.tubes.metric}) [mm]",
                           "task error per condition", legend=7, ylim0=True)


@dataclass(repr=False)
class SpeedResult(_Result):
    """``pick_speed``: s* (mm/s) at one configuration (``pick``, a ``SpeedPick``) or per hook (``table``)."""

    error_map: Any
    summary: dict
    pick: Any = None
    table: Any = None
    title: str = "pick-speed"

    @property
    def speed_mm_s(self) -> float | None:
        return None if self.pick is None else self.pick.speed_mm_s

    @property
    def safe(self) -> bool:
        return bool(self.pick.safe) if self.pick is not None else bool(self.table["safe"].all())

    def report(self) -> str:
        from .reports.runs import speed_text

        return speed_text(self.summary, self.error_map.metric)

    def _brief(self) -> str:
        if self.pick is None:
            return f"{len(self.table)} hook(s), {int(self.table['safe'].sum())} safe"
        s = "unsafe" if not self.pick.safe else f"s*={self.pick.speed_mm_s:.1f} mm/s"
        return f"{s} at {self.pick.pitch_deg:g}°, {self.pick.length_m:g} m, ē={self.pick.max_error_m * 1e3:g} mm"

    def _html_body(self) -> str:
        if self.table is None:
            return html_lines([self.report()])
        return (html_table(self.summary["hooks"], ("hook", "θ2 (°)", "d3 (m)", "s* (mm/s)", "e (m)", "limited by"),
                           f"speed per hook for ē = {self.summary['max_error_m'] * 1e3:g} mm",
                           keys=("hook", "pitch_deg", "length_m", "speed_mm_s", "predicted_e_m", "limited_by"))
                + html_lines([f"warning: {w}" for w in self.summary["warnings"]]))

    def plot(self, ax=None):
        """e(s) at the configuration with the threshold ē and s* (one configuration); s* per hook (hooks)."""
        fig, ax = axes_of(ax)
        e_bar = self.summary["max_error_m"] * 1e3
        if self.table is not None:
            s = self.table["speed_mm_s"].astype(float).fillna(0.0)
            ax.bar(self.table["hook"].astype(str), s, color=np.where(self.table["safe"], "C0", "C3"))
            return finish_axes(fig, ax, None, "s* [mm/s]", f"fastest safe speed per hook, ē = {e_bar:g} mm", legend=None)
        m, p = self.error_map, self.pick
        speeds = np.linspace(m.speed_mm_s.min(), m.speed_mm_s.max(), 100)
        e = m(np.full(speeds.size, p.pitch_deg), np.full(speeds.size, p.length_m), speeds, extrapolate=True)
        ax.plot(speeds, np.asarray(e) * 1e3, label=f"e(s) at {p.pitch_deg:g}°, {p.length_m:g} m")
        ax.axhline(e_bar, color="k", ls="--", lw=0.8, label=f"ē = {e_bar:g} mm")
        if p.safe:
            ax.axvline(p.speed_mm_s, color="C2", lw=1, label=f"s* = {p.speed_mm_s:.1f} mm/s")
        return finish_axes(fig, ax, "speed s [mm/s]", "task error e [mm]")
