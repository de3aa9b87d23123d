"""The ``emulated`` backend: ``HardwareRobot`` on emulated devices.

``EmulatedRobot(robot, **options)`` is the very same hardware driver (the same CAN, Dynamixel,
camera and NatNet code) handed an ``EmulatedDevices``: at the first enable it starts the
emulators of ``drivers.hardware.emulators`` — AK motors on a virtual CAN bus, XL430s on a
pseudo-terminal, a camera and a NatNet stream that see the emulated robot through its
kinematics (``emulators.world.EmulatedWorld``) — and points the driver's configuration at
them; at shutdown it stops them. ``driver.emulators`` holds them for fault injection;
``prepare_trial(task_frame=…)`` places the emulated tag board where the trial expects it;
``set_payload`` hangs a load in the emulated world.

``open_robot("hardware", robot, emulate=True, …)`` (``--backend hardware --option
emulate=true``) runs this backend too. The production driver never imports the emulators.
"""

from __future__ import annotations

import logging
import uuid

import numpy as np

from ..errors import ConfigError
from .hardware.dynamixel import TICKS_PER_REV
from .hardware.robot import OPTIONS, OVERRIDES, HardwareRobot

log = logging.getLogger(__name__)

EMULATED_TIMEOUT_S = 0.3  # how long an emulated device may take to answer (see EmulatedDevices.start)
#: what the emulators decide themselves (the bus, the port, the stream), so no option sets them
ADDRESSES = frozenset({"emulate", "can_interface", "can_channel", "serial_port", "mocap_server"})


class EmulatedDevices:
    """Starts and stops the emulated devices of one ``HardwareRobot`` (see the module)."""

    def __init__(self, camera: str = "project"):
        if camera not in ("render", "project"):
            raise ConfigError(f"emulated backend: emulate_camera must be 'render' or 'project', not {camera!r}")
        self.camera = camera

    def start(self, drv: HardwareRobot) -> None:
        self._motors_and_servos(drv)
        from .hardware.emulators.world import EmulatedWorld

        cfg = drv.cfg
        drv.world = EmulatedWorld(drv.robot, cfg, drv.emulators["ak"], drv.emulators.get("dynamixel"),
                                  mocap_frame=drv.mocap_frame)
        if cfg.camera.source is not None and cfg.camera.tags:
            self._camera(drv)
        if drv.use_mocap and drv.mocap_client_factory is None:
            from .hardware.emulators.natnet import FakeNatNetClient

            fake = FakeNatNetClient(drv.world.mocap_bodies)
            drv.emulators["mocap"] = fake
            drv.mocap_client_factory = lambda _cfg: fake

    @staticmethod
    def _motors_and_servos(drv: HardwareRobot) -> None:
        from .hardware.emulators.ak_motor import AKMotorEmulator
        from .hardware.emulators.dynamixel import DynamixelEmulator

        cfg = drv.cfg
        channel = f"longreach-emulated-{uuid.uuid4().hex[:8]}"
        cfg.can.interface, cfg.can.channel = "virtual", channel
        # the emulated devices answer from threads of this process, which wait for the GIL behind
        # the controller, the camera and the NatNet stream, and for a core on a loaded machine
        # (measured on a shared 2-core box at load 8-12: CAN replies up to 0.26 s, Dynamixel
        # statuses 0.09 s, NatNet frames 1 s apart): a real device answers in a millisecond or
        # two, an emulated one gets EMULATED_TIMEOUT_S before it counts as silent
        cfg.can.timeout_s = max(cfg.can.timeout_s, EMULATED_TIMEOUT_S)
        cfg.dynamixel.timeout_ms = max(cfg.dynamixel.timeout_ms, EMULATED_TIMEOUT_S * 1e3)
        drv.emulators["ak"] = {
            j.name: AKMotorEmulator(channel, j.id, cfg.can.models[j.model], cfg.can.protocol).start()
            for j in cfg.ak_joints}
        modes = {cfg.wheel.id: 4} if cfg.wheel.id is not None else {}
        if cfg.dxl_ids:
            dx = DynamixelEmulator(ids=cfg.dxl_ids, modes=modes).start()
            drv.emulators["dynamixel"] = dx
            cfg.dynamixel.port = dx.port
            spool = [j for j in cfg.ak_joints if j.prismatic and j.mode == "velocity"]
            if spool and cfg.wheel.id is not None:
                # the boom turns the wheel: boom travel = spool angle · m_per_rad (no blossoming);
                # integrating sampled spool speeds drifted up to 1.2 mm a move on a loaded machine
                emu, j = drv.emulators["ak"][spool[0].name], spool[0]
                turns_per_rad = j.sign * j.m_per_rad * cfg.wheel.sign / cfg.wheel.m_per_rev
                p0 = emu.state_now()[0]

                def shaft():
                    p, v = emu.state_now()
                    return (p - p0) * turns_per_rad * TICKS_PER_REV, v * turns_per_rad * 60.0 / 0.229

                dx.follow(cfg.wheel.id, shaft)

    def _camera(self, drv: HardwareRobot) -> None:
        from .hardware.apriltag import TagBoard
        from .hardware.emulators.camera import ProjectedTags, SyntheticCamera

        cfg = drv.cfg
        cam = cfg.camera
        if cam.K is None:
            raise ConfigError(f"{cfg.where}.camera: emulating the camera needs its intrinsics K")
        cam.dist = np.zeros(5)  # the emulated lens is an ideal pinhole
        board = TagBoard.from_config(cam.tags)
        size = (cam.width or int(2 * cam.K[0, 2] + 1), cam.height or int(2 * cam.K[1, 2] + 1))
        kind = SyntheticCamera if self.camera == "render" else ProjectedTags
        drv.emulators["camera"] = kind(cam.K, size, board, drv.world.T_board_cam, clock=drv.clock)

    @staticmethod
    def stop(drv: HardwareRobot) -> None:
        for name, emu in list(drv.emulators.items()):
            items = emu.values() if isinstance(emu, dict) else [emu]
            for e in items:
                for m in ("stop", "release", "shutdown"):
                    if hasattr(e, m):
                        try:
                            getattr(e, m)()
                        except Exception as exc:
                            log.debug("stopping emulator %s: %s", name, exc)
                        break
        drv.emulators.clear()
        drv.world = None


class EmulatedRobot(HardwareRobot):
    """``HardwareRobot`` on the emulated devices (``EmulatedDevices``)."""

    backend = "emulated"
    supports_payload = True  # the emulated world hangs a payload; on the robot a person does

    def __init__(self, robot, period_s: float | None = None, *, emulate_camera: str = "project", **options):
        options.pop("emulate", None)  # this backend always emulates
        addressed = sorted(set(options) & ADDRESSES)
        if addressed:
            raise ConfigError(f"emulated backend: option(s) {', '.join(addressed)} address real devices "
                              f"(the emulators choose their own): use --backend hardware")
        super().__init__(robot, period_s, devices=EmulatedDevices(emulate_camera), emulate_camera=emulate_camera,
                         **options)

    @classmethod
    def option_names(cls) -> frozenset:
        return frozenset((OVERRIDES | OPTIONS) - ADDRESSES)
