"""The simulator's truth: boom models (what the plant really does) and plant parameters.

A truth file has the calibration schema (``[static]``, ``[vibration]``, see
``longreach.physics.model``) plus a ``[plant]`` table of ``PlantParams`` fields.
Tables or fields a file leaves out take the defaults of ``giraf_truth.toml`` beside
this module (the paper's robot); a truth file with only ``[static]`` therefore still
vibrates, blossoms and has a camera. ``[plant]`` keys that are not fields are an error
naming the key, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from ...errors import ConfigError
from ...resources import resolve
from ...io.schema import load_checked
from ...physics.model import BoomModel, load_model_file

DEFAULT_TRUTH_FILE = Path(__file__).resolve().parent / "giraf_truth.toml"


@dataclass(frozen=True)
class PlantParams:
    """Everything about the simulated plant that is not a boom model (SI, see giraf_truth.toml)."""

    substep_hz: float = 600.0
    servo_tau_s: tuple = (0.05, 0.05, 0.04, 0.03, 0.03, 0.03)
    zeta_length_m: tuple = (0.05, 0.5, 1.0, 1.7)
    zeta: tuple = (0.08, 0.07, 0.06, 0.05)
    zeta_ref_pitch_rad: float = 0.0  # the pitch the zeta table was measured at (the damping loss is relative to it)
    participation: float = 1.0
    destab_stiffness: float = 3.0
    destab_damping: float = 0.3
    disturbance_m_s2: float = 0.35
    disturbance_vertical_gain: float = 1.0
    disturbance_speed_gain: float = 0.0
    blossom_beta: float = 0.5
    blossom_slack_m: float = 0.11
    blossom_tau_s: float = 0.1
    blossom_slack0: float = 1.0
    blossom_length_exp: float = 0.0
    blossom_shape: float = 1.0   # slack take-up exponent n (1: Duhem; < 1: a sharper play)
    blossom_gain: float = 1.0    # boom travel per spool travel beyond the slack (effective/nominal radius)
    blossom_slip: float = 0.0    # share of each extension lost for good (the creep)
    blossom_slack_exp: float = 0.0  # slack half-width σ_h·(L/1.3 m)^exp (more room as the coil shrinks)
    wheel_resolution_m: float = 1e-4
    wheel_velocity_tau_s: float = 0.03
    camera_rate_hz: float = 30.0
    camera_latency_s: float = 0.07
    camera_fov_deg: float = 70.0
    camera_position_noise_m: tuple = (4e-4, 4e-4, 1.5e-3)
    camera_rotation_noise_rad: float = 0.004
    camera_occlusion_p: float = 0.05
    camera_recovery_p: float = 0.5
    tag_layout_m: tuple = ((-0.09, -0.09), (0.09, -0.09), (0.09, 0.09), (-0.09, 0.09))
    tag_placement_m: float = 3e-4
    mocap_rate_hz: float = 120.0
    mocap_noise_m: float = 2e-4
    # dynamic effects that are absent by default (drivers/sim/dynamics.py names them)
    shoulder_compliance_rad_Nm: float = 0.0
    shoulder_zeta: float = 0.1
    pitch_play_rad: float = 0.0
    play_preload: float = 0.0
    zeta_length_exp: float = 0.0
    yaw_compliance_rad_Nm: float = 0.0
    yaw_zeta: float = 0.1
    yaw_play_rad: float = 0.0
    lateral_compliance_rad_Nm: float = 0.0  # the boom's root across the pitch plane (no servo holds it)
    lateral_zeta: float = 0.06
    lateral_coupling: float = 0.0  # share of the in-plane forcing the skewed slit tube puts across the plane

    def updated(self, where: str = "plant options", **changes) -> "PlantParams":
        names = {f.name: f for f in fields(self)}
        clean = {}
        for key, value in changes.items():
            if key not in names:
                from ...io.schema import nearest

                raise ConfigError(f"{where}: unknown plant parameter '{key}'{nearest(key, names)} "
                                  f"(known: {', '.join(sorted(names))})")
            default = getattr(self, key)
            try:
                if isinstance(default, tuple):
                    value = tuple(tuple(float(x) for x in v) if isinstance(v, (list, tuple)) else float(v)
                                  for v in value)
                else:
                    value = float(value)
            except (TypeError, ValueError):
                raise ConfigError(f"{where}: plant parameter '{key}' = {value!r} is not a number "
                                  f"(or list of numbers)") from None
            flat = [x for v in value for x in (v if isinstance(v, tuple) else (v,))] if isinstance(value, tuple) \
                else [value]
            if not all(np.isfinite(x) for x in flat):
                raise ConfigError(f"{where}: plant parameter '{key}' = {value!r} must be finite")
            clean[key] = value
        new = replace(self, **clean)
        new.check(where)
        return new

    def check(self, where: str = "plant") -> None:
        if len(self.zeta) != len(self.zeta_length_m) or len(self.zeta) < 1:
            raise ConfigError(f"{where}: zeta and zeta_length_m must have the same (non-zero) length")
        if np.any(np.diff(self.zeta_length_m) <= 0):
            raise ConfigError(f"{where}: zeta_length_m must increase")
        for name in ("substep_hz", "camera_rate_hz", "mocap_rate_hz", "blossom_tau_s", "wheel_velocity_tau_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{where}: {name} must be > 0")
        if not 0 <= self.blossom_beta < 1:
            raise ConfigError(f"{where}: blossom_beta must be in [0, 1) (the spool's share lost to slack)")
        if not self.blossom_slack_m > 0:
            raise ConfigError(f"{where}: blossom_slack_m must be > 0 (use blossom_beta = 0 for no blossoming)")
        if not (self.blossom_shape > 0 and self.blossom_gain > 0 and 0 <= self.blossom_slip < 1):
            raise ConfigError(f"{where}: blossom_shape and blossom_gain must be > 0, blossom_slip in [0, 1)")
        if len(self.servo_tau_s) < 1 or min(self.servo_tau_s) < 0:
            raise ConfigError(f"{where}: servo_tau_s must be a list of lags >= 0, one per joint")
        if min(self.shoulder_compliance_rad_Nm, self.pitch_play_rad, self.shoulder_zeta, self.yaw_compliance_rad_Nm,
               self.yaw_zeta, self.yaw_play_rad, self.lateral_compliance_rad_Nm, self.lateral_zeta) < 0 or \
                not -1 <= self.lateral_coupling <= 1 or \
                not 0 <= self.play_preload <= 1:
            raise ConfigError(f"{where}: shoulder, yaw and lateral compliances and zetas and pitch_play_rad must be "
                              ">= 0, play_preload in [0, 1], lateral_coupling in [-1, 1]")
        if not 0.0 <= self.zeta_ref_pitch_rad < 1.5:
            raise ConfigError(f"{where}: zeta_ref_pitch_rad must be in [0, 1.5) rad (the pitch the zeta table "
                              "was measured at)")
        if self.camera_latency_s < 0:
            raise ConfigError(f"{where}: camera_latency_s must be >= 0")
        if not (0 <= self.camera_occlusion_p <= 1 and 0 <= self.camera_recovery_p <= 1):
            raise ConfigError(f"{where}: camera_occlusion_p and camera_recovery_p are probabilities in [0, 1]")
        if any(len(t) != 2 for t in self.tag_layout_m) or not self.tag_layout_m:
            raise ConfigError(f"{where}: tag_layout_m must be a list of [x, y] tag centres on the board")


@dataclass
class Truth:
    """What the simulated robot really is: static + vibration boom models and plant parameters."""

    static: BoomModel
    vibration: BoomModel
    plant: PlantParams = field(default_factory=PlantParams)
    source: str = ""
    user_effects: tuple = ()  # ((plant effect name, {param: value}), …) from [plant.effects] (dynamics.py)
    # the experiment the truth was fitted on: [experiment] controller = {feedforward = …} (ControlGains
    # fields), used by every grid it runs unless the grid spec's [controller] sets the same key
    experiment: dict = field(default_factory=dict)

    @property
    def controller(self) -> dict:
        return dict(self.experiment.get("controller", {}))

    @property
    def boards(self) -> dict:
        """{pitch_deg: [wrist deg ×3]}: the boards of the grid the truth was fitted on (may be empty)."""
        return dict(self.experiment.get("boards", {}))

    @property
    def laps(self) -> int | None:
        """Continuous laps per run of the grid the truth was fitted on (the authors' files: 5), or None."""
        return self.experiment.get("laps")

    @property
    def drive_speeds(self) -> tuple | None:
        """(commanded mm/s, {pitch_deg: the speeds the robot's laps really ran}) of the grid the truth was
        fitted on (``[experiment.drive_speed_mm_s]``, measured from the laps), or None."""
        t = self.experiment.get("drive_speed_mm_s")
        return None if not t else (list(t["commanded"]), {p: list(v) for p, v in t["pitch"].items()})

    @property
    def log_ratio_rms(self) -> float | None:
        """The fitted twin's log(predicted/measured) RMS on its grid: how far its errors are to be trusted."""
        return self.experiment.get("log_ratio_rms")

    def with_plant(self, **changes) -> "Truth":
        return replace(self, plant=self.plant.updated(**changes))

    def rigid(self) -> "Truth":
        """The same plant with a rigid boom: no deflection, no vibration, no blossoming."""
        static = BoomModel(kind="static", params={"gravity_bending": {"EI": 1e12}}, rho=self.static.rho,
                           end_mass=self.static.end_mass, g=self.static.g)
        vib = BoomModel(kind="vibration", params={"cantilever": {"EI": 1e12}}, rho=self.vibration.rho,
                        end_mass=self.vibration.end_mass, g=self.vibration.g)
        return replace(self, static=static, vibration=vib,
                       plant=self.plant.updated(blossom_beta=0.0, blossom_tau_s=1e-4, blossom_gain=1.0,
                                                   blossom_slip=0.0, disturbance_m_s2=0.0,
                                                   destab_stiffness=0.0))

    def with_design(self, g_m_s2: float | None = None, end_mass_kg: float | None = None,
                    EI_scale: float | None = None) -> "Truth":
        """A design variant (another gravity, end mass or boom stiffness) of both boom models."""
        return replace(self, static=scale_model(self.static, g_m_s2, end_mass_kg, EI_scale),
                       vibration=scale_model(self.vibration, g_m_s2, end_mass_kg, EI_scale))


def scale_model(model: BoomModel, g_m_s2=None, end_mass_kg=None, EI_scale=None) -> BoomModel:
    new = model.copy()
    if g_m_s2 is not None:
        new.g = float(g_m_s2)
    if end_mass_kg is not None:
        new.end_mass = float(end_mass_kg)
    if EI_scale is not None:
        new.set(new.base, "EI", new.EI * float(EI_scale))
    return new


def load_truth(source: "str | os.PathLike | Truth | BoomModel | None" = None) -> Truth:
    """A ``Truth`` from a truth file (missing tables → the defaults), a static BoomModel, or None."""
    if isinstance(source, Truth):
        return source
    default = _load_file(DEFAULT_TRUTH_FILE, None)
    if source is None:
        return default
    if isinstance(source, BoomModel):
        if source.kind == "static":
            return replace(default, static=source, source="BoomModel")
        return replace(default, vibration=source, source="BoomModel")
    return _load_file(resolve(Path(source), "experiments"), default)  # a bare name may be shipped


def _load_file(path: Path, default: Truth | None) -> Truth:
    if not Path(path).is_file():
        raise ConfigError(f"{path}: truth file not found (a calibration-schema TOML with [static]/[vibration]/[plant])")
    raw = load_checked(path, "model")
    models = load_model_file(path) if ("static" in raw or "vibration" in raw) else {"static": None, "vibration": None}
    plant_table = raw.get("plant", {})
    if not isinstance(plant_table, dict):
        raise ConfigError(f"{path}: [plant] must be a table")
    base_plant = default.plant if default is not None else PlantParams()
    plant_table = dict(plant_table)
    effects = plant_table.pop("effects", {})
    plant = base_plant.updated(where=f"{path} [plant]", **plant_table)
    user = ()
    if effects:
        from .dynamics import apply_effects

        plant, user = apply_effects(plant, effects, where=f"{path} [plant.effects]")
    static = models["static"] or (default.static if default else None)
    vibration = models["vibration"] or (default.vibration if default else None)
    if static is None or vibration is None:
        raise ConfigError(f"{path}: the default truth needs both [static] and [vibration]")
    return Truth(static=static, vibration=vibration, plant=plant, source=str(path), user_effects=user,
                 experiment=_experiment(raw.get("experiment", {}), path))


def _experiment(table, path) -> dict:
    """A truth's [experiment]: ``controller`` (a table of numbers, checked as ControlGains fields where
    the grid runner builds its gains) and ``boards`` (pitch in degrees → the wrist with which the
    simulator faces that pitch's board, three numbers: how the fitted grid's boards lay), ``laps``,
    ``log_ratio_rms`` and ``drive_speed_mm_s`` (the speeds its laps ran: ``_drive_speeds``)."""
    if not isinstance(table, dict) or set(table) - {"controller", "boards", "laps", "log_ratio_rms",
                                                          "drive_speed_mm_s"}:
        raise ConfigError(f"{path}: [experiment] may only hold a controller table (the grid spec's "
                          "[controller] settings the truth was fitted with), a boards table, laps, log_ratio_rms and "
                          "a drive_speed_mm_s table")
    ctl = table.get("controller", {})
    if not isinstance(ctl, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                            for v in ctl.values()):
        raise ConfigError(f"{path}: [experiment] controller must be a table of numbers (e.g. feedforward = 0.78)")
    boards = table.get("boards", {})
    out = {"controller": {k: float(v) for k, v in ctl.items()}} if ctl else {}
    laps, rms = table.get("laps"), table.get("log_ratio_rms")
    if laps is not None:
        if isinstance(laps, bool) or not isinstance(laps, int) or not 1 <= laps <= 100:
            raise ConfigError(f"{path}: [experiment] laps must be a whole number of laps in 1…100 (got {laps!r})")
        out["laps"] = int(laps)
    if rms is not None:
        if isinstance(rms, bool) or not isinstance(rms, (int, float)) or not 0 <= rms < 10:
            raise ConfigError(f"{path}: [experiment] log_ratio_rms must be a number in [0, 10) (got {rms!r})")
        out["log_ratio_rms"] = float(rms)
    if "drive_speed_mm_s" in table:
        out["drive_speed_mm_s"] = _drive_speeds(table["drive_speed_mm_s"], path)
    if boards:
        try:
            out["boards"] = {float(k): [float(x) for x in v] for k, v in boards.items()}
            ok = all(len(v) == 3 and all(math.isfinite(x) for x in v) for v in out["boards"].values())
        except (TypeError, ValueError, AttributeError):
            ok = False
        if not ok:
            raise ConfigError(f"{path}: [experiment] boards must map a pitch in degrees to three wrist angles "
                              '(e.g. "0" = [0, -90, 0])')
    return out


def _drive_speeds(t, path) -> dict:
    """``[experiment.drive_speed_mm_s]``: ``commanded = [mm/s, …]`` (increasing) and, per pitch in degrees,
    the speeds the robot's laps really ran at them (as many, positive, increasing)."""
    msg = (f"{path}: [experiment] drive_speed_mm_s must hold commanded = [increasing mm/s …] and, per pitch in "
           'degrees, the speeds the laps ran at them (e.g. "90" = [18.3, 36.2, …], as many, increasing, > 0)')
    if not isinstance(t, dict) or "commanded" not in t or len(t) < 2:
        raise ConfigError(msg)

    def speeds(v):
        if isinstance(v, (str, bytes, dict)) or not hasattr(v, "__len__"):
            raise ValueError
        v = [float(x) for x in v]
        if not all(math.isfinite(x) and x > 0 for x in v) or any(b <= a for a, b in zip(v, v[1:])):
            raise ValueError
        return v
    try:
        commanded = speeds(t["commanded"])
        pitch = {float(k): speeds(v) for k, v in t.items() if k != "commanded"}
    except (TypeError, ValueError):
        raise ConfigError(msg) from None
    if not commanded or any(len(v) != len(commanded) for v in pitch.values()) or \
            not all(math.isfinite(k) for k in pitch):
        raise ConfigError(msg)
    return {"commanded": commanded, "pitch": pitch}


def driven_speed(drive: tuple | None, pitch_deg: float, speed_mm_s: float) -> float:
    """The speed the robot's lap runs at when ``speed_mm_s`` is commanded at ``pitch_deg``, from a truth's
    ``drive_speeds`` (None: the commanded speed): the measured ratio driven/commanded, linear in the
    commanded speed and in pitch between the tabulated ones, held beyond them."""
    if not drive:
        return float(speed_mm_s)
    commanded, table = drive
    pitches = sorted(table)
    ratios = [float(np.interp(speed_mm_s, commanded, np.asarray(table[p]) / np.asarray(commanded))) for p in pitches]
    return float(speed_mm_s) * float(np.interp(pitch_deg, pitches, ratios))
