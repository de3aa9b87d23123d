"""A stand-in for the authors' data folder, made from physics for the bad-input suites, so that a
clone without ``../shared/data/giraf`` still checks every bad-input path.

``make_world(base)`` lays out ``base/shared/data/giraf`` (the files the suites name, in the
authors' formats: the README of the real folder) and ``base/repo/experiments`` (a copy of the
repository's ``experiments/``), so that the shipped mapping's references
(``../../shared/data/giraf/grid/goals/...``, relative to the mapping) resolve inside the world
as they do in a checkout. Nothing here reads the toolkit's model code: the numbers are the
textbook ones.

- deflection: an Euler–Bernoulli cantilever, tip load F plus a 0.25 N end cap and its own weight
  ρg, δ = (F + 0.25) L³/3EI + ρ g L⁴/8EI, EI = 91 N·m², ρ = 0.188 kg/m, in whole mm;
- ring-down: a damped sine (f from the fixed-free first mode, ζ = 0.03) on gravity, ~455 Hz;
- grid logs: five laps of the goal square at the file name's speed (2X = 17 mm/s), 123.1 Hz,
  a 3 mm sag below the square and 0.3 mm noise;
- blossoming: a commanded boom square wave and an encoder that follows 40 % of it a second late;
- a camera image: a 640×480 chessboard PNG; a cable-routing primitive: a 60-point line.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
EI, RHO, CAP, G0 = 91.0, 0.188, 0.25, 9.81
RATE_HZ = 123.1  # the shipped mapping's rate_hz
SPEED_MM_S = {2: 17.0, 4: 33.0, 6: 50.0, 8: 67.0, 10: 80.0}


@dataclass(frozen=True)
class World:
    G: Path  # the data folder
    X: Path  # the experiments folder
    synthetic: bool


def _deflection(path: Path) -> None:
    rows = []
    for length_mm in (257, 502, 750, 1000, 1255, 1504, 1752, 2013):
        L = length_mm / 1e3
        for F in (0.0, 2.0, 4.0, 6.0):
            d = (F + CAP) * L**3 / (3 * EI) + RHO * G0 * L**4 / (8 * EI)
            d_mm = round(d * 1e3)
            rows.append(f"{length_mm},{F},{375 - d_mm},{d_mm}")
    path.write_text("Boom Extension (mm),Applied Force (N),Endpoint Height (mm),Deflection (mm)\n"
                    + "\n".join(rows) + "\n")


def _ringdown(path: Path, length_m: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    beta = 1.8751  # first root of the fixed-free beam
    f = beta**2 / (2 * np.pi * length_m**2) * np.sqrt(EI / RHO)  # ~ several Hz at 0.5 m
    t = np.cumsum(rng.uniform(1.8e-3, 2.6e-3, 4000))  # ~455 Hz, irregular host clock
    t0, zeta = 3.0, 0.03
    wn = 2 * np.pi * f
    tau = np.clip(t - t0, 0.0, None)
    ring = np.where(t > t0, 4.0 * np.exp(-zeta * wn * tau) * np.sin(wn * np.sqrt(1 - zeta**2) * tau), 0.0)
    noise = rng.normal(0, 0.02, (3, t.size))
    ax, ay, az = -8.4 + ring + noise[0], -1.5 + 0.3 * ring + noise[1], -2.2 + noise[2]
    path.write_text("t,accel_x,accel_y,accel_z\n" + "".join(
        f"{a:.6f},{b:.6f},{c:.6f},{d:.6f}\n" for a, b, c, d in zip(t, ax, ay, az)))


def _square(center, side: float, n: int, plane: str = "xy") -> np.ndarray:
    """``n`` points around a square (start at a corner, +u, +v, -u, -v), x,y,z in m."""
    s = np.arange(n) / n * 4
    u = np.select([s < 1, s < 2, s < 3], [s, 1.0 + 0 * s, 3 - s], 0.0) - 0.5
    v = np.select([s < 1, s < 2, s < 3], [0 * s, s - 1, 1.0 + 0 * s], 4 - s) - 0.5
    p = np.tile(np.asarray(center, float), (n, 1))
    iu, iv = {"xy": (0, 1), "xz": (0, 2)}[plane]
    p[:, iu] += side * u
    p[:, iv] += side * v
    return p


GOALS = {"0722": ((-0.20, 0.0, -0.278), "xy"), "0723": ((-0.20, 0.0, -0.278), "xz")}


def _grid_log(path: Path, day: str, speed_x: int, seed: int) -> None:
    center, plane = GOALS[day]
    per_lap = int(round(0.4 / (SPEED_MM_S[speed_x] / 1e3) * RATE_HZ))
    lap = _square(center, 0.1, per_lap, plane)
    p = np.tile(lap, (5, 1))
    p[:, 2] -= 0.003  # the boom sags a little below the square
    p += np.random.default_rng(seed).normal(0, 3e-4, p.shape)
    np.savetxt(path, p, delimiter=",")


def _blossoming(path: Path) -> None:
    t = np.arange(0, 20, 0.019)
    cmd = 0.39 + 0.124 * np.sign(np.sin(2 * np.pi * t / 8))
    real = 0.27 + 0.4 * np.interp(t - 1.0, t, cmd - 0.39)
    path.write_text("timestamp,d3_pos,d3_real\n" + "".join(f"{a:.5f},{b:.5f},{c:.6f}\n"
                                                          for a, b, c in zip(t, cmd, real)))


def _chessboard_png(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    yy, xx = np.mgrid[0:480, 0:640]
    board = (((xx - 80) // 48 + (yy - 60) // 48) % 2).astype(float)
    board[(xx < 80) | (xx >= 80 + 48 * 10) | (yy < 60) | (yy >= 60 + 48 * 7)] = 1.0
    plt.imsave(path, board, cmap="gray", vmin=0, vmax=1)


def make_world(base: Path) -> World:
    G = base / "shared" / "data" / "giraf"
    X = base / "repo" / "experiments"
    shutil.copytree(ROOT / "experiments", X)
    for sub in ("cantilever_deflection", "resonance_drop_impulse", "grid/processed", "grid/goals",
                "deployer_blossoming", "camera_calibration", "cable_routing"):
        (G / sub).mkdir(parents=True, exist_ok=True)
    _deflection(G / "cantilever_deflection" / "deflection_test_040425.csv")
    for i, cm in enumerate((50, 100, 150)):
        _ringdown(G / "resonance_drop_impulse" / f"boom_{cm}cm_trial1.csv", cm / 100, seed=i)
    np.savetxt(G / "grid" / "goals" / "0722_OPTIMAL_SQUARE.csv", _square(GOALS["0722"][0], 0.1, 200), delimiter=",")
    np.savetxt(G / "grid" / "goals" / "0723_VERT_OPTIMAL_SQUARE.csv", _square(GOALS["0723"][0], 0.1, 200, "xz"),
               delimiter=",")
    for k, (length_in, speed_x) in enumerate((L, s) for L in (24, 36) for s in (2, 4)):
        _grid_log(G / "grid" / "processed" / f"0722_length_{length_in}in_speed_{speed_x}X_CONVERTED.csv", "0722",
                  speed_x, seed=10 + k)
    _blossoming(G / "deployer_blossoming" / "boom_log_20250721_163320_noPID.csv")
    _chessboard_png(G / "camera_calibration" / "20250709_142646_253409.png")
    line = np.column_stack([-0.36 + 0.001 * np.arange(60), np.full(60, -0.057), -0.222 + 0.0005 * np.arange(60)])
    np.savetxt(G / "cable_routing" / "CLIVE_TRAJ_SMOOTH.csv", line, delimiter=",", header="x,y,z", comments="")
    return World(G, X, True)
