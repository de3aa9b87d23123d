"""The scene around the emulated robot: where its joints really are, and what the
camera and the motion capture therefore see.

``EmulatedWorld`` reads the joints from the device emulators themselves (the AK
motors' multi-turn angle, the servos' tick counts — never through the driver), puts
the end-effector where the robot file's kinematics with its boom model says
(``Arm(robot, nominal boom).fk(q, payload)``), and from that pose synthesises

* the wrist camera's view of the tag board (``T_board_cam(t)`` for
  ``SyntheticCamera``, which renders it, or ``ProjectedTags``, which projects the
  tag corners through the pinhole model);
* the OptiTrack rigid bodies (``mocap_bodies(t)`` for ``FakeNatNetClient``), laid out
  so that the stream's conversion (``[hardware.mocap]``: ``C · T_table⁻¹ · p`` for
  the task frame, ``B · T_base_body⁻¹ · p`` for the base frame) gives back the
  end-effector's position, with noise.

The board sits where the trial expects it (``set_board(T_base_task)``, from
``prepare_trial``) — in front of the camera at start-up — the way the operator places
it for the real robot. ``gripper_lost`` makes the mocap lose the gripper's markers
(the camera's own ``occluded`` hides the tags).
"""

from __future__ import annotations

import threading

import numpy as np

from ....kinematics.rotation import board_frame, inv_pose
from ....robot_defaults import default


class EmulatedWorld:
    def __init__(self, robot, cfg, ak: dict, dynamixel=None, mocap_frame: str = "task", mocap_noise_m: float = 2e-4,
                 standoff_m: float = default("standoff_m"), seed: int = 0):
        from ....physics.arm import Arm
        from ....physics.model import BoomModel

        self.robot = robot
        self.cfg = cfg
        self.ak = ak
        self.dynamixel = dynamixel
        self.arm = Arm(robot, BoomModel.from_robot(robot))
        self.mocap_frame = mocap_frame
        self.mocap_noise_m = float(mocap_noise_m)
        self.load_n = 0.0
        self.gripper_lost = False
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(seed)
        # velocity-mode joints count from where their motor stood at power-up
        self._p0 = {j.name: float(ak[j.name].p) for j in cfg.ak_joints if j.mode != "position"}
        from ..mocap import MocapConfig

        self._mocap_cfg = MocapConfig.from_table(cfg.mocap, cfg.where)
        self.T_base_task = self.board_in_front(standoff_m)

    # ---- the robot --------------------------------------------------------------------------
    def q(self) -> np.ndarray:
        """The joints as they really are (user-facing, SI)."""
        cfg = self.cfg
        q = np.zeros(self.robot.n_joints)
        for j in cfg.joints:
            if j.device == "ak":
                p = float(self.ak[j.name].position_now())
                if j.mode == "position":
                    q[j.index] = j.offset + j.sign * p / j.ratio
                elif j.prismatic:
                    q[j.index] = cfg.start_d3_m + j.sign * j.m_per_rad * (p - self._p0[j.name])
                else:
                    q[j.index] = j.offset + j.sign * (p - self._p0[j.name]) / j.ratio
            elif self.dynamixel is not None:
                ticks = float(self.dynamixel.present_ticks(j.id))
                q[j.index] = j.offset + j.sign * (ticks - j.zero_ticks) * 2 * np.pi / 4096
        return q

    def T_base_ee(self, q=None) -> np.ndarray:
        return self.arm.fk(self.q() if q is None else q, self.load_n)

    # ---- the board ------------------------------------------------------------------------
    def board_in_front(self, standoff_m: float = default("standoff_m")) -> np.ndarray:
        """A task frame facing the camera at the present pose (task z = camera axis)."""
        from ....kinematics import fk_frames

        q = self.q()
        T = self.T_base_ee(q) @ self.cfg.camera.T_ee_cam
        boom_axis = fk_frames(self.robot, q)[self.robot.boom_joint, :3, 2]
        return board_frame(T, boom_axis, standoff_m)

    def set_board(self, T_base_task) -> None:
        with self._lock:
            self.T_base_task = np.asarray(T_base_task, float).copy()

    def reseed(self, seed) -> None:
        if seed is not None:
            self._rng = np.random.default_rng(int(seed))

    def T_board_cam(self, t_s: float = 0.0) -> np.ndarray:
        with self._lock:
            T_base_board = self.T_base_task @ self.cfg.camera.T_task_board
        return inv_pose(T_base_board) @ self.T_base_ee() @ self.cfg.camera.T_ee_cam

    # ---- motion capture -------------------------------------------------------------------
    def mocap_bodies(self, t_s: float = 0.0) -> list:
        """Rigid bodies ``[(id, (x, y, z), (qx, qy, qz, qw)), …]`` in the mocap world frame.

        The world frame is anchored on the reference body of the stream's frame (the table
        for ``task``, the base body for ``base``), which sits at the world origin, so the
        stream's ``p = M · p_world`` (M = C or B) is the end-effector in that frame.
        """
        p = self.T_base_ee()[:3, 3]
        mc = self._mocap_cfg
        with self._lock:
            if self.mocap_frame == "base":
                ref_id, M = mc.base_body, mc.B
            else:
                ref_id, M = mc.table_body, mc.C
                T_task_base = inv_pose(self.T_base_task)
                p = T_task_base[:3, :3] @ p + T_task_base[:3, 3]
            noise = self._rng.normal(0.0, self.mocap_noise_m, 3)
        Mi = inv_pose(M)
        p_world = Mi[:3, :3] @ p + Mi[:3, 3] + noise
        bodies = [(ref_id, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]
        if not self.gripper_lost:
            bodies.append((mc.gripper_body, tuple(float(v) for v in p_world), (0.0, 0.0, 0.0, 1.0)))
        return bodies
