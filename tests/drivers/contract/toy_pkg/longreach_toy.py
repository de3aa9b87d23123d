"""A lab's backend, as a package outside longreach would ship it: one module and an entry
point (``[project.entry-points."longreach.backends"] toy = "longreach_toy:ToyRobot"``).

``ToyRobot`` is a rigid robot with perfect actuators: the joints integrate the commanded
velocity exactly, the camera sees the end effector where the rigid kinematics put it (one
tag, every tick) and the motion capture reports the same point. Nothing in longreach knows
its name.
"""

from __future__ import annotations

import numpy as np

from longreach.drivers import JointState, RobotDriver, Sensors
from longreach.kinematics import fk

Q0 = (0.0, 0.0, 1.2, np.pi / 2, 2 * np.pi / 3, 0.0)


class ToyRobot(RobotDriver):
    backend = "toy"

    def __init__(self, robot, period_s: float = 0.01, gain: float = 1.0):
        super().__init__(robot, period_s)
        self.gain = float(gain)  # actuator gain: 1 = the joints move exactly as commanded
        self._q = np.asarray(Q0, float)
        self._cmd = np.zeros(robot.n_joints)
        self._T_bt = np.eye(4)
        self._t = 0.0

    def _prepare_trial(self, q_start=None, task_frame=None, seed=None, **_):
        if q_start is not None:
            self._q = np.asarray(q_start, float).copy()
        if task_frame is not None:
            self._T_bt = np.asarray(task_frame, float)

    def _enable(self):
        pass

    def _read_state(self):
        return JointState(self._t, self._q.copy(), self._cmd * self.gain)

    def _read_sensors(self):
        T_te = np.linalg.inv(self._T_bt) @ fk(self.robot, self._q)
        return Sensors(self._t, tag_poses={0: T_te}, tag_t_s=self._t, mocap_m=T_te[None, :3, 3].copy(),
                       mocap_t_s=np.array([self._t]))

    def _send_velocity(self, qd):
        self._cmd = np.asarray(qd, float).copy()

    def _wait_tick(self):
        self._q = self._q + self.gain * self._cmd * self.period_s
        self._t += self.period_s
        return self._t
