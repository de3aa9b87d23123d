"""Task tube metric + error map: the 50 real runs and a synthetic 375-trial grid.

Synthetic: 3 pitches × 5 lengths × 5 speeds × 5 repetitions of 10,000 points
around a 200-point square (3.75 M points). Measured: ``evaluate_run`` (nearest
goal point for every point on all cores, per-trial and per-condition tubes,
point95 and tube95) plus building the trilinear map and 10,000 queries.
Target (issue 4): ≤ 2 s for the 3.75 M points on the 2-core machine.

The acceptance row (issue 14): ``longreach tube-report RUN`` timed as a whole command from
the shell (a new Python process: start-up, imports, reading the RUN, the metric, writing
tubes.parquet) on the same 3.75 M points written as a finished ``run-grid`` leaves them
(one compacted samples file), against a bare ``cKDTree(reference).query(points,
workers=-1)`` of those points in this process: target ≤ 2×. The same command on the
one-file-per-trial form (runs of older versions, a run still going) is reported beside it.
The acceptance row also gives the command's CPU time (user + sys of the child, from
``getrusage``: what a loaded machine does not inflate as much as the wall) against the
query's, and the CPU split of the same steps in a fresh process (``SPLIT``: the command's
imports, reading the RUN, the metric, writing tubes.parquet).

Baseline of the in-process rows, in the same run: brute force on a subset — the full point × goal distance
matrix in numpy for the nearest goal, then the tube as the authors' per-goal-point
loop — timed per point and scaled to the same 3.75 M points.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from longreach.experiments.error_map import ErrorMap
from longreach.experiments.tube import evaluate_run, square_path

GIRAF = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "giraf"


def synthetic_grid(points_per_trial=10_000, seed=0):
    rng = np.random.default_rng(seed)
    ref = square_path(0.1, [0.0, 0.0, 0.0], "xy", 200)
    rows, xyz, ids = [], [], []
    k = 0
    for p in (0.0, 45.0, 90.0):
        for L in (0.6, 0.9, 1.2, 1.5, 1.8):
            for s in (17.0, 33.0, 50.0, 67.0, 80.0):
                sigma = 0.0005 * (1 + 2 * L + s / 40 + p / 45)
                for rep in range(5):
                    tid = f"t{k:04d}"
                    rows.append({"trial_id": tid, "pitch_deg": p, "length_m": L, "speed_mm_s": s, "rep": rep,
                                 "status": "ok", "reason": "", "reference_id": "sq"})
                    i = (np.arange(points_per_trial) * 200 // 1000) % 200
                    xyz.append(ref[i] + rng.normal(0, sigma, (points_per_trial, 3)))
                    ids.append(np.full(points_per_trial, k))
                    k += 1
    xyz = np.concatenate(xyz)
    tids = np.array([r["trial_id"] for r in rows])[np.concatenate(ids)]
    samples = pd.DataFrame({"trial_id": tids, "x_m": xyz[:, 0], "y_m": xyz[:, 1], "z_m": xyz[:, 2]})
    return pd.DataFrame(rows), samples, {"sq": ref}


def metric_and_map(trials, samples, refs, metric="point95"):
    rep = evaluate_run(trials, samples, refs, metric=metric)
    emap = ErrorMap.from_table(rep.conditions)
    if len(emap.pitch_deg) > 1:
        rng = np.random.default_rng(1)
        emap(rng.uniform(emap.pitch_deg.min(), emap.pitch_deg.max(), 10_000),
             rng.uniform(emap.length_m.min(), emap.length_m.max(), 10_000),
             rng.uniform(emap.speed_mm_s.min(), emap.speed_mm_s.max(), 10_000))
    return rep, emap


def brute_force(points, ref):
    """Nearest goal by the full distance matrix; tube radii by a per-goal loop."""
    d_all = np.sqrt(((points[:, None, :] - ref[None, :, :]) ** 2).sum(-1))
    owner = d_all.argmin(axis=1)
    d = d_all[np.arange(len(points)), owner]
    radii = np.empty(len(ref))
    for i in range(len(ref)):
        mine = d[owner == i]
        radii[i] = mine.max() if len(mine) else d_all[:, i].min()
    return np.percentile(d, 95), np.percentile(radii, 95)


def _best(fn, repeat=2):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def write_grid_run(run_dir: Path, trials, samples, refs, compacted: bool = True) -> Path:
    """The synthetic grid as ``run-grid`` writes it: batches of 75 trials, then (finished) compacted."""
    from longreach.experiments import trials as trials_io

    samples = samples.assign(t_s=0.0)
    groups = dict(tuple(samples.groupby("trial_id", sort=False)))
    rows = trials.to_dict("records")
    trials_io.write_reference(run_dir, "sq", refs["sq"])
    for k in range(0, len(rows), 75):
        batch = rows[k:k + 75]
        trials_io.write_trials(run_dir, batch, [groups[r["trial_id"]].drop(columns="trial_id") for r in batch])
    if compacted:
        trials_io.compact_samples(run_dir)
    return run_dir


def _command_s(run_dir: Path, repeat: int = 3) -> tuple[float, float]:
    """Best wall time and best CPU time (user + sys) of ``longreach tube-report RUN`` as a new process."""
    wall = cpu = np.inf
    for _ in range(repeat):
        r0, t = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
        subprocess.run([sys.executable, "-m", "longreach", "tube-report", str(run_dir), "--overwrite"],
                       check=True, capture_output=True)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        wall = min(wall, time.perf_counter() - t)
        cpu = min(cpu, r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return wall, cpu


# tube-report's steps, in its order, in a fresh process: CPU (user + sys) of each
SPLIT = """
import json, resource, sys
from pathlib import Path
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
t = [cpu()]
import longreach.cli
from longreach.experiments.tube import evaluate_run, read_for_tubes
from longreach.experiments.paths import run_references
from longreach.io import write_parquet
t.append(cpu())
run = Path(sys.argv[1])
trials, samples = read_for_tubes(run, sample_references=True)
t.append(cpu())
trials, refs = run_references(run, trials, samples, None, None, "xy", None)
report = evaluate_run(trials, samples, refs)
t.append(cpu())
write_parquet(report.table(), run / "tubes_split.parquet")
t.append(cpu())
print(json.dumps(dict(zip(("imports", "read", "metric", "write"), [b - a for a, b in zip(t, t[1:])]))))
"""


def _split(run_dir: Path, repeat: int = 3) -> dict:
    """The least CPU of each step over ``repeat`` fresh processes."""
    best: dict = {}
    for _ in range(repeat):
        out = subprocess.run([sys.executable, "-c", SPLIT, str(run_dir)], check=True, capture_output=True, text=True)
        for k, v in json.loads(out.stdout.splitlines()[-1]).items():
            best[k] = min(best.get(k, np.inf), v)
    return best


def _query_cpu(points: np.ndarray, ref: np.ndarray, repeat: int = 3) -> float:
    from scipy.spatial import cKDTree

    best = np.inf
    for _ in range(repeat):
        c = time.process_time()   # the process's CPU over its threads
        cKDTree(ref).query(points, workers=-1)
        best = min(best, time.process_time() - c)
    return best


def command_rows(trials, samples, refs) -> list[dict]:
    """tube-report from the shell vs a bare KD-tree query of the same points (the acceptance row)."""
    from scipy.spatial import cKDTree

    pts = samples[["x_m", "y_m", "z_m"]].to_numpy(float)
    query = _best(lambda: cKDTree(refs["sq"]).query(pts, workers=-1), repeat=3)
    query_cpu = _query_cpu(pts, refs["sq"])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for compacted, label in ((True, "one compacted file, as a finished run-grid"),
                                 (False, "one file per trial (older runs)")):
            run_dir = write_grid_run(Path(tmp) / f"run{int(compacted)}", trials, samples, refs, compacted)
            t, cpu = _command_s(run_dir)
            rows.append({"name": f"tube-report command, {len(pts) / 1e6:.2f} M points, {label}", "value": t,
                         "unit": "s", "baseline": query, "ratio": t / query,
                         "target": "<= 2x the bare query" if compacted else None})
            if compacted:
                rows.append({"name": "  same, CPU (user+sys) against the query's CPU", "value": cpu, "unit": "s",
                             "baseline": query_cpu, "ratio": cpu / query_cpu, "target": None})
                for step, v in _split(run_dir).items():
                    rows.append({"name": f"    CPU split: {step}", "value": v, "unit": "s", "baseline": cpu,
                                 "ratio": v / cpu, "target": None})
    rows.append({"name": "  baseline: bare cKDTree query of the same points (workers=-1)", "value": query,
                 "unit": "s", "baseline": query, "ratio": 1.0, "target": None})
    rows.append({"name": "  baseline: the same query, CPU over its threads", "value": query_cpu, "unit": "s",
                 "baseline": query_cpu, "ratio": 1.0, "target": None})
    return rows


def run() -> list[dict]:
    rows = []
    trials, samples, refs = synthetic_grid()
    rows += command_rows(trials, samples, refs)
    n = len(samples)
    # baseline: brute force on 2 trials (20,000 points), scaled per point
    sub = samples.iloc[:20_000][["x_m", "y_m", "z_m"]].to_numpy()
    t_sub = _best(lambda: brute_force(sub, refs["sq"]))
    baseline = t_sub / len(sub) * n
    for metric in ("point95", "tube95"):
        t = _best(lambda: metric_and_map(trials, samples, refs, metric), repeat=3)
        rows.append({"name": f"tube metric {metric} + map, synthetic 375 trials ({n / 1e6:.2f} M points)", "value": t,
                     "unit": "s", "baseline": baseline, "ratio": t / baseline, "target": "<= 2 s"})
    c0 = time.process_time()
    metric_and_map(trials, samples, refs, "point95")
    cpu = time.process_time() - c0
    rows.append({"name": "  same, point95: CPU time over both cores (load-independent)", "value": cpu, "unit": "s",
                 "baseline": baseline, "ratio": cpu / baseline, "target": None})
    try:
        load = open("/proc/loadavg").read().split()[0]
        rows.append({"name": "  machine load average during the bench (2 cores)", "value": float(load), "unit": "",
                     "baseline": None, "ratio": None, "target": None})
    except OSError:
        pass
    rows.append({"name": "  baseline: brute force scaled from a 20,000-point subset", "value": baseline, "unit": "s",
                 "baseline": baseline, "ratio": 1.0, "target": None})
    if GIRAF.is_dir():
        from longreach.experiments.importers import import_files, load_mapping

        mapping = load_mapping(Path(__file__).resolve().parents[1] / "experiments" / "giraf_grid.toml")
        files = sorted((GIRAF / "grid" / "processed").glob("*.csv"))
        t0 = time.perf_counter()
        res = import_files(files, mapping)
        t_imp = time.perf_counter() - t0
        real = res.samples
        t = _best(lambda: metric_and_map(res.trials, real, dict(res.references)))
        pts = real[["x_m", "y_m", "z_m"]].to_numpy()[:20_000]
        base_real = _best(lambda: brute_force(pts, res.references["0722_OPTIMAL_SQUARE"])) / len(pts) * len(real)
        rows.append({"name": f"tube metric point95 + map, 50 real runs ({len(real) / 1e3:.0f} k points)", "value": t,
                     "unit": "s", "baseline": base_real, "ratio": t / base_real, "target": None})
        rows.append({"name": "  (import of the 50 converted files, laps split)", "value": t_imp, "unit": "s",
                     "baseline": None, "ratio": None, "target": None})
        rows += real_x10_rows(res)
    return rows


def real_x10_rows(res) -> list[dict]:
    """tube-report from the shell on the 50 real runs ×10 as import-trials writes them (one file per
    trial: 3,460 files), against a bare query of the same points to their goal square."""
    from scipy.spatial import cKDTree

    from longreach.experiments import trials as trials_io

    trials, samples = [], []
    for k in range(10):
        trials.append(res.trials.assign(trial_id=res.trials["trial_id"] + f"_x{k}", rep=res.trials["rep"] + 100 * k))
        samples.append(res.samples.assign(trial_id=res.samples["trial_id"] + f"_x{k}"))
    trials, samples = pd.concat(trials, ignore_index=True), pd.concat(samples, ignore_index=True)
    pts = samples[["x_m", "y_m", "z_m"]].to_numpy(float)
    query = _best(lambda: cKDTree(res.references["0722_OPTIMAL_SQUARE"]).query(pts, workers=-1), repeat=3)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = trials_io.write_run(Path(tmp) / "real10", trials, samples, dict(res.references))
        t, cpu = _command_s(run_dir, repeat=2)
    return [{"name": f"tube-report command, real runs x10 ({len(trials)} files, {len(pts) / 1e6:.2f} M points)",
             "value": t, "unit": "s", "baseline": query, "ratio": t / query, "target": None},
            {"name": "  same, CPU (user+sys)", "value": cpu, "unit": "s", "baseline": None, "ratio": None,
             "target": None}]


if __name__ == "__main__":
    for r in run():
        print(r)
