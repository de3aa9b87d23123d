"""What a hardware run needs, checked one device at a time (``longreach doctor``).

Each check returns a ``Check`` (``ok`` / ``fail`` / ``skipped``) with what was found
and, on failure, what to do. Nothing here moves the robot: the CAN check opens the
bus (and, only with ``probe_motors``, enters and at once leaves motor mode on each
motor to see that it answers); the Dynamixel check pings; the camera check grabs one
frame; the mocap check connects and waits for one frame.
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from ...errors import HardwareError
from .config import HardwareConfig

log = logging.getLogger(__name__)


@dataclass
class Check:
    device: str
    status: str  # "ok" | "fail" | "skipped"
    detail: str
    fix: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def check_can(cfg: HardwareConfig, probe_motors: bool = False) -> Check:
    from .cubemars import AKBus, AKMotor

    can = cfg.can
    if not cfg.ak_joints:
        return Check("can", "skipped", "no AK motors in the robot file")
    where = f"{can.interface} channel {can.channel}"
    if can.interface == "socketcan" and sys.platform.startswith("linux"):
        dev = Path("/sys/class/net") / str(can.channel)
        if not dev.exists():
            return Check("can", "fail", f"no network interface '{can.channel}' (no CAN adapter found)",
                         f"plug in the CAN adapter; then `sudo ip link set {can.channel} up type can "
                         f"bitrate {can.bitrate}`")
        try:
            up = int((dev / "flags").read_text().strip(), 16) & 0x1
        except (OSError, ValueError):
            up = 1
        if not up:
            return Check("can", "fail", f"'{can.channel}' exists but is down",
                         f"`sudo ip link set {can.channel} up type can bitrate {can.bitrate}`")
    try:
        bus = AKBus.open(can.interface, can.channel, can.bitrate, can.timeout_s)
    except HardwareError as exc:
        return Check("can", "fail", str(exc), "check the interface name and driver (--can-interface, --can-channel)")
    try:
        if not probe_motors:
            return Check("can", "ok", f"{where} is open (motors not probed: --probe-motors)")
        found, silent = [], []
        for j in cfg.ak_joints:
            m = AKMotor(bus, j.id, cfg.can.models[j.model], can.protocol, j.name)
            try:
                r = m.enter_motor_mode()
                found.append(f"{j.name}=id {j.id} ({r.temperature_c} °C)")
            except HardwareError as exc:
                silent.append(f"{j.name}=id {j.id}: {exc}")
            finally:
                m.exit_motor_mode()
        if silent:
            return Check("can", "fail", f"{where}: not answering: {'; '.join(silent)}",
                         "check motor power, the CAN wiring and 120 Ω termination, the IDs and "
                         "the protocol setting (legacy / v3)")
        return Check("can", "ok", f"{where}: motors answering: {', '.join(found)}")
    finally:
        bus.shutdown()


def check_dynamixel(cfg: HardwareConfig) -> Check:
    from .dynamixel import DynamixelBus

    ids = cfg.dxl_ids
    if not ids:
        return Check("dynamixel", "skipped", "no Dynamixel servos in the robot file")
    port = cfg.dynamixel.port
    if not Path(port).exists() and not port.upper().startswith("COM"):
        return Check("dynamixel", "fail", f"serial port {port} does not exist (no U2D2 found)",
                     "plug in the U2D2, or give the port with --serial-port")
    bus = DynamixelBus(port, cfg.dynamixel.baudrate, retries=2)
    try:
        bus.open()
    except HardwareError as exc:
        return Check("dynamixel", "fail", str(exc), "check permissions (group dialout) and that no other "
                                                    "program holds the port")
    try:
        found, silent = [], []
        for i in ids:
            try:
                found.append(f"{i} (model {bus.ping(i)})")
            except HardwareError:
                silent.append(i)
        if silent:
            return Check("dynamixel", "fail",
                         f"{port} @ {cfg.dynamixel.baudrate} baud: servo ID {', '.join(map(str, silent))} not "
                         f"answering (answering: {', '.join(found) or 'none'})",
                         "check servo power and daisy chain, the IDs and the baud rate (Dynamixel Wizard)")
        return Check("dynamixel", "ok", f"{port} @ {cfg.dynamixel.baudrate} baud: IDs {', '.join(found)} answer")
    finally:
        bus.close()


def check_camera(cfg: HardwareConfig, source=None) -> Check:
    from .apriltag import TagDetector
    from .camera import open_source

    cam = cfg.camera
    src = cam.source if source is None else source
    if src is None:
        return Check("camera", "skipped", "no camera configured ([hardware.camera] source)")
    if isinstance(src, int) and sys.platform.startswith("linux") and not Path(f"/dev/video{src}").exists():
        return Check("camera", "fail", f"camera {src}: /dev/video{src} does not exist (no camera found)",
                     "plug in the camera, or give another index / device / image folder with --camera")
    try:
        cap = open_source(src, cam.width, cam.height)
    except HardwareError as exc:
        return Check("camera", "fail", str(exc), "check the camera index or device with --camera")
    label = "emulated camera" if hasattr(src, "read") else repr(src)
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            return Check("camera", "fail", f"camera {label} opened but gave no frame", "check the cable and driver")
        h, w = frame.shape[:2]
        notes = []
        if cam.K is None:
            notes.append("no intrinsics K in [hardware.camera] (run calibrate-camera)")
        elif cam.width and cam.height and (w, h) != (cam.width, cam.height):
            notes.append(f"frames are {w}x{h} but the intrinsics are for {cam.width}x{cam.height}")
        seen = sorted(TagDetector(cam.dictionary).detect(frame))
        board = {int(t["id"]) for t in cam.tags}
        tags = f"tags in view: {seen or 'none'}" + (f" (board: {sorted(board)})" if board else "")
        status = "fail" if notes else "ok"
        return Check("camera", status, f"{label}: {w}x{h} frame; {tags}" + ("; " + "; ".join(notes) if notes else ""),
                     "calibrate the camera at the resolution it streams" if notes else "")
    finally:
        try:
            cap.release()
        except Exception:
            pass


def check_mocap(cfg: HardwareConfig, client_factory=None) -> Check:
    from .mocap import MocapConfig, MocapStream

    mc = MocapConfig.from_table(cfg.mocap, cfg.where)
    if not mc.server and client_factory is None:
        return Check("mocap", "skipped", "no mocap server configured ([hardware.mocap] server; optional)")
    if not mc.server:
        mc.server = "emulated"
    t0 = time.monotonic()
    stream = MocapStream(mc, lambda: time.monotonic() - t0, client_factory, record=False)
    try:
        stream.start()
        deadline = time.monotonic() + mc.connect_timeout_s
        while stream.latest_t_s is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if stream.latest_t_s is None:
            return Check("mocap", "fail", f"{mc.server}: connected, but no frame with the gripper (body "
                                          f"{mc.gripper_body}) and table (body {mc.table_body})",
                         "check that Motive streams rigid bodies and the body IDs")
        return Check("mocap", "ok", f"{mc.server}: gripper at {[round(float(v), 4) for v in stream.latest_m]} m "
                                    f"in the task frame")
    except HardwareError as exc:
        return Check("mocap", "fail", str(exc), "install natnet and check Motive's streaming settings")
    finally:
        stream.stop()


def run_checks(robot, emulate: bool = False, probe_motors: bool = False, **overrides) -> list[Check]:
    """Every check against the robot file's devices, or against the emulators."""
    from ..registry import open_robot

    # one rendered frame: the emulated camera check runs the real detector on an image
    drv = open_robot("hardware", robot, emulate=emulate, emulate_camera="render",
                     **{k: v for k, v in overrides.items() if v is not None})
    try:
        factory = None
        if emulate:
            drv._start_emulators()  # the emulated world: its NatNet stream sees the emulated gripper
            factory = drv.mocap_client_factory
            probe_motors = True
        cfg = drv.cfg
        return [check_can(cfg, probe_motors), check_dynamixel(cfg),
                check_camera(cfg, drv.emulators.get("camera")), check_mocap(cfg, factory)]
    finally:
        drv._stop_emulators()
