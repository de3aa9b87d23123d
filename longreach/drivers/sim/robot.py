"""``SimRobot``: the simulated robot behind the ``RobotDriver`` interface.

``SimRobot(robot, truth=..., seed=..., batch=None, **plant_options)``: ``truth`` is a
truth file, a ``Truth``, a static ``BoomModel``, ``"rigid"`` or None (the paper's
robot, ``giraf_truth.toml``); ``plant_options`` override ``[plant]`` fields
(``camera_latency_s=0.1``…). With ``batch=B`` it is B robots stepped in lockstep and
every array gains a leading axis B (the trial loop handles both shapes alike).

``prepare_trial(q_start=, task_frame=, seed=)`` resets the plant: robots at rest at
``q_start`` with the boom settled, the tag board at ``task_frame`` (base frame), noise
streams from ``seed``. Without it the robot starts at ``q_start``/``task_frame`` given to
the constructor, or at a mid-workspace pose with the board in front of the camera.

``mocap_frame="base"`` reports the motion capture in the robot base frame instead of
the task frame (static pose measurements); ``set_payload(load_n)`` hangs a static tip
load (its quasi-static sag; the vibration mode keeps the gripper's mass).
"""

from __future__ import annotations

import numpy as np

import inspect
from dataclasses import fields

from ...errors import ConfigError, HardwareError
from ...kinematics.fast import fk_jac_batch, robot_arrays
from ...kinematics.rotation import board_frame
from ...robot import Robot
from ...robot_defaults import default
from ..base import JointState, RobotDriver, Sensors
from .plant import Plant
from .truth import PlantParams, Truth, load_truth

DEFAULT_Q = (0.0, 0.0, 1.2, np.pi / 2, 2 * np.pi / 3, 0.0)  # camera looking sideways at the board
DEFAULT_STANDOFF_M = default("standoff_m")  # the authors' camera-to-board distance (their task frame z)


def board_in_front(robot: Robot, q, standoff_m: float = DEFAULT_STANDOFF_M) -> np.ndarray:
    """A tag board facing the (rigid) camera at ``q``: task z = camera axis, x along the boom."""
    from ...kinematics import fk_frames

    q = np.atleast_2d(np.asarray(q, float))
    N, n = q.shape
    T = np.empty((N, 4, 4))
    J = np.empty((N, 6, n))
    z = np.zeros(N)
    zz = np.zeros((N, n))
    fk_jac_batch(*robot_arrays(robot), np.ascontiguousarray(q), z, z, zz, zz, T, J)
    boom = fk_frames(robot, q)[:, robot.boom_joint, :3, 2]  # boom direction: rigid frame {3} z axis
    return board_frame(T, boom, standoff_m)


class SimRobot(RobotDriver):
    """Truth-file-driven plant (see ``plant``) behind the same interface as the hardware."""

    backend = "sim"
    supports_batch = True  # ``batch=B``: B robots in lockstep
    supports_design = True  # ``design={"g_m_s2": 1.62, "end_mass_kg": …, "EI_scale": …}``
    supports_payload = True  # ``set_payload(load_n)``
    file_options = ("truth",)  # the truth file: recorded with its sha256 in a RUN's run.toml

    def __init__(self, robot: Robot, truth=None, seed: int = 0, batch: int | None = None,
                 period_s: float = 0.01, q_start=None, task_frame=None, design: dict | None = None,
                 mocap_frame: str = "task", **plant_options):
        super().__init__(robot, float(period_s))
        if mocap_frame not in ("task", "base"):
            raise ConfigError(f"sim: mocap_frame must be 'task' or 'base', not {mocap_frame!r}")
        self.mocap_frame = mocap_frame
        if isinstance(truth, str) and truth == "rigid":
            t = load_truth(None).rigid()
        else:
            t = load_truth(truth)
        if plant_options:
            t = t.with_plant(**plant_options)
        if design:
            t = t.with_design(**design)
        self.truth: Truth = t
        self.batch = None if batch is None else int(batch)
        if self.batch is not None and self.batch < 1:
            raise ConfigError(f"sim: batch must be >= 1, not {batch}")
        self.plant = Plant(robot, t, self.batch or 1, period_s)
        self._t = 0.0
        q0 = np.asarray(DEFAULT_Q if q_start is None else q_start, float)
        self.prepare_trial(q_start=q0, task_frame=task_frame, seed=seed)

    @classmethod
    def option_names(cls) -> frozenset:
        """Every option the constructor takes: its arguments and the ``[plant]`` fields."""
        args = set(inspect.signature(cls.__init__).parameters) - {"self", "robot", "plant_options"}
        return frozenset(args | {f.name for f in fields(PlantParams)})

    @classmethod
    def design_model(cls, model, design: dict):
        """The controller's model of a robot of ``design``: the same scaling the plant's
        truth gets (``truth.scale_model``: g, end mass, EI)."""
        from .truth import scale_model

        if not design:
            return model
        return scale_model(model, design.get("g_m_s2"), design.get("end_mass_kg"), design.get("EI_scale"))

    def set_payload(self, load_n: float) -> None:
        """A static load (N) at the tip from now on (the plant's quasi-static deflection)."""
        self.plant.set_load(float(load_n))

    # ---- hooks ----------------------------------------------------------------------------
    def _prepare_trial(self, q_start=None, task_frame=None, seed=None, **_ignored) -> None:
        B, n = self.plant.B, self.robot.n_joints
        q = np.asarray(DEFAULT_Q if q_start is None else q_start, float)
        try:
            q = np.broadcast_to(q, (B, n))
        except ValueError:
            raise ConfigError(f"sim: q_start must have shape ({n},) or ({B}, {n}), not {q.shape}") from None
        self.robot.check_limits(q)
        T = board_in_front(self.robot, q) if task_frame is None else np.broadcast_to(np.asarray(task_frame, float), (B, 4, 4))
        seeds = np.broadcast_to(np.asarray(0 if seed is None else seed, dtype=np.int64), (B,))
        self.plant.reset(q, T, seeds)
        self._cmd = np.zeros((B, n))

    def _enable(self) -> None:
        pass

    def _one(self, x):
        return x[0] if self.batch is None else x

    def _read_state(self) -> JointState:
        q, qd = self.plant.joint_state()
        return JointState(t_s=self.plant.t, q=self._one(q), qd=self._one(qd))

    def _read_sensors(self) -> Sensors:
        pl = self.plant
        tm, xm = pl.take_mocap()
        frame = pl.take_frame()
        tags: dict[int, np.ndarray] = {}
        tag_t = None
        if frame is not None:
            tag_t, poses = frame
            for i in range(pl.n_tags):
                if self.batch is None:
                    if np.isfinite(poses[0, i, 0, 0]):
                        tags[i] = poses[0, i]
                else:
                    tags[i] = poses[:, i]
        if self.mocap_frame == "base" and len(tm):
            T = pl.T_bt  # (B, 4, 4) task frame in the base frame
            xm = (T[:, None, :3, :3] @ xm[..., None])[..., 0] + T[:, None, :3, 3]
        return Sensors(
            t_s=pl.t,
            boom_wheel_m=self._one(pl.wheel.copy()),
            boom_wheel_m_s=self._one(pl.wheel_v.copy()),
            tag_poses=tags,
            tag_t_s=tag_t,
            mocap_m=self._one(xm) if len(tm) else None,
            mocap_t_s=tm if len(tm) else None,
        )

    def _send_velocity(self, qd: np.ndarray) -> None:
        qd = np.asarray(qd, float)
        if not np.all(np.isfinite(qd)):
            raise HardwareError("sim: non-finite velocity command")
        self._cmd = np.broadcast_to(qd, self._cmd.shape).copy()

    def _retire(self, ended) -> None:
        self.plant.retire(ended)

    def _wait_tick(self) -> float:
        self.plant.step(self._cmd)
        return self.plant.t

    # ---- ground truth for tests and plots (not part of the driver interface) ------------------
    @property
    def real_boom_m(self):
        """The real boom coordinate d3 (what the spool really deployed)."""
        return self._one(self.plant.r.copy())
