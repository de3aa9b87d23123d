"""Kinematics latency: FK, FK + J with deflection, one resolved-rate tick; batched FK + J.

Baseline: a plain numpy product of six 4×4 matrices in the same process (the
irreducible cost of any numpy FK). Targets (issue 2): tick ≤ 25 µs, batched
FK + J ≤ 1 µs per configuration. Issue 14: the single-configuration servo tick (FK + J
with deflection + damped solve + eq. 13, ``control.tick``) ≤ Pinocchio's rigid
equivalent built from the same robot file (FK + frame Jacobian + damped solve + the
log3 twist), measured in the same run (skipped, with the reason printed, without
``pip install 'longreach[bench]'``); peak memory of batched FK + J at 1e6 into
``out=`` ≤ 1.2× the outputs (tracemalloc: every numpy allocation).
"""

from __future__ import annotations

import time
import timeit

import numpy as np

from longreach.kinematics import fk
from longreach.physics import Arm, BoomModel
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot


def _us(fn, n=5000):
    fn()
    return min(timeit.repeat(fn, number=n, repeat=3)) / n * 1e6


def run() -> list[dict]:
    robot = Robot.load()
    arm = Arm(robot, BoomModel(end_mass=robot.end_mass_kg, params={"gravity_bending": {"EI": robot.EI_Nm2}}))
    fast = FastArm(arm)
    q = np.array([0.1, 0.3, 1.2, 0.1, 0.2, 0.3])
    v = np.array([0.01, 0.0, 0.01])
    mats = [np.eye(4) for _ in range(6)]

    def baseline():
        T = mats[0]
        for M in mats[1:]:
            T = T @ M
        return T

    base = _us(baseline)
    rows = []

    def row(name, value, unit="us", target=None, baseline_value=base):
        rows.append({"name": name, "value": value, "unit": unit, "baseline": baseline_value,
                     "ratio": value / baseline_value if baseline_value else None, "target": target})

    row("baseline: numpy 6x 4x4 products (1 config)", base)
    row("FK rigid, numpy reference (1 config)", _us(lambda: fk(robot, q), 2000))
    row("FK + J with deflection, numpy reference (1 config)", _us(lambda: arm.fk_and_jacobian(q), 500))
    row("FK + J with deflection, compiled (1 config)", _us(lambda: fast.fk_and_jacobian(q)))
    row("resolved-rate tick: FK + J + damped solve (1 config)", _us(lambda: fast.tick(q, v)), target="<= 25 us")
    rng = np.random.default_rng(0)
    for n in (10_000, 1_000_000):
        Q = rng.uniform([-1, -0.4, 0.6, -1, -1, -1], [1, 1.5, 2.9, 1, 1, 1], (n, 6))
        fast.fk_and_jacobian(Q[:5000])
        best = min(_timed(lambda: fast.fk_and_jacobian(Q)) for _ in range(3))
        row(f"batched FK + J with deflection, per config (N={n:.0e})", best / n * 1e6, target="<= 1 us")
    rows += _memory_row(fast, Q)
    rows += _servo_tick_rows(robot, fast)
    return rows


def _memory_row(fast, Q) -> list[dict]:
    import tracemalloc

    n = len(Q)
    T, J = np.empty((n, 4, 4)), np.empty((n, 6, Q.shape[1]))
    out_bytes = T.nbytes + J.nbytes
    tracemalloc.start()
    fast.fk_and_jacobian(Q, out=(T, J))
    _, extra = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del T, J
    tracemalloc.start()
    fast.fk_and_jacobian(Q)
    _, alloc = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    peak = out_bytes + extra
    return [{"name": f"batched FK + J into out= (N={n:.0e}): peak memory / outputs", "value": peak / out_bytes,
             "unit": "x", "baseline": alloc / out_bytes, "ratio": peak / alloc,
             "target": "<= 1.2x the outputs (baseline: the allocating call)"}]


def _servo_inputs(rng):
    from longreach.kinematics.rotation import rot_exp

    T_ee = np.eye(4)
    T_ee[:3, :3] = rot_exp(rng.normal(0, 0.05, 3))
    T_ee[:3, 3] = rng.normal(0, 2e-3, 3)
    return T_ee, rng.normal(0, 2e-3, 3), np.array([0.017, 0.0, 0.0]), np.eye(3), rot_exp(rng.normal(0, 1.0, 3))


def _servo_tick_rows(robot, fast) -> list[dict]:
    from longreach.control.task import ControlGains
    from longreach.control.tick import ServoTick

    q = np.array([0.1, 0.3, 1.2, np.pi / 2, 2 * np.pi / 3, 0.0])
    T_ee, p_ref, v_ref, R_ref, R_bt = _servo_inputs(np.random.default_rng(1))
    g = ControlGains()
    qd = np.empty((1, 6))
    tick = ServoTick(fast, g)
    ours = _us(lambda: tick(q, T_ee, p_ref, v_ref, R_ref, R_bt, out=qd), 5000)
    name = "servo tick: FK + J with deflection + damped solve + eq. 13 (1 config)"
    try:
        pin_tick = _pinocchio_tick(robot, q, T_ee, p_ref, v_ref, R_ref, R_bt, g)
    except ImportError as exc:
        print(f"  (skipped the Pinocchio baseline: {exc}; pip install 'longreach[bench]')")
        return [{"name": name, "value": ours, "unit": "us", "baseline": None, "ratio": None,
                 "target": "<= Pinocchio's rigid tick (not installed)"}]
    base = _us(pin_tick, 5000)
    return [{"name": name, "value": ours, "unit": "us", "baseline": base, "ratio": ours / base,
             "target": "<= 1 (baseline: Pinocchio rigid FK + J + damped solve + log3 twist)"}]


def _pinocchio_model(robot):
    """The robot file's MDH chain as a Pinocchio model (rigid: no deflection)."""
    import pinocchio as pin

    model = pin.Model()
    parent = 0
    for i in range(robot.n_joints):
        th0, d0 = float(robot.theta[i]), float(robot.d[i])
        if robot.prismatic[i]:
            d0 += float(robot.offsets[i])
        else:
            th0 += float(robot.offsets[i])
        Rx = pin.SE3(pin.utils.rotate("x", float(robot.alpha[i])), np.zeros(3))
        Tx = pin.SE3(np.eye(3), np.array([float(robot.a[i]), 0.0, 0.0]))
        Rz = pin.SE3(pin.utils.rotate("z", th0), np.array([0.0, 0.0, d0]))
        joint = pin.JointModelPZ() if robot.prismatic[i] else pin.JointModelRZ()
        parent = model.addJoint(parent, joint, Rx * Tx * Rz, f"j{i}")
    return model


def _pinocchio_tick(robot, q, T_ee, p_ref, v_ref, R_ref, R_bt, g):
    import pinocchio as pin

    from longreach.kinematics import fk

    model = _pinocchio_model(robot)
    data = model.createData()
    jid = model.njoints - 1
    pin.forwardKinematics(model, data, q)
    err = np.abs(data.oMi[jid].homogeneous - fk(robot, q)).max()
    if err > 1e-9:
        raise RuntimeError(f"the Pinocchio model is not the robot's MDH chain (FK differs by {err:.2g})")
    I6 = np.eye(6)

    def tick():
        J = pin.computeJointJacobian(model, data, q, jid)  # FK + J (joint frame = tool frame)
        R = data.oMi[jid].rotation
        J = np.vstack([R @ J[:3], R @ J[3:]])  # world-aligned, as ours
        v = g.feedforward * v_ref + g.kp_task * (p_ref - T_ee[:3, 3])
        sp = np.linalg.norm(v)
        if sp > g.max_task_speed_m_s:
            v = v * g.max_task_speed_m_s / sp
        w = g.kr_task * pin.log3(R_ref @ T_ee[:3, :3].T)
        tw = np.concatenate([R_bt @ v, R_bt @ w])
        return J.T @ np.linalg.solve(J @ J.T + g.damping**2 * I6, tw)

    tick()
    return tick


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t
