"""OptiTrack ground truth streamed live over NatNet (the optional ``natnet`` package).

``MocapStream`` wraps ``natnet.NatNetClient`` (imported only when a stream is opened:
``pip install 'longreach[mocap]'``). Each data frame's rigid bodies are stamped with
the controller's clock on arrival, kept as rows of the raw NatNet log format
(``t_s, timestamp, rigid_body_id, x, y, z, qx, qy, qz, qw``) for the trials dataset,
and the gripper is converted into the task (tag) frame the authors' way:
``p_task = C · T_table⁻¹ · p_gripper`` with the table body's pose from the same frame
and the fixed transform C from the robot file::

    [hardware.mocap]
    server = "192.168.1.10"      # Motive's address; "" = no mocap
    local = "192.168.1.20"
    multicast = true
    gripper_body = 6
    table_body = 10
    task_from_table_rows = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    task_from_table_m = [0.0113, 0.0663, -0.037]
    dropout_s = 0.25             # no gripper sample this long = a mocap dropout fault
    # the robot base frame (measure-poses): a rigid body fixed to the base (default: the
    # table body) and the fixed transform from that body's frame to the robot base frame
    base_body = 10
    base_from_body_rows = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    base_from_body_m = [0.0, 0.0, 0.0]

``frame = "task"`` (the trials, default) or ``"base"`` (static poses: ``p_base = B ·
T_base_body⁻¹ · p_gripper``) chooses what ``read`` returns; the driver option
``mocap_frame`` sets it.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError, HardwareError
from ...kinematics.rotation import pose_from_position_quat

log = logging.getLogger(__name__)

RAW_COLUMNS = ["t_s", "timestamp", "rigid_body_id", "x", "y", "z", "qx", "qy", "qz", "qw"]


def task_position(p_gripper, T_table, C) -> np.ndarray:
    """p_task = C · T_table⁻¹ · p_gripper, batched over leading axes of ``p_gripper``/``T_table``."""
    from ...kinematics.rotation import inv_pose

    p = np.asarray(p_gripper, dtype=float)
    Ti = inv_pose(np.asarray(T_table, dtype=float))
    local = np.einsum("...ij,...j->...i", Ti[..., :3, :3], p) + Ti[..., :3, 3]
    C = np.asarray(C, dtype=float)
    return local @ C[:3, :3].T + C[:3, 3]


@dataclass
class MocapConfig:
    server: str = ""
    local: str = "127.0.0.1"
    multicast: bool = True
    gripper_body: int = 6
    table_body: int = 10
    C: np.ndarray = None
    dropout_s: float = 0.25
    connect_timeout_s: float = 2.0
    frame: str = "task"
    base_body: int = 10
    B: np.ndarray = None
    base_given: bool = False  # the file says where the robot base is (base_from_body_*)

    @classmethod
    def from_table(cls, t: dict, where: str = "", frame: str = "task") -> "MocapConfig":
        if frame not in ("task", "base"):
            raise ConfigError(f"{where}[hardware.mocap]: frame must be 'task' or 'base', not {frame!r}")
        try:
            C = np.eye(4)
            C[:3, :3] = np.asarray(t.get("task_from_table_rows", np.eye(3)), dtype=float).reshape(3, 3)
            C[:3, 3] = np.asarray(t.get("task_from_table_m", [0, 0, 0]), dtype=float).reshape(3)
            B = np.eye(4)
            B[:3, :3] = np.asarray(t.get("base_from_body_rows", np.eye(3)), dtype=float).reshape(3, 3)
            B[:3, 3] = np.asarray(t.get("base_from_body_m", [0, 0, 0]), dtype=float).reshape(3)
            table = int(t.get("table_body", 10))
            return cls(server=str(t.get("server", "")), local=str(t.get("local", "127.0.0.1")),
                       multicast=bool(t.get("multicast", True)), gripper_body=int(t.get("gripper_body", 6)),
                       table_body=table, C=C, dropout_s=float(t.get("dropout_s", 0.25)),
                       connect_timeout_s=float(t.get("connect_timeout_s", 2.0)), frame=frame,
                       base_body=int(t.get("base_body", table)), B=B,
                       base_given="base_from_body_m" in t or "base_from_body_rows" in t)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}[hardware.mocap]: {exc}") from None

    @property
    def reference_body(self) -> int:
        return self.base_body if self.frame == "base" else self.table_body

    @property
    def transform(self) -> np.ndarray:
        """Reference body frame → the frame ``read`` reports (C for the task, B for the base)."""
        return self.B if self.frame == "base" else self.C


def _natnet_client(cfg: MocapConfig):
    try:
        import natnet
    except ImportError:
        raise HardwareError("mocap: the 'natnet' package is not installed (pip install 'longreach[mocap]')") from None
    return natnet.NatNetClient(server_ip_address=cfg.server, local_ip_address=cfg.local,
                               use_multicast=cfg.multicast)


class MocapStream:
    """Live NatNet rigid bodies → gripper position (task or base frame) on the controller's clock.

    ``client_factory(cfg)`` builds the NatNet client (default: ``natnet.NatNetClient``);
    anything with ``on_data_frame_received_event.handlers``, ``connect(timeout)``,
    ``run_async()`` and ``shutdown()`` will do.
    """

    def __init__(self, cfg: MocapConfig, clock, client_factory=None, record: bool = True):
        self.cfg = cfg
        self.clock = clock
        self.client_factory = client_factory or _natnet_client
        self.record = record
        self.rows: list[tuple] = []
        self.latest_m: np.ndarray | None = None
        self.latest_t_s: float | None = None
        self._table: np.ndarray | None = None
        self._new: list = []
        self._lock = threading.Lock()
        self._joined = threading.local()
        self.client = None

    def start(self) -> "MocapStream":
        if not self.cfg.server:
            raise HardwareError("mocap: no server configured ([hardware.mocap] server in the robot file)")
        self.client = self.client_factory(self.cfg)
        self.client.on_data_frame_received_event.handlers.append(self.on_frame)
        try:
            self.client.connect(timeout=self.cfg.connect_timeout_s)
        except TimeoutError:
            raise HardwareError(f"mocap: Motive at {self.cfg.server} did not answer within "
                                f"{self.cfg.connect_timeout_s:g} s (is streaming on, and the address right?)") from None
        except OSError as exc:
            raise HardwareError(f"mocap: cannot reach {self.cfg.server}: {exc}") from None
        self.client.run_async()
        return self

    def stop(self) -> None:
        if self.client is not None:
            try:
                self.client.shutdown()
            except Exception as exc:
                log.debug("natnet shutdown: %s", exc)
            self.client = None

    def on_frame(self, frame) -> None:
        """Handle one NatNet data frame (called from the client's thread)."""
        t = self.clock()
        if not getattr(self._joined, "done", False):  # the client's own thread: the loop's priority
            from .priority import join

            join()
            self._joined.done = True
        stamp = getattr(getattr(frame, "suffix", None), "timestamp", float("nan"))
        bodies = {}
        for rb in getattr(frame, "rigid_bodies", ()) or ():
            if getattr(rb, "tracking_valid", True) is False:
                continue
            bodies[int(rb.id_num)] = (np.asarray(rb.pos, dtype=float), np.asarray(rb.rot, dtype=float))
        with self._lock:
            if self.record:
                for i, (p, q) in bodies.items():
                    self.rows.append((t, stamp, i, *p, *q))
            ref = self.cfg.reference_body
            if ref in bodies:
                self._table = pose_from_position_quat(*bodies[ref])  # NatNet: (x, y, z, w)
            if self.cfg.gripper_body in bodies and self._table is not None:
                self.latest_m = task_position(bodies[self.cfg.gripper_body][0], self._table, self.cfg.transform)
                self.latest_t_s = t
                self._new.append((t, self.latest_m))

    def read(self, now_s: float) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Every gripper sample (in ``cfg.frame``) since the last read: (k, 3) positions at (k,)
        controller times, or (None, None) when none arrived; raises on a dropout longer
        than ``dropout_s``."""
        with self._lock:
            t, new, self._new = self.latest_t_s, self._new, []
        if t is None or now_s - t > self.cfg.dropout_s:
            since = "since start" if t is None else f"for {(now_s - t) * 1e3:.0f} ms"
            raise HardwareError(f"mocap dropout: no gripper (rigid body {self.cfg.gripper_body}) sample {since} "
                                f"(limit {self.cfg.dropout_s * 1e3:.0f} ms)")
        if not new:
            return None, None
        return np.array([p for _, p in new]), np.array([ts for ts, _ in new])

    def recording(self):
        import pandas as pd

        with self._lock:
            return pd.DataFrame(self.rows, columns=RAW_COLUMNS)
