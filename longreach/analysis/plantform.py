"""Where a dynamic model's residual lives: along which conditions, in which trajectory features.

``fit-plant`` and ``compare-grid`` say whether the twin explains the measured task errors to
the repetition noise (``plantfit.adequacy``). When it does not, the next question is the
one ``diagnose``'s form search answers for the static model: what form the missing term
has. On a trial grid that is

- **along which condition variable** the log-ratio log(twin point95 / measured point95)
  moves: one weighted least-squares fit of the log-ratio on every condition variable with
  at least two levels (pitch, length, speed), each cell weighted by its repetition noise
  (the trial-to-trial spread of both sides over √trials); the slope's t uses the larger of
  that noise and the fit's own scatter, so a trend is only named when the cells' spread
  cannot make it (|t| ≥ ``T_TREND``);
- **which trajectory features** differ: per condition, each feature's mean over the
  measured trials minus its mean over the twin's trials, over its standard error from the
  trials' spread pooled over the conditions on each side (two trials give a poor spread of
  their own); the mean squared z over the conditions against F(conditions, pooled degrees
  of freedom), p < ``P_FEATURE``, and of one sign over the conditions (a one-sample t of the
  per-condition differences, p < ``P_SHIFT``: a peak-picked frequency jumps between modes from
  one run to the next while its trials within a run agree) names it, with the median
  measured and twin values and the sign of the difference (the lag a controller or camera
  gives, the overshoot at the corners, the oscillation's amplitude and frequency about the
  path, the error along and across the task axes).

Nothing here is fitted to the mechanism: the statement is what a physicist writing the
missing effect needs (a friction that damps the long boom's ringing shows as a twin that
over-predicts at long lengths with a larger oscillation amplitude; a delay as a lag).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats

from .gridcompare import FEATURES, KEYS, GridData, condition_errors, trial_feature_table

T_TREND = 3.0  # |t| of a condition variable's slope to name it
P_FEATURE = 0.01  # a feature's measured − twin difference over the conditions, against the trials' spread
P_SHIFT = 0.05  # … and of one sign over the conditions (one-sample t of the per-condition differences)
UNITS = {"pitch_deg": ("°", 1.0), "length_m": ("m", 1.0), "speed_mm_s": ("mm/s", 1.0)}
FEATURE_UNITS = {"lag_s": ("s", 1.0), "corner_overshoot_m": ("mm", 1e3), "osc_amp_m": ("mm", 1e3),
                 "osc_freq_hz": ("Hz", 1.0), "err_axis_rms_m": ("mm", 1e3), "err_across_rms_m": ("mm", 1e3),
                 "mean_offset_m": ("mm", 1e3)}
FEATURE_WORDS = {"lag_s": "lag behind the path", "corner_overshoot_m": "overshoot at the corners",
                 "osc_amp_m": "oscillation amplitude about the path", "osc_freq_hz": "oscillation frequency",
                 "err_axis_rms_m": "error along the task axis", "err_across_rms_m": "error across the task axis",
                 "mean_offset_m": "mean offset from the path"}


def trial_table(data: GridData) -> pd.DataFrame:
    """One row per full-lap trial: the conditions and every trajectory feature (``gridcompare``)."""
    return trial_feature_table(data)[0]


def _cells(measured: GridData, twin: GridData) -> pd.DataFrame:
    me, _ = condition_errors(measured)
    tw, _ = condition_errors(twin)
    c = me.merge(tw, on=KEYS, suffixes=("_meas", "_twin"))
    c["log_ratio"] = np.log(c["point95_m_twin"] / c["point95_m_meas"])
    se2 = np.zeros(len(c))
    for side in ("meas", "twin"):
        cv = (c[f"spread_m_{side}"] / c[f"point95_m_{side}"]).to_numpy(float)
        cv = np.where(np.isfinite(cv) & (cv > 0), cv, np.nanmedian(cv) if np.isfinite(cv).any() else 0.0)
        se2 += cv**2 / np.clip(c[f"n_trials_{side}"].to_numpy(float), 1.0, None)
    c["noise_log"] = np.sqrt(se2)
    return c[np.isfinite(c["log_ratio"])].reset_index(drop=True)


def _levels(cells: pd.DataFrame, v: str, s: np.ndarray) -> tuple[dict, float]:
    """The weighted mean log-ratio per level of ``v`` and the χ² p that the levels agree (known noise)."""
    y = cells["log_ratio"].to_numpy(float)
    w = 1.0 / s**2
    means, chi2 = {}, 0.0
    ybar = float(np.sum(w * y) / np.sum(w))
    for lev, idx in cells.groupby(v).indices.items():
        m = float(np.sum(w[idx] * y[idx]) / np.sum(w[idx]))
        means[float(lev)] = m
        chi2 += float(np.sum(w[idx])) * (m - ybar) ** 2
    return means, float(stats.chi2.sf(chi2, len(means) - 1))


def condition_trends(cells: pd.DataFrame) -> dict:
    """{variable: {slope_per_unit, change_over_range, t, per_level, p_levels, significant}} of the
    log-ratio: the slopes jointly, the levels' means one variable at a time (averaged over the rest)."""
    vars_ = [v for v in KEYS if cells[v].nunique() >= 2]
    n = len(cells)
    if not vars_ or n < len(vars_) + 2:
        return {}
    X = np.column_stack([np.ones(n)] + [cells[v].to_numpy(float) - cells[v].mean() for v in vars_])
    y = cells["log_ratio"].to_numpy(float)
    s = np.clip(cells["noise_log"].to_numpy(float), 0.02, None)  # a 2 % floor: the simulation's own resolution
    w = 1.0 / s
    coef, *_ = np.linalg.lstsq(X * w[:, None], y * w, rcond=None)
    chi2 = float(np.sum(((y - X @ coef) * w) ** 2))
    dof = n - X.shape[1]
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0  # the cells' scatter, where larger than the noise
    cov = np.linalg.pinv((X * w[:, None]).T @ (X * w[:, None])) * scale
    out = {}
    for i, v in enumerate(vars_, start=1):
        se = math.sqrt(max(cov[i, i], 1e-300))
        t = float(coef[i] / se)
        levels, p_lev = _levels(cells, v, s)
        out[v] = {"slope_per_unit": float(coef[i]), "change_over_range": float(coef[i] * np.ptp(cells[v])),
                  "range": [float(cells[v].min()), float(cells[v].max())], "t": t,
                  "per_level": levels, "p_levels": p_lev,
                  "significant": bool(abs(t) >= T_TREND or p_lev < P_FEATURE)}
    return out


def _pooled_var(g) -> tuple[float, int]:
    """The within-condition variance pooled over the conditions, and its degrees of freedom."""
    v, c = g["var"].to_numpy(float), g["count"].to_numpy(float)
    ok = np.isfinite(v) & (c > 1)
    dof = int(np.sum(c[ok] - 1))
    return (float(np.sum(v[ok] * (c[ok] - 1)) / dof), dof) if dof > 0 else (math.nan, 0)


def _side(table: pd.DataFrame, f: str, log: bool) -> pd.DataFrame:
    x = table[KEYS].copy()
    x["v"] = np.log(table[f].to_numpy(float)) if log else table[f].to_numpy(float)
    return x.groupby(KEYS)["v"].agg(["mean", "var", "count"])


def _diff(a: pd.DataFrame, b: pd.DataFrame):
    """Per shared condition: mean(a) − mean(b) and its variance from the pooled within-condition spreads."""
    (va, da), (vb, db) = _pooled_var(a), _pooled_var(b)
    va, vb = (va if np.isfinite(va) else vb), (vb if np.isfinite(vb) else va)
    j = a.add_suffix("_a").join(b.add_suffix("_b"), how="inner").dropna(subset=["mean_a", "mean_b"])
    d = (j["mean_a"] - j["mean_b"]).to_numpy(float)
    var = va / j["count_a"].to_numpy(float) + vb / j["count_b"].to_numpy(float)
    return j.index, d, var, da + db


def feature_differences(measured: GridData, twin: GridData, twin_again: GridData | None = None) -> dict:
    """{feature: {measured, twin (medians over the conditions), z_mean, F, dof, p, significant}}.

    Per condition d = mean(measured trials) − mean(twin trials) (of the log where a feature is
    positive: relative differences), its variance from the trials' spread pooled over the conditions
    on each side (two trials give a poor spread of their own); mean(d²/var) over the conditions
    against F(conditions, pooled dof). Trials of one run can agree more than two runs do (a
    peak-picked frequency jumps between modes from one run to the next): with ``twin_again`` (the
    twin simulated with another seed) the spread between two runs of the same plant is added to the
    variance beyond what the within-run spread predicts; without it, a feature is only named when its
    difference also has one sign over the conditions (one-sample t, p < ``P_SHIFT``)."""
    tm, tt = trial_table(measured), trial_table(twin)
    t2 = trial_table(twin_again) if twin_again is not None else None
    if tm.empty or tt.empty:
        return {}
    out = {}
    for f in FEATURES:
        vals = np.concatenate([tm[f].to_numpy(float), tt[f].to_numpy(float)])
        if not np.isfinite(vals).any():
            continue
        log = bool(np.nanmin(vals) > 0)
        idx, d, var, dof = _diff(_side(tm, f, log), _side(tt, f, log))
        if not len(d) or not dof or not np.all(np.isfinite(var)):
            continue
        excess, p_shift = 0.0, None
        if t2 is not None and not t2.empty:
            _, d0, var0, _ = _diff(_side(tt, f, log), _side(t2, f, log))
            if len(d0):
                excess = max(0.0, float(np.mean(d0**2) - np.mean(var0))) / 2.0  # per run: half a difference's
                dof = min(dof, len(d0))   # the between-run spread is known from that many conditions
        var = var + 2.0 * excess
        if not np.all(var > 0):
            continue
        z = d / np.sqrt(var)
        F = float(np.mean(z**2))
        p = float(stats.f.sf(F, len(z), dof))
        significant = p < P_FEATURE
        if t2 is None:
            p_shift = float(stats.ttest_1samp(d, 0.0).pvalue) if len(d) >= 3 and np.ptp(d) > 0 else 1.0
            significant = significant and p_shift < P_SHIFT
        back = np.exp if log else (lambda v: v)
        a_m = tm.groupby(KEYS)[f].mean().reindex(idx)
        a_t = tt.groupby(KEYS)[f].mean().reindex(idx)
        out[f] = {"measured": float(np.median(a_m)), "twin": float(np.median(a_t)),
                  "relative": log, "median_difference": float(np.median(d)) if not log else
                  float(back(np.median(d)) - 1.0), "z_mean": float(np.mean(z)), "F": F, "dof": [len(z), int(dof)],
                  "p": p, "p_shift": p_shift, "between_runs": t2 is not None, "significant": bool(significant)}
    return out


def residual_form(measured: GridData, twin: GridData, twin_again: GridData | None = None) -> dict:
    """Where the twin's misfit lives on this grid: ``{"trends", "features", "text"}`` (see the module;
    ``twin_again``: the twin simulated with another seed, the spread between two runs)."""
    cells = _cells(measured, twin)
    trends = condition_trends(cells) if len(cells) else {}
    feats = feature_differences(measured, twin, twin_again)
    return {"trends": trends, "features": feats, "text": statement(trends, feats)}


def _fmt(f: str, v: float) -> str:
    unit, k = FEATURE_UNITS.get(f, ("", 1.0))
    return f"{v * k:.3g} {unit}".strip()


def statement(trends: dict, feats: dict) -> str:
    """The residual's place in one paragraph."""
    parts = []
    sig = [(v, d) for v, d in trends.items() if d["significant"]]
    if sig:
        parts.append("the misfit log(point95 twin/measured) lives along " + ", ".join(
            f"{v} (per level: " + ", ".join(f"{lev:g} {UNITS[v][0]} {m:+.2f}" for lev, m in d["per_level"].items())
            + f"; levels differ p = {d['p_levels']:.1g}, straight-line t = {d['t']:+.1f})" for v, d in sig))
    elif trends:
        parts.append("no trend of the log-ratio along " + ", ".join(trends) + " beyond the repetition noise (" +
                     ", ".join(f"{v} t = {d['t']:+.1f}" for v, d in trends.items()) + ")")
    fs = [(f, d) for f, d in feats.items() if d["significant"]]
    if fs:
        parts.append("trajectory features that differ beyond the repetition noise: " + "; ".join(
            f"{FEATURE_WORDS.get(f, f)} ({f}: measured {_fmt(f, d['measured'])}, twin {_fmt(f, d['twin'])}, "
            f"p = {d['p']:.1g})" for f, d in sorted(fs, key=lambda t: t[1]["p"])))
    elif feats:
        parts.append("no trajectory feature differs beyond the repetition noise")
    return "; ".join(parts)
