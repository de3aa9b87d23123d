"""The damped sinusoid of a ring-down and its fit: start values, least squares, honest intervals."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError, FitError

F_MAX_HZ = 50.0  # first bending mode search band upper edge; an IMU's electrical lines sit far above
F_MIN_HZ = 0.2
N_PARAMS = 5  # a, zeta, f_n, phi, offset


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


def _uniform_signal(t, y, where: str):
    """Check the samples and return them on a uniform grid: (tu, yu, dt)."""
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
        return t, y, dt
    tu = t[0] + dt * np.arange(int((t[-1] - t[0]) / dt) + 1)
    return tu, np.interp(tu, t, y), dt


def _zeta_start(tu, yu, dt: float, f0: float, t_start: float) -> float:
    """ζ from the log-slope of the mode's Hilbert envelope, weighted by its strength."""
    env = mode_envelope(yu, dt, f0)
    w0 = 2 * np.pi * f0
    k = max(1, int(round(1.0 / (f0 * dt))))
    sl = slice(k, max(k + 2, len(env) - k))
    te, le = tu[sl] - t_start, np.log(np.maximum(env[sl], 1e-300))
    wts = env[sl] ** 2  # the strong early part carries the decay; the noise floor does not
    if len(te) >= 3 and np.ptp(te) > 0:
        slope = np.polyfit(te, le, 1, w=np.sqrt(wts))[0]
        return float(np.clip(-slope / w0, 1e-4, 0.5))
    return 0.02


def _best_least_squares(tt, y, starts, lower, upper, where: str):
    """Bounded nonlinear least squares from each start; the lowest cost wins."""
    from scipy import optimize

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
    return best, resid(best.x.copy())


def _result(best, r, y, f0: float, zeta0: float) -> DampedSineFit:
    """The fit with 95% intervals inflated by the residuals' autocorrelation time."""
    from scipy import stats

    x = best.x.copy()
    n = len(y)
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
    return DampedSineFit(
        f_hz=float(x[2]), f_ci95_hz=(float(x[2] - tq * se[2]), float(x[2] + tq * se[2])),
        zeta=float(x[1]), zeta_ci95=(float(x[1] - tq * se[1]), float(x[1] + tq * se[1])),
        amplitude=float(x[0]), phase_rad=phase, offset=float(x[4]),
        r2=1.0 - rss / tss if tss > 0 else math.nan, rms=math.sqrt(rss / n), n=n,
        residual_autocorr=rho, ci_inflation=float(math.sqrt(inflation)),
        start={"f_hz": f0, "zeta": zeta0}, success=bool(best.success), notes=notes)


def _quality_notes(fit: DampedSineFit, x, lower, upper, duration: float) -> None:
    """Say when the window is short, the oscillation grows, the fit hit a bound or fits poorly."""
    cycles = fit.f_damped_hz * duration
    if cycles < 3:
        fit.notes.append(f"the window holds only {cycles:.1f} cycle(s); f and ζ are poorly determined")
    if fit.zeta < 0:
        fit.notes.append(f"ζ = {fit.zeta:.3g} < 0: the oscillation grows in this window (still being excited?)")
    if x[1] >= upper[1] - 1e-6 or x[2] <= lower[2] * (1 + 1e-6) or x[2] >= upper[2] * (1 - 1e-6):
        fit.notes.append("the fit ended at a bound of ζ or f; treat it as failed")
        fit.success = False
    if fit.r2 < 0.5:
        fit.notes.append(f"poor fit (R² = {fit.r2:.2f}): the signal is not one damped sinusoid in this window")


def fit_damped_sine(t, y, f_range: tuple[float, float] = (F_MIN_HZ, F_MAX_HZ), source: str = "") -> DampedSineFit:
    """Fit a·e^(−ζω_n t)·cos(ω_d t + φ) + offset to samples ``y(t)`` (t from the window start).

    Start values: FFT peak for f_n, the log-slope of the mode's Hilbert envelope for ζ,
    linear least squares for a, φ and offset; then a bounded nonlinear least squares
    from a few starts around them.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    where = f"{source}: " if source else ""
    tu, yu, dt = _uniform_signal(t, y, where)
    duration = float(t[-1] - t[0])
    f_lo = max(f_range[0], 1.0 / max(duration, 1e-9))
    f_hi = min(f_range[1], 0.45 / dt)
    f0 = spectrum_peak(yu, dt, f_lo, f_hi)
    if not math.isfinite(f0):
        raise FitError(f"{where}the window ({duration:.3g} s at {1 / dt:.0f} Hz) cannot resolve any frequency in "
                       f"[{f_range[0]:g}, {f_range[1]:g}] Hz; widen the window")
    zeta0 = _zeta_start(tu, yu, dt, f0, t[0])
    starts = []
    for z in (zeta0, zeta0 / 3, min(0.4, 3 * zeta0)):
        a, ph, off = _amp_phase(t - t[0], y, f0, z)
        starts.append(np.array([max(a, 1e-12), z, f0, ph, off]))
    lower = [0.0, -0.5, 0.5 * f_lo, -np.inf, -np.inf]
    upper = [np.inf, 0.95, 1.5 * f_hi, np.inf, np.inf]
    best, r = _best_least_squares(t - t[0], y, starts, lower, upper, where)
    fit = _result(best, r, y, f0, zeta0)
    _quality_notes(fit, best.x, lower, upper, duration)
    return fit
