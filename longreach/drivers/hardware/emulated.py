"""The emulated robot behind ``HardwareRobot(robot, emulate=True)``: the AK motors on
python-can's virtual bus, the servos on a pty, the encoder wheel turned by the boom, the
emulated world (``emulators.world``) and the camera and NatNet stream that see it.

The emulated devices answer from threads of this process, which wait for the GIL behind
the controller, the camera and the NatNet stream, and for a core on a loaded machine: a
real device answers in a millisecond or two, an emulated one gets ``EMULATED_TIMEOUT_S``
before it counts as silent.
"""

from __future__ import annotations

import logging
import uuid

import numpy as np

from ...errors import ConfigError
from .dynamixel import TICKS_PER_REV

log = logging.getLogger(__name__)

EMULATED_TIMEOUT_S = 0.3  # how long an emulated device may take to answer


def start_emulators(drv) -> None:
    """Start the emulators and the emulated world for driver ``drv`` (``emulate=True``); each
    device's address (virtual CAN channel, pty) goes into its config."""
    from .emulators.ak_motor import AKMotorEmulator
    from .emulators.dynamixel import DynamixelEmulator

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
            # the boom turns the wheel: boom travel = spool angle · m_per_rad (no blossoming)
            emu, j = drv.emulators["ak"][spool[0].name], spool[0]
            turns_per_rad = j.sign * j.m_per_rad * cfg.wheel.sign / cfg.wheel.m_per_rev
            p0 = emu.state_now()[0]

            def shaft():
                p, v = emu.state_now()
                return (p - p0) * turns_per_rad * TICKS_PER_REV, v * turns_per_rad * 60.0 / 0.229

            dx.follow(cfg.wheel.id, shaft)
    from .emulators.world import EmulatedWorld

    drv.world = EmulatedWorld(drv.robot, cfg, drv.emulators["ak"], drv.emulators.get("dynamixel"),
                               mocap_frame=drv.mocap_frame)
    if cfg.camera.source is not None and cfg.camera.tags:
        from .apriltag import TagBoard
        from .emulators.camera import ProjectedTags, SyntheticCamera

        cam = cfg.camera
        if cam.K is None:
            raise ConfigError(f"{cfg.where}.camera: emulating the camera needs its intrinsics K")
        cam.dist = np.zeros(5)  # the emulated lens is an ideal pinhole
        board = TagBoard.from_config(cam.tags)
        size = (cam.width or int(2 * cam.K[0, 2] + 1), cam.height or int(2 * cam.K[1, 2] + 1))
        kind = SyntheticCamera if drv.emulate_camera == "render" else ProjectedTags
        drv.emulators["camera"] = kind(cam.K, size, board, drv.world.T_board_cam, clock=drv.clock)
    if drv.use_mocap and drv.mocap_client_factory is None:
        from .emulators.natnet import FakeNatNetClient

        fake = FakeNatNetClient(drv.world.mocap_bodies)
        drv.emulators["mocap"] = fake
        drv.mocap_client_factory = lambda _cfg: fake


def stop_emulators(drv) -> None:
    """Stop every emulator of driver ``drv`` (whatever of them started)."""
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
