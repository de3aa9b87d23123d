"""The frequency-vs-length model: fitting f_n(L) and asking whether it explains the data to their noise."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError, FitError
from ..physics.model import BoomModel
from .fit import FitResult, fit_model

ADEQUACY_P = 0.01  # lack of fit below this p-value: the model does not explain the data to their noise


def frequency_adequacy(length_m, f_hz, predicted_hz, k: int, f_ci95_lo=None, f_ci95_hi=None) -> dict:
    """Does an f(L) model explain the frequencies to their measurement noise? (relative errors)

    The noise is, in this order: the scatter of replicate records at one length (pure error;
    the lack-of-fit F-test of the model's length means against it), else the ring-down fits'
    own f_n intervals (a χ² test of the residuals against them), else unknown. Exact
    duplicate rows (same length and f_n to 12 digits) count once.
    Returns the JSON keys ``adequate`` (bool, None if the noise is unknown), ``noise_rel``,
    ``noise_source``, ``residual_to_noise`` and ``lack_of_fit`` {statistic, p_value, dof}.
    """
    from scipy import stats

    L = np.asarray(length_m, dtype=float)
    f = np.asarray(f_hz, dtype=float)
    r = (f - np.asarray(predicted_hz, dtype=float)) / f
    keep = np.ones(len(f), dtype=bool)
    seen = set()
    for i in range(len(f)):  # an exact duplicate row (a record listed twice) is not an independent replicate
        key = (round(L[i], 9), float(f"{f[i]:.12g}"))
        if key in seen:
            keep[i] = False
        seen.add(key)
    L, f, r = L[keep], f[keep], r[keep]
    n = len(r)
    rms = float(np.sqrt(np.mean(r**2))) if n else math.nan
    groups = {}
    for i, l in enumerate(np.round(L, 6)):
        groups.setdefault(l, []).append(i)
    g = len(groups)
    df_pe = n - g
    out = {"adequate": None, "noise_rel": None, "noise_source": "unknown", "residual_to_noise": None,
           "lack_of_fit": None, "n_independent": n}
    if df_pe >= 2 and g > k:
        ss_pe = float(sum(np.sum((r[idx] - r[idx].mean()) ** 2) for idx in groups.values()))
        ss = float(np.sum(r**2))
        df_lof = g - k
        if ss_pe > 0:
            F = ((ss - ss_pe) / df_lof) / (ss_pe / df_pe)
            pval = float(stats.f.sf(F, df_lof, df_pe))
            noise = math.sqrt(ss_pe / df_pe)
            out.update(adequate=bool(pval >= ADEQUACY_P), noise_rel=noise,
                       noise_source=f"replicate records ({df_pe + g} at {g} lengths: pure error)",
                       residual_to_noise=rms / noise,
                       lack_of_fit={"test": "F (lack of fit against pure error)", "statistic": float(F),
                                    "p_value": pval, "dof": [df_lof, df_pe]})
            return out
    if f_ci95_lo is not None and f_ci95_hi is not None:
        lo = np.asarray(f_ci95_lo, dtype=float)[keep]
        hi = np.asarray(f_ci95_hi, dtype=float)[keep]
        sd = (hi - lo) / (2 * 1.96) / f
        ok = np.isfinite(sd) & (sd > 0)
        if ok.sum() > k:
            chi2 = float(np.sum((r[ok] / sd[ok]) ** 2))
            dof = int(ok.sum()) - k
            pval = float(stats.chi2.sf(chi2, dof))
            noise = float(np.sqrt(np.mean(sd[ok] ** 2)))
            out.update(adequate=bool(pval >= ADEQUACY_P), noise_rel=noise,
                       noise_source="the ring-down fits' f_n intervals (no replicate records)",
                       residual_to_noise=rms / noise,
                       lack_of_fit={"test": "chi2 (residuals against the f_n intervals)", "statistic": chi2,
                                    "p_value": pval, "dof": [dof]})
    return out


def adequacy_summary(a: dict) -> str:
    """One line for the printed summary."""
    if a.get("adequate") is None:
        return ("adequacy unknown: no replicate records and no f_n intervals, so the measurement noise is unknown")
    ratio = a["residual_to_noise"]
    if a["adequate"]:
        return (f"adequate: residual {ratio:.2g}× the noise ({100 * a['noise_rel']:.2g}% from "
                f"{a['noise_source']}; p = {a['lack_of_fit']['p_value']:.2g})")
    return (f"still missing something: residual {ratio:.2g}× the noise ({100 * a['noise_rel']:.2g}% from "
            f"{a['noise_source']}; lack of fit p = {a['lack_of_fit']['p_value']:.2g})")


@dataclass
class FrequencyModelFit:
    """A vibration model fitted to f_n(L): the fit result plus relative errors.

    ``pinned`` lists stiffnesses whose unconstrained optimum was negative (no real
    spring is): they were fixed at their bound ∞ (compliance 0) and the rest refitted.
    """

    result: FitResult
    f_hz: np.ndarray
    length_m: np.ndarray
    tip_mass_kg: np.ndarray
    pinned: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    adequacy: dict = field(default_factory=dict)

    @property
    def model(self) -> BoomModel:
        return self.result.model

    @property
    def effects(self) -> list[str]:
        return self.model.effects

    @property
    def rel_residuals(self) -> np.ndarray:
        return self.result.residuals / self.f_hz

    @property
    def rms_rel(self) -> float:
        return float(np.sqrt(np.mean(self.rel_residuals**2)))

    @property
    def max_rel(self) -> float:
        return float(np.max(np.abs(self.rel_residuals)))

    def predict(self, length_m, tip_mass_kg=None) -> np.ndarray:
        return self.model.frequency(length_m, tip_mass_kg)

    def as_dict(self) -> dict:
        params = self.result.effect_params()
        for key in self.pinned:
            e, p = key.split(".")
            params.setdefault(e, {})[p] = {"value": math.inf, "ci95": [math.inf, math.inf], "stderr": 0.0,
                                           "unit": self.model.effect(e).param(p).unit, "pinned": True}
        return {
            "base": self.model.base, "effects": self.effects, "params": params,
            "rms_rel": self.rms_rel, "max_rel": self.max_rel, "rms_hz": self.result.rms,
            "bic": self.result.bic, "n": self.result.n, "k": self.result.k,
            "rho_kg_m": self.model.rho, "tip_mass_kg": sorted({float(m) for m in self.tip_mass_kg}),
            "pinned": list(self.pinned), "warnings": self.result.warnings + self.notes,
            "residuals_rel": [float(v) for v in self.rel_residuals],
            **{k: self.adequacy.get(k) for k in ("adequate", "noise_rel", "noise_source", "residual_to_noise",
                                                  "lack_of_fit")},
        }


def frequency_predictor(length_m, tip_mass_kg):
    """predict(model) → f_n at each measurement's length and tip mass."""
    L = np.asarray(length_m, dtype=float)
    M = np.asarray(tip_mass_kg, dtype=float)
    return lambda model: model.frequency(L, M)


def fit_frequency_model(freqs: pd.DataFrame, model: BoomModel, fixed=frozenset(),
                        source: str = "the frequency measurements") -> FrequencyModelFit:
    """Fit the vibration model's free parameters to measured f_n(L), in relative error.

    Rows without a ``tip_mass_kg`` use the model's end mass. A stiffness (EI, k_j)
    whose best value is negative is pinned at ∞ and the fit repeated, with a note.
    """
    if model.kind != "vibration":
        raise FitError("the frequency-vs-length fit needs a vibration model")
    L = freqs["length_m"].to_numpy(float)
    f = freqs["f_hz"].to_numpy(float)
    M = freqs["tip_mass_kg"].to_numpy(float) if "tip_mass_kg" in freqs else np.full(len(f), np.nan)
    M = np.where(np.isfinite(M), M, model.end_mass)
    bad = ~(np.isfinite(L) & np.isfinite(f) & (f > 0) & (L > 0))
    if bad.any():
        raise DataError(f"{source}: row {int(np.flatnonzero(bad)[0]) + 1} has no usable length_m/f_hz")
    predict = frequency_predictor(L, M)
    fixed = set(fixed)
    work = model.copy()
    pinned: list[str] = []
    notes: list[str] = []
    while True:
        try:
            res = fit_model(work, predict, f, sigma=f, fixed=fixed)
        except FitError as exc:
            raise FitError(f"{source}: {exc}") from None
        negative = [p for p in res.params if p.scale == "inverse" and p.value < 0]
        if not negative:
            break
        worst = min(negative, key=lambda p: p.value)
        notes.append(f"{worst.key} came out negative ({worst.value:.4g} {worst.unit}), but a stiffness "
                     f"cannot be negative: pinned at its bound ∞ (that compliance is negligible in this data) and "
                     f"the rest refitted")
        pinned.append(worst.key)
        fixed.add(worst.key)
        work = res.model.copy()
        work.set(worst.effect, worst.name, math.inf)
        for p in res.params:  # restart the others from the model's own start values
            if p.key not in fixed:
                work.set(p.effect, p.name, model.get(p.effect, p.name))
    for key in pinned:
        res.model.ci95[key] = [math.inf, math.inf]
    ci = [freqs[c].to_numpy(float) if c in freqs else None for c in ("f_ci95_lo_hz", "f_ci95_hi_hz")]
    adequacy = frequency_adequacy(L, f, res.predicted, res.k, *ci)
    return FrequencyModelFit(res, f, L, M, pinned, notes, adequacy)


def compare_models(freqs: pd.DataFrame, model: BoomModel, source: str = "the frequency measurements"
                   ) -> list[FrequencyModelFit]:
    """The pure base (cantilever) and, if it has effects, the given model, both fitted."""
    base = BoomModel(kind="vibration", params={model.base: dict(model.params[model.base])}, rho=model.rho,
                     end_mass=model.end_mass, g=model.g, registry=model.registry,
                     effects_files=list(model.effects_files))
    fits = [fit_frequency_model(freqs, base, source=source)]
    if model.effects:
        fits.append(fit_frequency_model(freqs, model, source=source))
    return fits


def fit_length_models(freqs: pd.DataFrame, model: BoomModel, source: str = "the frequency measurements"
                      ) -> tuple[list[FrequencyModelFit], str]:
    """The f_n(L) fits of :func:`compare_models`, or ([], why not) when one record cannot fit EI.

    Too few records for the effects asked for is a FitError (drop effects or give more records).
    """
    n_needed = 1 + sum(len(model.effect(e).param_names) for e in model.params)
    if len(freqs) >= n_needed:
        return compare_models(freqs, model, source=source), ""
    if model.effects:
        raise FitError(f"{len(freqs)} record(s) cannot fit the f(L) model cantilever + {', '.join(model.effects)} "
                       f"({n_needed - 1} parameter(s)); give at least {n_needed} records or drop effects")
    return [], "one record cannot fit EI: give records at two or more lengths for the f(L) model"


def save_frequency_model(path, fit: FrequencyModelFit, end_mass_kg: float, records, window: str,
                         length_offset_m: float, tip_mass_kg: float) -> None:
    """Write the fitted f(L) model into the calibration TOML ``path`` ([vibration]; other tables kept),
    noting the records (with their SHA-256), window and tip mass in its [fit] table.

    The fit's parameters are physical; the model keeps the robot's end mass (``end_mass_kg``).
    """
    from ..io import file_sha256, load_toml
    from ..physics.model import save_model

    path = Path(path)
    existing = load_toml(path) if path.is_file() else {}
    saved = fit.model.copy()
    saved.end_mass = end_mass_kg
    fit_table = dict(existing.get("fit", {}))
    fit_table["vibration"] = {
        "records": [str(p) for p in records], "records_sha256": [file_sha256(p) for p in records],
        "window": window, "length_offset_m": length_offset_m, "tip_mass_kg": tip_mass_kg,
        "rms_rel": fit.rms_rel, "n": fit.result.n, "pinned": fit.pinned}
    save_model(path, saved, extra={"fit": fit_table})
