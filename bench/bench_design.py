"""Acceptance of ``design`` (issue 15): does measuring the plan let diagnose find the truth?

On the authors' cantilever design (the 8 lengths and loads of deflection_test_040425.csv,
their 25 g end cap, pitch 0) with a confounded truth — shoulder_compliance (rival
length_offset), precurvature (rival tip_mass_offset), shear (rival shoulder_compliance) —
simulated with 0.5 mm noise: plan N readings with ``plan_deflection`` (rivals found
automatically, or ``--between`` the pair), simulate them from the truth with the same noise,
and count how often ``diagnose`` on old + new data selects exactly the truth; against the
same number of readings drawn at random within the same limits, and the old data alone.

    .venv/bin/python bench/bench_design.py --seeds 20 --n 12
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from longreach.analysis.design import limits_for, plan_deflection, random_plan
from longreach.analysis.diagnose import diagnose
from longreach.analysis.measurements import measurements_from_frame, read_measurements
from longreach.analysis.simulate import DeflectionDesign, simulate_deflection
from longreach.physics import BoomModel
from longreach.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
AUTHORS = ROOT.parent / "shared" / "data" / "giraf" / "cantilever_deflection" / "deflection_test_040425.csv"
NOISE = 1.0e-3  # the authors read whole millimetres; their best model leaves 1.7 mm
END_CAP = 0.025484
# truth effect: (parameter, low, high, random sign), rival named for --between
CASES = {
    "shoulder_compliance": ("k", 400.0, 800.0, False, "length_offset"),
    "precurvature": ("kappa0", 0.001, 0.003, True, "tip_mass_offset"),
    "shear": ("GA", 1000.0, 4000.0, False, "shoulder_compliance"),
}
# --weak: half-size effects, so that the authors' design confounds them more often
WEAK = {"shoulder_compliance": (800.0, 1600.0), "precurvature": (0.0005, 0.0015), "shear": (2000.0, 8000.0)}


def base() -> BoomModel:
    return BoomModel("static", end_mass=END_CAP, rho=0.188, params={"gravity_bending": {"EI": 91.246}})


def truth_for(effect: str, seed: int, weak: bool = False) -> BoomModel:
    p, lo, hi, signed, _ = CASES[effect]
    lo, hi = WEAK[effect] if weak else (lo, hi)
    rng = np.random.default_rng(2000 + seed)
    v = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    v = -v if signed and rng.random() < 0.5 else v
    return base().with_effect(effect, {p: v})


def trial(effect: str, seed: int, n: int, conditions: pd.DataFrame, between: bool = False,
          weak: bool = False, limit_options: dict | None = None) -> dict:
    robot = Robot.load()
    truth = truth_for(effect, seed, weak)
    old = simulate_deflection(truth, DeflectionDesign(rows=conditions), noise_m=NOISE, seed=seed)
    data = measurements_from_frame(old, "static")
    limits = limits_for(robot, data, **(limit_options or {}))
    behind = robot.boom_length_offset_m
    names = [effect, CASES[effect][4]] if between else None

    def selects(new_conditions, s) -> bool:
        new = simulate_deflection(truth, DeflectionDesign(rows=new_conditions), noise_m=NOISE, seed=s)
        both = measurements_from_frame(pd.concat([old, new], ignore_index=True), "static")
        return set(diagnose(both, base(), cv="none", max_extra_length_m=behind).selected) == {effect}

    before = set(diagnose(data, base(), cv="none", max_extra_length_m=behind).selected) == {effect}
    try:
        plan = plan_deflection(data, base(), n, limits, between=names, max_extra_length_m=behind)
    except Exception as exc:  # nothing to separate: the old data already decide
        return {"effect": effect, "seed": seed, "before": before, "planned": before, "random": before,
                "n_needed": 0, "rivals": [], "note": str(exc)}
    planned = selects(plan.conditions, 10_000 + seed)
    rand = selects(random_plan(plan.rivals[0].fit.model, limits, n, seed=seed), 10_000 + seed)
    return {"effect": effect, "seed": seed, "before": before, "planned": planned, "random": rand,
            "n_needed": plan.n_needed, "expected_delta_bic": float(plan.curve[n - 1]),
            "rivals": [r.name for r in plan.rivals]}


def _median_needed(g: pd.DataFrame) -> float | None:
    planned = g[g["rivals"].map(len) > 0]
    if not len(planned):
        return None
    return float(np.median(pd.to_numeric(planned["n_needed"], errors="coerce").fillna(41.0)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--between", action="store_true", help="plan between the truth and its named rival only")
    ap.add_argument("--weak", action="store_true", help="half-size effects (more often confounded)")
    ap.add_argument("--cases", default=",".join(CASES), help="truth effects to run, comma-separated")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    conditions = read_measurements(AUTHORS).frame[["length_m", "load_n", "pitch_deg"]]
    t0 = time.time()
    rows = [trial(e, s, args.n, conditions, args.between, args.weak) for e in args.cases.split(",") for s in range(args.seeds)]
    df = pd.DataFrame(rows)
    summary = {}
    for e, g in df.groupby("effect", sort=False):
        summary[e] = {"rival": CASES[e][4], "seeds": len(g), "before_rate": float(g["before"].mean()),
                      "planned_rate": float(g["planned"].mean()), "random_rate": float(g["random"].mean()),
                      # over the seeds that needed a plan (old data undecided); not within 40 readings = 41
                      "median_n_needed": _median_needed(g)}
    out = {"n": args.n, "noise_m": NOISE, "between": args.between, "weak": args.weak, "cases": summary, "wall_s": time.time() - t0,
           "planned_rate": float(df["planned"].mean()), "random_rate": float(df["random"].mean())}
    if args.json:
        print(json.dumps(out))
    else:
        for e, s in summary.items():
            print(f"{e:20s} vs {s['rival']:20s}: truth selected before {s['before_rate']:.0%}, with the plan "
                  f"{s['planned_rate']:.0%}, with {args.n} random readings {s['random_rate']:.0%} "
                  f"({s['seeds']} seeds; median N needed {s['median_n_needed']})")
        print(f"all: planned {out['planned_rate']:.0%}, random {out['random_rate']:.0%} ({out['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
