"""The simulated plant's modes from a ring-down, to hold against the robot's vibration records.

A fitted twin must agree with what the robot's own vibration tests measured, or its
mechanism is wrong however well it fits the grid. ``ringdown`` does to the simulated
plant what the authors did to the robot in ``resonance_step_velocity``: it drives one
joint at a constant speed for a short pulse, holds it, and records the tip's free
motion in that joint's plane (by default from the step test's 0.2 rad pitch to 0.45 rad) (pitch: the bending mode's dynamic deflection plus the
shoulder spring's L·ε; yaw: the yaw spring's L·cosθ2·ε). The tip acceleration (what
the IMU sees) is fitted with the same damped sinusoid as ``fit-vibration``
(``calibration/ringdown.py``); each mechanism's own part is fitted alone as well, so a
second, softer mode hiding under the first shows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..calibration.ringdown import fit_damped_sine

# the authors' step records name the extension beyond the deployer; free length = extension
# + 0.265 m (their analysis script), and the plant's boom coordinate d3 = free length + the
# robot's boom_length_offset_m (0.255 m for the paper's robot)
STEP_FREE_OFFSET_M = 0.265


@dataclass
class Ringdown:
    """One simulated ring-down: the fitted first mode and each mechanism's own mode."""

    axis: str
    d3_m: float
    pitch_deg: float
    f_hz: float
    zeta: float
    parts: dict = field(default_factory=dict)  # mechanism → (f_hz, zeta, peak tip motion m)

    def to_dict(self) -> dict:
        return {"axis": self.axis, "d3_m": self.d3_m, "pitch_deg": self.pitch_deg, "f_hz": self.f_hz,
                "zeta": self.zeta, "parts": {k: list(v) for k, v in self.parts.items()}}


def _fit(t, y):
    if not np.any(np.abs(y) > 1e-12):
        return math.nan, math.nan
    f = fit_damped_sine(t, y, f_range=(0.2, 20.0))
    return float(f.f_hz), float(f.zeta)


STEP_PITCH_DEG = math.degrees(0.2)  # the step records: pitch held at 0.2 rad, pulsed to 0.45 rad


def ringdown(truth, d3_m: float, pitch_deg: float = STEP_PITCH_DEG, axis: str = "pitch", pulse_rad_s: float = 0.5,
             pulse_s: float = 0.5, record_s: float = 10.0, robot=None) -> Ringdown:
    """Pulse ``axis`` ("pitch" or "yaw") at ``pulse_rad_s`` for ``pulse_s``, hold, and fit the free
    ring-down of the tip over ``record_s`` (no base disturbance: the plant's own modes)."""
    from ..drivers.sim.plant import Plant
    from ..drivers.sim.robot import DEFAULT_Q
    from ..drivers.sim.truth import load_truth
    from ..robot import Robot

    if axis not in ("pitch", "yaw"):
        raise ValueError(f"axis must be 'pitch' or 'yaw', not {axis!r}")
    robot = Robot.load(None) if robot is None else robot
    tr = load_truth(truth).with_plant(disturbance_m_s2=0.0)
    plant = Plant(robot, tr, batch=1)
    q = np.array(DEFAULT_Q, float)
    q[plant.pitch], q[plant.boom] = math.radians(pitch_deg), float(d3_m)
    plant.reset(q[None], np.eye(4)[None], [0])
    joint = plant.pitch if axis == "pitch" else plant.yaw
    v = np.zeros(robot.n_joints)
    n_pulse = int(round(pulse_s / plant.period_s))
    n = n_pulse + int(round(record_s / plant.period_s))
    bend, spring = np.zeros(n), np.zeros(n)
    for i in range(n):
        v[joint] = pulse_rad_s if i < n_pulse else 0.0
        plant.step(v)
        r = float(plant.r[0])
        if axis == "pitch":
            ds, _ = plant._static(plant.qm[:, plant.pitch], plant.r)
            bend[i] = float(plant.z[0] - ds[0])
            spring[i] = r * float(plant.eps[0])
        else:
            spring[i] = r * math.cos(float(plant.qm[0, plant.pitch])) * float(plant.epsy[0])
    dt = plant.period_s
    t = np.arange(n) * dt
    start = n_pulse + int(round(0.1 / dt))  # the servo's lag has settled
    tt = t[start:] - t[start]
    parts = {}
    for name, x in (("bending", bend), ("shoulder" if axis == "pitch" else "yaw_spring", spring)):
        a = np.gradient(np.gradient(x, dt), dt)[start:]
        if np.any(np.abs(x[start:]) > 1e-9):
            f, z = _fit(tt, a)
            parts[name] = (f, z, float(np.abs(x[start:]).max()))
    total = np.gradient(np.gradient(bend + spring, dt), dt)[start:]
    f, z = _fit(tt, total)
    return Ringdown(axis, float(d3_m), float(pitch_deg), f, z, parts)


def mode_table(truth, extensions_m=(0.0508, 0.28575, 0.54102, 0.8001, 1.08204, 1.37414, 1.66878),
               pitch_deg: float = STEP_PITCH_DEG,
               axis: str = "pitch", robot=None) -> list[dict]:
    """``ringdown`` at the step records' boom extensions (m beyond the deployer): d3 = extension +
    0.265 m + the robot's boom_length_offset_m."""
    from ..robot import Robot

    robot = Robot.load(None) if robot is None else robot
    out = []
    for e in extensions_m:
        d3 = float(e) + STEP_FREE_OFFSET_M + robot.boom_length_offset_m
        rd = ringdown(truth, d3, pitch_deg, axis, robot=robot)
        out.append({"extension_m": float(e), **rd.to_dict()})
    return out
