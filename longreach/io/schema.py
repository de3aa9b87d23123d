"""The schema of every TOML file the toolkit reads, and one-line errors when a file breaks it.

One module so that a reader never checks a file its own way: ``load_checked(path, kind)``
reads the file (``load_toml``) and validates it against the schema of ``kind``; the
reader then parses the (now well-formed) dict as before. Kinds:

    robot     calibrations/giraf.toml: [robot] [kinematics] [limits] [boom] [hardware.*]
    model     a calibration or truth file: [static] [vibration] [plant] [fit]
    grid      a grid spec (experiments/grid_375.toml): [grid] [path] [trial] [controller] [run]
    mapping   an import-trials mapping (experiments/giraf_grid.toml)
    hooks     route's [[hook]] tables (experiments/hooks_paper.toml)
    speed_hooks  pick-speed's [[hooks]] tables
    design    a simulate design: [deflection] [vibration] [poses]
    camera    camera intrinsics written by calibrate-camera: [camera]
    run       a RUN's run.toml (run-grid; schema_run.py)

The schemas are pydantic models that forbid unknown keys, take TOML's types strictly (a
string where a number belongs is an error, an integer is a number) and refuse nan/inf.
A broken file gives one line (``ConfigError``)::

    FILE: [section] key: what is wrong (did you mean …?)

Tables whose fields are a dataclass elsewhere ([trial] ``TrialTiming``, [controller]
``ControlGains``, [plant] ``PlantParams``) are built from that dataclass, so a field added
there is accepted here without a second list.
"""

from __future__ import annotations

import dataclasses
import os
import typing
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import BaseModel, BeforeValidator, Field, ValidationError, create_model

from ..errors import ConfigError
from ..robot_defaults import default
from .schema_errors import describe_error, nearest
from .schema_types import (
    AnyFloat, Mat3, NonNeg, NonNegInt, Numbers, NumbersOrOne, PosInt, Positive, PositiveNumbers,
    PositiveOrOne, Vec3, _listify, _Table,
)
from .tomlio import load_toml





# ---- robot description ---------------------------------------------------------------

class RobotInfo(_Table):
    name: str = ""
    description: str = ""
    g_m_s2: NonNeg = default("g_m_s2")


class Kinematics(_Table):
    joints: list[str] = []
    types: list[Literal["R", "P", "r", "p"]]
    a_m: list[float]
    alpha_deg: list[float]
    d_m: list[float]
    theta_deg: list[float]
    offsets: list[float]
    boom_length_offset_m: NonNeg = 0.0


class Limits(_Table):
    lower: list[float]
    upper: list[float]
    velocity: list[Positive]


class Boom(_Table):
    rho_kg_m: Positive
    EI_Nm2: Positive
    end_mass_kg: NonNeg
    end_cap_mass_kg: NonNeg = 0.0


class AKModelTable(_Table):
    v_max_rad_s: Positive
    t_max_nm: Positive
    p_max_rad: Positive = 12.5
    kp_max: Positive = 500.0
    kd_max: Positive = 5.0


class CanTable(_Table):
    interface: str = "socketcan"
    channel: Union[str, int] = "can0"
    bitrate: PosInt = 1_000_000
    protocol: Literal["legacy", "v3"] = "legacy"
    timeout_ms: Positive = 20.0
    models: dict[str, AKModelTable] = {}


class JointTable(_Table):
    device: Literal["ak", "dynamixel"]
    id: NonNegInt
    model: str = ""
    mode: Literal["position", "velocity"] = "position"
    kp: NonNeg = 0.0
    kd: NonNeg = 0.0
    sign: float = 1.0
    ratio: float = 1.0
    offset: float = 0.0
    m_per_rad: NonNeg = 0.0
    zero_ticks: NonNegInt = 2048


class DynamixelTable(_Table):
    port: str = "/dev/ttyUSB0"
    baudrate: PosInt = 57600
    retries: NonNegInt = 3
    gripper_id: NonNegInt | None = None
    profile_velocity: NonNegInt = 0


class WheelTable(_Table):
    id: NonNegInt | None = 10
    m_per_rev: Positive = 0.1725
    sign: float = 1.0


class TagTable(_Table):
    id: NonNegInt
    size_mm: Positive | None = None
    size_m: Positive | None = None
    xyz_m: Vec3 = [0.0, 0.0, 0.0]
    rpy_deg: Vec3 = [0.0, 0.0, 0.0]


class CameraTable(_Table):
    source: Union[int, str] = 0
    width: NonNegInt = 0
    height: NonNegInt = 0
    K: Mat3 | None = None
    dist: list[float] | None = None
    rms_px: NonNeg | None = None
    intrinsics: str = ""
    ee_from_camera_xyz_m: Vec3 = [0.0, 0.0, 0.0]
    ee_from_camera_rpy_deg: Vec3 = [0.0, 0.0, 0.0]
    task_from_board_xyz_m: Vec3 = [0.0, 0.0, 0.0]
    task_from_board_rpy_deg: Vec3 = [0.0, 0.0, 0.0]
    required: bool = False
    lost_timeout_s: Positive = 0.5
    dictionary: str = "DICT_APRILTAG_36h11"
    tags: list[TagTable] = []
    detector: dict[str, Any] = {}


class MocapTable(_Table):
    server: str = ""
    local: str = "127.0.0.1"
    multicast: bool = True
    gripper_body: NonNegInt = 6
    table_body: NonNegInt = 10
    base_body: NonNegInt | None = None
    task_from_table_rows: Mat3 | None = None
    task_from_table_m: Vec3 | None = None
    base_from_body_rows: Mat3 | None = None
    base_from_body_m: Vec3 | None = None
    dropout_s: Positive = 0.25
    connect_timeout_s: Positive = 2.0


class SafetyTable(_Table):
    workspace_min_m: Vec3 | None = None
    workspace_max_m: Vec3 | None = None
    max_deflection_m: Positive | None = None
    watchdog_periods: Positive = 2.0


class HardwareTable(_Table):
    period_s: Positive = 0.01
    start_d3_m: float = 0.39
    torque_policy: Literal["off", "hold"] = "off"
    stop_hold_s: NonNeg = 0.1
    max_lead_rad: Positive = 0.2
    can: CanTable = CanTable()
    joints: dict[str, JointTable] = {}
    dynamixel: DynamixelTable = DynamixelTable()
    encoder_wheel: WheelTable = WheelTable()
    camera: CameraTable = CameraTable()
    mocap: MocapTable = MocapTable()
    safety: SafetyTable = SafetyTable()


class TaskTable(_Table):
    standoff_m: Positive = default("standoff_m")


class RobotFile(_Table):
    robot: RobotInfo = RobotInfo()
    kinematics: Kinematics
    limits: Limits
    boom: Boom
    task: TaskTable | None = None
    pitch_joint: NonNegInt | None = None
    hardware: HardwareTable | None = None
    camera: CameraIntrinsics | None = None  # calibrate-camera --save ROBOT.toml writes it here


# ---- calibration / truth ------------------------------------------------------------------

class ModelTable(_Table):
    base: str = ""
    rho_kg_m: Positive = default("rho_kg_m")
    end_mass_kg: NonNeg = default("end_mass_kg")
    g_m_s2: NonNeg = default("g_m_s2")
    effects_files: list[str] = []
    # ∞ is a stiffness fitted as a compliance of 0 (rigid); the effect's own bounds are checked
    # where the model is built (physics.model), which knows each parameter
    effects: dict[str, dict[str, AnyFloat]] = {}
    ci95: dict[str, list[AnyFloat]] = {}


def _dataclass_table(cls, name: str, number=float) -> type[_Table]:
    """A table schema from a dataclass's fields: bool stays bool, a tuple is a list of numbers
    (or of lists of numbers), anything else a (finite) number."""
    hints = typing.get_type_hints(cls)
    spec = {}
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else None
        hint = hints.get(f.name)
        if hint is bool or isinstance(default, bool):
            spec[f.name] = (bool, None)
        elif isinstance(default, tuple):
            nested = any(isinstance(v, tuple) for v in default)
            spec[f.name] = (list[list[float]] if nested else list[float], None)
        else:
            spec[f.name] = (number, None)
    return create_model(name, __base__=_Table, **spec)


def _plant_table():
    from ..drivers.sim.truth import PlantParams

    # [plant.effects.NAME] tables: the plant's named dynamic effects (drivers/sim/dynamics.py checks
    # names and parameters against its registry, which a user's --effects-file may extend)
    return create_model("PlantTable", __base__=_dataclass_table(PlantParams, "PlantParamsTable"),
                        effects=(dict[str, dict[str, Any]], {}))


def _model_file():
    return create_model("ModelFile", __base__=_Table, static=(Optional[ModelTable], None),
                        vibration=(Optional[ModelTable], None), plant=(Optional[_plant_table()], None),
                        fit=(dict[str, Any], {}), experiment=(dict[str, Any], {}))


# ---- grid spec ---------------------------------------------------------------------------

class GridAxes(_Table):
    name: str = ""
    pitch_deg: Numbers
    length_m: PositiveNumbers
    speed_mm_s: PositiveNumbers
    # 1e4 repetitions of one condition is already days of robot time; a typo (1e9) would hang
    repetitions: Annotated[int, Field(ge=1, le=10_000)] = 1
    g_m_s2: Annotated[list[NonNeg], BeforeValidator(_listify), Field(min_length=1)] | None = None
    end_mass_kg: Annotated[list[NonNeg], BeforeValidator(_listify), Field(min_length=1)] | None = None
    EI_scale: Annotated[PositiveOrOne, Field(min_length=1)] | None = None
    conditions: list[Annotated[list[float], Field(min_length=3, max_length=3)]] | None = None  # a design-grid plan


class PathTable(_Table):
    kind: Literal["square"] = "square"
    size_m: Positive = 0.1
    standoff_m: Positive = default("standoff_m")
    wrist_deg: Vec3 = [90.0, 120.0, 0.0]
    laps: Annotated[int, Field(ge=1, le=1000)] = 1


class RunTable(_Table):
    batch: PosInt = 75


def _grid_file():
    from ..control.task import ControlGains
    from ..control.trial import TrialTiming

    return create_model("GridFile", __base__=_Table, grid=(GridAxes, ...), path=(PathTable, PathTable()),
                        trial=(Optional[_dataclass_table(TrialTiming, "TrialTable", NonNeg)], None),
                        controller=(Optional[_dataclass_table(ControlGains, "ControllerTable", NonNeg)], None),
                        run=(RunTable, RunTable()))


# ---- import mapping ------------------------------------------------------------------------

class SquareReference(_Table):
    square_m: Positive
    center_m: Vec3
    plane: Literal["xy", "xz", "yz"] = "xy"
    n_points: Annotated[int, Field(ge=4)] = 200
    id: str = ""


Reference = Union[str, SquareReference]
Text = Union[str, int, float]  # a case matches a field's text; 0722 may be written as a number


class CaseTable(_Table):
    match: dict[str, Text] = {}
    pitch_deg: float | None = None
    length_m: Positive | None = None
    speed_mm_s: Positive | None = None
    reference: Reference | None = None
    task_rotation_deg: float | None = None   # the in-plane turn that puts the boom on task +x
    board_wrist_deg: Vec3 | None = None      # the wrist with which the simulator faces this board


class PatternTable(_Table):
    pattern: str
    pitch_deg: float | None = None
    length_m: Positive | None = None
    speed_mm_s: Positive | None = None
    reference: Reference | None = None
    cases: list[CaseTable] = []


class SpeedX(_Table):
    mm_s: dict[str, Positive] = {}
    mm_s_per_x: Positive | None = None


class TransformTable(_Table):
    rotation: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    translation_m: Vec3 = [0.0, 0.0, 0.0]


class NatnetTable(_Table):
    tool_id: NonNegInt | None = None
    frame_id: NonNegInt | None = None


class MotiveTable(_Table):
    tool: Union[str, int, None] = None
    frame: Union[str, int, None] = None


class SnapTable(_Table):
    pitch_deg: Numbers | None = None
    length_m: PositiveNumbers | None = None
    speed_mm_s: PositiveNumbers | None = None


class MappingFile(_Table):
    rate_hz: Positive = 120.0
    split_laps: bool = True
    strip_suffixes: list[str] = []
    backend: str = "import"
    speed_x: SpeedX = SpeedX()
    patterns: Annotated[list[PatternTable], BeforeValidator(lambda v: [v] if isinstance(v, dict) else v),
                        Field(min_length=1)]
    transform: TransformTable = TransformTable()
    natnet: NatnetTable = NatnetTable()
    motive: MotiveTable = MotiveTable()
    snap: SnapTable = SnapTable()


# ---- hooks, designs, camera -----------------------------------------------------------

class HookTable(_Table):
    name: Union[str, int] = ""
    position_m: Vec3 | None = None
    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None
    rpy_deg: Vec3 | None = None
    roll_deg: float | None = None
    pitch_deg_tag: float | None = None
    yaw_deg: float | None = None
    capture_radius_mm: Positive = 25.0
    clearance_mm: NonNeg = 40.0


class HooksFile(_Table):
    hook: Annotated[list[HookTable], Field(min_length=1)]


class SpeedHookTable(_Table):
    name: Union[str, int, None] = None
    hook: Union[str, int, None] = None
    pitch_deg: float
    length_m: Positive


class SpeedHooksFile(_Table):
    hooks: Annotated[list[SpeedHookTable], Field(min_length=1)]


class DeflectionDesignTable(_Table):
    lengths_m: PositiveOrOne | None = None
    loads_n: Annotated[list[NonNeg], BeforeValidator(_listify)] | None = None
    pitches_deg: NumbersOrOne | None = None
    repeats: PosInt = 1
    load_fractions: Annotated[list[NonNeg], BeforeValidator(_listify)] | None = None
    max_load_n: Annotated[list[Positive], BeforeValidator(_listify)] | None = None
    max_deflection_ratio: Annotated[list[Positive], BeforeValidator(_listify)] | None = None


class VibrationDesignTable(_Table):
    lengths_m: PositiveOrOne | None = None
    tip_mass_kg: Annotated[list[NonNeg], BeforeValidator(_listify)] | None = None
    repeats: PosInt = 3


class PoseDesignTable(_Table):
    pitches_deg: NumbersOrOne | None = None
    lengths_m: PositiveOrOne | None = None
    loads_n: Annotated[list[NonNeg], BeforeValidator(_listify)] | None = None
    wrists: PosInt = 3
    seed: int = 0
    yaw_deg: NumbersOrOne | None = None


class DesignFile(_Table):
    deflection: DeflectionDesignTable | None = None
    vibration: VibrationDesignTable | None = None
    poses: PoseDesignTable | None = None


class BoardTable(_Table):
    """How calibrate-camera got there (read back by people, not by the toolkit)."""

    inner_corners: Annotated[list[PosInt], Field(min_length=2, max_length=2)] | None = None
    square_mm: Positive | None = None
    views_used: NonNegInt | None = None
    views_rejected: list[str] = []


class CameraIntrinsics(_Table):
    K: Mat3
    dist: list[float] = [0.0, 0.0, 0.0, 0.0, 0.0]
    image_size: Annotated[list[NonNegInt], Field(min_length=2, max_length=2)] | None = None
    rms_px: NonNeg | None = None
    board: BoardTable | None = None


class CameraFile(_Table):
    camera: CameraIntrinsics


RobotFile.model_rebuild()  # its [camera] table is defined below it


_SCHEMAS = {
    "robot": lambda: RobotFile, "model": _model_file, "grid": _grid_file, "mapping": lambda: MappingFile,
    "hooks": lambda: HooksFile, "speed_hooks": lambda: SpeedHooksFile, "design": lambda: DesignFile,
    "camera": lambda: CameraFile, "run": lambda: _run_file(),
}
_CACHE: dict[str, type[BaseModel]] = {}


def _run_file():
    from .schema_run import run_file

    return run_file()


def schema(kind: str) -> type[BaseModel]:
    if kind not in _SCHEMAS:
        raise KeyError(f"no TOML schema '{kind}' (known: {', '.join(_SCHEMAS)})")
    if kind not in _CACHE:
        _CACHE[kind] = _SCHEMAS[kind]()
    return _CACHE[kind]


def validate(kind: str, data: dict, source: str | os.PathLike = "") -> dict:
    """Check ``data`` (a parsed TOML file) against the schema ``kind``; return it unchanged."""
    try:
        schema(kind).model_validate(data)
    except ValidationError as exc:
        raise ConfigError(describe_error(exc, data, schema(kind), str(source))) from None
    if kind == "robot":
        _check_robot(data, f"{source}: " if source else "")
    return data


def _check_robot(data: dict, where: str) -> None:
    """What one table cannot know: limits that enclose something, [hardware.joints] names
    the joints of [kinematics]."""
    joints = data["kinematics"].get("joints") or []
    lim = data["limits"]
    for i, (lo, hi) in enumerate(zip(lim["lower"], lim["upper"])):
        if not lo < hi:
            name = joints[i] if i < len(joints) else f"#{i + 1}"
            raise ConfigError(f"{where}[limits] lower/upper: joint {name} has lower {lo:g} ≥ upper {hi:g}")
    for name in (data.get("hardware") or {}).get("joints", {}):
        if joints and name not in joints:
            raise ConfigError(f"{where}[hardware.joints] {name}: not a joint of [kinematics] joints"
                              f"{nearest(name, joints)} (joints: {', '.join(joints)})")


def load_checked(path: str | os.PathLike, kind: str) -> dict:
    """``load_toml(path)`` validated against the schema ``kind`` (the parsed dict, unchanged)."""
    return validate(kind, load_toml(path), path)


__all__ = ["load_checked", "validate", "schema", "describe_error", "nearest"]
