"""Result objects of the Python API (``longreach.api``): thin wrappers of the library's results.

Each holds the library object (``fit``, ``diagnosis``, ``report``…) and the summary dict the
matching command prints with ``--json``, and offers

- ``report() -> str``: the text the command prints, as plain text;
- ``_repr_html_()``: the same tables as HTML (a notebook shows them);
- ``plot(ax=None) -> matplotlib.figure.Figure``: drawn into ``ax``, or into a new ``Figure``
  made without pyplot (no global state, no backend change);
- ``to_dict()``: the command's ``--json`` body;
- a short ``repr`` (no table dumps).

matplotlib is imported by ``plot`` only, so ``import longreach`` stays light.
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .reports import html_lines, html_table, mm


def axes_of(ax=None, size=(5.5, 4.0)):
    """(figure, axes): the given axes and their figure, or a new pyplot-free Figure with one axes."""
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.add_subplot()


def finish_axes(fig, ax, xlabel: str | None, ylabel: str, title: str | None = None, legend: float | None = 8,
                ylim0: bool = False):
    """The figure, its axes labelled (``xlabel`` None: left as set), from 0 up with ``ylim0``, a
    legend of this font size (None: none) and the title (None: none)."""
    if xlabel is not None:
        ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if ylim0:
        ax.set_ylim(bottom=0)
    if legend is not None:
        ax.legend(fontsize=legend)
    if title is not None:
        ax.set_title(title)
    return fig


class _Result:
    summary: dict
    title: str = ""

    def report(self) -> str:  # pragma: no cover - every result overrides it
        raise NotImplementedError

    def _brief(self) -> str:  # pragma: no cover - every result overrides it
        raise NotImplementedError

    def __repr__(self) -> str:
        """The class name and the result in a line (no table dumps): ``GridResult(4 run (4 ok …)``."""
        return f"{type(self).__name__}({self._brief()})"

    def to_dict(self) -> dict:
        """The command's ``--json`` body (SI, keys with units)."""
        return self.summary

    def _repr_html_(self) -> str:
        return f"<div class='longreach-result'><h4>{html.escape(self.title)}</h4>{self._html_body()}</div>"

    def _html_body(self) -> str:
        return f"<pre>{html.escape(self.report())}</pre>"

    def _repr_pretty_(self, p, cycle) -> None:  # IPython's plain-text display: the short repr
        p.text(repr(self))


# ---------------------------------------------------------------------------- calibrate-ei

@dataclass(repr=False)
class CalibrationResult(_Result):
    """``calibrate_ei``: the fit (``calibration.fit.FitResult``), the data and calibrate-ei's summary."""

    fit: Any
    data: Any
    summary: dict
    source: str = "<table>"

    @property
    def title(self) -> str:
        return f"calibrate-ei {self.source}"

    @property
    def EI_Nm2(self) -> float:
        return float(self.summary["EI_Nm2"])

    @property
    def EI_ci95_Nm2(self) -> tuple[float, float]:
        lo, hi = self.summary["EI_ci95_Nm2"]
        return float(lo), float(hi)

    @property
    def rms_m(self) -> float:
        return float(self.summary["rms_m"])

    @property
    def model(self):
        """The fitted ``BoomModel``."""
        return self.fit.model

    @property
    def adequate(self) -> bool:
        return bool(self.summary["adequate"])

    def report(self) -> str:
        from .reports.fits import calibration_text

        return calibration_text(self.summary, self.title)

    def _brief(self) -> str:
        return (f"EI={self.EI_Nm2:.5g} N·m², rms={self.rms_m * 1e3:.3f} mm, n={self.summary['n']}, "
                f"effects={list(self.model.effects)}, adequate={self.adequate}")

    def _html_body(self) -> str:
        s = self.summary
        params = [{"parameter": k, "value": p["value"], "ci": p["ci95"], "unit": p["unit"]}
                  for k, p in s["params"].items()]
        rows = [{**r, "mean": r["mean"] * 1e3, "rms": r["rms"] * 1e3} for r in s["by_condition"][:12]]
        return (html_table(params, ("parameter", "value", "95% CI", "unit"), keys=("parameter", "value", "ci", "unit"))
                + html_lines([f"RMS residual {s['rms_m'] * 1e3:.3f} mm over {s['n']} measurements"])
                + html_table(rows, ("variable", "level", "n", "mean [mm]", "RMS [mm]"),
                             "where the model fails (RMS by condition, worst first)",
                             keys=("variable", "level", "n", "mean", "rms"))
                + html_lines([f"warning: {w}" for w in s["warnings"]] + [f"adequacy: {s['adequacy']['summary']}"]))

    def plot(self, ax=None):
        """The paper's Fig. 2B: tip deflection against the generalised load Q, measured and model."""
        from .calibration.deflection import generalised_load

        fig, ax = axes_of(ax)
        Q = generalised_load(self.data, self.model)
        sc = ax.scatter(Q, self.data.deflection_m * 1e3, c=self.data.length_m, cmap="viridis", s=18, label="measured")
        order = np.argsort(Q)
        ax.plot(Q[order], self.fit.predicted[: len(self.data)][order] * 1e3, "k.-", lw=0.8, ms=3, label="model")
        fig.colorbar(sc, ax=ax, label="cantilever length L [m]")
        return finish_axes(fig, ax, "generalised load Q = cos θ2 (F L³/3 + ρ g L⁴/8)  [N·m³]", "tip deflection δ [mm]",
                           f"EI = {self.EI_Nm2:.2f} N·m², RMS {self.rms_m * 1e3:.2f} mm")


# ---------------------------------------------------------------------------- diagnose

@dataclass(repr=False)
class DiagnosisResult(_Result):
    """``diagnose``: the ``analysis.diagnose.Diagnosis`` and diagnose's summary."""

    diagnosis: Any
    summary: dict
    source: str = "<table>"
    frequency_adequacy: dict = field(default_factory=dict)

    @property
    def title(self) -> str:
        return f"diagnose {self.source}"

    @property
    def selected(self) -> list[str]:
        return list(self.diagnosis.selected)

    @property
    def verdict(self) -> str:
        return self.diagnosis.verdict

    @property
    def model(self):
        """The selected ``BoomModel`` (start model + the effects added)."""
        return self.diagnosis.model

    def report(self) -> str:
        from .reports.diagnosis import diagnosis_text

        return diagnosis_text(self.diagnosis, self.source, self.summary, self.frequency_adequacy)

    def _brief(self) -> str:
        d = self.diagnosis
        return (f"selected={self.selected}, verdict={self.verdict!r}, rms "
                f"{mm(d.rms_before, d.data.unit)} → {mm(d.rms_after, d.data.unit)}, n={d.final.n}")

    def _html_body(self) -> str:
        from .reports.diagnosis import params_text

        d, unit = self.diagnosis, self.diagnosis.data.unit
        ranking = [{"effect": c["effect"] + ("" if c.get("status", "fitted") == "fitted" else f" ({c['status']})"),
                    "dbic": c["delta_bic"], "rms": mm(c.get("rms_m", c.get("rms_rel")), unit),
                    "params": params_text(c["params"])} for c in self.summary["ranking"]]
        params = [{"parameter": k, "value": p["value"], "ci": "pinned" if p.get("pinned") else p["ci95"],
                   "unit": p["unit"]} for k, p in self.summary["params"].items()]
        return (html_table(ranking, ("effect", "ΔBIC", "RMS", "parameters (95% CI)"),
                           f"candidates on the start model (≥ {d.threshold:g} to be added)",
                           keys=("effect", "dbic", "rms", "params"))
                + html_table(params, ("parameter", "value", "95% CI", "unit"),
                             f"selected: {', '.join(d.selected) or 'nothing'}", keys=("parameter", "value", "ci", "unit"))
                + html_lines([f"RMS {mm(d.rms_before, unit)} → {mm(d.rms_after, unit)}"]
                             + [f"warning: {w}" for w in d.warnings] + [f"verdict: {d.verdict_text()}"]))

    def plot(self, ax=None):
        """The error falling step by step: in-sample and cross-validated RMS after each added effect."""
        d = self.diagnosis
        scale, unit = (1e3, "mm") if d.data.unit == "m" else (100.0, "%")
        fig, ax = axes_of(ax)
        x = np.arange(len(d.steps))
        labels = ["start"] + [f"+ {s.added}" + (f" + {s.together_with}" if s.together_with else "")
                              for s in d.steps[:-1]]
        ax.plot(x, [s.result.rms * scale for s in d.steps], "o-", label="RMS (in sample)")
        cv = np.array([s.cv_rms * scale if s.cv_rms is not None else np.nan for s in d.steps], dtype=float)
        if np.isfinite(cv).any():
            ax.plot(x, cv, "s--", label="CV RMS (lengths held out)")
        ax.set_xticks(x, labels[: len(x)], rotation=20, ha="right", fontsize=8)
        return finish_axes(fig, ax, None, f"RMS residual [{unit}]", f"the error falling: {d.rms_before * scale:.3g} → "
                           f"{d.rms_after * scale:.3g} {unit}", ylim0=True)


# ---------------------------------------------------------------------------- fit-vibration

@dataclass(repr=False)
class VibrationResult(_Result):
    """``fit_vibration``: the record fits (``RecordFit``), the f_n(L) model fits and fit-vibration's summary."""

    records: list
    models: list
    summary: dict
    title: str = "fit-vibration"

    @property
    def frequencies(self):
        """The frequency measurements (SPEC §4: length_m, f_hz, zeta, tip_mass_kg, file …) as a DataFrame."""
        from .calibration.vibration import frequency_table

        return frequency_table(self.records)

    @property
    def model(self):
        """The chosen f_n(L) ``BoomModel`` (None with fewer records than parameters)."""
        return self.models[-1].model if self.models else None

    def report(self) -> str:
        from .reports.fits import vibration_text

        return vibration_text(self.summary)

    def _brief(self) -> str:
        m = self.summary["model"]
        tail = "no f(L) model" if m is None else f"model {' + '.join([m['base'], *m['effects']])}, rms " \
            f"{100 * m['rms_rel']:.1f}%"
        return f"{len(self.records)} record(s), {tail}"

    def _html_body(self) -> str:
        recs = [{**r, "file": r["file"], "window": f"{r['t0_s']:.2f}–{r['t1_s']:.2f}"} for r in self.summary["records"]]
        models = [{"model": " + ".join([m["base"], *m["effects"]]), "rms": f"{100 * m['rms_rel']:.1f}%",
                   "max": f"{100 * m['max_rel']:.1f}%", "bic": m["bic"]} for m in self.summary["comparison"]]
        return (html_table(recs, ("record", "L (m)", "f_n (Hz)", "ζ", "window (s)", "R²"), "damped-sinusoid fit "
                           "per record", keys=("file", "length_m", "f_hz", "zeta", "window", "r2"))
                + html_table(models, ("model", "rms rel.", "max rel.", "BIC"), "f_n(L) models",
                             keys=("model", "rms", "max", "bic"))
                + html_lines([f"note: {n}" for n in self.summary["notes"]]))

    def plot(self, ax=None):
        """f_n against the free length L: the records (95% CIs) and each f_n(L) model."""
        fig, ax = axes_of(ax)
        rows = self.summary["records"]
        L = np.array([r["length_m"] for r in rows])
        f = np.array([r["f_hz"] for r in rows])
        err = np.array([[r["f_hz"] - r["f_ci95_hz"][0], r["f_ci95_hz"][1] - r["f_hz"]] for r in rows]).T
        ax.errorbar(L, f, yerr=np.abs(err), fmt="o", color="k", ms=4, label="records (95% CI)")
        if len(L) > 1:
            grid = np.linspace(L.min() * 0.9, L.max() * 1.05, 100)
            for m in self.models:
                ax.plot(grid, m.predict(grid), label=" + ".join([m.model.base, *m.effects]))
        return finish_axes(fig, ax, "free length L [m]", "first-mode frequency f_n [Hz]", "f_n(L)")


from .results_runs import GridResult, SpeedResult, TubeResult  # noqa: E402  (re-exported: one module of results)

__all__ = ["CalibrationResult", "DiagnosisResult", "VibrationResult", "GridResult", "TubeResult", "SpeedResult",
           "axes_of", "finish_axes"]

