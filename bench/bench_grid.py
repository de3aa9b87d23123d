"""run-grid speed: the whole 375-trial sim grid against real time; the control tick's cost.

Rows:
* the whole grid (experiments/grid_375.toml, sim backend, serial and on 2 local
  processes): wall time and real-time factor = robot motion time / wall time (issue 5
  targets: ≤ 60 s, i.e. ≥ 70×; aim ≥ 1000×);
* one controller tick for B trials in lockstep (fusion/filter, eq. 13, J† through the
  deflection-corrected Jacobian, eq. 2 and 3), per trial, against the kinematics
  baseline measured in the same run: FK + J with deflection for the same batch.
"""

from __future__ import annotations

import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

from longreach.control.joint import BoomPI, JointVelocityControl
from longreach.control.pose import PoseFilter, fuse_tags
from longreach.control.task import ControlGains, resolved_rates, task_twist
from longreach.experiments.grid import GridSpec, run_grid
from longreach.physics import Arm, BoomModel
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot

ROOT = Path(__file__).resolve().parents[1]


def _controller_tick(robot, arm, B):
    rng = np.random.default_rng(0)
    q = np.tile([0.0, 0.3, 1.2, np.pi / 2, 2 * np.pi / 3, 0.0], (B, 1)) + rng.normal(0, 0.01, (B, 6))
    tags = np.tile(np.eye(4), (B, 4, 1, 1))
    tags[..., :3, 3] = rng.normal(0, 1e-3, (B, 4, 3))
    filt = PoseFilter(B)
    joint = JointVelocityControl(robot, B)
    pi = BoomPI(B)
    g = ControlGains()
    p_ref = np.zeros((B, 3))
    v_ref = np.full((B, 3), 0.01)
    R_bt = np.tile(np.eye(3), (B, 1, 1))
    wheel_v = np.zeros(B)
    joint.reset(q)

    def tick():
        p, qq, n = fuse_tags(tags)
        filt.update(p, qq, n > 0, 0.0)
        T = filt.matrix()
        v, w = task_twist(T[:, :3, 3], T[:, :3, :3], p_ref, v_ref, T[:, :3, :3], g)
        qd = resolved_rates(arm, q, (R_bt @ v[..., None])[..., 0], (R_bt @ w[..., None])[..., 0], g)
        out = joint.step(qd, q, 0.01)
        out[:, 2] = pi.step(qd[:, 2], wheel_v, 0.01)
        return out

    def kin():
        return arm.fk_and_jacobian(q)

    tick()
    n = 200 if B > 1 else 1000
    t_tick = min(timeit.repeat(tick, number=n, repeat=3)) / n
    t_kin = min(timeit.repeat(kin, number=n, repeat=3)) / n
    return t_tick, t_kin


def run() -> list[dict]:
    robot = Robot.load()
    arm = FastArm(Arm(robot, BoomModel(params={"gravity_bending": {"EI": robot.EI_Nm2}}, end_mass=robot.end_mass_kg)))
    rows = []
    for B in (1, 75):
        t_tick, t_kin = _controller_tick(robot, arm, B)
        rows.append({"name": f"controller tick, per trial (B={B} in lockstep)", "value": t_tick / B * 1e6,
                     "unit": "us", "baseline": t_kin / B * 1e6, "ratio": t_tick / t_kin,
                     "target": "baseline: FK + J with deflection, same batch"})
    spec = GridSpec.load(ROOT / "experiments" / "grid_375.toml")
    motion = spec.motion_time_s()
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = run_grid(spec, Path(tmp) / "run", seed=0, workers=workers)
            wall = time.perf_counter() - t0
        rows.append({"name": f"run-grid 375 trials, sim, workers={workers}: wall time", "value": wall, "unit": "s",
                     "baseline": motion, "ratio": wall / motion, "target": "<= 60 s"})
        rows.append({"name": f"run-grid 375 trials, sim, workers={workers}: real-time factor", "value": motion / wall,
                     "unit": "x", "baseline": 1.0, "ratio": motion / wall, "target": ">= 70x (aim >= 1000x)"})
        assert res.n_run == 375
    return rows
