"""Does the fitted slack law explain the boom logs to their noise? (``fit-blossoming``'s verdict)

The same question ``diagnose`` and ``fit-plant`` ask of their fits, here of the blossoming
law on the real boom over each log's cycle window:

* **noise**: what the encoder wheel's reading scatters by sample to sample, from the
  residual's local curvature, e_i − (e_{i−1} + e_{i+1})/2 (it removes anything smooth on the
  scale of three samples; for white noise its variance is 1.5 σ²), robustly (MAD);
* **adequate** when the residual RMS is within ``ADEQUATE_FACTOR`` × that noise in every log
  and no shape below explains ``FORM_SHARE`` of the residual (white noise leaves each ~1/N);
* otherwise the **form of what is missing**: the share of the residual's variance that each
  of a few physical shapes explains (least squares, one at a time, per log):

  - ``cycle``: a waveform that repeats with every command cycle (mean residual by the
    phase of the cycle): a function of the spool's position or of the cycle the law lacks
    (spool eccentricity, a position-dependent slack);
  - ``direction``: a step at each reversal (sign of the command's velocity): more or less
    hysteresis than the slack law gives (gear or roller play);
  - ``rate``: the command's velocity: a rate-dependent slip or a different lag;
  - ``position``: the command itself: the swing ratio is off (the slack's amplitude);
  - ``drift``: a trend over the log: the slack creeps from cycle to cycle (the law has no drift).
"""

from __future__ import annotations

import numpy as np

ADEQUATE_FACTOR = 2.0   # residual RMS beyond this many times the sample noise: the law misses something
FORM_SHARE = 0.2        # a form explaining at least this share of the residual's variance is named
PHASE_BINS = 24
FORMS = {
    "cycle": "a waveform repeating with every command cycle (a function of the spool's position the law lacks: "
             "eccentricity, a position-dependent slack)",
    "direction": "a step at each reversal (more or less hysteresis than the slack law: play)",
    "rate": "a term following the command's velocity (rate-dependent slip or a different lag)",
    "position": "a term following the command's position (the swing ratio is off)",
    "drift": "a trend across the log (the slack creeps from cycle to cycle)",
}


def sample_noise(e: np.ndarray) -> float:
    """The white-noise level of ``e`` from its local curvature (robust: MAD)."""
    e = np.asarray(e, float)
    if len(e) < 5:
        return float("nan")
    d = e[1:-1] - 0.5 * (e[:-2] + e[2:])
    mad = np.median(np.abs(d - np.median(d))) / 0.6745
    return float(mad / np.sqrt(1.5))


def _share(e: np.ndarray, x: np.ndarray) -> float:
    """Share of var(e) that a least-squares fit on [1, x] explains."""
    x = x - x.mean()
    xx = float(x @ x)
    if xx <= 0:
        return 0.0
    b = float(x @ e) / xx
    return float((b * b * xx) / max(float(e @ e), 1e-300))


def _cycle_share(e: np.ndarray, t: np.ndarray, tp_times: list) -> float:
    """Share of var(e) explained by its mean waveform over the command cycles (by phase)."""
    starts = np.asarray(tp_times, float)
    if len(starts) < 3:
        return 0.0
    cyc = np.searchsorted(starts, t, side="right") - 1
    ok = (cyc >= 0) & (cyc < len(starts) - 1)
    if ok.sum() < 2 * PHASE_BINS:
        return 0.0
    c = cyc[ok]
    phase = (t[ok] - starts[c]) / (starts[c + 1] - starts[c])
    b = np.clip((phase * PHASE_BINS).astype(int), 0, PHASE_BINS - 1)
    eo = e[ok]
    counts = np.bincount(b, minlength=PHASE_BINS)
    means = np.bincount(b, weights=eo, minlength=PHASE_BINS) / np.clip(counts, 1, None)
    # a bin mean of white noise explains 1/count of it: subtract that expectation (unbiased share)
    fitted = means[b]
    raw = float(fitted @ fitted) / max(float(eo @ eo), 1e-300)
    return float(max(0.0, raw - PHASE_BINS / len(eo)))


def log_structure(t, cmd, e, cycle_starts) -> dict:
    """Per log: the residual's RMS, its sample noise and the share each form explains."""
    t, cmd, e = (np.asarray(v, float) for v in (t, cmd, e))
    e = e - e.mean()
    v = np.gradient(cmd, t)
    k = max(1, int(round(0.2 / max(np.median(np.diff(t)), 1e-6))))   # 0.2 s: the sign of a real motion
    vs = np.convolve(v, np.ones(k) / k, mode="same")
    shapes = {"cycle": _cycle_share(e, t, cycle_starts), "direction": _share(e, np.sign(vs)),
              "rate": _share(e, v), "position": _share(e, cmd), "drift": _share(e, t)}
    return {"rms_m": float(np.sqrt(np.mean(e ** 2))), "noise_m": sample_noise(e), "forms": shapes}


def verdict(per_log: dict) -> dict:
    """The fit's verdict over the logs: adequate, or inadequate with the forms that are missing."""
    ratios = {n: s["rms_m"] / max(s["noise_m"], 1e-9) for n, s in per_log.items()}
    rms = float(np.sqrt(np.mean([s["rms_m"] ** 2 for s in per_log.values()]))) if per_log else float("nan")
    noise = float(np.sqrt(np.mean([s["noise_m"] ** 2 for s in per_log.values()]))) if per_log else float("nan")
    forms = {f: float(np.mean([s["forms"][f] for s in per_log.values()])) for f in FORMS} if per_log else {}
    named = sorted((f for f, share in forms.items() if share >= FORM_SHARE), key=lambda f: -forms[f])
    # white noise leaves every shape a share of ~1/N: a named shape is structure even within the RMS margin
    adequate = bool(per_log) and all(r <= ADEQUATE_FACTOR for r in ratios.values()) and not named
    if adequate:
        text = (f"explains the logs to their noise: residual RMS {rms * 1e3:.2f} mm within {ADEQUATE_FACTOR:g}× the "
                f"sample noise ({noise * 1e3:.2f} mm)")
    else:
        what = "; ".join(f"{FORMS[f]}: {forms[f]:.0%} of the residual" for f in named) or \
            "no single shape dominates (several small misses)"
        text = (f"inadequate: residual structure, RMS {rms * 1e3:.1f} mm against a sample noise of "
                f"{noise * 1e3:.2f} mm; missing: {what}")
    return {"adequate": adequate, "rms_m": rms, "noise_m": noise, "rms_over_noise": ratios, "forms": forms,
            "missing": named, "statement": text}
