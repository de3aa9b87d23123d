"""Physical constraints on a fit: which values are implausible, and a fit that pins or drops them.

A stiffness that comes out negative is pinned at its bound ∞ (that compliance is
negligible in these data) and the rest refitted; a length effect may not leave a
free length ≤ 0 or make the boom longer than the part behind the clamp allows; a
load effect may not make the end mass negative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..calibration.fit import FitResult
from ..physics.model import BoomModel
from .measurements import Measurements


def _perturbed(model: BoomModel, name: str) -> BoomModel:
    """The model with effect ``name`` at clearly non-default values (to see if the data feel it)."""
    eff = model.effect(name)
    values = {}
    for p in eff.params:
        d = model.params.get(name, {}).get(p.name, p.default)
        if p.scale == "inverse":
            values[p.name] = d / 2.0 if math.isfinite(d) and d != 0 else 1.0
        else:
            values[p.name] = d + (0.1 * abs(d) if d else 0.01)
    return model.with_effect(name, values)


def effect_is_testable(data: Measurements, model: BoomModel, name: str) -> bool:
    """False when effect ``name`` changes no prediction on these data (e.g. beam-column at pitch 0)."""
    with np.errstate(all="ignore"):
        ref = data.prediction_vector(model)
        scale = float(np.nanmax(np.abs(ref))) if ref.size else 1.0
        if data.kind == "poses":  # tip positions: the scale is the deflection, not the reach
            scale = float(np.nanmax(np.abs(data.predicted(model)))) if len(data) else 1.0
        tries = [model.with_effect(name), _perturbed(model, name)]
        preds = [data.prediction_vector(m) for m in tries]
    tol = 1e-9 * max(scale, 1e-12)
    diffs = [np.nanmax(np.abs(p - ref)) for p in preds] + [np.nanmax(np.abs(preds[0] - preds[1]))]
    return any(np.isfinite(d) and d > tol for d in diffs) or not all(np.isfinite(p).all() for p in preds)


def effective_length_change(data: Measurements, model: BoomModel) -> np.ndarray:
    """Free length after the model's length-stage effects minus the stated one, per measurement (m)."""
    L = data.free_length_m
    if data.model_kind == "static":
        b = model.staged_conditions(L, data.frame["load_n"].to_numpy(float),
                                    np.radians(data.frame["pitch_deg"].to_numpy(float)), through="length")
    else:
        b = model.staged_conditions(L, through="length")
    return np.broadcast_to(b.L, L.shape) - L


def implausibilities(result: FitResult, data: Measurements | None = None) -> dict[str, str]:
    """{key: why} for fitted values that are physically implausible.

    A parameter below its plausible minimum (a negative stiffness); and, given the data,
    a length effect that leaves a free length ≤ 0, or makes one longer than the stated
    length plus the boom that lies behind the stated clamp (``data.max_extra_length_m``,
    the robot's ``boom_length_offset_m``): the boom cannot bend behind its pitch axis.
    """
    out = {}
    for p in result.params:
        meta = result.model.effect(p.effect).param(p.name)
        if p.value < meta.plausible_min:
            what = "negative stiffness" if meta.scale == "inverse" else f"below {meta.plausible_min:g}"
            out[p.key] = f"{p.key} = {p.value:.4g} {p.unit} ({what})"
    if data is not None:
        lengths = [e for e in result.model.params if result.model.effect(e).stage == "length"]
        if lengths:
            change = effective_length_change(data, result.model)
            L = data.free_length_m
            why = None
            if not np.all(np.isfinite(change)) or np.any(L + change <= 0):
                i = int(np.nanargmin(L + change)) if np.isfinite(change).any() else 0
                why = f"a free length ≤ 0 (at the stated {L[i]:.4g} m)"
            elif data.max_extra_length_m is not None and np.max(change) > data.max_extra_length_m + 1e-9:
                why = (f"free lengths {np.max(change):.3g} m longer than stated, but only {data.max_extra_length_m:g} m "
                       "of boom lies behind the stated clamp (the robot's boom_length_offset_m)")
            if why:
                for e in lengths:
                    out[e] = f"{e} gives {why}"
        masses = [e for e in result.model.params if result.model.effect(e).stage == "load"]
        if masses:
            tip = result.model.end_load(data.free_length_m)
            if np.any(tip < 0):
                for e in masses:
                    out[e] = f"{e} gives a negative end mass (tip weight {float(np.min(tip)):.3g} N with no load)"
        # each effect's physically plausible range in terms of these data (analysis/plausibility.py)
        from .plausibility import implausible_selection

        for e, why in implausible_selection(data, result, selected=list(result.model.effects)).items():
            out.setdefault(e, why)
    return out


def implausible(result: FitResult, data: Measurements | None = None) -> list[str]:
    """Keys of implausible fitted values (see :func:`implausibilities`)."""
    return list(implausibilities(result, data))


def _pin_value(meta) -> float | None:
    """Where an implausible parameter is held: a stiffness at ∞ (zero compliance), else its minimum."""
    if meta.scale == "inverse" and meta.plausible_min <= 0:
        return math.inf
    return meta.plausible_min if math.isfinite(meta.plausible_min) else None


@dataclass
class ConstrainedFit:
    result: FitResult
    pinned: list[str] = field(default_factory=list)  # 'effect.param' held at a physical bound
    removed: list[str] = field(default_factory=list)  # effects dropped (stand-ins made implausible)
    bad: dict[str, str] = field(default_factory=dict)  # what is still implausible

    @property
    def ok(self) -> bool:
        return not self.bad


def constrained_fit(data: Measurements, model: BoomModel, removable=frozenset(), protect=frozenset()) -> ConstrainedFit:
    """Least squares with the physical constraints enforced one at a time.

    A value that comes out implausible is, in turn: for an effect in ``protect`` (the
    candidate being tried) left as it is and reported in ``bad``; for an effect in
    ``removable`` (an earlier stand-in) dropped; otherwise pinned at its bound (a
    negative stiffness at ∞: that compliance is negligible in these data) — then the
    rest is refitted. Pinned parameters are not counted as free in BIC.
    """
    res = data.fit(model)
    fixed: set[str] = set()
    out = ConstrainedFit(res)
    for _ in range(len(model.free_parameters()) + 2):
        bad = implausibilities(res, data)
        out.result, out.bad = res, bad
        if not bad:
            return out
        if any(k.split(".")[0] in protect for k in bad):
            return out
        work = None
        for key in bad:
            eff = key.split(".")[0]
            if eff in removable and eff in res.model.params:
                work = res.model.without_effect(eff)
                out.removed.append(eff)
                break
            if "." in key and key not in fixed:
                pin = _pin_value(res.model.effect(eff).param(key.split(".")[1]))
                if pin is not None:
                    work = res.model.copy()
                    work.set(eff, key.split(".")[1], pin)
                    fixed.add(key)
                    out.pinned.append(key)
                    break
        if work is None:
            return out
        res = data.fit(work, fixed=frozenset(k for k in fixed if k.split(".")[0] in work.params))
        for key in out.pinned:
            eff, par = key.split(".")
            if eff in res.model.params:
                res.model.ci95[key] = [res.model.get(eff, par)] * 2
    out.result, out.bad = res, implausibilities(res, data)
    return out

