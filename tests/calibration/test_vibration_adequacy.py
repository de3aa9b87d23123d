"""Vibration adequacy: does the f(L) model explain the frequencies to their noise? Out-of-library hub inertia."""

import numpy as np
import pandas as pd
import pytest
import scipy.linalg

from longreach.calibration.vibration import fit_frequency_model, frequency_adequacy
from longreach.physics import BoomModel

RHO, END_MASS = 0.188, 0.5
LENGTHS = np.array([0.15, 0.3, 0.5, 0.8, 1.1, 1.5, 2.0, 2.5])


def fe_frequency(L, EI, k, J, M=END_MASS, rho=RHO, n=30):
    """f₁ (Hz) of Hermite beam elements on a root spring k with hub inertia J, end mass M: written
    independently of the library's model (flexibility form M x = (1/ω²) K x, largest eigenvalue)."""
    h = L / n
    ke = EI / h**3 * np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                               [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]])
    me = rho * h / 420 * np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                                   [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]])
    N = 2 * (n + 1)
    K, Mm = np.zeros((N, N)), np.zeros((N, N))
    for e in range(n):
        K[2 * e:2 * e + 4, 2 * e:2 * e + 4] += ke
        Mm[2 * e:2 * e + 4, 2 * e:2 * e + 4] += me
    K[1, 1] += k
    Mm[1, 1] += J
    Mm[-2, -2] += M
    keep = np.arange(1, N)
    lam = scipy.linalg.eigh(Mm[np.ix_(keep, keep)], K[np.ix_(keep, keep)], eigvals_only=True,
                            subset_by_index=[N - 2, N - 2])[0]
    return 1 / (2 * np.pi * np.sqrt(lam))


TRUE_F = None


def hub_data(seed, noise_rel=0.003, repeats=3):
    global TRUE_F
    if TRUE_F is None:
        TRUE_F = np.array([fe_frequency(L, 95.0, 80.0, 0.06) for L in LENGTHS])
    rng = np.random.default_rng(seed)
    L = np.repeat(LENGTHS, repeats)
    f = np.repeat(TRUE_F, repeats) * (1 + rng.normal(0, noise_rel, L.size))
    return pd.DataFrame({"length_m": L, "f_hz": f, "zeta": np.nan, "tip_mass_kg": END_MASS, "file": "fe"})


def start(*effects):
    m = BoomModel("vibration", end_mass=END_MASS, rho=RHO)
    for e in effects:
        m = m.with_effect(e)
    return m


@pytest.mark.parametrize("seed", range(5))
def test_hidden_hub_inertia_is_flagged_until_the_effect_is_added(seed):
    data = hub_data(seed)
    without = fit_frequency_model(data, start("joint_compliance"))
    a = without.adequacy
    assert a["noise_source"].startswith("replicate records") and a["adequate"] is False
    assert a["residual_to_noise"] > 3 and a["lack_of_fit"]["p_value"] < 1e-3
    assert 0.0015 < a["noise_rel"] < 0.006  # the pure error is the planted 0.3 % (16 degrees of freedom)
    with_hub = fit_frequency_model(data, start("joint_compliance", "hub_inertia"))
    b = with_hub.adequacy
    assert b["adequate"] is True and b["residual_to_noise"] < 1.5
    for key, true in (("cantilever.EI", 95.0), ("joint_compliance.k_j", 80.0), ("hub_inertia.J_h", 0.06)):
        p = with_hub.result.param(key)
        assert p.ci95[0] <= true <= p.ci95[1], (key, p)
    # the eigen-model's fit is unbiased: EI within 5 % (the series formula's fit of the same data is not)
    assert with_hub.result.param("cantilever.EI").value == pytest.approx(95.0, rel=0.05)


def test_noise_sources_in_order_and_duplicates_count_once():
    L = np.repeat([0.5, 1.0, 1.5, 2.0], 2)
    f = 2.0 / L * (1 + np.tile([0.002, -0.002], 4))
    pred = 2.0 / L
    rep = frequency_adequacy(L, f, pred, 1)
    assert rep["noise_source"].startswith("replicate records") and rep["adequate"] is True
    assert rep["noise_rel"] == pytest.approx(0.002 * np.sqrt(2), rel=1e-3)
    # one record per length: the ring-down intervals are the noise
    one = slice(0, None, 2)
    lo, hi = f[one] * (1 - 1.96 * 0.002), f[one] * (1 + 1.96 * 0.002)
    ci = frequency_adequacy(L[one], f[one], pred[one], 1, lo, hi)
    assert ci["noise_source"].startswith("the ring-down") and ci["noise_rel"] == pytest.approx(0.002, rel=1e-6)
    assert ci["adequate"] is True
    bad = frequency_adequacy(L[one], f[one] * (1 + 0.05 * L[one]), pred[one], 1, lo, hi)
    assert bad["adequate"] is False and bad["residual_to_noise"] > 10
    assert frequency_adequacy(L[one], f[one], pred[one], 1)["adequate"] is None
    # every record listed twice is not a replicate: no pure error, no claim
    dup = frequency_adequacy(np.repeat(L[one], 2), np.repeat(f[one], 2), np.repeat(pred[one], 2), 1)
    assert dup["n_independent"] == 4 and dup["noise_source"] == "unknown"


def test_diagnose_on_frequencies_reports_adequacy(tmp_path):
    import json

    from typer.testing import CliRunner

    from longreach.cli import app

    path = tmp_path / "hub.csv"
    hub_data(7).drop(columns=["zeta"]).to_csv(path, index=False)
    runner = CliRunner()
    out = {}
    for pool in ("joint_compliance", "joint_compliance,hub_inertia"):
        res = runner.invoke(app, ["diagnose", str(path), "--candidates", pool, "--tip-mass-kg", "0.5", "--json"])
        assert res.exit_code == 0, res.output
        out[pool] = json.loads(res.stdout)
    built_in = out["joint_compliance"]
    assert built_in["selected"] == ["joint_compliance"] and built_in["adequate"] is False
    assert built_in["noise_source"].startswith("replicate") and built_in["residual_to_noise"] > 3
    full = out["joint_compliance,hub_inertia"]
    assert set(full["selected"]) == {"joint_compliance", "hub_inertia"} and full["adequate"] is True
    assert 0.0015 < full["noise_rel"] < 0.006
