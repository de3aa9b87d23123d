"""The ``[hardware]`` table of the robot file, parsed and checked once.

Layout (see ``calibrations/giraf.toml`` for the paper's robot)::

    [hardware]
    period_s = 0.01              # the 100 Hz loop
    start_d3_m = 0.39            # boom coordinate at power-up (the spool and wheel counts are relative)
    torque_policy = "off"        # wrist servos after a fault / at shutdown: "off" or "hold"
    stop_hold_s = 0.1            # zero velocity held this long before motor mode is left on a fault
    max_lead_rad = 0.2           # position target may lead the measured joint by at most this

    [hardware.can]               # python-can: any interface (socketcan, pcan, slcan, virtual …)
    interface = "socketcan"
    channel = "can0"
    bitrate = 1000000
    protocol = "legacy"          # or "v3" (extended IDs (8 << 8) | id)
    timeout_ms = 20
    [hardware.can.models."AK70-10"]  # overrides fields of the manufacturer's table (cubemars.py,
    v_max_rad_s = 50.0             # source cited there) or adds a model: v_max_rad_s, t_max_nm,
    t_max_nm = 25.0                # p_max_rad, kp_max, kd_max, temperature ("uint8" | "int8")

    [hardware.joints.theta1]     # one table per joint of [kinematics] joints
    device = "ak"                # "ak" or "dynamixel"
    id = 1
    model = "AK70-10"
    mode = "position"            # position-based velocity control (paper eq. 2); "velocity" for the spool
    kp = 40.0
    kd = 1.5
    sign = 1.0
    ratio = 1.0                  # motor rad per joint unit
    offset = 0.0                 # joint value (deg / m) when the motor reads zero
    m_per_rad = 0.02             # velocity-mode (spool) joints: boom metres per motor radian

    [hardware.dynamixel]
    port = "/dev/ttyUSB0"
    baudrate = 57600
    retries = 3
    gripper_id = 14              # optional
    timeout_ms = 0               # a status may take at least this long (0: the SDK's ~36 ms)

    [hardware.encoder_wheel]
    id = 10
    m_per_rev = 0.1725
    sign = 1.0

    [hardware.camera]
    source = 0                   # cv2.VideoCapture index or device; an image folder / glob; "none"
    intrinsics = "calibrations/camera.toml"   # the file `calibrate-camera --save` wrote: K, dist,
                                 # image size (or K = [[…]] and dist = […] given here instead)
    [hardware.camera.detector]   # cv2.aruco.DetectorParameters fields, e.g. aprilTagQuadDecimate = 2.0

    [hardware.camera] (board, frames, filter) / [hardware.mocap] / [hardware.safety]: see
    apriltag.py, mocap.py, safety.py.

A relative ``intrinsics`` path is looked up beside the robot file, then in the folder
above it (the project root, for a robot file in ``calibrations/``), then from the
working directory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import ConfigError
from .cubemars import DEFAULT_MODELS, PROTOCOLS, AKModel, models_with


@dataclass
class JointMap:
    name: str
    index: int
    device: str  # "ak" | "dynamixel"
    id: int
    prismatic: bool
    model: str = ""
    mode: str = "position"
    kp: float = 0.0
    kd: float = 0.0
    sign: float = 1.0
    ratio: float = 1.0
    offset: float = 0.0  # SI (rad / m)
    m_per_rad: float = 0.0
    zero_ticks: int = 2048


@dataclass
class CanConfig:
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 1_000_000
    protocol: str = "legacy"
    timeout_s: float = 0.02
    models: dict[str, AKModel] = field(default_factory=lambda: dict(DEFAULT_MODELS))


@dataclass
class DxlConfig:
    port: str = "/dev/ttyUSB0"
    baudrate: int = 57600
    retries: int = 3
    gripper_id: int | None = None
    profile_velocity: int = 0
    timeout_ms: float = 0.0  # a status may take at least this long (0: the SDK's rule, ~36 ms)


@dataclass
class WheelConfig:
    id: int | None = 10
    m_per_rev: float = 0.1725
    sign: float = 1.0


@dataclass
class CameraConfig:
    source: object = None  # index, device path, image folder/glob, or None = no camera
    width: int = 0
    height: int = 0
    K: np.ndarray | None = None
    dist: np.ndarray | None = None
    rms_px: float = float("nan")
    tags: list = field(default_factory=list)
    T_ee_cam: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_task_board: np.ndarray = field(default_factory=lambda: np.eye(4))
    required: bool = False
    lost_timeout_s: float = 0.5
    dictionary: str = "DICT_APRILTAG_36h11"
    intrinsics: str = ""  # the calibration file K/dist came from ('' = given in the robot file)
    detector: dict = field(default_factory=dict)  # cv2.aruco.DetectorParameters overrides


@dataclass
class HardwareConfig:
    period_s: float
    joints: list[JointMap]
    can: CanConfig
    dynamixel: DxlConfig
    wheel: WheelConfig
    camera: CameraConfig
    mocap: dict
    safety: dict
    start_d3_m: float = 0.39
    torque_policy: str = "off"
    stop_hold_s: float = 0.1
    max_lead_rad: float = 0.2
    where: str = ""

    @property
    def ak_joints(self) -> list[JointMap]:
        return [j for j in self.joints if j.device == "ak"]

    @property
    def dxl_joints(self) -> list[JointMap]:
        return [j for j in self.joints if j.device == "dynamixel"]

    @property
    def dxl_ids(self) -> list[int]:
        ids = [j.id for j in self.dxl_joints]
        if self.dynamixel.gripper_id is not None:
            ids.append(self.dynamixel.gripper_id)
        if self.wheel.id is not None:
            ids.append(self.wheel.id)
        return ids


def _f(t: dict, key: str, default, where: str, cast=float):
    try:
        return cast(t.get(key, default))
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: '{key}' must be a {cast.__name__}, got {t.get(key)!r}") from None


def parse_hardware(robot, table: dict | None = None, **overrides) -> HardwareConfig:
    """``[hardware]`` of ``robot``'s file (or ``table``), with command-line ``overrides``.

    Overrides: ``can_interface``, ``can_channel``, ``can_protocol``, ``serial_port``,
    ``baudrate``, ``camera``, ``period_s``, ``start_d3_m``, ``mocap_server``, ``watchdog_periods``.
    """
    hw = dict(robot.extra.get("hardware", {}) if table is None else table)
    src = robot.source or "robot description"
    where = f"{src} [hardware]"
    if not hw:
        raise ConfigError(f"{src}: no [hardware] table; the hardware backend needs the robot's devices "
                          f"(see calibrations/giraf.toml)")
    can = _parse_can(dict(hw.get("can", {})), where, overrides)
    joints = _parse_joints(robot, hw.get("joints", {}), where, can.models)
    dxl, wheel = _parse_dynamixel(hw, where, overrides)
    camera = parse_camera(dict(hw.get("camera", {})), f"{where}.camera", overrides.get("camera", "config"),
                          base_dir=None if not robot.source else Path(robot.source).resolve().parent)
    mocap = dict(hw.get("mocap", {}))
    if overrides.get("mocap_server") is not None:
        mocap["server"] = overrides["mocap_server"]
    policy = str(hw.get("torque_policy", "off"))
    if policy not in ("off", "hold"):
        raise ConfigError(f"{where}: torque_policy must be 'off' or 'hold', got {policy!r}")
    period = float(overrides.get("period_s") or hw.get("period_s", 0.01))
    if period <= 0:
        raise ConfigError(f"{where}: period_s must be positive")
    start = overrides.get("start_d3_m")
    safety = dict(hw.get("safety", {}))
    if overrides.get("watchdog_periods") is not None:
        safety["watchdog_periods"] = float(overrides["watchdog_periods"])
    return HardwareConfig(period_s=period, joints=joints, can=can, dynamixel=dxl, wheel=wheel, camera=camera,
                          mocap=mocap, safety=safety,
                          start_d3_m=float(start if start is not None else hw.get("start_d3_m", 0.39)),
                          torque_policy=policy, stop_hold_s=_f(hw, "stop_hold_s", 0.1, where),
                          max_lead_rad=_f(hw, "max_lead_rad", 0.2, where), where=where)


def _parse_can(can_t: dict, where: str, overrides: dict) -> CanConfig:
    """``[hardware.can]``: the bus, the protocol, the motor models (the manufacturer's table,
    the file's overrides on top)."""
    models = models_with(can_t.get("models", {}))
    can = CanConfig(interface=str(overrides.get("can_interface") or can_t.get("interface", "socketcan")),
                    channel=str(overrides.get("can_channel") or can_t.get("channel", "can0")),
                    bitrate=_f(can_t, "bitrate", 1_000_000, where, int),
                    protocol=str(overrides.get("can_protocol") or can_t.get("protocol", "legacy")),
                    timeout_s=_f(can_t, "timeout_ms", 20, where) / 1e3, models=models)
    if can.protocol not in PROTOCOLS:
        raise ConfigError(f"{where}.can: protocol '{can.protocol}' must be one of {', '.join(PROTOCOLS)}")
    return can


def _parse_joints(robot, jt: dict, where: str, models: dict) -> list[JointMap]:
    """``[hardware.joints.<name>]`` for every joint of the robot, in its order."""
    joints = []
    for i, name in enumerate(robot.joint_names):
        if name not in jt:
            raise ConfigError(f"{where}.joints: no entry for joint '{name}' (every joint needs a device)")
        t = jt[name]
        w = f"{where}.joints.{name}"
        pris = bool(robot.prismatic[i])
        unit = 1.0 if pris else math.pi / 180
        dev = str(t.get("device", ""))
        if dev not in ("ak", "dynamixel"):
            raise ConfigError(f"{w}: device must be 'ak' or 'dynamixel', got {dev!r}")
        j = JointMap(name=name, index=i, device=dev, id=_f(t, "id", -1, w, int), prismatic=pris,
                     model=str(t.get("model", "")), mode=str(t.get("mode", "position")),
                     kp=_f(t, "kp", 0.0, w), kd=_f(t, "kd", 0.0, w), sign=_f(t, "sign", 1.0, w),
                     ratio=_f(t, "ratio", 1.0, w), offset=_f(t, "offset", 0.0, w) * unit,
                     m_per_rad=_f(t, "m_per_rad", 0.0, w), zero_ticks=_f(t, "zero_ticks", 2048, w, int))
        if j.id < 0:
            raise ConfigError(f"{w}: needs an 'id'")
        if dev == "ak":
            _check_ak_joint(robot, j, w, models)
        joints.append(j)
    ids = [j.id for j in joints if j.device == "ak"]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{where}.joints: AK motor IDs must be distinct, got {ids}")
    return joints


def _check_ak_joint(robot, j: JointMap, w: str, models: dict) -> None:
    """An AK joint's model, mode and gains fit the motor (its MIT ranges) and the joint's travel."""
    i, pris = j.index, j.prismatic
    if j.model not in models:
        raise ConfigError(f"{w}: unknown motor model '{j.model}' (known: {', '.join(models)}; "
                          f"add one under [hardware.can.models])")
    m = models[j.model]
    if j.mode not in ("position", "velocity"):
        raise ConfigError(f"{w}: mode must be 'position' or 'velocity'")
    if not (0 <= j.kp <= m.kp_max and 0 <= j.kd <= m.kd_max):
        raise ConfigError(f"{w}: kp/kd must be within 0–{m.kp_max:g} / 0–{m.kd_max:g} for {m.name}")
    if j.mode == "position":
        span = max(abs(robot.lower[i] - j.offset), abs(robot.upper[i] - j.offset)) * abs(j.ratio)
        if span > m.p_max:
            raise ConfigError(f"{w}: the joint range needs ±{span:.3g} rad of motor travel, more than "
                              f"the MIT position range ±{m.p_max:g} rad; use mode = \"velocity\"")
        if j.kp <= 0:
            raise ConfigError(f"{w}: position mode needs kp > 0")
    elif j.m_per_rad <= 0 and pris:
        raise ConfigError(f"{w}: a velocity-mode boom joint needs m_per_rad > 0 (boom metres per motor rad)")
    elif j.kd <= 0:
        raise ConfigError(f"{w}: velocity mode needs kd > 0")


def _parse_dynamixel(hw: dict, where: str, overrides: dict) -> tuple[DxlConfig, WheelConfig]:
    """``[hardware.dynamixel]`` (the bus) and ``[hardware.encoder_wheel]``."""
    dt = dict(hw.get("dynamixel", {}))
    dxl = DxlConfig(port=str(overrides.get("serial_port") or dt.get("port", "/dev/ttyUSB0")),
                    baudrate=int(overrides.get("baudrate") or dt.get("baudrate", 57600)),
                    retries=_f(dt, "retries", 3, where, int),
                    gripper_id=None if dt.get("gripper_id") is None else int(dt["gripper_id"]),
                    profile_velocity=_f(dt, "profile_velocity", 0, where, int),
                    timeout_ms=_f(dt, "timeout_ms", 0.0, where))
    wt = dict(hw.get("encoder_wheel", {}))
    wheel = WheelConfig(id=None if wt.get("id", 10) is None else int(wt.get("id", 10)),
                        m_per_rev=_f(wt, "m_per_rev", 0.1725, where), sign=_f(wt, "sign", 1.0, where))
    if wheel.m_per_rev <= 0:
        raise ConfigError(f"{where}.encoder_wheel: m_per_rev must be positive")
    return dxl, wheel


def _intrinsics_path(name: str, where: str, base_dir: Path | None) -> Path:
    p = Path(name).expanduser()
    if p.is_absolute():
        tried = [p]
    else:
        tried = ([base_dir / p, base_dir.parent / p] if base_dir is not None else []) + [Path.cwd() / p]
    for c in tried:
        if c.is_file():
            return c
    raise ConfigError(f"{where}: intrinsics file '{name}' not found (looked in {', '.join(str(c) for c in tried)}); "
                      f"write it with `longreach calibrate-camera IMAGES… --save {name}`")


def parse_camera(t: dict, where: str, source_override="config", base_dir: Path | None = None) -> CameraConfig:
    from ...kinematics.rotation import pose_from_xyz_rpy

    source = t.get("source") if source_override == "config" else source_override
    if isinstance(source, str) and source.strip().lower() in ("", "none", "off"):
        source = None
    if isinstance(source, str) and source.isdigit():
        source = int(source)
    K, dist, rms, width, height = t.get("K"), t.get("dist"), t.get("rms_px"), t.get("width"), t.get("height")
    intrinsics = ""
    if t.get("intrinsics"):
        from ...calibration.camera import load_camera_calibration

        if K is not None or dist is not None:
            raise ConfigError(f"{where}: give the intrinsics either as a file (intrinsics = ...) or as K/dist "
                              f"in the robot file, not both")
        path = _intrinsics_path(str(t["intrinsics"]), where, base_dir)
        cal = load_camera_calibration(path)
        intrinsics = str(path)
        K, dist = cal.K, cal.dist
        rms = cal.rms_px if rms is None else rms
        cw, ch = (int(v) for v in cal.image_size) if len(cal.image_size) == 2 else (0, 0)
        if cw and ch:
            if (width and int(width) != cw) or (height and int(height) != ch):
                raise ConfigError(f"{where}: {path} was calibrated at {cw}x{ch} but the camera is set to stream "
                                  f"{width}x{height}; calibrate at the streaming resolution")
            width, height = width or cw, height or ch
    detector = t.get("detector", {})
    if not isinstance(detector, dict):
        raise ConfigError(f"{where}: detector must be a table of cv2.aruco.DetectorParameters fields")
    cam = CameraConfig(source=source, width=int(width or 0), height=int(height or 0),
                       K=None if K is None else np.asarray(K, dtype=float),
                       dist=np.asarray([0, 0, 0, 0, 0] if dist is None else dist, dtype=float),
                       rms_px=float(float("nan") if rms is None else rms), tags=list(t.get("tags", [])),
                       T_ee_cam=pose_from_xyz_rpy(t.get("ee_from_camera_xyz_m", [0, 0, 0]),
                                                  t.get("ee_from_camera_rpy_deg", [0, 0, 0])),
                       T_task_board=pose_from_xyz_rpy(t.get("task_from_board_xyz_m", [0, 0, 0]),
                                                      t.get("task_from_board_rpy_deg", [0, 0, 0])),
                       required=bool(t.get("required", False)), lost_timeout_s=float(t.get("lost_timeout_s", 0.5)),
                       dictionary=str(t.get("dictionary", "DICT_APRILTAG_36h11")), intrinsics=intrinsics,
                       detector=dict(detector))
    if cam.K is not None and cam.K.shape != (3, 3):
        raise ConfigError(f"{where}: K must be 3x3")
    return cam
