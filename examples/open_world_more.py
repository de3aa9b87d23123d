"""More hidden effects that are NOT in longreach's library, generated from the physics.

Independent of longreach.physics (like examples/open_world.py): the boom is a planar
inextensible elastica (EI·φ' = m(s), m' = −t × R, R the force of everything outboard,
solved by shooting on the root moment with scipy) or, where the geometry is small, the
Euler–Bernoulli curvature integrated with solve_ivp. The measured deflection is what
the authors measure: the drop of the tip perpendicular to the unloaded boom axis (at
pitch 0: 375 mm − endpoint height), whole readings with Gaussian noise.

Effects (``KINDS``):
- ``elastica``: the exact large-deflection boom (the library's beam theory is linear);
  a soft boom (EI 35–50 N·m²) on the authors' lengths and loads, tip rotations to ~0.4 rad;
- ``seams``: a straightness error periodic along the boom (seams of the rolled tape every
  λ ≈ 0.3 m: the unloaded centre line wavers by a·sin(2πs/λ + ψ), a of 1–2 mm);
- ``camera_tilt``: the camera's vertical is tilted by α (2–5 mrad): the reading is the
  drop along a tilted axis, y·cos α + x·sin α (a measurement effect, not a boom one);
- ``camera_scale``: the camera's scale is off by ε (2–5%): δ·(1 + ε) — the same as a
  change of EI, so NO test can see it (the honest answer is "adequate, EI biased");
- ``drift``: the height datum creeps with reading order (temperature of the mount:
  +d·i/n over the session, d of 2–4 mm), readings taken in a shuffled order;
- ``drift_sorted``: the same drift, readings in the authors' order (length by length,
  load ascending): the drift is then a function of the design and looks like physics;
- ``twist``: an eccentric tip load twists the boom (φ = e·F·L/GJ) and rotates the
  bending out of the measured plane: the reading is δ·cos φ;
- ``cable``: a cable from the tip to an anchor on the fixed base a height h below the
  pitch axis, tension P: it pulls the tip toward the base (transverse ∝ h·cos θ/distance,
  axial compression P), on a design with pitches 0/30/60° (elastica with the boom's own
  weight and axial loads: the library's beam-column is part of the truth).

Designs: ``authors`` (the cantilever file's 53 lengths × loads, pitch 0) and ``rich``
(12 lengths 0.25–2.0 m × 6 loads scaled to the length, pitch 0; the cable: × 3 pitches).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from open_world import CAP_N, DESIGN, EI0, W

KINDS = ["elastica", "seams", "camera_tilt", "camera_scale", "drift", "drift_sorted", "twist", "cable"]
# whether an effect of the form library can take the error to the noise (for the bench's rate (d))
IN_FORM_LIBRARY = {"elastica": True, "twist": True, "camera_tilt": True}


def rich_design(pitches=(0.0,)) -> pd.DataFrame:
    """12 lengths 0.25–2.0 m × 6 loads up to ~ the authors' maximum at that length, × pitches."""
    rows = []
    for L in np.linspace(0.25, 2.0, 12):
        fmax = min(20.0, 12.0 / L)
        for F in np.linspace(0.0, fmax, 6):
            for p in pitches:
                rows.append((round(float(L), 4), round(float(F), 3), p))
    return pd.DataFrame(rows, columns=["length_m", "load_n", "pitch_deg"])


# ---- the planar elastica -------------------------------------------------------------------

def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def elastica_tip(L, EI, pitch_rad, tip_force, w=W, n_iter=8):
    """Tip position (x, y) of an inextensible elastica clamped at the origin at angle ``pitch_rad``,
    loaded by its weight w (N/m, −y) and ``tip_force`` (a 2-vector, or a function of the tip position
    for a follower load such as a cable; iterated to a fixed point)."""
    def solve(Ftip):
        Ftip = np.asarray(Ftip, float)

        def rhs(s, z):  # z = φ, m, x, y
            phi, m = z[0], z[1]
            t = (math.cos(phi), math.sin(phi))
            R = (Ftip[0], Ftip[1] - w * (L - s))  # force of everything outboard of s
            return [m / EI, -_cross(t, R), t[0], t[1]]

        def end_moment(m0):
            sol = solve_ivp(rhs, (0.0, L), [pitch_rad, m0, 0.0, 0.0], rtol=1e-10, atol=1e-13)
            return sol.y[1, -1], sol.y[2, -1], sol.y[3, -1]

        # the linear root moment brackets the elastica's (it only shrinks the lever arms)
        m_lin = _cross((L * math.cos(pitch_rad), L * math.sin(pitch_rad)), Ftip) \
            + _cross((L / 2 * math.cos(pitch_rad), L / 2 * math.sin(pitch_rad)), (0.0, -w * L))
        span = 2.0 * abs(m_lin) + 1e-6
        m0 = brentq(lambda m: end_moment(m)[0], m_lin - span, m_lin + span, xtol=1e-12)
        _, x, y = end_moment(m0)
        return np.array([x, y])

    if not callable(tip_force):
        return solve(tip_force)
    tip = np.array([L * math.cos(pitch_rad), L * math.sin(pitch_rad)])
    for _ in range(n_iter):
        new = solve(tip_force(tip))
        if np.max(np.abs(new - tip)) < 1e-12:
            break
        tip = new
    return tip


def drop(tip, pitch_rad) -> float:
    """The tip's displacement perpendicular to the unloaded axis, downward."""
    n = (math.sin(pitch_rad), -math.cos(pitch_rad))
    return float(tip[0] * n[0] + tip[1] * n[1])


def eb_tip(L, F, EI=EI0) -> float:
    """Euler–Bernoulli tip drop at pitch 0, ∫∫ M/EI by solve_ivp (the small-deflection boom)."""
    def M(x):
        s = L - x
        return F * s + W * s**2 / 2

    sol = solve_ivp(lambda x, z: [M(x) / EI, z[0]], (0.0, L), [0.0, 0.0], rtol=1e-10, atol=1e-13)
    return float(sol.y[1, -1])


# ---- the hidden effects ------------------------------------------------------------------------

def parameters(kind: str, seed: int) -> dict:
    rng = np.random.default_rng(9100 + seed)
    return {
        "elastica": lambda: {"EI": float(rng.uniform(35.0, 50.0))},
        "seams": lambda: {"a": float(rng.uniform(1e-3, 2e-3)), "lam": float(rng.uniform(0.27, 0.33)),
                          "psi": float(rng.uniform(0, 2 * np.pi))},
        "camera_tilt": lambda: {"alpha": float(rng.uniform(2e-3, 5e-3) * rng.choice([-1, 1]))},
        "camera_scale": lambda: {"eps": float(rng.uniform(0.02, 0.05) * rng.choice([-1, 1]))},
        "drift": lambda: {"d": float(rng.uniform(2e-3, 4e-3) * rng.choice([-1, 1]))},
        "drift_sorted": lambda: {"d": float(rng.uniform(2e-3, 4e-3) * rng.choice([-1, 1]))},
        "twist": lambda: {"e_over_GJ": float(rng.uniform(0.015, 0.03))},  # rad per N·m of tip torque·length
        "cable": lambda: {"P": float(rng.uniform(2.0, 4.0)), "h": float(rng.uniform(0.10, 0.20))},
    }[kind]()


def truth(kind: str, p: dict, L: float, load: float, pitch_deg: float, order: float) -> float:
    """The measured drop (m) of hidden effect ``kind`` at one condition; ``order`` in [0, 1] is
    when in the session the reading was taken."""
    F = load + CAP_N
    th = math.radians(pitch_deg)
    if kind == "elastica":
        return drop(elastica_tip(L, p["EI"], th, (0.0, -F)), th)
    if kind == "seams":
        return eb_tip(L, F) + p["a"] * math.sin(2 * math.pi * L / p["lam"] + p["psi"])
    if kind == "camera_tilt":  # the camera's vertical is rotated by α: drop read along the tilted axis
        y = eb_tip(L, F)
        return y * math.cos(p["alpha"]) + L * math.sin(p["alpha"])
    if kind == "camera_scale":
        return eb_tip(L, F) * (1 + p["eps"])
    if kind in ("drift", "drift_sorted"):
        return eb_tip(L, F) + p["d"] * order
    if kind == "twist":
        phi = p["e_over_GJ"] * F * L  # torque F·e over GJ, times the length it acts over
        return eb_tip(L, F) * math.cos(phi)
    if kind == "cable":
        anchor = np.array([0.0, -p["h"]])

        def pull(tip):
            d = anchor - tip
            return p["P"] * d / np.linalg.norm(d) + np.array([0.0, -F])

        return drop(elastica_tip(L, EI0, th, pull), th)
    raise ValueError(kind)


def dataset(kind: str, seed: int, noise_m: float, design: str = "authors",
            repeats: int = 1) -> tuple[pd.DataFrame, dict]:
    """Readings (canonical columns, in reading order) of hidden effect ``kind``, Gaussian noise;
    ``repeats`` > 1 measures every condition that many times (later in the session)."""
    p = parameters(kind, seed)
    rng = np.random.default_rng(seed)
    if design == "authors":
        d0 = DESIGN.assign(pitch_deg=0.0)
    else:
        d0 = rich_design((0.0, 30.0, 60.0) if kind == "cable" else (0.0,))
    frame = pd.concat([d0] * repeats, ignore_index=True)
    if kind != "drift_sorted":  # readings in a shuffled order (a drift is then not a function of the design)
        frame = frame.sample(frac=1.0, random_state=seed).reset_index(drop=True)
    order = np.arange(len(frame)) / max(len(frame) - 1, 1)
    y = np.array([truth(kind, p, L, F, th, o) for L, F, th, o in
                  zip(frame["length_m"], frame["load_n"], frame["pitch_deg"], order)])
    frame = frame.copy()
    frame["deflection_m"] = y + rng.normal(0.0, noise_m, y.size)
    return frame, p
