"""The built-in effects of SPEC §3, static (tip deflection δ, rotation φ) and vibration.

Conditions ``b``: ``L`` cantilever length (m), ``F`` tip force m_e·g + load (N),
``w`` = ρ·g (N/m), ``c``/``s`` = cos/sin of pitch, ``EI`` (N·m²), ``M`` end mass
(kg), ``rho`` (kg/m), ``g``, ``load`` (N), ``pitch`` (rad). δ is positive downward in
the bending plane.
"""

from __future__ import annotations

import numpy as np

from ..robot_defaults import default
from .effects import Param, Registry, effect
from .modes import first_mode_omega

INV = "inverse"


# ---- static ---------------------------------------------------------------------

@effect(kind="static", stage="base", params={"EI": Param("EI", "N*m^2", default("EI_Nm2"), 0.0, np.inf, INV, plausible_min=0.0)})
def gravity_bending(b, EI):
    """Euler-Bernoulli cantilever under its own weight and a tip force (paper eqs. 1, 6, 7)."""
    delta = b.c * (b.F * b.L**3 / 3 + b.w * b.L**4 / 8) / EI
    phi = b.c * (b.F * b.L**2 / 2 + b.w * b.L**3 / 6) / EI
    return delta, phi


@effect(kind="static", stage="add",
        params={"k": Param("k", "N*m/rad", 2.0e3, 0.0, np.inf, INV, plausible_min=0.0)},
        hint="vary the load at both short and long lengths: shoulder sag grows as L², bending as L³")
def shoulder_compliance(b, k):
    """The shoulder/deployer is a torsional spring: the whole boom rotates by its base moment over k."""
    alpha = b.c * (b.F * b.L + b.w * b.L**2 / 2) / k
    return b.L * alpha, alpha


@effect(kind="static", stage="add",
        params={"GA": Param("GA", "N", 1.0e5, 0.0, np.inf, INV, plausible_min=0.0)},
        hint="short lengths under load separate shear (∝ L) from bending (∝ L³)")
def shear(b, GA):
    """Timoshenko shear deformation of the thin-walled section: δ grows with the shear force over GA."""
    return b.c * (b.F * b.L + b.w * b.L**2 / 2) / GA, 0.0 * b.L


@effect(kind="static", stage="add", params={"kappa0": Param("kappa0", "1/m", 0.0)},
        hint="measure at more than one pitch: pre-curvature does not scale with cos θ2")
def precurvature(b, kappa0):
    """The boom leaves the spool with a residual curvature kappa0 that bends it even unloaded."""
    return kappa0 * b.L**2 / 2, kappa0 * b.L


@effect(kind="static", stage="add", params={"c0": Param("c0", "m", 0.0)},
        hint="a zero-load, shortest-length reading pins the sensor offset")
def zero_offset(b, c0):
    """The deflection sensor reads c0 at zero true deflection (a datum error)."""
    return c0 + 0.0 * b.L, 0.0 * b.L


@effect(kind=("static", "vibration"), stage="length", params={"L0": Param("L0", "m", 0.0)},
        hint="more lengths, especially short ones, separate a length offset from stiffness")
def length_offset(b, L0):
    """The free length differs from the nominal one by L0 (the boom is clamped L0 further out)."""
    return b.L - L0


@effect(kind=("static", "vibration"), stage="load", params={"dm": Param("dm", "kg", 0.0)},
        hint="zero-load readings at several lengths separate an unknown end mass (∝ L³) from self-weight (∝ L⁴); "
             "in vibration, long booms (where the boom's own mass dominates) separate it from EI")
def tip_mass_offset(b, dm):
    """The real end mass differs from the nominal one by dm (a heavier gripper, a cable, a payload).

    Returns the tip force (M + dm)·g; a vibration model's end mass is that over g.
    """
    return b.F + dm * b.g


@effect(kind="static", stage="scale", params={},
        hint="measure at several pitches: axial load grows with sin θ2")
def beam_column(b):
    """Axial gravity load softens bending (beam-column): terms × 1/(1 − P/Pcr), Pcr = π²EI/(4L²)."""
    P = b.s * (b.F + b.w * b.L / 2)
    Pcr = np.pi**2 * b.EI / (4 * b.L**2)
    return 1.0 / (1.0 - P / Pcr)


# ---- vibration (first bending mode) ------------------------------------------------
#
# The base solves the Euler–Bernoulli eigenproblem of the boom on its root (physics/modes.py);
# "root" effects return what they add to the root's (compliance rad/(N·m), hub inertia kg·m²),
# "flex" effects (a user's) a series term added to 1/ω².

@effect(kind="vibration", stage="base", params={"EI": Param("EI", "N*m^2", default("EI_Nm2"), 0.0, np.inf, INV,
                                                                 plausible_min=0.0)})
def cantilever(b, EI):
    """First bending mode of the beam with its end mass on the root (exact Euler–Bernoulli): 1/ω².

    Clamped (no root effects) it is the cantilever with a tip mass; the Rayleigh estimate
    3EI / ((M + 33/140·ρL)·L³) is up to 1.5 % high in ω.
    """
    root_c, J_h = getattr(b, "root_c", None), getattr(b, "J_h", None)
    w = first_mode_omega(b.L, EI, b.rho, b.M, 0.0 if root_c is None else root_c, 0.0 if J_h is None else J_h)
    return 1.0 / w**2


@effect(kind="vibration", stage="root",
        params={"k_j": Param("k_j", "N*m/rad", 100.0, 0.0, np.inf, INV, plausible_min=0.0)},
        hint="short booms are dominated by the joint spring, long ones by bending: cover both")
def joint_compliance(b, k_j):
    """The base joint is a torsional spring k_j under the boom's root (alone: ω_j² = k_j / (M L² + ρL³/3))."""
    return 1.0 / k_j + 0.0 * b.L, 0.0 * b.L


@effect(kind="vibration", stage="root",
        params={"J_h": Param("J_h", "kg*m^2", 0.0, 0.0, np.inf, plausible_min=0.0)},
        hint="a hub inertia acts only through the joint spring (add joint_compliance too) and lowers the "
             "frequency of short booms most, where the boom's own inertia about the root is small")
def hub_inertia(b, J_h):
    """The hub the boom is clamped to turns with it against the joint spring: its inertia J_h rides along."""
    return 0.0 * b.L, J_h + 0.0 * b.L


BUILTINS = (gravity_bending, shoulder_compliance, shear, precurvature, zero_offset, length_offset,
            tip_mass_offset, beam_column, cantilever, joint_compliance, hub_inertia)

for _e in BUILTINS:
    object.__setattr__(_e, "source", "built-in")


def builtin_registry() -> Registry:
    reg = Registry()
    for e in BUILTINS:
        reg.register(e)
    return reg
