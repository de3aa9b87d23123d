"""One record's fit: where the excitation ends, which axis, which window, then the damped sinusoid."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import DataError, FitError
from .records import VibrationRecord
from .ringdown import F_MAX_HZ, F_MIN_HZ, N_PARAMS, DampedSineFit, fit_damped_sine, mode_envelope, spectrum_peak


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
