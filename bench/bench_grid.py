"""run-grid speed: the whole 375-trial sim grid against real time; a design sweep on Dask;
the control tick's cost.

Rows:
* one controller tick for B trials in lockstep (fusion/filter, eq. 13, J† through the
  deflection-corrected Jacobian, eq. 2 and 3), per trial, against the kinematics
  baseline measured in the same run: FK + J with deflection for the same batch;
* the whole grid (experiments/grid_375.toml, sim backend, 1 and 2 local processes):
  real-time factor = robot motion time / wall time (issue 14: ≥ 1000× with
  ``--workers 2``), against the same grid in the chunks of before (one speed per
  chunk, ``[run] batch = 75``) run serially in the same run;
* a design sweep (g_m_s2 = [9.81, 1.62] × end_mass_kg = 4 values × the 375 grid =
  3,000 trials; ``LONGREACH_BENCH_SWEEP_REPS`` repetitions instead of 5 for a shorter
  one) on a Dask LocalCluster of 1 and of 2 worker processes, started and warmed (one
  short trial on each worker) before the timed run, as a user's running cluster is: the
  wall speed-up from 1 to 2 (target ≥ 1.7×) and the CPU of the client and of each worker.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

from longreach.control.joint import BoomPI, JointVelocityControl
from longreach.control.pose import PoseFilter, fuse_tags
from longreach.control.task import ControlGains
from longreach.experiments.grid import GridSpec, run_grid
from longreach.physics import Arm, BoomModel
from longreach.physics.fastarm import FastArm
from longreach.robot import Robot

ROOT = Path(__file__).resolve().parents[1]


def _controller_tick(robot, arm, B):
    """One tick of the trial loop's command (``tick.control_batch``: eq. 13, J† with deflection,
    eq. 2 and 3) after the tag fusion and the pose filter, for B servoing trials."""
    from longreach.control.tick import RUN, control_batch, table_args

    rng = np.random.default_rng(0)
    n = robot.n_joints
    q = np.tile([0.0, 0.3, 1.2, np.pi / 2, 2 * np.pi / 3, 0.0], (B, 1)) + rng.normal(0, 0.01, (B, n))
    tags = np.tile(np.eye(4), (B, 4, 1, 1))
    tags[..., :3, 3] = rng.normal(0, 1e-3, (B, 4, 3))
    filt = PoseFilter(B)
    joint = JointVelocityControl(robot, B, joints=[j for j in range(n) if j != robot.boom_joint])
    pi = BoomPI(B)
    g = ControlGains()
    p_ref, v_ref = np.zeros((B, 3)), np.full((B, 3), 0.01)
    R = np.tile(np.eye(3), (B, 1, 1))
    zeros3, wheel_v, no = np.zeros((B, 3)), np.zeros(B), np.zeros(B, bool)
    joint.reset(q)
    pre = table_args(arm)
    err, flag, v_cmd = np.empty(B), np.empty(B, np.int64), np.empty((B, n))
    stats = np.zeros(B), np.zeros(B), np.zeros(B)

    def tick():
        p, qq, k = fuse_tags(tags)
        filt.update(p, qq, k > 0, 0.0)
        control_batch(*pre, np.full(B, RUN), q, q, q, -0.5 * robot.velocity, 0.5 * robot.velocity, filt.p, filt.q,
                      zeros3, no, p_ref, v_ref, R, R, zeros3, g.feedforward, g.kp_task, g.max_task_speed_m_s,
                      g.kr_task, g.damping, g.threshold, 1.0, *stats, robot.lower, robot.upper, 0.01, g.k_joint,
                      joint.mask, joint.target, True, wheel_v, pi.integral, pi.kp, pi.ki, pi.integral_max_m, err,
                      flag, v_cmd)
        return v_cmd

    def kin():
        return arm.fk_and_jacobian(q)

    tick()
    n_rep = 200 if B > 1 else 1000
    t_tick = min(timeit.repeat(tick, number=n_rep, repeat=3)) / n_rep
    t_kin = min(timeit.repeat(kin, number=n_rep, repeat=3)) / n_rep
    return t_tick, t_kin


def _cpu() -> tuple[float, float]:
    """CPU s (user + system) of this process and of its children that have ended (getrusage)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def _grid_rtf(spec, **kw) -> tuple[float, float]:
    """(real-time factor, wall s) of one run of ``spec``; ``_grid_rtf.cpu``: (this process's CPU s,
    its ended children's: the local workers) during it."""
    with tempfile.TemporaryDirectory() as tmp:
        c0 = _cpu()
        t0 = time.perf_counter()
        res = run_grid(spec, Path(tmp) / "run", seed=0, **kw)
        wall = time.perf_counter() - t0
        c1 = _cpu()
    _grid_rtf.cpu = (c1[0] - c0[0], c1[1] - c0[1])
    assert res.n_run == len(spec.trials(0))
    return res.motion_s / wall, wall


def _proc_cpu(procs) -> dict:
    """CPU s (user + system) of each live process in ``procs`` (psutil), by pid."""
    out = {}
    for proc in procs:
        try:
            t = proc.cpu_times()
            out[proc.pid] = t.user + t.system
        except Exception:  # ended meanwhile
            pass
    return out


def _sweep_rows() -> list[dict]:
    """The design sweep on a LocalCluster of 1 and of 2 workers, each started and warmed before
    its timed run (``gridexec.warm_workers``: one short trial on every worker, so each has
    imported longreach and loaded the compiled kernels, as a user's running cluster has; the
    cluster with ``gridexec.CLUSTER_CONFIG``). Timed: ``run_grid`` alone, the same way for both."""
    try:
        import dask
        import psutil
        from distributed import Client, LocalCluster
    except ImportError as exc:
        print(f"  (skipped the Dask sweep: {exc}; pip install 'longreach[cluster]')")
        return []
    from longreach.experiments.gridchunk import RunContext
    from longreach.experiments.gridexec import CLUSTER_CONFIG, warm_workers

    raw = GridSpec.load(ROOT / "experiments" / "grid_375.toml").raw
    reps = int(os.environ.get("LONGREACH_BENCH_SWEEP_REPS", "5"))
    grid = dict(raw["grid"], repetitions=reps, g_m_s2=[9.81, 1.62], end_mass_kg=[0.25, 0.5, 0.75, 1.0])
    spec = GridSpec.from_dict(dict(raw, grid=grid), "design sweep")
    n = len(spec.trials(0))
    warm = [t for t in GridSpec.from_dict(dict(raw, grid=dict(raw["grid"], repetitions=1)), "warm").trials(0)
            if t.speed_mm_s == max(raw["grid"]["speed_mm_s"])][:1]  # one short trial
    ctx = RunContext(spec=spec.raw, spec_source=spec.source)  # the sim, as run_grid's chunks
    walls, split, loads = {}, {}, {}
    for workers in (1, 2):
        with dask.config.set(CLUSTER_CONFIG), \
                LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
            with Client(cl) as client:
                warm_workers(client, ctx, warm)
            procs = psutil.Process().children(recursive=True)  # the worker processes (the nannies run here)
            w0 = _proc_cpu(procs)
            walls[workers] = _grid_rtf(spec, scheduler=cl.scheduler_address)[1]
            w1 = _proc_cpu(procs)
            loads[workers] = os.getloadavg()[0]
        worker_cpu = sorted((w1[p] - w0[p] for p in w1 if p in w0 and w1[p] - w0[p] > 0.05), reverse=True)
        split[workers] = (_grid_rtf.cpu[0], worker_cpu)
    rows = [{"name": f"design sweep {n} trials on Dask, warmed workers: 1 -> 2 workers speed-up (wall)",
             "value": walls[1] / walls[2], "unit": "x", "baseline": walls[1], "ratio": walls[1] / walls[2],
             "target": ">= 1.7x (baseline: 1 worker's wall time, s)"}]
    for workers in (1, 2):
        client, each = split[workers]
        rows.append({"name": f"  design sweep, {workers} worker(s): wall s; CPU s of the client / each worker",
                     "value": walls[workers], "unit": "s", "baseline": None, "ratio": None,
                     "target": f"client {client:.2f} s (the run, the scheduler and nannies' thread), workers "
                               f"{' + '.join(f'{c:.2f}' for c in each)} s (getrusage, psutil); load "
                               f"{loads[workers]:.1f}"})
    return rows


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
    old = GridSpec.from_dict(dict(spec.raw, run={"batch": 75}), spec.source)  # one speed per chunk, as before
    base, _ = _grid_rtf(old)
    base_cpu = sum(_grid_rtf.cpu)
    for workers in (1, 2):
        rtf, wall = _grid_rtf(spec, workers=workers)
        parent, kids = _grid_rtf.cpu
        rows.append({"name": f"run-grid 375 trials, sim, workers={workers}: real-time factor", "value": rtf,
                     "unit": "x", "baseline": base, "ratio": rtf / base,
                     "target": ">= 1000x with 2 workers (baseline: per-speed chunks, serial)"})
        rows.append({"name": f"run-grid 375 trials, sim, workers={workers}: wall time", "value": wall, "unit": "s",
                     "baseline": None, "ratio": None, "target": "<= 60 s"})
        rows.append({"name": f"run-grid 375 trials, sim, workers={workers}: CPU s, parent + workers",
                     "value": parent + kids, "unit": "s", "baseline": base_cpu, "ratio": (parent + kids) / base_cpu,
                     "target": f"parent {parent:.2f} s, workers {kids:.2f} s (getrusage; baseline: per-speed "
                               "chunks' CPU)"})
    rows.append({"name": "machine load average during the grid rows (2 cores)", "value": os.getloadavg()[0],
                 "unit": "", "baseline": None, "ratio": None, "target": "wall rows mean something at ~1"})
    return rows + _sweep_rows()
