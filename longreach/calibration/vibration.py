"""Vibration records, damped-sinusoid fits and the frequency-vs-length model.

Frequency measurements (SPEC §4) are what ``fit-vibration --out`` writes and what
``compare``/``diagnose`` read: one row per record, ``length_m`` (free cantilever
length), ``f_hz`` (first-mode natural frequency), optional ``zeta`` (damping
ratio), ``tip_mass_kg`` (mass at the tip during the test; NaN = unknown, use the
model's end mass) and ``file`` (the record it came from). Extra columns (CIs,
windows) are kept.
"""

from __future__ import annotations

import logging
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError, FitError
from ..io import atomic_path, read_table, require_columns, write_parquet
from ..physics.model import BoomModel
from .fit import FitResult, fit_model

log = logging.getLogger(__name__)

FREQUENCY_COLUMNS = ("length_m", "f_hz", "zeta", "tip_mass_kg", "file")
FREQUENCY_UNITS = {"length_m": "m", "f_hz": "Hz", "zeta": "1", "tip_mass_kg": "kg", "t0_s": "s", "t1_s": "s",
                   "f_ci95_lo_hz": "Hz", "f_ci95_hi_hz": "Hz", "zeta_ci95_lo": "1", "zeta_ci95_hi": "1",
                   "r2": "1", "extension_m": "m"}
# The authors' lab sheet (resonance_step_velocity/frequency_data.csv) names its frequency so.
_FREQUENCY_ALIASES = ("sine_fit_freq_hz", "frequency_hz", "natural_frequency_hz", "fn_hz")


# ---- frequency measurements (SPEC §4) ----------------------------------------------

def read_frequencies(path: str | os.PathLike) -> pd.DataFrame:
    """Read a frequency-measurement table (CSV or parquet) into canonical columns.

    Returns a DataFrame with at least ``length_m``, ``f_hz``, ``zeta``, ``tip_mass_kg``
    (NaN where the file has none) and ``file`` (the row's record, else this file's
    name). The authors' ``frequency_data.csv`` loads as it is (its ``Sine Fit Freq
    (Hz)`` is taken as ``f_hz``; note its lengths are extensions, not free lengths).
    """
    path = Path(path)
    df = read_table(path)
    if "f_hz" not in df.columns:
        for alias in _FREQUENCY_ALIASES:
            if alias in df.columns:
                df = df.rename(columns={alias: "f_hz"})
                break
    require_columns(df, path, {"length_m": "free boom length", "f_hz": "natural frequency"})
    for col in ("zeta", "tip_mass_kg"):
        if col in df.columns:
            require_columns(df, path, {col: col}, finite=False)
        else:
            df[col] = np.nan
    if "file" not in df.columns:
        df["file"] = path.name
    df["file"] = df["file"].astype(str)
    for col, what in (("length_m", "length"), ("f_hz", "frequency")):
        bad = df[col].to_numpy(float) <= 0
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise DataError(f"{path}: column '{col}', row {row + 2}: {what} must be positive, not {df[col].iloc[row]:g}")
    tm = df["tip_mass_kg"].to_numpy(float)
    if (tm < 0).any():
        row = int(np.flatnonzero(tm < 0)[0])
        raise DataError(f"{path}: column 'tip_mass_kg', row {row + 2}: a mass cannot be negative")
    return df.reset_index(drop=True)


def write_frequencies(frame: pd.DataFrame | list[dict], path: str | os.PathLike,
                      provenance: dict | None = None) -> Path:
    """Write frequency measurements atomically: parquet (units + provenance) or CSV by suffix."""
    path = Path(path)
    df = pd.DataFrame(frame).copy()
    missing = [c for c in ("length_m", "f_hz") if c not in df.columns]
    if missing:
        raise DataError(f"{path}: frequency measurements need columns {missing}")
    for col in ("zeta", "tip_mass_kg"):
        if col not in df.columns:
            df[col] = np.nan
    if "file" not in df.columns:
        df["file"] = ""
    order = [c for c in FREQUENCY_COLUMNS] + [c for c in df.columns if c not in FREQUENCY_COLUMNS]
    df = df[order]
    suffix = path.suffix.lower()
    if suffix in (".parquet", ".pq"):
        write_parquet(df, path, provenance=provenance,
                      units={c: u for c, u in FREQUENCY_UNITS.items() if c in df.columns})
    elif suffix in (".csv", ".txt", ""):
        with atomic_path(path) as tmp:
            df.to_csv(tmp, index=False, float_format="%.10g")
    else:
        raise DataError(f"{path}: unknown output format '{path.suffix}' (use .parquet or .csv)")
    return path


# ---- vibration records -----------------------------------------------------------

# a length in a file name: 42p6in, 150cm, 1.2m, 1p2m, 600mm ('p' is the decimal point)
_LENGTH_IN_NAME = re.compile(r"(?<![0-9.])(\d+(?:[p.]\d+)?)(mm|cm|in|m)(?![a-z0-9])")
_NAME_UNITS = {"mm": 1e-3, "cm": 1e-2, "in": 0.0254, "m": 1.0}
ACCEL_PREFIXES = ("accel", "acc_")
F_MAX_HZ = 50.0  # first bending mode search band upper edge; an IMU's electrical lines sit far above
F_MIN_HZ = 0.2
N_PARAMS = 5  # a, zeta, f_n, phi, offset


def length_from_name(path: str | os.PathLike) -> tuple[float, str] | None:
    """Boom length (m) written in a file name (``boom_42p6in_trial1`` → 1.08204), with the token."""
    stem = Path(path).stem.lower()
    hits = {(m.group(0), float(m.group(1).replace("p", ".")) * _NAME_UNITS[m.group(2)])
            for m in _LENGTH_IN_NAME.finditer(stem)}
    values = {round(v, 9) for _, v in hits}
    if not hits:
        return None
    if len(values) > 1:
        raise DataError(f"{path}: the file name holds more than one length ({', '.join(sorted(t for t, _ in hits))}); "
                        "give --length-m")
    token, value = sorted(hits)[0]
    return value, token


@dataclass
class VibrationRecord:
    """One accelerometer record, cleaned: strictly increasing time, raw samples (SI).

    ``t_s`` and ``accel`` (n × k, columns ``axes``) after merging repeated timestamps
    (averaged) and dropping stale repeats (an IMU re-logging its previous reading
    under a new timestamp); ``pitch_rad`` when the record has ``pitch_pos``.
    """

    source: str
    t_s: np.ndarray
    accel: np.ndarray
    axes: list[str]
    pitch_rad: np.ndarray | None
    length_m: float  # free length used by the model: nominal + offset
    length_nominal_m: float
    length_source: str
    n_raw: int
    n_merged: int = 0  # rows merged into another with the same timestamp
    n_stale: int = 0  # stale repeated readings dropped
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return Path(self.source).name

    def uniform(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Resample to a uniform grid at the median sample interval: (t, accel, dt)."""
        t = self.t_s
        dt = float(np.median(np.diff(t)))
        n = int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
        grid = t[0] + dt * np.arange(n)
        acc = np.column_stack([np.interp(grid, t, self.accel[:, j]) for j in range(self.accel.shape[1])])
        return grid, acc, dt


def _merge_and_clean(t: np.ndarray, acc: np.ndarray, pitch: np.ndarray | None):
    """Average rows sharing a timestamp; drop stale repeats (≤ 2 identical readings in a row)."""
    uniq, inv, counts = np.unique(t, return_inverse=True, return_counts=True)
    n_merged = int(len(t) - len(uniq))
    if n_merged:
        acc = np.column_stack([np.bincount(inv, weights=acc[:, j]) / counts for j in range(acc.shape[1])])
        pitch = None if pitch is None else np.bincount(inv, weights=pitch) / counts
        t = uniq
    same = np.r_[False, np.all(np.diff(acc, axis=0) == 0, axis=1)]
    # a long run of identical readings is a genuinely constant (quantised) signal, not a stale read
    drop = same.copy()
    run_start = None
    for i in range(len(same) + 1):
        if i < len(same) and same[i]:
            run_start = i if run_start is None else run_start
        elif run_start is not None:
            if i - run_start > 2:
                drop[run_start:i] = False
            run_start = None
    keep = ~drop
    return t[keep], acc[keep], (None if pitch is None else pitch[keep]), n_merged, int(drop.sum())


def read_record(path: str | os.PathLike, length_m: float | None = None, length_offset_m: float = 0.0) -> VibrationRecord:
    """Read one vibration record (SPEC §4): ``t_s``/``t`` + ``accel_*`` [+ ``pitch_pos``, ``length_m``].

    The boom length comes from ``length_m`` (the --length-m option), else a
    ``length_m`` column, else the file name (``42p6in``, ``150cm``, ``1.2m``); the
    model's free length is that plus ``length_offset_m``.
    """
    path = Path(path)
    df = read_table(path)
    tcol = next((c for c in ("t_s", "t") if c in df.columns), None)
    if tcol is None:
        raise DataError(f"{path}: missing column 't_s' (time in seconds; 't' is accepted too); "
                        f"columns present: {', '.join(map(str, df.columns))}")
    axes = [c for c in df.columns if str(c).startswith(ACCEL_PREFIXES)]
    if not axes:
        raise DataError(f"{path}: missing acceleration column(s) 'accel_x', 'accel_y', … (m/s²); "
                        f"columns present: {', '.join(map(str, df.columns))}")
    need = {tcol: "time in seconds", **{a: "acceleration (m/s²)" for a in axes}}
    pcol = next((c for c in ("pitch_pos", "pitch_rad") if c in df.columns), None)
    if pcol:
        need[pcol] = "pitch joint position (rad)"
    require_columns(df, path, need)
    t = df[tcol].to_numpy(float)
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise DataError(f"{path}: column '{tcol}', row {i + 2}: time goes backwards ({t[i]:.6g} s after "
                        f"{t[i - 1]:.6g} s); the record must be in time order")
    acc = df[axes].to_numpy(float)
    pitch = df[pcol].to_numpy(float) if pcol else None

    if length_m is not None:
        nominal, source = float(length_m), "--length-m"
    elif "length_m" in df.columns:
        require_columns(df, path, {"length_m": "boom length"})
        vals = df["length_m"].to_numpy(float)
        if not np.allclose(vals, vals[0], rtol=1e-9, atol=1e-12):
            raise DataError(f"{path}: column 'length_m' changes within the record ({vals.min():g}…{vals.max():g} m); "
                            "one record is one boom length")
        nominal, source = float(vals[0]), "column length_m"
    else:
        found = length_from_name(path)
        if found is None:
            raise DataError(f"{path}: no boom length known: give --length-m, add a 'length_m' column, or name the "
                            "file with it (boom_42p6in.csv, boom_150cm.csv, rec_1.2m.csv)")
        nominal, source = found[0], f"file name '{found[1]}'"
    free = nominal + float(length_offset_m)
    if not np.isfinite(free) or free <= 0:
        raise DataError(f"{path}: boom length {nominal:g} m + offset {length_offset_m:g} m = {free:g} m is not positive")

    n_raw = len(t)
    t, acc, pitch, n_merged, n_stale = _merge_and_clean(t, acc, pitch)
    if len(t) <= N_PARAMS:
        raise FitError(f"{path}: column '{tcol}' holds {len(t)} distinct sample time(s), fewer than the "
                       f"{N_PARAMS + 1} a damped sinusoid ({N_PARAMS} parameters) needs")
    rec = VibrationRecord(str(path), t, acc, axes, pitch, free, nominal, source, n_raw, n_merged, n_stale)
    dt = np.diff(t)
    gap = float(dt.max() / np.median(dt))
    if gap > 10:
        rec.notes.append(f"the longest gap in '{tcol}' is {dt.max():.3g} s ({gap:.0f}× the median interval); "
                         "it is bridged by linear interpolation")
    # a few merged stamps and stale readings are routine (counted in the result); many are worth a note
    if n_merged > 0.01 * n_raw:
        rec.notes.append(f"{n_merged} of {n_raw} rows repeat a timestamp; they were averaged into their twin")
    if n_stale > 0.01 * n_raw:
        rec.notes.append(f"{n_stale} of {n_raw} readings are stale repeats of the previous one; dropped")
    return rec


# ---- the damped sinusoid ------------------------------------------------------------

def damped_sine(t, a, zeta, f_n, phi, offset=0.0):
    """a·e^(−ζ ω_n t)·cos(ω_d t + φ) + offset with ω_n = 2π f_n, ω_d = ω_n √(1 − ζ²).

    Parameters broadcast against ``t`` (give them a trailing axis for a batch of curves).
    """
    w = 2 * np.pi * np.asarray(f_n, dtype=float)
    z = np.asarray(zeta, dtype=float)
    wd = w * np.sqrt(np.clip(1 - z * z, 0.0, None))
    return a * np.exp(-z * w * t) * np.cos(wd * t + phi) + offset


def spectrum_peak(y, dt: float, f_lo: float = F_MIN_HZ, f_hi: float = F_MAX_HZ) -> float:
    """Frequency (Hz) of the largest Hann-windowed, zero-padded FFT peak in [f_lo, f_hi]."""
    y = np.asarray(y, dtype=float) - np.mean(y)
    n = len(y)
    nfft = 1 << int(np.ceil(np.log2(max(8 * n, 1024))))
    spec = np.abs(np.fft.rfft(y * np.hanning(n), nfft))
    freqs = np.fft.rfftfreq(nfft, dt)
    band = (freqs >= f_lo) & (freqs <= f_hi)
    if not band.any():
        return math.nan
    idx = np.flatnonzero(band)
    k = idx[np.argmax(spec[idx])]
    if 0 < k < len(spec) - 1 and spec[k - 1] > 0 and spec[k + 1] > 0:  # parabolic refinement in log magnitude
        l, c, r = np.log(spec[k - 1: k + 2])
        den = l - 2 * c + r
        if den < 0:
            return float(freqs[k] + 0.5 * (l - r) / den * (freqs[1] - freqs[0]))
    return float(freqs[k])


def mode_envelope(y, dt: float, f0: float) -> np.ndarray:
    """Amplitude envelope of the mode near f0: band-pass [0.6, 1.6]·f0, Hilbert, one-period smoothing."""
    from scipy import signal

    fs = 1.0 / dt
    hi = min(1.6 * f0, 0.45 * fs)
    lo = min(0.6 * f0, 0.5 * hi)
    y = np.asarray(y, dtype=float) - np.mean(y)
    if len(y) < 16:
        return np.abs(y)
    sos = signal.butter(2, [lo, hi], btype="bandpass", fs=fs, output="sos")
    yb = signal.sosfiltfilt(sos, y, padlen=min(len(y) - 1, 3 * max(1, int(fs / f0))))
    env = np.abs(signal.hilbert(yb))
    w = max(1, int(round(fs / f0)))
    return np.convolve(env, np.ones(w) / w, mode="same")


@dataclass
class DampedSineFit:
    """A damped-sinusoid fit of one signal: natural frequency, damping, CIs, quality.

    95% intervals come from the Jacobian at the optimum, with the variance inflated by
    the residuals' integrated autocorrelation time (an effective sample size):
    resampled accelerometer data and a mode whose frequency drifts with amplitude
    leave strongly correlated residuals, and white-noise intervals would be far too
    narrow. ``ci_inflation`` is the factor on the half-widths.
    """

    f_hz: float
    f_ci95_hz: tuple[float, float]
    zeta: float
    zeta_ci95: tuple[float, float]
    amplitude: float
    phase_rad: float
    offset: float
    r2: float
    rms: float
    n: int
    residual_autocorr: float
    ci_inflation: float
    start: dict
    success: bool = True
    notes: list[str] = field(default_factory=list)

    @property
    def f_damped_hz(self) -> float:
        return self.f_hz * math.sqrt(max(0.0, 1 - self.zeta**2))

    def predict(self, t) -> np.ndarray:
        return damped_sine(np.asarray(t, dtype=float), self.amplitude, self.zeta, self.f_hz, self.phase_rad, self.offset)

    def as_dict(self) -> dict:
        return {"f_hz": self.f_hz, "f_ci95_hz": list(self.f_ci95_hz), "zeta": self.zeta,
                "zeta_ci95": list(self.zeta_ci95), "f_damped_hz": self.f_damped_hz,
                "amplitude_m_s2": self.amplitude, "phase_rad": self.phase_rad, "offset_m_s2": self.offset,
                "r2": self.r2, "rms_m_s2": self.rms, "n": self.n, "residual_autocorr": self.residual_autocorr,
                "ci_inflation": self.ci_inflation, "start": self.start}


def _amp_phase(t, y, f_n, zeta):
    """Linear least squares for a, φ, offset at fixed f_n, ζ."""
    w = 2 * np.pi * f_n
    wd = w * math.sqrt(max(1e-12, 1 - zeta**2))
    e = np.exp(-zeta * w * t)
    X = np.column_stack([e * np.cos(wd * t), e * np.sin(wd * t), np.ones_like(t)])
    (c, s, off), *_ = np.linalg.lstsq(X, y, rcond=None)
    return math.hypot(c, s), math.atan2(-s, c), float(off)


def _autocorrelation_time(r: np.ndarray) -> tuple[float, float]:
    """(lag-1 autocorrelation, integrated autocorrelation time τ = 1 + 2 Σ ρ_k).

    The sum runs over the initial positive lags (Geyer's initial positive sequence):
    for white residuals τ = 1; residuals that are a slow misfit (a drifting frequency,
    a second mode) count as about one independent sample per correlated stretch.
    """
    n = len(r)
    r = r - r.mean()
    if n < 4 or not np.any(r):
        return 0.0, 1.0
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(r, nfft)
    acf = np.fft.irfft(spec * np.conj(spec), nfft)[:n]
    acf = acf / acf[0]
    nonpos = np.flatnonzero(acf[1:] <= 0)
    k = int(nonpos[0]) + 1 if nonpos.size else n
    tau = 1.0 + 2.0 * float(np.sum(acf[1:k]))
    return float(acf[1]), float(min(max(tau, 1.0), n / (N_PARAMS + 1)))


def fit_damped_sine(t, y, f_range: tuple[float, float] = (F_MIN_HZ, F_MAX_HZ), source: str = "") -> DampedSineFit:
    """Fit a·e^(−ζω_n t)·cos(ω_d t + φ) + offset to samples ``y(t)`` (t from the window start).

    Start values: FFT peak for f_n, the log-slope of the mode's Hilbert envelope for ζ,
    linear least squares for a, φ and offset; then a bounded nonlinear least squares
    from a few starts around them.
    """
    from scipy import optimize, stats

    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    where = f"{source}: " if source else ""
    n = len(t)
    if n <= N_PARAMS:
        raise FitError(f"{where}{n} sample(s) cannot fit the {N_PARAMS} parameters of a damped sinusoid; widen the window")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise DataError(f"{where}the signal has NaN/inf samples")
    if np.ptp(y) == 0:
        raise FitError(f"{where}the signal is constant in the window: nothing oscillates")
    dts = np.diff(t)
    dt = float(np.median(dts))
    if np.allclose(dts, dt, rtol=1e-6, atol=0):
        tu, yu = t, y
    else:
        tu = t[0] + dt * np.arange(int((t[-1] - t[0]) / dt) + 1)
        yu = np.interp(tu, t, y)
    duration = float(t[-1] - t[0])
    f_lo = max(f_range[0], 1.0 / max(duration, 1e-9))
    f_hi = min(f_range[1], 0.45 / dt)
    f0 = spectrum_peak(yu, dt, f_lo, f_hi)
    if not math.isfinite(f0):
        raise FitError(f"{where}the window ({duration:.3g} s at {1 / dt:.0f} Hz) cannot resolve any frequency in "
                       f"[{f_range[0]:g}, {f_range[1]:g}] Hz; widen the window")
    env = mode_envelope(yu, dt, f0)
    w0 = 2 * np.pi * f0
    k = max(1, int(round(1.0 / (f0 * dt))))
    sl = slice(k, max(k + 2, len(env) - k))
    te, le = tu[sl] - t[0], np.log(np.maximum(env[sl], 1e-300))
    wts = env[sl] ** 2  # the strong early part carries the decay; the noise floor does not
    if len(te) >= 3 and np.ptp(te) > 0:
        slope = np.polyfit(te, le, 1, w=np.sqrt(wts))[0]
        zeta0 = float(np.clip(-slope / w0, 1e-4, 0.5))
    else:
        zeta0 = 0.02
    starts = []
    for fz in (f0,):
        for z in (zeta0, zeta0 / 3, min(0.4, 3 * zeta0)):
            a, ph, off = _amp_phase(t - t[0], y, fz, z)
            starts.append(np.array([max(a, 1e-12), z, fz, ph, off]))
    lower = [0.0, -0.5, 0.5 * f_lo, -np.inf, -np.inf]
    upper = [np.inf, 0.95, 1.5 * f_hi, np.inf, np.inf]
    tt = t - t[0]

    def resid(x):
        return damped_sine(tt, *x) - y

    best = None
    for x0 in starts:
        x0 = np.clip(x0, np.array(lower) + 1e-12, np.array(upper) - 1e-12)
        try:
            sol = optimize.least_squares(resid, x0, bounds=(lower, upper), method="trf", x_scale="jac",
                                         xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=4000)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        raise FitError(f"{where}the damped-sinusoid fit failed from every start value")
    x = best.x.copy()
    r = resid(x)
    rss = float(r @ r)
    tss = float(np.sum((y - y.mean()) ** 2))
    dof = n - N_PARAMS
    s2 = rss / dof
    rho, inflation = _autocorrelation_time(r)
    dof_eff = max(1.0, n / inflation - N_PARAMS)
    tq = float(stats.t.ppf(0.975, dof_eff))
    J = best.jac
    notes = []
    try:
        cov = np.linalg.inv(J.T @ J) * s2 * inflation
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        se = np.full(N_PARAMS, np.inf)
        notes.append("uncertainties could not be estimated (singular Jacobian)")
    phase = float((x[3] + np.pi) % (2 * np.pi) - np.pi)
    fit = DampedSineFit(
        f_hz=float(x[2]), f_ci95_hz=(float(x[2] - tq * se[2]), float(x[2] + tq * se[2])),
        zeta=float(x[1]), zeta_ci95=(float(x[1] - tq * se[1]), float(x[1] + tq * se[1])),
        amplitude=float(x[0]), phase_rad=phase, offset=float(x[4]),
        r2=1.0 - rss / tss if tss > 0 else math.nan, rms=math.sqrt(rss / n), n=n,
        residual_autocorr=rho, ci_inflation=float(math.sqrt(inflation)),
        start={"f_hz": f0, "zeta": zeta0}, success=bool(best.success), notes=notes)
    cycles = fit.f_damped_hz * duration
    if cycles < 3:
        notes.append(f"the window holds only {cycles:.1f} cycle(s); f and ζ are poorly determined")
    if fit.zeta < 0:
        notes.append(f"ζ = {fit.zeta:.3g} < 0: the oscillation grows in this window (still being excited?)")
    if x[1] >= upper[1] - 1e-6 or x[2] <= lower[2] * (1 + 1e-6) or x[2] >= upper[2] * (1 - 1e-6):
        notes.append("the fit ended at a bound of ζ or f; treat it as failed")
        fit.success = False
    if fit.r2 < 0.5:
        notes.append(f"poor fit (R² = {fit.r2:.2f}): the signal is not one damped sinusoid in this window")
    return fit


# ---- excitation, axis and window --------------------------------------------------

@dataclass
class Excitation:
    """Where the excitation ends: the pitch pulse's end, or the impact peak and its transient."""

    kind: str  # "pitch pulse" | "impact"
    t_end_s: float  # the ring-down is free from here
    t_peak_s: float  # pulse end or impact peak
    reason: str


def _lowpass(acc, dt, f_hi):
    from scipy import signal

    fc = min(f_hi, 0.45 / dt)
    if acc.shape[0] < 16 or fc >= 0.5 / dt:
        return acc
    sos = signal.butter(4, fc, btype="lowpass", fs=1.0 / dt, output="sos")
    return signal.sosfiltfilt(sos, acc, axis=0)


def find_excitation(rec: VibrationRecord, grid, acc, dt, f0: float | None = None) -> Excitation:
    """The end of the excitation: the pitch pulse (``pitch_pos``), else the impact peak + its transient."""
    p = rec.pitch_rad
    if p is not None and len(p) > 10:
        m = max(3, len(p) // 50)
        p0, p1 = float(np.median(p[:m])), float(np.median(p[-m:]))
        step = p1 - p0
        if abs(step) > 1e-3:
            tol = max(1e-3 * abs(step), 3 * float(np.std(p[-max(m, len(p) // 10):])))
            moving = np.flatnonzero(np.abs(p - p0) > 0.02 * abs(step))
            i_start = int(moving[0]) if moving.size else 0
            arrived = np.flatnonzero(np.abs(p[i_start:] - p1) <= tol)
            i_end = i_start + int(arrived[0]) if arrived.size else len(p) - 1
            t_end = float(rec.t_s[i_end])
            return Excitation("pitch pulse", t_end, t_end,
                              f"the pitch pulse ended at {t_end:.3f} s (pitch_pos moved {p0:.4g} → {p1:.4g} rad "
                              f"from {rec.t_s[i_start]:.3f} s)")
    # impact: the largest deviation of the acceleration vector from its median (gravity) reading
    dev = np.linalg.norm(acc - np.median(acc, axis=0), axis=1)
    ipk = int(np.argmax(dev))
    t_peak = float(grid[ipk])
    if f0 is None or not math.isfinite(f0):
        return Excitation("impact", t_peak, t_peak, f"the impact peak at {t_peak:.3f} s")
    # the impact rings the structure broadband; the free first-mode ring-down starts when the
    # energy well above the mode has died down to its level over the rest of the record
    from scipy import signal

    fc = max(3.0 * f0, 10.0)
    if fc < 0.45 / dt and len(grid) - ipk > 32:
        sos = signal.butter(4, fc, btype="highpass", fs=1.0 / dt, output="sos")
        hp = signal.sosfiltfilt(sos, acc - acc.mean(axis=0), axis=0)
        w = max(3, int(round(0.05 / dt)))
        e = np.sqrt(np.convolve(np.sum(hp**2, axis=1), np.ones(w) / w, mode="same"))
        quiet = float(np.median(e[ipk:]))
        after = np.flatnonzero(e[ipk:] <= 2.0 * quiet)
        i0 = ipk + (int(after[0]) if after.size else 0)
        i0 = min(i0, ipk + int(round(2.0 / dt)))  # never wait more than 2 s
        t0 = float(grid[i0])
        return Excitation("impact", t0, t_peak,
                          f"the impact transient (energy above {fc:.3g} Hz) died down {t0 - t_peak:.3f} s after the "
                          f"impact peak at {t_peak:.3f} s")
    return Excitation("impact", t_peak, t_peak, f"the impact peak at {t_peak:.3f} s")


def choose_axis(acc, axes: list[str], dt: float, mode: str = "auto") -> tuple[np.ndarray, str, np.ndarray]:
    """The signal to fit: (y, name, weights over ``axes``).

    ``auto``: the axis with the most oscillation energy (variance of the detrended,
    low-passed signal: an IMU's electrical lines near Nyquist do not count); ``pc``:
    the first principal component of those signals; or an axis name.
    """
    from scipy import signal

    if mode not in ("auto", "pc") and mode not in axes:
        raise DataError(f"--axis '{mode}' is not a column of the record (axes: {', '.join(axes)}; or auto, pc)")
    if mode in axes:
        j = axes.index(mode)
        w = np.zeros(len(axes))
        w[j] = 1.0
        return acc[:, j], mode, w
    osc = _lowpass(signal.detrend(acc, axis=0), dt, F_MAX_HZ)
    if mode == "auto" or len(axes) == 1:
        j = int(np.argmax(osc.var(axis=0)))
        w = np.zeros(len(axes))
        w[j] = 1.0
        return acc[:, j], axes[j], w
    _, vecs = np.linalg.eigh(osc.T @ osc)
    w = vecs[:, -1]
    w = w * np.sign(w[np.argmax(np.abs(w))])
    return acc @ w, "pc1(" + ", ".join(f"{c:+.2f}·{a}" for c, a in zip(w, axes)) + ")", w


def parse_window(text: str | None) -> tuple[str, float | None, float | None]:
    """'auto' | 'full' | 'T0:T1' (either end may be empty) → (mode, t0, t1)."""
    s = (text or "auto").strip().lower()
    if s in ("auto", "full"):
        return s, None, None
    if ":" not in s:
        raise DataError(f"--window '{text}': give auto, full or T0:T1 in seconds (either end may be open, e.g. 4:)")
    a, b = s.split(":", 1)
    try:
        t0 = float(a) if a.strip() else None
        t1 = float(b) if b.strip() else None
    except ValueError:
        raise DataError(f"--window '{text}': T0 and T1 must be numbers of seconds (e.g. 4:, 1.5:8, :6)") from None
    if t0 is not None and t1 is not None and t1 <= t0:
        raise DataError(f"--window '{text}': T1 must be after T0")
    return "given", t0, t1


def ringdown_end(y, dt: float, f0: float) -> tuple[float | None, dict]:
    """Where the ring-down meets the noise floor: fit env ≈ √(A²e^(−2στ) + F²) to the mode envelope.

    Returns (τ_end or None if the record ends first, {A, sigma, floor}).
    """
    from scipy import optimize

    env = mode_envelope(y, dt, f0)
    k = max(1, int(round(1.0 / (f0 * dt))))
    if len(env) < 4 * k:
        return None, {}
    tau = dt * np.arange(len(env))
    sl = slice(k, len(env) - k)
    te, le = tau[sl], np.log(np.maximum(env[sl], 1e-300))

    def res(x):
        A, s, F = np.exp(x[0]), x[1], np.exp(x[2])
        return le - 0.5 * np.log(A**2 * np.exp(-2 * s * te) + F**2)

    A0 = float(env[k])
    F0 = float(max(np.percentile(env[sl], 5), 1e-12))
    half = slice(0, max(3, len(te) // 2))
    s0 = max(1e-3, -float(np.polyfit(te[half], le[half], 1)[0]))
    try:
        sol = optimize.least_squares(res, [math.log(max(A0, 1e-12)), s0, math.log(F0)],
                                     bounds=([-np.inf, 0.0, -np.inf], [np.inf, np.inf, np.inf]), method="trf")
        A, s, F = math.exp(sol.x[0]), float(sol.x[1]), math.exp(sol.x[2])
    except (ValueError, np.linalg.LinAlgError):
        return None, {}
    info = {"A": A, "sigma": s, "floor": F}
    if A <= F or s <= 0:
        return None, info
    end = math.log(A / F) / s
    return (end if end < tau[-1] else None), info


@dataclass
class RecordFit:
    """The fit of one record: where, which signal, which window and why, and the damped sinusoid."""

    record: VibrationRecord
    axis: str
    axis_weights: list[float]
    window_mode: str
    t0_s: float
    t1_s: float
    window_reason: str
    excitation: Excitation
    fit: DampedSineFit
    t_grid: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    tip_mass_kg: float = math.nan
    notes: list[str] = field(default_factory=list)

    @property
    def file(self) -> str:
        return self.record.name

    def as_dict(self) -> dict:
        f = self.fit
        return {
            "file": self.record.name, "path": self.record.source,
            "length_m": self.record.length_m, "length_nominal_m": self.record.length_nominal_m,
            "length_source": self.record.length_source,
            "f_hz": f.f_hz, "f_ci95_hz": list(f.f_ci95_hz), "zeta": f.zeta, "zeta_ci95": list(f.zeta_ci95),
            "f_damped_hz": f.f_damped_hz, "t0_s": self.t0_s, "t1_s": self.t1_s, "window": self.window_mode,
            "window_reason": self.window_reason, "excitation": self.excitation.kind,
            "excitation_end_s": self.excitation.t_end_s, "axis": self.axis, "r2": f.r2, "rms_m_s2": f.rms,
            "n": f.n, "amplitude_m_s2": f.amplitude, "ci_inflation": f.ci_inflation,
            "tip_mass_kg": self.tip_mass_kg, "start": f.start, "success": f.success,
            "samples": {"raw": self.record.n_raw, "merged": self.record.n_merged, "stale": self.record.n_stale},
            "notes": self.record.notes + self.notes + f.notes,
        }

    def row(self) -> dict:
        """One row of the frequency-measurement table (SPEC §4)."""
        f = self.fit
        return {"length_m": self.record.length_m, "f_hz": f.f_hz, "zeta": f.zeta, "tip_mass_kg": self.tip_mass_kg,
                "file": self.record.name, "length_nominal_m": self.record.length_nominal_m,
                "f_ci95_lo_hz": f.f_ci95_hz[0], "f_ci95_hi_hz": f.f_ci95_hz[1],
                "zeta_ci95_lo": f.zeta_ci95[0], "zeta_ci95_hi": f.zeta_ci95[1],
                "t0_s": self.t0_s, "t1_s": self.t1_s, "axis": self.axis, "r2": f.r2}


def fit_record(rec: VibrationRecord, window: str = "auto", axis: str = "auto",
               tip_mass_kg: float = math.nan) -> RecordFit:
    """Resample, pick the signal and the window, and fit the damped sinusoid."""
    mode, w0, w1 = parse_window(window)
    grid, acc, dt = rec.uniform()
    t_first, t_last = float(grid[0]), float(grid[-1])
    exc = find_excitation(rec, grid, acc, dt)
    after = grid >= exc.t_end_s
    if after.sum() <= N_PARAMS:
        after = np.ones_like(grid, dtype=bool)
    y_all, axis_name, weights = choose_axis(acc[after], rec.axes, dt, axis)
    y = acc @ weights
    f0 = spectrum_peak(y[after], dt, max(F_MIN_HZ, 1.0 / max(grid[after][-1] - grid[after][0], 1e-9)),
                       min(F_MAX_HZ, 0.45 / dt))
    if exc.kind == "impact":
        exc = find_excitation(rec, grid, acc, dt, f0)
    notes: list[str] = []
    if mode == "given":
        t0 = t_first if w0 is None else w0
        t1 = t_last if w1 is None else w1
        if t0 >= t_last or t1 <= t_first:
            raise DataError(f"{rec.source}: --window {window} lies outside the record ({t_first:.3f}…{t_last:.3f} s)")
        t0, t1 = max(t0, t_first), min(t1, t_last)
        reason = (f"given {window.strip()} → {t0:.3f}–{t1:.3f} s"
                  + (" (the end of the record)" if w1 is None or w1 >= t_last else ""))
        if t0 < exc.t_end_s:
            notes.append(f"the window starts before the excitation ended ({exc.reason}); the fit also sees the excitation")
    else:
        t0 = exc.t_end_s
        if mode == "full":
            t1 = t_last
            reason = f"full: from {t0:.3f} s, where {exc.reason}, to the end of the record at {t1:.3f} s"
        else:
            sel = grid >= t0
            end, info = ringdown_end(y[sel], dt, f0) if math.isfinite(f0) else (None, {})
            if end is not None and end * f0 >= 3:
                t1 = t0 + end
                why1 = (f"where the ring-down envelope {info['A']:.3g}·e^(−{info['sigma']:.3g}·t) m/s² meets the "
                        f"noise floor {info['floor']:.3g} m/s²")
            else:
                t1 = t_last
                why1 = (f"the end of the record: the ring-down is still above the noise floor there"
                        + (f" ({info['floor']:.3g} m/s²)" if info else ""))
            reason = f"auto: from {t0:.3f} s, where {exc.reason}, to {t1:.3f} s, {why1}"
    sel = (grid >= t0 - 1e-12) & (grid <= t1 + 1e-12)
    if sel.sum() <= N_PARAMS:
        raise FitError(f"{rec.source}: the window {t0:.3f}–{t1:.3f} s holds {int(sel.sum())} sample(s) of "
                       f"'{axis_name}', fewer than the {N_PARAMS + 1} a damped sinusoid ({N_PARAMS} parameters) needs")
    fit = fit_damped_sine(grid[sel] - grid[sel][0], y[sel], source=rec.source)
    return RecordFit(rec, axis_name, [float(v) for v in weights], mode, float(grid[sel][0]), float(grid[sel][-1]),
                     reason, exc, fit, grid, y, float(tip_mass_kg), notes)


def frequency_table(fits: list[RecordFit]) -> pd.DataFrame:
    """The frequency measurements (SPEC §4) of a list of record fits."""
    return pd.DataFrame([f.row() for f in fits])


# ---- frequency vs length ------------------------------------------------------------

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
