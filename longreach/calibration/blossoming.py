"""The spool's blossoming, fitted on the ``deployer_blossoming`` logs (``fit-blossoming``).

A log is time, the commanded boom coordinate (the spool, ``d3_pos``) and the real one
(encoder wheel, ``d3_real``, arbitrary offset). Two numbers describe it, measured the same
way on the authors' logs and on a simulated ``boom-test`` log (``blossoming_metrics``):

* the **cycle window**: from the first to the last turning point of the command (a
  reversal of more than ``REVERSAL_M`` from its running extreme), i.e. the square cycles
  without the ramps that lead to and from them;
* **swing ratio**: per full command cycle (turning point to the next of the same kind),
  the peak-to-peak of the real boom over the peak-to-peak of the command; the median over
  cycles (a full cycle contains the whole range of a delayed copy, so the lag does not
  bias it);
* **lag**: the delay k (0 … 3 s) that maximises the correlation coefficient of the command
  over the cycle window (t0, t1) with the real boom over (t0 + k, t1 + k), both resampled to
  100 Hz, each with its mean and linear trend removed, refined by a parabola through the peak.

The plant's law (``drivers/sim/plant.py``, the same here in ``simulate_boom``), the physics
of a tape boom rolled on a spool between the motor and the exit rollers:

* **slack** σ (m, |σ| ≤ σ_h): the loose coil between spool and rollers. Of each spool
  increment ds the share 2β·q^n goes into slack, q = (1 − sign(ds)·σ/σ_h)/2 the slack
  still to take up in that direction (1 just after a reversal, 0 when the coil is
  tight): dσ = 2β·q^n·ds. n = 1 is the Duhem law dσ = β·ds·(1 − sign(ds)σ/σ_h) the plant
  had; n < 1 a sharper play. With β ≤ 1/2 the boom never moves against the spool.
* **feed**: the boom gets the rest times the spool's gain g (the coil's effective radius
  over the nominal one the command assumes), less a share κ of every extension that
  slips for good (pushed out, the tape slides on the coil; pulled in, under tension, it
  does not): du = (ds − dσ)·g·(1 − κ·[ds > 0]). κ is the creep from cycle to cycle.
* **lag**: the boom follows u through a first-order lag τ_b, r += (1 − e^(−h/τ_b))·(u − r).

``fit_blossoming`` drives that law with the logged commands (600 Hz, linear in time
between samples) and fits β, σ_h, τ_b, n, g, κ (shared by all logs) and each log's
initial slack (a nuisance: the state the session left the spool in) to the real boom over
the cycle windows by least squares.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError
from ..kinematics.fast import _jit

REVERSAL_M = 0.03   # a turning point: the command came back this far from its running extreme
SIM_HZ = 600.0      # the plant's substep rate
CORR_HZ = 100.0     # the lag's resampling rate
MAX_LAG_S = 3.0
PARAMS = ("beta", "slack_m", "lag_s", "shape", "gain", "slip")
FIELDS = {"beta": "blossom_beta", "slack_m": "blossom_slack_m", "lag_s": "blossom_tau_s",
          "shape": "blossom_shape", "gain": "blossom_gain", "slip": "blossom_slip"}
UNITS = {"beta": "1", "slack_m": "m", "lag_s": "s", "shape": "1", "gain": "1", "slip": "1"}
# β ≤ 1/2: the share into slack never exceeds the spool's motion (beyond it the boom would run
# against the spool at every reversal, which no coil does)
BOUNDS = {"beta": (0.0, 0.5), "slack_m": (0.005, 0.5), "lag_s": (1e-3, 3.0), "shape": (0.1, 3.0),
          "gain": (0.5, 1.5), "slip": (0.0, 0.5)}
START = {"beta": 0.45, "slack_m": 0.11, "lag_s": 0.1, "shape": 1.0, "gain": 1.0, "slip": 0.02}


@dataclass
class BoomLog:
    name: str
    t_s: np.ndarray
    cmd_m: np.ndarray
    real_m: np.ndarray


def read_boom_log(path) -> BoomLog:
    """A deployer log (``timestamp, d3_pos, d3_real``) or a ``boom-test --out`` log (``t_s, …``)."""
    from ..io import read_table

    path = Path(path)
    df = read_table(path)
    tcol = "timestamp" if "timestamp" in df.columns else "t_s"
    missing = [c for c in (tcol, "d3_pos", "d3_real") if c not in df.columns]
    if missing:
        raise DataError(f"{path}: a boom log needs columns timestamp (or t_s), d3_pos, d3_real; "
                        f"missing {', '.join(missing)}")
    cols = [pd.to_numeric(df[c], errors="coerce").to_numpy(float) for c in (tcol, "d3_pos", "d3_real")]
    ok = np.all([np.isfinite(c) for c in cols], axis=0)
    t, cmd, real = (c[ok] for c in cols)
    if len(t) < 10 or np.any(np.diff(t) < 0):
        raise DataError(f"{path}: a boom log needs at least 10 rows with increasing {tcol}")
    return BoomLog(path.name, t - t[0], cmd, real)


def turning_points(x: np.ndarray, reversal: float = REVERSAL_M) -> list[tuple[int, int]]:
    """Indices of the command's reversals and their kind (+1 maximum, −1 minimum)."""
    out: list[tuple[int, int]] = []
    hi = lo = 0
    trend = 0
    for i in range(1, len(x)):
        if x[i] > x[hi]:
            hi = i
        if x[i] < x[lo]:
            lo = i
        if trend >= 0 and x[hi] - x[i] > reversal:
            if trend > 0 or hi > 0:
                out.append((hi, 1))
            trend, lo = -1, i
        elif trend <= 0 and x[i] - x[lo] > reversal:
            if trend < 0 or lo > 0:
                out.append((lo, -1))
            trend, hi = 1, i
    return out


def cycle_turning_points(x: np.ndarray, t: np.ndarray) -> list[tuple[int, int]]:
    """The turning points of the square cycles: the longest run of legs (turning point to the
    next) of at least 0.4× the median leg's swing and at most 3× its duration."""
    tp = turning_points(x)
    if len(tp) < 2:
        return tp
    amp = np.array([abs(x[j] - x[i]) for (i, _), (j, _) in zip(tp, tp[1:])])
    dur = np.array([t[j] - t[i] for (i, _), (j, _) in zip(tp, tp[1:])])
    good = (amp >= 0.4 * np.median(amp)) & (dur <= 3.0 * np.median(dur))
    best, start, run = (0, 0), 0, 0
    for k, g in enumerate(good):
        run = run + 1 if g else 0
        if run == 1:
            start = k
        if run > best[1] - best[0]:
            best = (start, k + 1)
    return tp[best[0]: best[1] + 1] if best[1] > best[0] else tp[:1]


def _uniform(t, x, hz):
    tu = np.arange(t[0], t[-1], 1.0 / hz)
    return tu, np.interp(tu, t, x)


def _detrend(x):
    n = np.arange(len(x))
    return x - np.polyval(np.polyfit(n, x, 1), n)


def cross_lag(t, a, b, window, max_lag_s: float = MAX_LAG_S) -> float:
    """The delay of ``b`` behind ``a`` (s): the shift k that maximises the correlation coefficient of
    ``a`` over ``window`` (t0, t1) with ``b`` over (t0 + k, t1 + k), each with its mean and trend removed."""
    tu, au = _uniform(t, a, CORR_HZ)
    _, bu = _uniform(t, b, CORR_HZ)
    i0, i1 = np.searchsorted(tu, window[0]), np.searchsorted(tu, window[1])
    kmax = max(0, min(int(max_lag_s * CORR_HZ), len(tu) - i1))
    aw = _detrend(au[i0:i1])
    # normalised by the shifted window's own norm: a bare dot product prefers shifts into a
    # stretch of larger swing (0.13 s on a boom that follows its spool exactly)
    c = np.empty(kmax + 1)
    for k in range(kmax + 1):
        bk = _detrend(bu[i0 + k: i1 + k])
        c[k] = np.dot(aw, bk) / max(float(np.sqrt(np.dot(bk, bk))), 1e-300)
    k = int(np.argmax(c))
    frac = 0.0
    if 0 < k < kmax:
        den = c[k - 1] - 2 * c[k] + c[k + 1]
        frac = 0.5 * (c[k - 1] - c[k + 1]) / den if den != 0 else 0.0
    return (k + frac) / CORR_HZ


def blossoming_metrics(t, cmd, real, where: str = "boom log") -> dict:
    """Cycle window, swing ratio and lag of one log (module docstring)."""
    t, cmd, real = (np.asarray(v, float) for v in (t, cmd, real))
    tp = cycle_turning_points(cmd, t)
    if len(tp) < 3:
        raise DataError(f"{where}: the command has {len(tp)} turning points; swing ratio and lag need at least one "
                        f"full cycle (3 reversals of more than {REVERSAL_M * 1000:.0f} mm)")
    cycles = []
    for (i, ki), (j, kj) in zip(tp, tp[2:]):
        if ki == kj and j - i > 4:
            cs, rs = np.ptp(cmd[i: j + 1]), np.ptp(real[i: j + 1])
            cycles.append((cs, rs, rs / cs if cs > 0 else np.nan))
    cyc = np.array(cycles)
    i0, i1 = tp[0][0], tp[-1][0]
    return {"n_cycles": len(cycles), "window_s": [float(t[i0]), float(t[i1])],
            "cmd_swing_m": float(np.median(cyc[:, 0])), "real_swing_m": float(np.median(cyc[:, 1])),
            "ratio": float(np.median(cyc[:, 2])), "lag_s": float(cross_lag(t, cmd, real, (t[i0], t[i1])))}


@_jit
def _boom_kernel(s, beta, slack, tau, shape, gain, slip, sig0, h, out):
    """The plant's blossoming law on a spool trajectory ``s`` sampled every ``h`` s: the real boom (from s[0])."""
    sig = sig0 * slack
    u = s[0]
    r = s[0]
    a = 1.0 - math.exp(-h / tau)
    out[0] = r
    for i in range(1, len(s)):
        ds = s[i] - s[i - 1]
        q = 0.5 * (1.0 - sig / slack) if ds > 0.0 else 0.5 * (1.0 + sig / slack)
        dsig = 2.0 * beta * ds * (q if q > 0.0 else 0.0) ** shape
        sig += dsig
        feed = (ds - dsig) * gain
        if ds > 0.0:
            feed *= 1.0 - slip
        u += feed
        r += a * (u - r)
        out[i] = r


def simulate_boom(t, cmd, beta: float, slack_m: float, lag_s: float, slack0: float = 1.0, shape: float = 1.0,
                  gain: float = 1.0, slip: float = 0.0) -> np.ndarray:
    """The real boom the plant's law gives for the logged commands (at the log's times, from cmd[0])."""
    t = np.asarray(t, float)
    tu = np.arange(t[0], t[-1] + 0.5 / SIM_HZ, 1.0 / SIM_HZ)
    su = np.interp(tu, t, np.asarray(cmd, float))
    out = np.empty_like(su)
    _boom_kernel(su, float(beta), float(slack_m), float(lag_s), float(shape), float(gain), float(slip),
                 float(slack0), 1.0 / SIM_HZ, out)
    return np.interp(t, tu, out)


def _law(x, k):
    """simulate_boom's keywords from the fit vector ``x`` (the PARAMS, then each log's initial slack)."""
    return dict(zip(PARAMS, x[: len(PARAMS)]), slack0=x[len(PARAMS) + k])


@dataclass
class BlossomFit:
    values: dict                 # beta, slack_m, lag_s, shape, gain, slip (PARAMS)
    ci95: dict
    slack0: dict                 # per log: the initial slack (fraction of σ_h), a nuisance
    rms_m: dict                  # per log: RMS of the real boom's residual over the cycle window
    measured: dict               # per log: blossoming_metrics of the log
    simulated: dict              # per log: the same of the fitted law driven by the log's commands
    logs: list = field(default_factory=list)
    structure: dict = field(default_factory=dict)   # per log: residual RMS, sample noise, forms (blossoming_adequacy)
    adequacy: dict = field(default_factory=dict)    # the verdict: explains the logs to their noise, or what is missing
    held: list = field(default_factory=list)        # parameters held at a given value (not fitted)

    def plant_fields(self) -> dict:
        """The fitted values as ``[plant]`` fields of a truth file."""
        return {FIELDS[k]: float(v) for k, v in self.values.items()}

    def to_dict(self) -> dict:
        return {"values": self.values, "ci95": self.ci95, "plant": self.plant_fields(), "slack0": self.slack0,
                "rms_m": self.rms_m, "measured": self.measured, "simulated": self.simulated, "logs": self.logs,
                "structure": self.structure, "adequacy": self.adequacy, "held": self.held}


def _window(log: BoomLog):
    m = blossoming_metrics(log.t_s, log.cmd_m, log.real_m, where=log.name)
    w = (log.t_s >= m["window_s"][0]) & (log.t_s <= m["window_s"][1])
    return m, w


def _residuals(x, logs, windows):
    res = []
    for k, (log, w) in enumerate(zip(logs, windows)):
        r = simulate_boom(log.t_s, log.cmd_m, **_law(x, k))[w]
        y = log.real_m[w]
        res.append((r - r.mean()) - (y - y.mean()))
    return np.concatenate(res)


def fit_blossoming(logs: list[BoomLog], start: dict | None = None, hold: dict | None = None) -> BlossomFit:
    """Least-squares fit of β, σ_h, τ_b, n, g, κ (shared) and each log's initial slack to the real boom;
    ``hold`` keeps some of them at given values (their interval is the value itself)."""
    from scipy.optimize import least_squares

    if not logs:
        raise DataError("fit-blossoming needs at least one boom log")
    hold = {k: float(v) for k, v in (hold or {}).items()}
    for k, v in hold.items():
        if k not in PARAMS:
            raise DataError(f"fit-blossoming: cannot hold '{k}' (the law's parameters: {', '.join(PARAMS)})")
        if not BOUNDS[k][0] <= v <= BOUNDS[k][1]:
            raise DataError(f"fit-blossoming: {k} = {v:g} {UNITS[k]} is outside its bounds "
                            f"[{BOUNDS[k][0]:g}, {BOUNDS[k][1]:g}]")
    measured, windows = {}, []
    for log in logs:
        measured[log.name], w = _window(log)
        windows.append(w)
    free = [p for p in PARAMS if p not in hold]
    nf = len(free)

    def full(xf):
        it = iter(xf[:nf])
        return np.array([hold[p] if p in hold else next(it) for p in PARAMS] + list(xf[nf:]))

    st = {**START, **(start or {})}
    lo = [BOUNDS[k][0] for k in free] + [-1.0] * len(logs)
    hi = [BOUNDS[k][1] for k in free] + [1.0] * len(logs)
    best = None
    for tau0 in (st["lag_s"], 0.3, 0.8):   # the lag trades against the slack: start from a few
        x0 = [tau0 if k == "lag_s" else st[k] for k in free] + [0.0] * len(logs)
        x0 = np.clip(x0, np.add(lo, 1e-6), np.subtract(hi, 1e-6))
        sol = least_squares(lambda xf: _residuals(full(xf), logs, windows), x0, bounds=(lo, hi), x_scale="jac",
                            diff_step=1e-4)
        if best is None or sol.cost < best.cost:
            best = sol
        if "lag_s" in hold:
            break
    J = best.jac
    n, k = len(best.fun), len(best.x)
    s2 = 2 * best.cost / max(n - k, 1)
    # neighbouring samples are far from independent: inflate by (1 + ρ1)/(1 − ρ1) of the residuals (AR(1))
    f = best.fun
    rho = float(np.clip(np.dot(f[:-1], f[1:]) / max(np.dot(f, f), 1e-300), 0.0, 0.999))
    try:
        cov = np.linalg.inv(J.T @ J) * s2 * (1 + rho) / (1 - rho)
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        se = np.full(k, np.inf)
    x = full(best.x)
    values = {p: float(x[i]) for i, p in enumerate(PARAMS)}
    ci95 = {p: [values[p], values[p]] for p in hold}
    for i, p in enumerate(free):
        ci95[p] = [max(BOUNDS[p][0], values[p] - 1.96 * se[i]), min(BOUNDS[p][1], values[p] + 1.96 * se[i])]
    ci95 = {p: ci95[p] for p in PARAMS}
    fit = BlossomFit(values, ci95, {}, {}, measured, {}, [log.name for log in logs], held=sorted(hold))
    _assess(fit, x, logs, windows)
    return fit


def _assess(fit: BlossomFit, x, logs, windows) -> None:
    """Per log the fitted law's metrics, residual RMS and structure; the verdict over the logs."""
    from .blossoming_adequacy import log_structure, verdict

    res = _residuals(x, logs, windows)
    off = 0
    for i, (log, w) in enumerate(zip(logs, windows)):
        r = simulate_boom(log.t_s, log.cmd_m, **_law(x, i))
        fit.simulated[log.name] = blossoming_metrics(log.t_s, log.cmd_m, r, where=log.name)
        nw = int(w.sum())
        e = res[off: off + nw]
        off += nw
        fit.rms_m[log.name] = float(np.sqrt(np.mean(e ** 2)))
        fit.slack0[log.name] = float(x[len(PARAMS) + i])
        tp = cycle_turning_points(log.cmd_m, log.t_s)
        starts = [log.t_s[j] for j, kind in tp if kind == tp[0][1]]
        fit.structure[log.name] = log_structure(log.t_s[w], log.cmd_m[w], e, starts)
    fit.adequacy = verdict(fit.structure)


def save_blossoming_truth(path, fit: BlossomFit, base_file=None) -> None:
    """A truth file: the base truth's tables with the fitted blossoming as ``[plant]`` fields."""
    import copy

    from ..io import load_toml, save_toml

    data = copy.deepcopy(load_toml(base_file)) if base_file else {}
    plant = data.setdefault("plant", {})
    eff = plant.get("effects", {})
    if "blossoming" in eff:  # an effect table would override the fields: the fitted values win
        del eff["blossoming"]
    plant.update(fit.plant_fields())
    save_toml(path, data, header="longreach fit-blossoming: the spool's blossoming fitted on "
                                 f"{', '.join(fit.logs)}; SI units")
