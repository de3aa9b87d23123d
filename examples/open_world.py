"""Deflection data with a hidden effect that is NOT in longreach's library.

Each generator integrates the Euler–Bernoulli curvature of a cantilever numerically
(scipy's solve_ivp from the clamp to the tip: θ' = κ(x), y' = θ) with its own weight
and a tip load; none of longreach.physics is used, so the data are an honest test of
what diagnose can and cannot explain. The design is the authors' cantilever test (the
lengths and loads of deflection_test_040425.csv, 0.25 N end cap, pitch 0).

    python examples/open_world.py brazier --seed 1 --noise-mm 0.5 --repeats 2 --out softening.csv

Effects: ``ei_length`` (EI = EI0·(1 − L/L*)), ``brazier`` (κ = M/EI·(1 + (M/Mc)²)),
``play`` (tip drop L·θb·tanh(T/T0), T the root moment). The tests (tests/analysis/
test_open_world.py) and bench/open_world.py use the same generators.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

RHO, G, CAP_N = 0.188, 9.81, 0.25
W = RHO * G
END_MASS = CAP_N / G
EI0 = 91.246

# (length m, added load N) of the authors' file: 8 extensions, loads lighter at long lengths
_LOADS = {0.257: [0, 5, 10, 15, 20], 0.502: [0, 3, 6, 8, 10, 12, 15], 0.75: [0, 2.5, 4, 5, 6, 8, 10],
          1.0: [0, 1.9, 2.5, 3, 4, 5, 6, 8], 1.255: [0, 1.8, 2.5, 3, 4, 5, 6], 1.504: [0, 1.8, 2.5, 3, 4, 5],
          1.752: [0, 1.8, 2.5, 3, 3.5, 4, 4.5, 5], 2.013: [0, 1.8, 2.5, 3, 3.5, 4, 4.5, 5, 5.5, 6]}
DESIGN = pd.DataFrame([(L, F) for L, loads in _LOADS.items() for F in loads], columns=["length_m", "load_n"])


def moment(x, L, F):
    """Bending moment at x from the clamp: tip force F·(L − x) + weight w(L − x)²/2."""
    s = L - x
    return F * s + W * s**2 / 2


def tip_deflection(L, F, curvature) -> float:
    """∫∫ κ: integrate θ' = κ(x), y' = θ from the clamp (θ = y = 0) to the tip."""
    sol = solve_ivp(lambda x, z: [curvature(x), z[0]], (0.0, L), [0.0, 0.0], rtol=1e-10, atol=1e-13)
    return float(sol.y[1, -1])


def ei_falls_with_length(L, F, Lstar):
    """EI(L) = EI0·(1 − L/L*): the deployed boom is softer the longer it is."""
    EI = EI0 * (1 - L / Lstar)
    return tip_deflection(L, F, lambda x: moment(x, L, F) / EI)


def brazier(L, F, Mc):
    """κ = M/EI·(1 + (M/Mc)²): the section flattens under moment and softens."""
    return tip_deflection(L, F, lambda x: moment(x, L, F) / EI0 * (1 + (moment(x, L, F) / Mc) ** 2))


def root_play(L, F, theta_b, T0):
    """Elastic bending plus a tip drop L·θb·tanh(T/T0) from play taken up by the root moment T."""
    T = moment(0.0, L, F)
    return tip_deflection(L, F, lambda x: moment(x, L, F) / EI0) + L * theta_b * np.tanh(T / T0)


def parameters(kind: str, seed: int) -> dict:
    rng = np.random.default_rng(7000 + seed)
    if kind == "ei_length":
        return {"Lstar": float(rng.uniform(8.0, 14.0))}
    if kind == "brazier":
        return {"Mc": float(rng.uniform(30.0, 50.0))}
    return {"theta_b": float(rng.uniform(0.006, 0.012)), "T0": float(rng.uniform(1.0, 2.5))}


GENERATORS = {"ei_length": ei_falls_with_length, "brazier": brazier, "play": root_play}


def dataset(kind: str, seed: int, noise_m: float, repeats: int = 1) -> tuple[pd.DataFrame, dict]:
    """Deflection measurements (canonical columns) of hidden effect ``kind``, Gaussian noise;
    ``repeats`` > 1 measures every condition that many times (independent noise)."""
    p = parameters(kind, seed)
    gen = GENERATORS[kind]
    rng = np.random.default_rng(seed)
    design = pd.concat([DESIGN] * repeats, ignore_index=True)
    F = design["load_n"].to_numpy(float) + CAP_N
    d = np.array([gen(L, f, **p) for L, f in zip(design["length_m"], F)])
    df = design.copy()
    df["pitch_deg"] = 0.0
    df["deflection_m"] = d + rng.normal(0.0, noise_m, d.size)
    return df, p


if __name__ == "__main__":
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("effect", choices=sorted(GENERATORS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise-mm", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=1, help="measure every condition this many times")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    frame, truth = dataset(a.effect, a.seed, a.noise_mm * 1e-3, a.repeats)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    frame.to_csv(a.out, index=False)
    print(f"wrote {a.out}: {len(frame)} deflections, hidden {a.effect} "
          + ", ".join(f"{k} = {v:.4g}" for k, v in truth.items()))
