"""fit-plant on the full measured grid (the authors' 0° and 90°: 50 conditions), here and on
a Dask LocalCluster of 2 workers: wall time of each, and whether the parameters agree.

The fit is the one of docs/sim.md (the default parameters: base disturbance and its
vertical gain, blossoming β, camera latency, shoulder compliance; 1 repetition per
condition, seed 0, --max-iter 4, the default coarse scan). Target: ≤ 10 min on this
2-core machine. Needs the authors' data (../shared/data/giraf) and longreach[cluster].
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

from typer.testing import CliRunner

from longreach.cli import app

ROOT = Path(__file__).resolve().parents[1]
GIRAF = Path(os.environ.get("LONGREACH_GIRAF", ROOT.parent / "shared" / "data" / "giraf"))
ARGS = ["--max-iter", "4", "--json"]


def _fit(run: Path, out: Path, extra: list[str]) -> tuple[float, float, dict]:
    t0, c0 = time.perf_counter(), time.process_time()
    res = CliRunner().invoke(app, ["fit-plant", str(run), "--out", str(out), *ARGS, *extra])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # on a shared machine the wall time is the load's; the CPU time of this process is the fit's
    # (the LocalCluster's workers are other processes: their CPU is not in it)
    print(f"  fit-plant {' '.join(extra) or '(here)'}: {wall:.0f} s wall, {cpu:.0f} s CPU here", flush=True)
    if res.exit_code != 0:
        raise RuntimeError(f"fit-plant failed: {res.output[-2000:]}")
    return wall, cpu, json.loads(res.stdout)


def run() -> list[dict]:
    if not (GIRAF / "grid" / "processed").is_dir():
        print(f"  skipped: the authors' data folder {GIRAF} is absent")
        return []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        files = sorted(str(p) for p in (GIRAF / "grid" / "processed").glob("*_CONVERTED.csv"))
        res = CliRunner().invoke(app, ["import-trials", *files, "--mapping", str(ROOT / "experiments" / "giraf_grid.toml"),
                                       "--out", str(tmp / "RUN"), "--json"])
        if res.exit_code != 0:
            raise RuntimeError(res.output[-2000:])
        wall_here, cpu_here, here = _fit(tmp / "RUN", tmp / "here.toml", [])
        wall_dask, _, dask = _fit(tmp / "RUN", tmp / "dask.toml", ["--scheduler", "local:2"])
    vh = {k: v["value"] for k, v in here["params"].items()}
    vd = {k: v["value"] for k, v in dask["params"].items()}
    diff = max(abs(vh[k] - vd[k]) / max(abs(vh[k]), 1e-12) for k in vh)
    for k in vh:
        print(f"  {k}: here {vh[k]:.6g}, dask {vd[k]:.6g}")
    n = here["n_simulations"]
    return [
        {"name": f"fit-plant, full measured grid, here ({n} simulations)", "value": wall_here, "unit": "s",
         "target": "<= 600 s"},
        {"name": "  the same, CPU time of the fitting process", "value": cpu_here, "unit": "s", "target": "<= 600 s"},
        {"name": "fit-plant, full measured grid, Dask LocalCluster(2)", "value": wall_dask, "unit": "s",
         "baseline": wall_here, "ratio": wall_dask / wall_here, "target": "<= 600 s"},
        {"name": "largest relative parameter difference, Dask vs here", "value": diff, "unit": "1", "target": "0"},
    ]
