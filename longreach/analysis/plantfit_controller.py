"""Controller settings of the measured experiment that fit-plant may fit beside the plant.

The real robot's visual servo (paper eq. 13) is v = f·ṗ_task + K_p·(p_task − p_ee); the
authors changed the feed-forward gain f between experiments (their ``*_25ff`` blossoming log
ran with f = 0.25) and did not record it for the grid. A gain below 1 makes the tip lag the
reference and cut the square's corners instead of overshooting them — the measured grid's
corner-cut lag (0.17 s against the twin's 0.05 s at the short boom) and its smaller
overshoot. It is the same for every condition, a property of the experiment, so it is
fitted like a plant parameter (``controller.feedforward``) and lives in the grid spec's
``[controller]`` table, which ``run-grid --spec``, ``compare-grid --spec`` and
``fit-plant --spec`` read.
"""

from __future__ import annotations

import copy

from ..errors import ConfigError
from ..physics.effects import Param

PREFIX = "controller."
# key → (parameter, plausible range, one line of physics)
PARAMS = {
    "controller.feedforward": (Param("feedforward", "1", 1.0, 0.0, 1.2, doc=""), (0.2, 1.0),
                               "gain on the reference velocity in the visual-servo law (paper eq. 13; the authors "
                               "used 0.25 in their 25ff log): below 1 the tip lags and cuts corners"),
    "controller.kp_task": (Param("kp_task", "1/s", 0.5, 0.05, 3.0, doc=""), (0.2, 2.0),
                           "proportional gain on the camera's tip error (paper eq. 13)"),
}


def is_controller(key: str) -> bool:
    return key.startswith(PREFIX)


def param(key: str) -> Param:
    if key not in PARAMS:
        raise ConfigError(f"controller parameter '{key}' cannot be fitted (fittable: {', '.join(PARAMS)})")
    return PARAMS[key][0]


def load_spec(spec):
    from ..experiments.grid import GridSpec
    from .gridcompare import DEFAULT_GRID

    if spec is None:
        return GridSpec.load(DEFAULT_GRID)
    return spec if isinstance(spec, GridSpec) else GridSpec.load(spec)


def current(spec, key: str, truth=None) -> float:
    """The value ``spec``'s [controller] table gives ``key``, else the truth's [experiment] controller
    (the setting it was fitted with), else the controller's default (the parameter's default:
    ``ControlGains``' own, tested)."""
    name = key[len(PREFIX):]
    p = param(key)
    table = {**(getattr(truth, "controller", None) or {}), **(load_spec(spec).controller or {})}
    return float(table.get(name, p.default))


def spec_with(spec, values: dict):
    """``spec`` (a GridSpec, a file or None: the default grid) with the controller values set."""
    from ..experiments.grid import GridSpec

    ctl = {k[len(PREFIX):]: float(v) for k, v in values.items() if is_controller(k)}
    gs = load_spec(spec)
    if not ctl:
        return gs
    raw = copy.deepcopy(gs.raw)
    table = raw.get("controller") or {}
    table.update(ctl)
    raw["controller"] = table
    return GridSpec.from_dict(raw, gs.source)


def plausibility_warnings(values: dict) -> list[str]:
    out = []
    for key, v in values.items():
        if is_controller(key):
            p, (lo, hi), _ = PARAMS[key]
            if not lo <= v <= hi:
                out.append(f"{key} = {v:.4g} {p.unit} is outside its plausible range [{lo:g}, {hi:g}]")
    return out
