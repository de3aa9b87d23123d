"""boom-test, the closed-loop blossoming experiment, against known answers and the authors' logs.

Known answers: with no slack and no lag the real boom moves the spool's gain times the spool
(ratio = g, lag ≈ 0) whether the PI loop is on or off. The authors' logs (issue 13's
acceptance): with the law fitted on them (``experiments/giraf_blossoming.toml``) the simulated
swing ratio and lag are within 15 % of the log's, measured by the same code
(``calibration.blossoming.blossoming_metrics``) — PI off against ``*_noPID``, PI on at the
feed-forward gain that log was taken with (0.25) against ``*_25ff``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from longreach.calibration.blossoming import blossoming_metrics, read_boom_log
from longreach.experiments.boomtest import boom_test

FITTED = Path(__file__).resolve().parents[2] / "experiments" / "giraf_blossoming.toml"


@pytest.mark.parametrize("pi", [False, True])
def test_without_slack_the_ratio_is_the_spools_gain(tmp_path, pi):
    truth = tmp_path / "gain.toml"
    truth.write_text("[plant]\nblossom_beta = 0.0\nblossom_tau_s = 0.0001\n"
                     "[plant.effects.spool_slip]\ngain = 0.8\n")
    m = boom_test(pi=pi, truth=truth, laps=3, seed=1).metrics()
    assert m["status"] == "ok"
    assert m["ratio"] == pytest.approx(0.8, rel=0.02)
    assert m["lag_s"] < 0.1


@pytest.mark.parametrize("pi, log, gains", [
    (False, "boom_log_20250721_163320_noPID.csv", {}),
    (True, "boom_log_20250721_162744_25ff.csv", {"feedforward": 0.25}),
])
def test_the_fitted_law_reproduces_the_logs_swing_ratio_and_lag(giraf, pi, log, gains):
    d = read_boom_log(giraf / "deployer_blossoming" / log)
    want = blossoming_metrics(d.t_s, d.cmd_m, d.real_m, where=log)
    got = boom_test(pi=pi, truth=FITTED, gains=gains, seed=0).metrics()
    assert got["status"] == "ok"
    assert abs(got["ratio"] / want["ratio"] - 1) <= 0.15, (got, want)
    assert abs(got["lag_s"] / want["lag_s"] - 1) <= 0.15, (got, want)
