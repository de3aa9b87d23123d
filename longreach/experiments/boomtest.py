"""The blossoming experiment (paper Fig. 2C; ``deployer_blossoming/`` logs).

Square cycles with the boom's PI loop on or off, logging what the authors logged:
the commanded boom coordinate (the spool, ``d3_pos``) and the real one from the
encoder wheel (``d3_real``), plus what the visual servo wanted (``d3_ref``, the
integrated boom velocity reference). Without the PI loop the spool swings much
more than the boom, which lags (the authors: ratio ≈ 0.40, lag ≈ 1 s); with it the
real boom follows what was wanted more closely.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..control.task import ControlGains
from ..control.trial import TrialTiming, run_trials
from ..drivers import open_robot
from ..physics.arm import Arm
from ..robot import Robot
from .grid import GridSpec, controller_model, plans_for, route_options, trial_seed, Trial


@dataclass
class BoomTestResult:
    log: pd.DataFrame  # t_s, d3_pos, d3_real, d3_ref, x_m, y_m, z_m, x_ref_m…
    status: str
    reason: str
    pi: bool
    laps: int
    reference: np.ndarray

    def metrics(self) -> dict:
        d = self.log
        t = d["t_s"].to_numpy()
        if len(t) < 3:  # the trial failed before its lap (a fault): nothing to measure
            nan = float("nan")
            return {"status": self.status, "reason": self.reason, "laps": self.laps, "n_samples": int(len(t)),
                    "cmd_swing_m": nan, "real_swing_m": nan, "ratio": nan, "lag_s": nan,
                    "boom_rms_error_m": nan, "boom_max_error_m": nan, "task_p95_m": nan,
                    "published": {"ratio": 0.40, "lag_s": 1.0}}
        cmd, real, ref = (d[c].to_numpy() for c in ("d3_pos", "d3_real", "d3_ref"))
        # swing ratio and lag measured as on the authors' logs (calibration.blossoming)
        from ..calibration.blossoming import blossoming_metrics
        from ..errors import DataError

        try:
            bm = blossoming_metrics(t, cmd, real, where="boom-test")
        except DataError:  # fewer than one full cycle of the command (e.g. --laps 1)
            bm = {"cmd_swing_m": np.nan, "real_swing_m": np.nan, "ratio": np.nan, "lag_s": np.nan}
        sw, lag = (bm["cmd_swing_m"], bm["real_swing_m"]), bm["lag_s"]
        err = (real - real[0]) - (ref - ref[0])
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(self.reference).query(d[["x_m", "y_m", "z_m"]].to_numpy())
        return {"status": self.status, "reason": self.reason, "laps": self.laps, "n_samples": int(len(t)),
                "cmd_swing_m": float(sw[0]), "real_swing_m": float(sw[1]), "ratio": float(bm["ratio"]),
                "lag_s": lag, "boom_rms_error_m": float(np.sqrt(np.mean(err**2))),
                "boom_max_error_m": float(np.max(np.abs(err))), "task_p95_m": float(np.percentile(dist, 95)),
                "published": {"ratio": 0.40, "lag_s": 1.0}}


def boom_test(pi: bool = True, backend: str = "sim", truth=None, model_file=None, robot_file=None,
              pitch_deg: float = 0.0, length_m: float = 0.9, speed_mm_s: float = 33.0, laps: int = 6,
              seed: int = 0, gains: dict | None = None, backend_options: dict | None = None) -> BoomTestResult:
    from ..physics.fastarm import FastArm

    robot = Robot.load(robot_file)
    spec = GridSpec.from_dict({"grid": {"pitch_deg": [pitch_deg], "length_m": [length_m],
                                        "speed_mm_s": [speed_mm_s], "repetitions": 1},
                               "path": {"laps": int(laps)}}, "boom-test")
    arm = FastArm(Arm(robot, controller_model(robot, str(model_file) if model_file else None)))
    tid = f"boomtest_p{pitch_deg:g}_L{length_m:g}_s{speed_mm_s:g}"
    trial = Trial(tid, pitch_deg, length_m, speed_mm_s, 0, trial_seed(seed, tid))
    plan = plans_for(spec, arm, [trial])[0]
    from .speed import check_path_speed  # a speed the joints cannot reach would be a standstill, not a test

    check_path_speed(arm, plan.q_start, plan.task_frame, plan.path.points[0], speed_mm_s, where="--speed-mm-s: ")
    g = ControlGains().updated(**(gains or {}), boom_pi=pi)
    opts = dict(backend_options or {})
    if truth is not None:
        opts["truth"] = str(truth)
    opts, _ = route_options(backend, opts)  # --truth is the sim's; the hardware takes its own options
    with open_robot(backend, robot, **opts) as driver:
        res = run_trials(driver, [plan], arm, g, TrialTiming())[0]
    s = res.samples
    b = robot.joint_names[robot.boom_joint]
    log = pd.DataFrame({"t_s": s["t_s"], "d3_pos": s[f"{b}_m"], "d3_real": s["boom_wheel_m"],
                        "d3_ref": s[f"{b}_ref_m"], "x_m": s["x_m"], "y_m": s["y_m"], "z_m": s["z_m"],
                        "x_ref_m": s["x_ref_m"], "y_ref_m": s["y_ref_m"], "z_ref_m": s["z_ref_m"]})
    return BoomTestResult(log, res.status, res.reason, pi, int(laps), spec.reference_points())


def plot_boom_test(res: BoomTestResult, out_dir) -> Path:
    """Commanded vs real boom coordinate over the cycles, like the authors' figure."""
    import matplotlib.pyplot as plt

    from ..io import atomic_path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    d = res.log
    m = res.metrics()
    fig, ax = plt.subplots(figsize=(9, 4), constrained_layout=True)
    ax.plot(d["t_s"], d["d3_pos"] - d["d3_pos"].iloc[0], label="commanded (spool)")
    ax.plot(d["t_s"], d["d3_real"] - d["d3_real"].iloc[0], label="real (encoder wheel)")
    ax.plot(d["t_s"], d["d3_ref"] - d["d3_ref"].iloc[0], "k--", lw=0.8, label="wanted by the visual servo")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("boom coordinate change (m)")
    ax.set_title(f"boom-test, PI {'on' if res.pi else 'off'}: ratio {m['ratio']:.2f}, lag {m['lag_s']:.2f} s, "
                 f"boom RMS error {m['boom_rms_error_m'] * 1e3:.1f} mm")
    ax.legend(loc="best")
    path = out_dir / f"boom_test_pi_{'on' if res.pi else 'off'}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
