"""fit-blossoming: swing ratio and lag of a boom log, and the fit of the spool's slack law.

Known answers: a command with a delayed, scaled copy (ratio and lag by construction);
synthetic logs from the slack law integrated in closed form here (the slack left to take
up decays as a power law — exponentially for n = 1 — in the spool coordinate on each
monotone stretch, the boom's lag solved exactly between samples), independent of the
plant's stepped kernel; the authors' logs.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from longreach.calibration.blossoming import (BoomLog, blossoming_metrics, fit_blossoming, read_boom_log,
                                              turning_points)
from longreach.cli import app
from longreach.drivers.sim.truth import load_truth


def _command(rng, n_cycles=8, period=11.5, swing=0.25, hz=62.0):
    """A spool command like the authors': a ramp out, then square-cycle swings, held between samples."""
    t = np.cumsum(rng.uniform(0.8, 1.2, int((20 + n_cycles * period) * hz)) / hz)
    ramp = np.clip(t / 10.0, 0, 1) * 0.8
    phase = np.clip(t - 12.0, 0, None) * 2 * np.pi / period
    wave = 0.5 * swing * (1 - np.cos(phase)) * (t > 12.0)
    return t, 0.39 + ramp + wave


def _slack_law(t, s, beta, slack, tau, sig0, shape=1.0, gain=1.0, slip=0.0):
    """The law in closed form per monotone step between samples.

    The slack still to take up, q = (1 − sign(ds)σ/σ_h)/2, obeys dq/d|s| = −(β/σ_h)·q^n:
    q = q0·e^(−β|Δs|/σ_h) for n = 1, q^(1−n) = q0^(1−n) − (1 − n)(β/σ_h)|Δs| otherwise (a play:
    for n < 1 it reaches 0, the coil tight, after a finite travel). The boom gets
    (Δs − Δσ)·g, less κ of an extension; its lag is solved exactly for a linear ramp of u.
    """
    sig, u, r = sig0 * slack, s[0], s[0]
    out = np.empty_like(s)
    out[0] = r
    for i in range(1, len(s)):
        ds = s[i] - s[i - 1]
        d = 1.0 if ds > 0 else -1.0
        q0 = max(0.0, 0.5 * (1.0 - d * sig / slack))
        k = beta * abs(ds) / slack
        if shape == 1.0:
            q = q0 * math.exp(-k)
        elif shape < 1.0:
            q = max(0.0, q0 ** (1.0 - shape) - (1.0 - shape) * k) ** (1.0 / (1.0 - shape))
        else:
            q = (q0 ** (1.0 - shape) + (shape - 1.0) * k) ** (-1.0 / (shape - 1.0)) if q0 > 0 else 0.0
        new = d * slack * (1.0 - 2.0 * q)
        u_old = u
        u += (ds - (new - sig)) * gain * ((1.0 - slip) if ds > 0 else 1.0)
        sig = new
        # u moves linearly over the interval (the spool ramps between samples): exact first-order response
        dt = t[i] - t[i - 1]
        a = math.exp(-dt / tau)
        slope = (u - u_old) / dt
        r = u - slope * tau + (r - u_old + slope * tau) * a
        out[i] = r
    return out


def test_metrics_of_a_scaled_delayed_copy():
    t = np.arange(0, 120, 1 / 60)
    cmd = 0.5 + 0.12 * np.sin(2 * np.pi * t / 12.0)
    real = 3.0 + 0.4 * 0.12 * np.sin(2 * np.pi * (t - 0.7) / 12.0)
    m = blossoming_metrics(t, cmd, real)
    assert m["ratio"] == pytest.approx(0.4, rel=0.01)
    assert m["lag_s"] == pytest.approx(0.7, abs=0.02)
    assert m["cmd_swing_m"] == pytest.approx(0.24, rel=0.01)
    assert m["n_cycles"] >= 7


def test_turning_points_ignore_monotone_ramps_and_small_wiggles():
    x = np.r_[np.linspace(0, 1, 100), 1 + 0.01 * np.sin(np.arange(50)), np.linspace(1, 0.5, 50), np.linspace(0.5, 1, 50)]
    tp = turning_points(x)
    assert [k for _, k in tp] == [1, -1]


TRUE = {"beta": 0.45, "slack_m": 0.09, "lag_s": 0.4, "shape": 0.6, "gain": 0.95, "slip": 0.05}


def test_fit_recovers_a_known_slack_law():
    """A play-like slack (n = 0.6), a spool gain and an extension slip (the creep), 1 mm of wheel
    noise: every parameter recovered inside its 95 % interval, and the verdict says the law
    explains the logs to their noise."""
    rng = np.random.default_rng(3)
    logs, clean = [], {}
    for k, sig0 in enumerate((-1.0, -0.5)):
        t, s = _command(rng)
        real = _slack_law(t, s, TRUE["beta"], TRUE["slack_m"], TRUE["lag_s"], sig0, TRUE["shape"], TRUE["gain"],
                          TRUE["slip"]) + 1.7
        clean[f"synthetic{k}"] = blossoming_metrics(t, s, real)  # the known answer (no noise)
        logs.append(BoomLog(f"synthetic{k}", t - t[0], s, real + rng.normal(0, 1e-3, len(t))))
    fit = fit_blossoming(logs)
    for key, true in TRUE.items():
        lo, hi = fit.ci95[key]
        assert lo <= true <= hi, (key, fit.values[key], fit.ci95[key])
        assert fit.values[key] == pytest.approx(true, rel=0.1, abs=0.005), key
        assert hi - lo < 0.5 * max(true, 0.1), (key, fit.ci95[key])   # an interval that says something
    for name in fit.logs:
        assert fit.simulated[name]["ratio"] == pytest.approx(clean[name]["ratio"], rel=0.03)
        assert fit.simulated[name]["lag_s"] == pytest.approx(clean[name]["lag_s"], rel=0.05)
    assert fit.adequacy["adequate"], fit.adequacy["statement"]
    assert fit.adequacy["noise_m"] == pytest.approx(1e-3, rel=0.15)


def test_the_hand_tuned_duhem_law_is_the_special_case():
    """The old law (n = 1, g = 1, κ = 0) fitted with every parameter free: the new ones come back at
    their neutral values; held, a parameter keeps its value and a zero-width interval."""
    rng = np.random.default_rng(4)
    t, s = _command(rng)
    real = _slack_law(t, s, 0.4, 0.11, 0.2, -1.0) + rng.normal(0, 1e-3, len(t))
    fit = fit_blossoming([BoomLog("duhem", t - t[0], s, real)])
    assert fit.values["shape"] == pytest.approx(1.0, abs=0.1)
    assert fit.values["gain"] == pytest.approx(1.0, abs=0.03)
    assert fit.values["slip"] == pytest.approx(0.0, abs=0.01)
    assert fit.values["beta"] == pytest.approx(0.4, rel=0.1)
    held = fit_blossoming([BoomLog("duhem", t - t[0], s, real)], hold={"shape": 1.0, "gain": 1.0, "slip": 0.0})
    assert held.ci95["shape"] == [1.0, 1.0] and held.held == ["gain", "shape", "slip"]
    assert held.values["beta"] == pytest.approx(0.4, rel=0.05)
    assert held.values["slack_m"] == pytest.approx(0.11, rel=0.05)
    assert held.values["lag_s"] == pytest.approx(0.2, rel=0.05)


def test_the_authors_logs(giraf):
    logs = [read_boom_log(p) for p in sorted((giraf / "deployer_blossoming").glob("*.csv"))]
    assert len(logs) == 2
    for log in logs:  # the README: the real boom moves ~0.40 of the command and lags ~1 s
        m = blossoming_metrics(log.t_s, log.cmd_m, log.real_m)
        assert 0.35 < m["ratio"] < 0.46
        assert 0.7 < m["lag_s"] < 1.1
        assert 0.23 < m["cmd_swing_m"] < 0.27
    fit = fit_blossoming(logs)
    # acceptance (issue 13): the fitted law, driven by each log's commands, within 15 % of the log
    for name in fit.logs:
        a, b = fit.measured[name], fit.simulated[name]
        assert abs(b["ratio"] / a["ratio"] - 1) <= 0.15, (name, a, b)
        assert abs(b["lag_s"] / a["lag_s"] - 1) <= 0.15, (name, a, b)
        assert fit.rms_m[name] < 0.01
    # the physics the logs show: the boom never runs against the spool (β ≤ 1/2), a play sharper
    # than the Duhem law (n < 1), and an extension slip that makes the boom creep back
    assert fit.values["beta"] <= 0.5 and fit.values["shape"] < 0.9
    assert 0.02 < fit.values["slip"] < 0.1
    # the creep was half of the old law's residual: no trend left, the per-cycle shape remains
    assert fit.adequacy["forms"]["drift"] < 0.05
    assert "cycle" in fit.adequacy["missing"]


def test_cli_writes_a_truth_the_simulator_takes(tmp_path):
    rng = np.random.default_rng(5)
    t, s = _command(rng, n_cycles=5)
    real = _slack_law(t, s, beta=0.5, slack=0.11, tau=0.3, sig0=-1.0)
    log = tmp_path / "log.csv"
    pd.DataFrame({"timestamp": t, "d3_pos": s, "d3_real": real}).to_csv(log, index=False)
    out = tmp_path / "blossom.toml"
    res = CliRunner().invoke(app, ["fit-blossoming", str(log), "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    truth = load_truth(out)
    assert truth.plant.blossom_beta == pytest.approx(0.5, rel=0.05)
    assert truth.plant.blossom_slack_m == pytest.approx(0.11, rel=0.05)
    assert truth.plant.blossom_tau_s == pytest.approx(0.3, rel=0.05)


@pytest.mark.parametrize("content, words", [
    ("timestamp,d3_pos\n0,1\n1,2\n", "d3_real"),
    ("timestamp,d3_pos,d3_real\n" + "".join(f"{i},{0.01 * i},{0.01 * i}\n" for i in range(50)), "turning points"),
])
def test_cli_bad_logs(tmp_path, content, words):
    log = tmp_path / "bad.csv"
    log.write_text(content)
    out = tmp_path / "out.toml"
    res = CliRunner().invoke(app, ["fit-blossoming", str(log), "--out", str(out)])
    assert res.exit_code == 2
    assert words in res.output and "bad.csv" in res.output
    assert not out.exists()
