"""Where does a model fail? Residuals of one or more models on the same measurements.

``compare(data, {"base": m0, "with shear": m1})`` evaluates each model as it is (no
refit) and returns, per model: the RMS overall and by condition (each length, load,
pitch; binned when continuous), the worst conditions first (every combination of
the conditions), structure statistics (a trend against each variable, Durbin–Watson
and a runs test along length) and plain-language findings such as "at load_n = 0,
the residuals rise with length_m: the model under-predicts there". With two models
it is the before/after view. ``plot_comparison`` draws residuals against every
variable with the models overlaid, and measured against modelled values.

Residuals are measured − model: metres for deflections, relative for frequencies; for
poses the tip position error along the bending direction (metres, the deflection the
model misses), with the 3-D tip error's RMS beside it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..physics.model import BoomModel
from .measurements import Measurements
from .residuals import condition_levels, residual_table, structure, trend

T_LIMIT = 3.0  # |t| of a residual trend worth a sentence (noise alone rarely reaches it)
DW_LIMIT = 1.0  # Durbin-Watson below this along length: neighbouring residuals share a cause
MAX_FINDINGS = 6


def _fmt(value: float, unit: str) -> str:
    if unit == "m":
        return f"{value * 1e3:+.2f} mm"
    return f"{value * 100:+.2f} %"


def _t(t: float) -> str:
    return f"t = {t:+.1f}" if abs(t) < 1000 else f"t {'≫ +' if t > 0 else '≪ −'}1000, exactly linear"


def _line(r: np.ndarray, x: np.ndarray):
    """(fitted residual at min x, at max x, t of the slope), or None when x does not vary."""
    tr = trend(r, x)
    if not math.isfinite(tr["t"]) and tr["t"] != math.inf and tr["t"] != -math.inf:
        return None
    if np.ptp(x) == 0:
        return None
    a = float(np.mean(r) - tr["slope"] * np.mean(x))
    return a + tr["slope"] * float(x.min()), a + tr["slope"] * float(x.max()), tr["t"]


def _reading(line, var: str, what: str) -> str:
    """': the model under-predicts the deflection at large length_m' (the end that errs most)."""
    lo, hi = line[0], line[1]
    value, end = (hi, "large") if abs(hi) >= abs(lo) else (lo, "small")
    return f": the model {'under' if value > 0 else 'over'}-predicts the {what} at {end} {var}"


def _what(data: Measurements) -> str:
    return "frequency" if data.kind == "vibration" else "deflection"


def condition_cells(conditions: pd.DataFrame, residuals: np.ndarray, by: list[str]) -> pd.DataFrame:
    """RMS and mean residual for each combination of the (binned) conditions, worst first.

    Columns: one per variable (the mean of its values in the cell), ``<var>_min`` and
    ``<var>_max`` (the range a binned variable covers in the cell), n, mean, rms.
    """
    by = [v for v in by if v in conditions and conditions[v].nunique() > 1]
    r = np.asarray(residuals, dtype=float)
    if not by:
        return pd.DataFrame([{"n": r.size, "mean": float(r.mean()), "rms": float(np.sqrt(np.mean(r**2)))}])
    keys = pd.DataFrame({f"_{v}": condition_levels(conditions[v].to_numpy(float)).to_numpy() for v in by})
    for v in by:
        keys[v] = conditions[v].to_numpy(float)
    keys["_r"] = r
    g = keys.groupby([f"_{v}" for v in by], sort=True)
    cells = pd.DataFrame({"n": g["_r"].size(), "mean": g["_r"].mean(),
                          "rms": g["_r"].apply(lambda x: float(np.sqrt(np.mean(x**2))))})
    for v in by:
        cells[v] = g[v].mean()
        cells[f"{v}_min"] = g[v].min()
        cells[f"{v}_max"] = g[v].max()
    cells = cells.reset_index(drop=True).sort_values("rms", ascending=False, kind="stable").reset_index(drop=True)
    return cells[by + ["n", "mean", "rms"] + [f"{v}_{e}" for v in by for e in ("min", "max")]]


def cell_label(row, var: str) -> str:
    """'6' or '5.5–6' for a variable in a row of :func:`condition_cells`."""
    lo, hi = row.get(f"{var}_min", row[var]), row.get(f"{var}_max", row[var])
    return f"{lo:.4g}" if np.isclose(lo, hi) else f"{lo:.4g}–{hi:.4g}"


def findings(data: Measurements, residuals: np.ndarray) -> list[str]:
    """Plain-language structure of the residuals: bias, trends, structure along length, worst cell.

    Residuals are measured − model: positive where the model under-predicts.
    """
    r = np.asarray(residuals, dtype=float)
    unit, what = data.unit, _what(data)
    cond = data.frame
    vary = data.varying
    out: list[tuple[float, str]] = []  # (size of the pattern in residual units, sentence)
    n = r.size
    if n >= 3:
        se = float(np.std(r, ddof=1) / math.sqrt(n)) if n > 1 else math.inf
        t = float(np.mean(r) / se) if se > 0 else 0.0
        if abs(t) > T_LIMIT:
            out.append((abs(float(np.mean(r))),
                        f"on average the model {'under' if t > 0 else 'over'}-predicts the {what} by "
                        f"{_fmt(abs(float(np.mean(r))), unit)[1:]} ({_t(t)})"))
    for v in vary:
        x = cond[v].to_numpy(float)
        line = _line(r, x)
        if line and abs(line[2]) > T_LIMIT:
            out.append((abs(line[1] - line[0]), f"measured − model goes from {_fmt(line[0], unit)} at {v} = "
                                                 f"{x.min():g} to {_fmt(line[1], unit)} at {v} = {x.max():g} "
                                                 f"({_t(line[2])}){_reading(line, v, what)}"))
    # conditional trends at the extremes of each other variable (e.g. zero load, longest boom)
    for a in vary:
        va = cond[a].to_numpy(float)
        for level, label in ((va.min(), "lowest"), (va.max(), "highest")):
            sel = np.isclose(va, level)
            for b in vary:
                xb = cond[b].to_numpy(float)[sel]
                if b == a or sel.sum() < 4 or np.unique(xb).size < 3:
                    continue
                line = _line(r[sel], xb)
                if line and abs(line[2]) > T_LIMIT:
                    out.append((abs(line[1] - line[0]),
                                f"at {a} = {level:g} ({label}), measured − model goes from {_fmt(line[0], unit)} "
                                f"at {b} = {xb.min():g} to {_fmt(line[1], unit)} at {b} = {xb.max():g} ({_t(line[2])})"
                                f"{_reading(line, b, what)}"))
    rms = float(np.sqrt(np.mean(r**2))) if n else 0.0
    out = [o for o in out if o[0] >= 0.5 * rms]  # patterns smaller than the scatter are not the story
    out.sort(key=lambda t: -t[0])
    texts = [t for _, t in out[:MAX_FINDINGS]]
    if "length_m" in vary and n >= 8:
        st = structure(cond, r, [], along="length_m")
        dw, rz = st["durbin_watson"], st["runs_z"]
        if dw is not None and math.isfinite(dw) and dw < DW_LIMIT:
            texts.append(f"the residuals are structured along length_m (Durbin–Watson {dw:.2f}"
                         f"{'' if rz is None or not math.isfinite(rz) else f', runs z = {rz:+.1f}'}): "
                         "neighbouring lengths err alike, a missing effect rather than noise")
    cells = condition_cells(cond, r, vary)
    if len(cells) and "mean" in cells:
        worst = cells.iloc[0]
        where = ", ".join(f"{v} = {cell_label(worst, v)}" for v in vary if v in cells)
        texts.append(f"worst condition: {where or 'all'}: measured − model = {_fmt(float(worst['mean']), unit)} "
                     f"(RMS {_fmt(float(worst['rms']), unit)[1:]}, n = {int(worst['n'])})")
    return texts


@dataclass
class ModelResiduals:
    """One model's residuals on the data, with the tables and statistics of where it fails."""

    label: str
    model: BoomModel
    predicted: np.ndarray
    residuals: np.ndarray  # measured − model (m), or relative for frequencies
    by_condition: pd.DataFrame
    cells: pd.DataFrame
    structure: dict
    findings: list[str] = field(default_factory=list)
    tip_error: np.ndarray | None = None  # poses: |measured − model| tip position error per pose (m)

    @property
    def tip_rms(self) -> float | None:
        """Poses: RMS of the 3-D tip position error (m); None for other kinds."""
        if self.tip_error is None:
            return None
        e = self.tip_error[np.isfinite(self.tip_error)]
        return float(np.sqrt(np.mean(e**2))) if e.size else math.nan

    @property
    def rms(self) -> float:
        r = self.residuals[np.isfinite(self.residuals)]
        return float(np.sqrt(np.mean(r**2))) if r.size else math.nan

    @property
    def max_abs(self) -> float:
        return float(np.nanmax(np.abs(self.residuals)))

    def to_dict(self, unit: str, cells: int = 10) -> dict:
        return {
            "label": self.label, f"rms_{unit}": self.rms, f"max_abs_{unit}": self.max_abs, "rms": self.rms,
            "effects": self.model.effects, "model": self.model.describe(),
            "by_condition": self.by_condition.to_dict(orient="records"),
            "worst": self.cells.head(cells).to_dict(orient="records"),
            "structure": self.structure, "findings": list(self.findings),
        } | ({} if self.tip_error is None else {"tip_rms_m": self.tip_rms,
                                                "tip_max_m": float(np.nanmax(self.tip_error))})


@dataclass
class Comparison:
    """Several models on one data set (the first is 'before', the last 'after')."""

    data: Measurements
    models: list[ModelResiduals]

    def table(self) -> pd.DataFrame:
        """variable, level, n, then rms_<label> for each model; ordered by the first model's RMS."""
        first = self.models[0].by_condition
        out = first[["variable", "level", "n"]].copy()
        for m in self.models:
            t = m.by_condition.set_index(["variable", "level"])["rms"]
            out[f"rms_{m.label}"] = [float(t.get((v, lv), math.nan)) for v, lv in zip(out["variable"], out["level"])]
        return out

    def to_dict(self) -> dict:
        u = self.data.unit
        out = {"data": self.data.source, "kind": self.data.kind, "unit": u, "n": len(self.data),
               "variables": self.data.varying, "models": [m.to_dict(u) for m in self.models],
               "table": self.table().to_dict(orient="records")}
        if len(self.models) >= 2:
            a, b = self.models[0], self.models[-1]
            out["rms_ratio"] = b.rms / a.rms if a.rms > 0 else math.nan
        return out


def _unique_labels(labels: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for lab in labels:
        if lab in seen:
            seen[lab] += 1
            out.append(f"{lab}#{seen[lab]}")
        else:
            seen[lab] = 1
            out.append(lab)
    return out


def compare(data: Measurements, models) -> Comparison:
    """Residuals of each model (``{label: model}`` or ``[(label, model)]``) on ``data``."""
    items = list(models.items()) if isinstance(models, dict) else list(models)
    labels = _unique_labels([lab for lab, _ in items])
    out = []
    for label, (_, model) in zip(labels, items):
        pred = data.predicted(model)
        r = data.residuals_from(pred)
        by = data.variables
        st = structure(data.frame, r, data.varying)
        found = findings(data, r)
        # structure along every recorded variable and their products, against the noise (not only length)
        from .adequacy import assess

        adequacy = assess(r, data.frame[list(data.variables)], 0, measured=data.measured, unit=data.unit)
        st["adequacy"] = adequacy.to_dict()
        found.append(adequacy.summary())
        out.append(ModelResiduals(
            label=label, model=model, predicted=pred, residuals=r,
            by_condition=residual_table(data.frame, r, by), cells=condition_cells(data.frame, r, data.varying),
            structure=st, findings=found, tip_error=data.tip_error(model)))
    return Comparison(data, out)


# ---- figures -----------------------------------------------------------------------------

_LABELS = {"length_m": "cantilever length L [m]", "load_n": "added tip load [N]", "pitch_deg": "pitch θ2 [deg]",
           "tip_mass_kg": "tip mass [kg]"}


def _label(data: Measurements, var: str) -> str:
    if data.kind == "poses" and var == "length_m":
        return "boom coordinate d3 [m]"
    return _LABELS.get(var, var)


def plot_comparison(cmp: Comparison, out_dir: str | os.PathLike, stem: str = "compare") -> list[Path]:
    """Residuals against every variable (models overlaid) and measured vs modelled values."""
    from ..plotting import new_figure, save_figure

    out_dir = Path(out_dir)
    data = cmp.data
    scale, ylab = (1e3, "measured − model [mm]") if data.unit == "m" else (100.0, "(measured − model)/measured [%]")
    vary = data.varying or ["length_m"]
    paths = []
    fig, axes = new_figure(ncols=len(vary))
    colours = [f"C{i}" for i in range(10)]
    for ax, v in zip(axes[0], vary):
        x = data.frame[v].to_numpy(float)
        ax.axhline(0, color="0.6", lw=0.8)
        for i, m in enumerate(cmp.models):
            c = colours[i % 10]
            jitter = (i - (len(cmp.models) - 1) / 2) * 0.006 * (np.ptp(x) or 1.0)
            ax.scatter(x + jitter, m.residuals * scale, s=12, color=c, alpha=0.7,
                       label=f"{m.label} (RMS {m.rms * scale:.3g})")
            lev = condition_levels(x)
            means = pd.Series(m.residuals * scale).groupby(lev.to_numpy()).mean()
            ax.plot(means.index, means.to_numpy(), "-", color=c, lw=1.2)
        ax.set_xlabel(_label(data, v))
        ax.set_ylabel(ylab)
    axes[0][0].legend(fontsize=7)
    axes[0][0].set_title("residuals by condition (line: mean per level)")
    paths.append(save_figure(fig, out_dir / f"{stem}_residuals.png"))

    # measured against modelled: curves along length when the other conditions take few
    # levels, else a parity plot (model vs measurement, the diagonal is a perfect model)
    fig, axes = new_figure()
    ax = axes[0][0]
    L = data.length_m
    if data.kind == "poses":
        yscale, quantity = 1e3, "tip sag from the rigid FK, along ŷ3 [mm]"
        groups = data.frame[[v for v in ("load_n", "pitch_deg") if v in data.varying]]
    elif data.kind == "static":
        yscale, quantity = 1e3, "tip deflection δ [mm]"
        groups = data.frame[[v for v in ("load_n", "pitch_deg") if v in data.varying]]
    else:
        yscale, quantity = 1.0, "first-mode frequency f [Hz]"
        groups = data.frame[[v for v in ("tip_mass_kg",) if v in data.varying]]
    keys = [tuple(row) for row in groups.itertuples(index=False)] if groups.shape[1] else [()] * len(L)
    uniq = list(dict.fromkeys(keys))
    if len(uniq) <= 8:
        ax.scatter(L, data.measured * yscale, s=14, color="k", label="measured", zorder=3)
        for i, m in enumerate(cmp.models):
            for j, key in enumerate(uniq):
                sel = np.array([k == key for k in keys])
                order = np.argsort(L[sel])
                ax.plot(L[sel][order], m.predicted[sel][order] * yscale, "-", color=colours[i % 10], lw=1,
                        label=m.label if j == 0 else None)
        ax.set_xlabel(_label(data, "length_m"))
        ax.set_ylabel(quantity)
        ax.set_title("measured (dots) and modelled (a line per load/pitch)" if groups.shape[1] else
                     "measured (dots) and modelled")
    else:
        y = data.measured * yscale
        for i, m in enumerate(cmp.models):
            ax.scatter(y, m.predicted * yscale, s=12, color=colours[i % 10], alpha=0.75, label=m.label)
        lim = [float(np.nanmin(y)), float(np.nanmax(y))]
        ax.plot(lim, lim, "k--", lw=0.8, label="model = measured")
        ax.set_xlabel(f"measured {quantity}")
        ax.set_ylabel(f"modelled {quantity}")
        ax.set_title("modelled against measured")
    ax.legend(fontsize=7)
    paths.append(save_figure(fig, out_dir / f"{stem}_values.png"))
    return paths
