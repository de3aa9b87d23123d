"""The plant's dynamic effects: named mechanisms with parameters, units, bounds and plausibility.

The simulated plant (``plant.py``) is a base — servos, spool and wheel, the first
bending mode about the truth's static deflection, camera and motion capture — plus
these effects, exactly as a static boom model is a base plus effects
(``physics/effects.py``). A built-in effect names a few ``PlantParams`` fields and
gives each a physical parameter (unit, bounds, plausible range, one line of physics);
its mechanism lives in the compiled plant kernel. A user's effect (``--effects-file``)
is a Python function decorated with ``@plant_effect`` that returns an extra tip
acceleration per control tick from the trial's state (vectorised over the batch, so
lockstep trials stay bit-identical to single ones)::

    from longreach.drivers.sim.dynamics import plant_effect

    @plant_effect(params={"a_m_s2": ("m/s^2", 0.1, 0.0, 2.0), "f_hz": ("Hz", 3.0, 0.1, 20.0)})
    def motor_ripple(c, a_m_s2, f_hz):
        \"\"\"Cogging of the pitch motor: a tip acceleration at a fixed frequency.\"\"\"
        return a_m_s2 * np.sin(2 * np.pi * f_hz * c.t_s) * np.ones_like(c.length_m)

A truth file sets effects in its ``[plant]`` table, by field (``camera_latency_s =
0.1``) or by effect::

    [plant.effects.shoulder_spring]
    compliance_rad_Nm = 0.004
    zeta = 0.1
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ...errors import ConfigError
from ...physics.effects import Param, _as_param


@dataclass(frozen=True)
class PlantEffect:
    """A dynamic mechanism of the plant: parameters → ``PlantParams`` fields (built-in) or a force (user)."""

    name: str
    doc: str
    params: tuple  # Param, …
    fields: dict = field(default_factory=dict)  # param name → (PlantParams field, index or None)
    plausible: dict = field(default_factory=dict)  # param name → (lo, hi)
    off: dict = field(default_factory=dict)  # param values with which the mechanism is absent
    fn: Callable | None = None  # user effects: fn(c, **params) → extra tip acceleration (B,)
    source: str = "built-in"

    @property
    def param_names(self) -> tuple:
        return tuple(p.name for p in self.params)

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise ConfigError(f"plant effect '{self.name}' has no parameter '{name}' "
                          f"(it has: {', '.join(self.param_names)})")

    def values(self, plant) -> dict:
        """This effect's parameter values in ``plant`` (a PlantParams)."""
        out = {}
        for p in self.params:
            fname, idx = self.fields[p.name]
            v = getattr(plant, fname)
            out[p.name] = float(v[idx] if idx is not None else v)
        return out

    def describe(self) -> dict:
        return {"effect": self.name, "doc": self.doc, "source": self.source,
                "params": {p.name: {"unit": p.unit, "default": p.default, "lower": p.lower, "upper": p.upper,
                                    "plausible": list(self.plausible.get(p.name, (p.lower, p.upper))),
                                    "field": self.fields.get(p.name, (None,))[0]}
                           for p in self.params}}


REGISTRY: dict[str, PlantEffect] = {}


def _builtin(name, doc, params, off=None):
    plist, fields_, plaus = [], {}, {}
    for pname, (unit, default, lo, hi, plo, phi, fname) in params.items():
        fname, _, idx = fname.partition("[")
        plist.append(Param(pname, unit, float(default), float(lo), float(hi), doc=""))
        fields_[pname] = (fname, int(idx.rstrip("]")) if idx else None)
        plaus[pname] = (float(plo), float(phi))
    REGISTRY[name] = PlantEffect(name, doc, tuple(plist), fields_, plaus, dict(off or {}))


# Today's calibrated pieces (docs/sim.md), now named mechanisms with their parameters.
_builtin("base_disturbance", "Torque ripple of the base joints: white tip acceleration held per 10 ms tick, "
         "growing toward vertical by (1 + vertical_gain·sinθ2).",
         {"level_m_s2": ("m/s^2", 0.35, 0.0, 1.5, 0.01, 1.0, "disturbance_m_s2"),
          "vertical_gain": ("1", 1.0, 0.0, 4.0, 0.0, 3.0, "disturbance_vertical_gain")}, off={"level_m_s2": 0.0})
_builtin("tracking_excitation", "Ripple of the moving drives: the base disturbance grows with the tip speed the "
         "pitch and spool motors make, ×(1 + gain·v_tip) (excitation by tracking, not white noise alone).",
         {"speed_gain_s_m": ("s/m", 0.0, 0.0, 100.0, 0.0, 60.0, "disturbance_speed_gain")},
         off={"speed_gain_s_m": 0.0})
_builtin("vertical_destabilisation", "Toward vertical gravity stops restoring the mode (inverted pendulum "
         "k·g·sinθ2/d3 off ω²) and the unloaded gear trains lose damping (ζ·(1 − c·sinθ2)).",
         {"stiffness_k": ("1", 3.0, 0.0, 12.0, 0.5, 6.0, "destab_stiffness"),
          "damping_loss": ("1", 0.3, 0.0, 0.95, 0.0, 0.8, "destab_damping")},
         off={"stiffness_k": 0.0, "damping_loss": 0.0})
_builtin("blossoming", "Slack between spool and boom (Duhem hysteresis dσ = β·ds·(1 − sign(ds)σ/σ_h)) "
         "and the boom's first-order lag behind the spool.",
         {"beta": ("1", 0.5, 0.0, 0.95, 0.2, 0.7, "blossom_beta"),
          "slack_m": ("m", 0.11, 0.005, 0.5, 0.05, 0.2, "blossom_slack_m"),
          "lag_s": ("s", 0.1, 1e-4, 2.0, 0.01, 1.0, "blossom_tau_s")}, off={"beta": 0.0})
_builtin("blossoming_length", "The share of the spool's motion that goes into slack changes with the deployed "
         "length: β·(L/0.9 m)^n (0.9 m: the blossoming logs' boom; the guide's friction the spool pushes against "
         "grows with the boom's root load).",
         {"exponent": ("1", 0.0, -2.0, 3.0, -1.0, 2.0, "blossom_length_exp")}, off={"exponent": 0.0})
_builtin("slack_play", "How sharply the slack is taken up after a reversal: a share 2β·q^n of the spool's motion goes "
         "into slack, q the slack left to take up (n = 1 the Duhem law; n < 1 a play: the loose coil is wound in or "
         "out almost freely until it is nearly tight).",
         {"exponent": ("1", 1.0, 0.1, 3.0, 0.3, 1.5, "blossom_shape")}, off={"exponent": 1.0})
_builtin("spool_slip", "The spool's feed beyond the slack: boom travel per spool travel (the coil's effective radius "
         "over the nominal one the command assumes), less a share of every extension that slips for good (the tape "
         "pushed out slides on the coil; pulled in, under tension, it does not): the boom creeps back cycle by cycle.",
         {"gain": ("1", 1.0, 0.5, 1.5, 0.85, 1.15, "blossom_gain"),
          "extension_slip": ("1", 0.0, 0.0, 0.5, 0.0, 0.15, "blossom_slip")},
         off={"gain": 1.0, "extension_slip": 0.0})
_builtin("slack_length", "The slack's width grows with the tape paid out: σ_h·(L/1.3 m)^n (the coil on the spool "
         "shrinks and has more room to loosen; 1.3 m: the blossoming logs' cycles, which span too little length to fit n).",
         {"exponent": ("1", 0.0, -2.0, 4.0, 0.0, 3.0, "blossom_slack_exp")}, off={"exponent": 0.0})
_builtin("camera_latency", "Time from the camera's exposure to the pose reaching the controller.",
         {"latency_s": ("s", 0.07, 0.0, 0.25, 0.02, 0.2, "camera_latency_s")}, off={"latency_s": 0.0})
_builtin("servo_lag", "First-order velocity lag of the pitch and spool servos (the motor drives' current "
         "and velocity loops).",
         {"pitch_s": ("s", 0.05, 0.0, 0.5, 0.005, 0.2, "servo_tau_s[1]"),
          "boom_s": ("s", 0.04, 0.0, 0.5, 0.005, 0.2, "servo_tau_s[2]")})
# Mechanisms the paper's discussion and the data point to (absent by default).
_builtin("shoulder_spring", "Compliant shoulder: the boom rotates on a torsional spring about the pitch axis, "
         "a mode of ω² = (1/C − g(ρL²/2 + ML)sinθ2)/(ρL³/3 + ML²) (gravity softens it toward vertical) "
         "the motor's acceleration excites; the tip moves L·ε.",
         {"compliance_rad_Nm": ("rad/(N*m)", 0.0, 0.0, 0.03, 0.0, 0.02, "shoulder_compliance_rad_Nm"),
          "zeta": ("1", 0.1, 0.005, 1.0, 0.01, 0.5, "shoulder_zeta")}, off={"compliance_rad_Nm": 0.0})
_builtin("yaw_spring", "Compliant yaw axis (the base's yaw servo and gear): the boom turns about the vertical "
         "axis on a torsional spring, ω² = 1/(C·(ρL³/3 + ML²)·cos²θ2) (no gravity torque about that axis), "
         "excited by the yaw motor's acceleration; the tip moves L·cosθ2·ε sideways.",
         {"compliance_rad_Nm": ("rad/(N*m)", 0.0, 0.0, 0.06, 0.003, 0.04, "yaw_compliance_rad_Nm"),
          "zeta": ("1", 0.1, 0.005, 1.0, 0.01, 0.5, "yaw_zeta")}, off={"compliance_rad_Nm": 0.0})
_builtin("yaw_backlash", "Play in the yaw gear train: the boom stays put while the yaw motor crosses the gap; "
         "no gravity torque about the vertical axis closes it, at any pitch.",
         {"play_rad": ("rad", 0.0, 0.0, 0.05, 0.0, 0.02, "yaw_play_rad")}, off={"play_rad": 0.0})
_builtin("lateral_spring", "The boom's root across the pitch plane (the deployer's clamp and the pitch bearing's tilt, "
         "held by no servo): a rigid root rotation on a torsional spring, ω² = (1/C − g(ρL²/2 + ML)sinθ2)/(ρL³/3 + ML²) "
         "(toward vertical an inverted pendulum on it), driven by the yaw motor's acceleration ×cosθ2 and coupled to "
         "the bending mode by a cross stiffness κ·ω·ω_l (the root's stiff and soft axes skewed from the pitch plane: "
         "the modes swing obliquely); the tip moves L·ε along the pitch axis.",
         {"compliance_rad_Nm": ("rad/(N*m)", 0.0, 0.0, 0.06, 0.003, 0.04, "lateral_compliance_rad_Nm"),
          "zeta": ("1", 0.06, 0.005, 0.5, 0.01, 0.3, "lateral_zeta"),
          "coupling": ("1", 0.0, -1.0, 1.0, -0.8, 0.8, "lateral_coupling")}, off={"compliance_rad_Nm": 0.0})
_builtin("shoulder_backlash", "Play in the pitch gear train: the boom stays put while the motor crosses the "
         "gap; gravity closes the gap by preload·|cosθ2| (a horizontal boom rests on one flank).",
         {"play_rad": ("rad", 0.0, 0.0, 0.05, 0.0, 0.02, "pitch_play_rad"),
          "preload": ("1", 0.0, 0.0, 1.0, 0.0, 1.0, "play_preload")}, off={"play_rad": 0.0})
_builtin("damping_length", "Damping of the bending mode changing with length: ζ(L)·(L/1 m)^(−n) "
         "(the deployer's friction matters less on a long boom).",
         {"exponent": ("1", 0.0, -3.0, 3.0, -2.0, 2.0, "zeta_length_exp")}, off={"exponent": 0.0})

BUILTIN = tuple(REGISTRY)


def plant_effect(fn: Callable | None = None, *, params: dict | None = None, name: str | None = None):
    """A user's dynamic effect: ``fn(c, **params)`` → extra tip acceleration (m/s², shape (B,)).

    ``c`` has ``t_s`` (float), ``pitch_rad``, ``length_m`` (real boom coordinate),
    ``z_m``/``zd_m_s`` (the mode's tip deflection and rate), all (B,) arrays, and ``g``.
    """
    import inspect

    def make(f):
        names = list(inspect.signature(f).parameters)[1:]
        spec = dict(params or {})
        plist = []
        for n in names:
            if n not in spec:
                raise ConfigError(f"plant effect {f.__name__}: parameter '{n}' needs (unit, default, lower, upper)")
            plist.append(_as_param(n, spec[n]))
        doc = (inspect.getdoc(f) or "").splitlines()
        return PlantEffect(name or f.__name__, doc[0] if doc else "", tuple(plist), fn=f,
                           plausible={p.name: (p.lower, p.upper) for p in plist},
                           source=getattr(f, "__module__", "user"))

    return make(fn) if fn is not None else make


def get(name: str) -> PlantEffect:
    eff = REGISTRY.get(name)
    if eff is None:
        raise ConfigError(f"unknown plant effect '{name}' (available: {', '.join(REGISTRY)}); user effects come "
                          "from --effects-file FILE.py")
    return eff


def load_plant_effects_file(path: str | os.PathLike) -> list[PlantEffect]:
    """Import a user's Python file and register every ``PlantEffect`` in it."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such effects file")
    from ...physics.effects import import_user_file

    module = import_user_file(path, "longreach_user_plant_effects")
    found = [v for v in vars(module).values() if isinstance(v, PlantEffect)]
    if not found:
        raise ConfigError(f"{path}: defines no plant effect (decorate a function with @plant_effect)")
    for eff in found:
        old = REGISTRY.get(eff.name)
        if old is not None and old.source == "built-in":
            raise ConfigError(f"{path}: plant effect '{eff.name}' clashes with the built-in of that name; rename it")
        eff = PlantEffect(eff.name, eff.doc, eff.params, eff.fields, eff.plausible, eff.off, eff.fn, str(path))
        REGISTRY[eff.name] = eff
    return found


def apply_effects(plant, effects: dict, where: str = "[plant.effects]"):
    """``plant`` (PlantParams) with the built-in effects' parameters set, and the user effects
    as ((name, {param: value}), …)."""
    if not isinstance(effects, dict):
        raise ConfigError(f"{where} must be a table of effect tables")
    changes: dict = {}
    user = []
    for name, values in effects.items():
        try:
            eff = get(name)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        if not isinstance(values, dict):
            raise ConfigError(f"{where}.{name} must be a table of parameters ({', '.join(eff.param_names)})")
        full = {p.name: p.default for p in eff.params} if eff.fn is not None else {}
        for pname, v in values.items():
            try:
                p = eff.param(pname)
            except ConfigError as exc:
                raise ConfigError(f"{where}: {exc}") from None
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise ConfigError(f"{where}.{name}.{pname} = {v!r} is not a number") from None
            if not (p.lower <= v <= p.upper):
                raise ConfigError(f"{where}.{name}.{pname} = {v:g} {p.unit} is outside its bounds "
                                  f"[{p.lower:g}, {p.upper:g}]")
            if eff.fn is not None:
                full[pname] = v
                continue
            fname, idx = eff.fields[pname]
            if idx is None:
                changes[fname] = v
            else:
                cur = list(changes.get(fname, getattr(plant, fname)))
                cur[idx] = v
                changes[fname] = cur
        if eff.fn is not None:
            user.append((name, full))
    return (plant.updated(where=where, **changes) if changes else plant), tuple(user)


def set_params(plant, values: dict):
    """``plant`` with ``{"effect.param": value}`` set (the names fit-plant uses)."""
    tables: dict = {}
    for key, v in values.items():
        name, _, pname = key.partition(".")
        tables.setdefault(name, {})[pname] = v
    return apply_effects(plant, tables, where="plant parameters")[0]


def effect_table(plant) -> dict:
    """Every built-in effect's parameter values in ``plant``: {effect: {param: value}}."""
    return {name: eff.values(plant) for name, eff in REGISTRY.items() if eff.fn is None}


def plausibility_warnings(values: dict) -> list[str]:
    out = []
    for key, v in values.items():
        name, _, pname = key.partition(".")
        eff = get(name)
        lo, hi = eff.plausible.get(pname, (-math.inf, math.inf))
        if not (lo <= v <= hi):
            out.append(f"{key} = {v:.4g} {eff.param(pname).unit} is outside its plausible range [{lo:g}, {hi:g}]")
    return out
