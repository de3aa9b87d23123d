"""The loop on the full 375-trial grid for both hidden effects of docs/loop.md.

For each truth (experiments/hidden_shoulder.toml: + a 300 N·m/rad shoulder spring;
experiments/hidden_end_mass.toml: 1.0 kg at the tip where the model says 0.5 kg):
run-grid with the nominal model → simulate poses → diagnose → run-grid --model the
diagnosed calibration, and the acceptance (analysis.loop.acceptance): the median task
error where the effect matters (pitch ≤ 30°, d3 ≥ 1.5 m) before / after, target ≥ 1.5×,
and the conditions made worse by more than their run-to-run spread (target 0).

Rows: value = the reduction with the model-aware controller (experiments/
grid_375_fused.toml, the loop's grid), baseline = the reduction with the paper's
camera-only loop (experiments/grid_375.toml) measured in the same run — on its 0° and
45° rows only: on these softer robots the camera-only loop undamps the vertical 1.8 m
boom until the trials diverge (> 150 mm), so its map has no 90°/1.8 m conditions.
Four loops: about 2 minutes on the 2-core machine.

Timing rows (issue 14), each a whole command from the shell: ``longreach loop --truth
experiments/hidden_shoulder.toml`` (target ≤ 30 s) against the wall time of its grids
alone (the ``run-grid`` steps of its own ``wall_s``: the simulation, measured in the same
run), and ``python -m longreach.demo`` (``make demo`` once installed; target ≤ 60 s)
against the loop command of the same run (the demo's largest step).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from longreach.analysis.loop import Region, acceptance, run_loop
from longreach.experiments.grid import GridSpec

ROOT = Path(__file__).resolve().parents[1]
TRUTHS = {"shoulder k=300 N*m/rad": "hidden_shoulder.toml", "end mass 1.0 kg (model 0.5)": "hidden_end_mass.toml"}


def timing_rows() -> list[dict]:
    """The loop and the demo as commands, with what of them is simulation."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "longreach", "loop", "--truth", "experiments/hidden_shoulder.toml",
                               "--out", str(Path(tmp) / "loop"), "--json"], cwd=ROOT, capture_output=True, text=True,
                              check=True)
        loop_s = time.perf_counter() - t0
        wall = json.loads(proc.stdout)["wall_s"]
        grids = sum(v for k, v in wall.items() if k.startswith("run-grid"))
        rows.append({"name": "loop command on the shipped example (hidden_shoulder)", "value": loop_s, "unit": "s",
                     "baseline": grids, "ratio": loop_s / grids, "target": "<= 30 s (baseline: its grids' wall)"})
        for k, v in wall.items():
            rows.append({"name": f"  loop step: {k}", "value": v, "unit": "s", "baseline": None, "ratio": None,
                         "target": None})
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "longreach.demo", "--out", str(Path(tmp) / "demo")], cwd=ROOT,
                       capture_output=True, text=True, check=True)
        demo_s = time.perf_counter() - t0
    rows.append({"name": "make demo (python -m longreach.demo, installed)", "value": demo_s, "unit": "s",
                 "baseline": loop_s, "ratio": demo_s / loop_s, "target": "<= 60 s (baseline: the loop command)"})
    return rows


def run(seed: int = 0) -> list[dict]:
    rows = timing_rows()
    for label, truth in TRUTHS.items():
        res = {}
        paper = GridSpec.load(ROOT / "experiments" / "grid_375.toml")
        paper = GridSpec.from_dict({**paper.raw, "grid": {**paper.raw["grid"], "pitch_deg": [0, 45]}}, paper.source)
        for ctl, spec in (("fused", GridSpec.load(ROOT / "experiments" / "grid_375_fused.toml")), ("paper", paper)):
            with tempfile.TemporaryDirectory() as tmp:
                r = run_loop(ROOT / "experiments" / truth, spec, Path(tmp) / "loop", seed=seed)
            res[ctl] = (r.acceptance, acceptance(r.comparison, Region(45.0, 1.5)), r.diagnosis)
        (acc, acc45, diag), (pacc, pacc45, _) = res["fused"], res["paper"]
        rows.append({"name": f"loop {label}: median e reduction, pitch<=30, d3>=1.5", "value": acc["reduction_x"],
                     "unit": "x", "baseline": pacc["reduction_x"], "ratio": acc["reduction_x"] / pacc["reduction_x"],
                     "target": ">= 1.5x (baseline: the paper's camera-only loop)"})
        rows.append({"name": f"loop {label}: median e before, pitch<=30, d3>=1.5", "value": acc["median_before_m"] * 1e3,
                     "unit": "mm", "baseline": pacc["median_before_m"] * 1e3,
                     "ratio": acc["median_before_m"] / pacc["median_before_m"], "target": ""})
        rows.append({"name": f"loop {label}: median e after, pitch<=30, d3>=1.5", "value": acc["median_after_m"] * 1e3,
                     "unit": "mm", "baseline": pacc["median_after_m"] * 1e3,
                     "ratio": acc["median_after_m"] / pacc["median_after_m"], "target": ""})
        rows.append({"name": f"loop {label}: median e reduction, pitch<=45, d3>=1.5", "value": acc45["reduction_x"],
                     "unit": "x", "baseline": pacc45["reduction_x"], "ratio": acc45["reduction_x"] / pacc45["reduction_x"],
                     "target": "(reported)"})
        rows.append({"name": f"loop {label}: conditions worse than their spread", "value": acc["n_worse_than_spread"],
                     "unit": "of 75", "baseline": pacc["n_worse_than_spread"], "ratio": None,
                     "target": "0 (baseline: of the paper's loop's 50)"})
        rows.append({"name": f"loop {label}: effects diagnosed from the poses: {', '.join(diag.selected)}",
                     "value": len(diag.selected), "unit": "effects", "baseline": None, "ratio": None, "target": ""})
    return rows
