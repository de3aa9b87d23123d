"""fit-blossoming's verdict: does the fitted slack law explain the logs to their noise?

Known answers: synthetic logs from the slack law in closed form (``test_blossoming._slack_law``,
independent of the plant's stepped kernel) with 1 mm white wheel noise → adequate; the
same logs with a planted mechanism outside the law (the spool's eccentricity: a once-per-turn
error in the spool coordinate; a slip that creeps 0.8 mm per cycle) → inadequate, naming the
form of what is missing; the authors' logs → inadequate (a per-cycle shape is left; the
drift across the session, half of the Duhem law's residual, is the extension slip now).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from longreach.calibration.blossoming import BoomLog, fit_blossoming, read_boom_log
from longreach.calibration.blossoming_adequacy import sample_noise
from longreach.cli import app


def _sibling(name):
    """The closed-form slack law and the command of ``test_blossoming`` (one source of the known answer)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("_blossoming_known", Path(__file__).with_name("test_blossoming.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return getattr(mod, name)


_command, _slack_law = _sibling("_command"), _sibling("_slack_law")

NOISE_M = 1e-3


def _logs(planted=None, seed=3):
    rng = np.random.default_rng(seed)
    logs = []
    for k, sig0 in enumerate((-1.0, -0.5)):
        t, s = _command(rng)
        real = _slack_law(t, s, beta=0.45, slack=0.09, tau=0.5, sig0=sig0) + 1.7
        if planted == "eccentric":   # a spool of 70 mm diameter, 4 mm off-centre in its effect on the boom
            real = real + 0.004 * np.sin(2 * np.pi * s / (math.pi * 0.07))
        elif planted == "creep":     # the boom slips outward 0.8 mm per 11.5 s cycle (the law's slip is inward)
            real = real + 0.0008 * t / 11.5
        logs.append(BoomLog(f"synthetic{k}", t - t[0], s, real + rng.normal(0, NOISE_M, len(t))))
    return logs


def test_sample_noise_of_white_noise_on_a_smooth_signal():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 100, 6000)
    e = 0.01 * np.sin(2 * np.pi * t / 11.5) + rng.normal(0, 0.002, len(t))
    assert sample_noise(e) == pytest.approx(0.002, rel=0.08)


@pytest.mark.parametrize("seed", [3, 11])
def test_logs_from_the_law_itself_are_explained_to_their_noise(seed):
    fit = fit_blossoming(_logs(seed=seed))
    v = fit.adequacy
    assert v["adequate"], v["statement"]
    assert v["statement"].startswith("explains the logs to their noise")
    assert v["noise_m"] == pytest.approx(NOISE_M, rel=0.15)
    assert v["missing"] == []


@pytest.mark.parametrize("planted, form", [("eccentric", "cycle"), ("creep", "drift")])
def test_a_planted_mechanism_outside_the_law_is_inadequate_and_named(planted, form):
    fit = fit_blossoming(_logs(planted))
    v = fit.adequacy
    assert not v["adequate"]
    assert v["statement"].startswith("inadequate: residual structure")
    assert v["missing"][0] == form, v
    # the law's gain and sharpness take a little of an outward creep (its slip is inward only):
    # 29 % of the residual is left as drift (40 % with the Duhem law alone)
    assert v["forms"][form] > 0.25


def test_the_authors_logs_get_a_verdict(giraf):
    logs = [read_boom_log(p) for p in sorted((giraf / "deployer_blossoming").glob("*.csv"))]
    v = fit_blossoming(logs).adequacy
    # 6–8 mm of residual against a wheel that reads to a fraction of a mm: not noise
    assert not v["adequate"]
    assert v["rms_m"] > 20 * v["noise_m"]
    # the slip took the creep (the Duhem law left 52 % of its residual as drift); a per-cycle shape is left
    assert v["missing"] == ["cycle"]
    assert v["forms"]["drift"] < 0.05


def test_cli_prints_the_verdict(tmp_path):
    import pandas as pd

    log = _logs("creep")[0]
    path = tmp_path / "log.csv"
    pd.DataFrame({"timestamp": log.t_s, "d3_pos": log.cmd_m, "d3_real": log.real_m}).to_csv(path, index=False)
    res = CliRunner().invoke(app, ["fit-blossoming", str(path)])
    assert res.exit_code == 0, res.output
    assert "inadequate: residual structure" in " ".join(res.output.split())
