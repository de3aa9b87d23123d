"""Is what diagnose selected physically plausible *for these data*?

A parameter's ``plausible_min`` catches the impossible (a negative stiffness); this
catches the possible-but-absurd: an effect that fits because it bends into the shape
of something else. Each rule states the physical range of one effect in terms of the
data and the declared set-up:

- ``length_offset``: |L0| below half the shortest length (a clamp cannot be
  misplaced by a large part of the boom it holds);
- ``tip_mass_offset``: |dm| at most twice the declared end mass (or 0.2 kg if that
  is smaller): a cable or a payload, not a different robot;
- ``zero_offset``: |c0| below a third of the largest measured deflection;
- ``precurvature``: |κ0| below 0.02 1/m (a spool radius of 50 m; a formed boom leaves
  its spool with a far smaller residual curvature);
- ``shear``: GA above 100 N (a thin-walled steel section of mm walls has GA ≫ 10⁴ N);
- ``shoulder_compliance``: k above 20 N·m/rad (below that the boom would visibly
  droop at the shoulder with no load).

A base parameter that moves by more than a factor 1.5 from the prior (the start model's
value: the robot file's calibration) when the effects are added is also flagged: the
effects have bent the base model out of shape.

User effects declare only ``plausible_min``; a user can add a rule with
:func:`plausible_range`.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

# effect → (parameter, rule(value, data, model) → reason or None)
RULES: dict[str, tuple[str, Callable]] = {}
EI_FACTOR = 1.5  # a calibrated EI is known far better than this


def plausible_range(effect: str, param: str):
    """Register ``rule(value, data, model) -> str | None`` (the reason it is implausible) for an effect."""
    def deco(fn):
        RULES[effect] = (param, fn)
        return fn
    return deco


@plausible_range("length_offset", "L0")
def _length(v, data, model):
    lim = 0.5 * float(np.min(data.free_length_m))
    return None if abs(v) <= lim else (f"|L0| = {abs(v):.3g} m is more than half the shortest length "
                                       f"({lim:.3g} m)")


@plausible_range("tip_mass_offset", "dm")
def _mass(v, data, model):
    lim = 2.0 * max(model.end_mass, 0.1)
    return None if abs(v) <= lim else (f"|dm| = {abs(v):.3g} kg is more than twice the declared end mass "
                                       f"({model.end_mass:.3g} kg)")


@plausible_range("zero_offset", "c0")
def _offset(v, data, model):
    if data.kind != "static":
        return None
    lim = float(np.nanmax(np.abs(data.measured))) / 3.0
    return None if abs(v) <= lim else f"|c0| = {abs(v) * 1e3:.3g} mm is over a third of the largest deflection"


@plausible_range("precurvature", "kappa0")
def _curv(v, data, model):
    return None if abs(v) <= 0.02 else f"|κ0| = {abs(v):.3g} 1/m (a spool radius under 50 m)"


@plausible_range("shear", "GA")
def _shear(v, data, model):
    # a negative stiffness is already impossible (plausible_min): this is about small positive ones
    return None if v >= 100.0 or v <= 0 else f"GA = {v:.3g} N is far below any thin-walled section's"


@plausible_range("shoulder_compliance", "k")
def _shoulder(v, data, model):
    return None if v >= 20.0 or v <= 0 else f"k = {v:.3g} N·m/rad would let the boom droop visibly at the shoulder"


def implausible_selection(data, final, prior_EI: float | None = None, selected: list[str] | None = None) -> dict[str, str]:
    """{effect or 'base.EI': why} for selected effects outside their plausible range (see module docstring)."""
    model = final.model
    out = {}
    for name in (selected if selected is not None else model.effects):
        if name not in model.params or name not in RULES:
            continue
        param, rule = RULES[name]
        v = model.params[name].get(param)
        if v is None or not math.isfinite(v):
            continue
        why = rule(float(v), data, model)
        if why:
            out[name] = why
    if prior_EI and math.isfinite(model.EI) and model.EI > 0 and (selected or model.effects):
        f = model.EI / prior_EI
        if f > EI_FACTOR or f < 1 / EI_FACTOR:
            out[f"{model.base}.EI"] = (f"EI moved from the prior {prior_EI:.4g} to {model.EI:.4g} N·m² "
                                       f"(×{f:.2f}) with {', '.join(selected or model.effects)}")
    return out
