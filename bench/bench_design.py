"""Acceptance of ``design`` (issue 15): does measuring the plan let diagnose find the truth, and from which N?

On the authors' cantilever design (the lengths and loads of deflection_test_040425.csv, their
25 g end cap, pitch 0) with a confounded truth — shoulder_compliance (rival length_offset),
precurvature (rival tip_mass_offset), shear (rival shoulder_compliance) — simulated with the
authors' noise (1.767 mm, the residual RMS of their file's best model): plan 12 readings with
``plan_deflection`` (rivals found automatically, or ``--between`` the pair), and for each N in
``--ns`` simulate the first N from the truth (same noise) and count how often ``diagnose`` on
old + new data selects exactly the truth; against the first N of 12 readings drawn uniformly
within the same limits (the same noise draws), and the old data alone.

    .venv/bin/python bench/bench_design.py --seeds 20 --ns 1,2,3,4,6,8,12 [--pitch-deg 0,45,90] \
        [--progress seeds.jsonl]; .venv/bin/python bench/bench_design.py --table seeds.jsonl

Measured (20 seeds each, planned / random, docs/design.md), the default space (pitches 0, 45, 90°)
and criterion (expected ΔBIC over the truth's posterior):

    truth (rival)                        old   N=1    N=2    N=3    N=4    N=6    N=8    N=12    90 % at
    shoulder_compliance (length_offset)  75%   75/75  85/75  70/80  90/80  85/85  85/85  100/90  planned 4, random 12
      the same, seeds 0-59               78%   85/80  83/80  77/82  82/82  78/85  82/85  98/92   planned 12, random 12
    precurvature (tip_mass_offset)       40%   60/45  85/55  95/55  95/65  95/75  95/80  100/85  planned 3, random >12
    shear (shoulder_compliance)          95%   90/95  100/95 95/95  95/90  100/100 100/100 100/95 planned 1, random 1
    at pitch 0 (--pitch-deg 0, the earlier default): precurvature 55/45 … 70/55 at N = 12 (neither reaches 90 %)

``--poses DIR``: the pose acceptance end to end through the CLI (docs/design.md, "Poses").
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
NOISE = 1.767e-3  # the authors' file: the residual RMS of its best model (design prints σ = 1.767 mm)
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


def trial(effect: str, seed: int, ns: list[int], conditions: pd.DataFrame, between: bool = False,
          weak: bool = False, noise_m: float = NOISE, limit_options: dict | None = None,
          posterior: bool = True) -> dict:
    """One seed: does diagnose select the truth after the first N planned / random readings, for each N?

    The greedy plan's first N readings are its plan for N, and the first N of i.i.d. uniform
    draws are N uniform draws, so one plan and one random sequence of max(ns) serve every N;
    the new readings' noise is the same draws for both (common random numbers)."""
    robot = Robot.load()
    truth = truth_for(effect, seed, weak)
    old = simulate_deflection(truth, DeflectionDesign(rows=conditions), noise_m=noise_m, seed=seed)
    data = measurements_from_frame(old, "static")
    limits = limits_for(robot, data, **(limit_options or {}))
    behind = robot.boom_length_offset_m
    names = [effect, CASES[effect][4]] if between else None

    def selects(frame) -> bool:
        d = measurements_from_frame(frame, "static")
        return set(diagnose(d, base(), cv="none", max_extra_length_m=behind, assess=False).selected) == {effect}

    def rates(new_conditions) -> dict:
        new = simulate_deflection(truth, DeflectionDesign(rows=new_conditions), noise_m=noise_m, seed=10_000 + seed)
        return {n: selects(pd.concat([old, new.iloc[:n]], ignore_index=True)) for n in ns}

    before = selects(old)
    n_max = max(ns)
    try:
        plan = plan_deflection(data, base(), n_max, limits, between=names, max_extra_length_m=behind,
                               posterior=posterior)
    except Exception as exc:  # nothing to separate: the old data already decide
        same = {n: before for n in ns}
        return {"effect": effect, "seed": seed, "before": before, "planned": same, "random": same,
                "n_needed": 0, "rivals": [], "note": str(exc)}
    return {"effect": effect, "seed": seed, "before": before, "planned": rates(plan.conditions),
            "random": rates(random_plan(plan.rivals[0].fit.model, limits, n_max, seed=seed)),
            "n_needed": plan.n_needed, "expected_delta_bic": [float(v) for v in plan.curve[:n_max]],
            "rivals": [r.name for r in plan.rivals]}


POSE_TRUTH = """[static]
base = "gravity_bending"
rho_kg_m = 0.188
end_mass_kg = 0.5
g_m_s2 = 9.81
[static.effects.gravity_bending]
EI = 91.246
[static.effects.{effect}]
{param} = {value!r}
"""
POSE_OLD = """[poses]
pitches_deg = [0]
lengths_m = [0.8, 1.4, 2.0, 2.6]
loads_n = [0]
wrists = 2
seed = {seed}
"""
# sizes at which the old level poses often take one effect for the other (the test: κ0 = 0.006 is taken for a spring)
POSE_CASES = {"precurvature": ("kappa0", 0.002, 0.006), "shoulder_compliance": ("k", 800.0, 2000.0)}


def pose_trial(effect: str, seed: int, workdir: Path, n: int = 12, noise_mm: float = 0.5) -> dict:
    """One seed of the pose acceptance, end to end through the CLI: old poses at pitch 0 only (simulate
    poses), diagnose, design --between shoulder_compliance,precurvature, measure-poses --plan on the sim
    backend (the truth in the simulated robot), diagnose old + new. Does it select the truth?"""
    import subprocess

    param, lo, hi = POSE_CASES[effect]
    rng = np.random.default_rng(3000 + seed)
    value = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    d = workdir / f"{effect}_{seed}"
    d.mkdir(parents=True, exist_ok=True)
    (d / "truth.toml").write_text(POSE_TRUTH.format(effect=effect, param=param, value=value))
    (d / "old.toml").write_text(POSE_OLD.format(seed=seed + 1))

    def cli(*args) -> dict:
        res = subprocess.run([sys.executable, "-m", "longreach", *map(str, args), "--json"], capture_output=True,
                             text=True, check=False)
        if res.returncode != 0:
            raise RuntimeError(f"longreach {' '.join(map(str, args))}: {res.stderr.strip()[-300:]}")
        return json.loads(res.stdout)

    old, plan, new = d / "old.csv", d / "plan.csv", d / "new.csv"
    cli("simulate", "poses", d / "truth.toml", "--design", d / "old.toml", "--noise-mm", noise_mm, "--seed", seed,
        "--out", old, "--overwrite")
    before = cli("diagnose", old)["selected"]
    p = cli("design", old, "--between", "shoulder_compliance,precurvature", "--n", n, "--out", plan, "--overwrite")
    m = cli("measure-poses", "--backend", "sim", "--truth", d / "truth.toml", "--plan", plan, "--out", new,
            "--option", "disturbance_m_s2=0", "--settle-timeout-s", "60", "--seed", seed, "--overwrite")
    after = cli("diagnose", old, new)["selected"]
    return {"effect": effect, "seed": seed, param: value, "before": before, "after": after,
            "selects_truth": after == [effect], "n_poses": n, "n_measured": m["n_ok"],
            "expected_delta_bic": p["expected_delta_bic"], "n_needed": p["n_needed"],
            "pitches_deg": sorted({round(q["pitch_deg"]) for q in p["points"]})}


def _median_needed(g: pd.DataFrame) -> float | None:
    planned = g[g["rivals"].map(len) > 0]
    if not len(planned):
        return None
    return float(np.median(pd.to_numeric(planned["n_needed"], errors="coerce").fillna(41.0)))


def _first_reaching(rates: dict, target: float = 0.9):
    """The smallest N whose selection rate reaches ``target`` (None: none of the Ns)."""
    return next((n for n, r in rates.items() if r >= target), None)


def summarise(df: pd.DataFrame, ns: list[int]) -> dict:
    summary = {}
    for e, g in df.groupby("effect", sort=False):
        planned = {n: float(np.mean([p[n] for p in g["planned"]])) for n in ns}
        rand = {n: float(np.mean([p[n] for p in g["random"]])) for n in ns}
        summary[e] = {"rival": CASES[e][4], "seeds": len(g), "before_rate": float(g["before"].mean()),
                      "planned_rate": planned, "random_rate": rand,
                      "planned_n90": _first_reaching(planned), "random_n90": _first_reaching(rand),
                      # over the seeds that needed a plan (old data undecided); not within 40 readings = 41
                      "median_n_needed": _median_needed(g)}
    return summary


def print_table(summary: dict, ns: list[int]) -> None:
    print("truth (rival) | old data | " + " | ".join(f"N={n}" for n in ns) + " | N reaching 90 %")
    for e, s in summary.items():
        cells = " | ".join(f"{s['planned_rate'][n]:.0%} / {s['random_rate'][n]:.0%}" for n in ns)
        print(f"{e} ({s['rival']}) | {s['before_rate']:.0%} | {cells} | "
              f"planned {s['planned_n90'] or '>' + str(max(ns))}, random {s['random_n90'] or '>' + str(max(ns))}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed … first-seed + seeds − 1")
    ap.add_argument("--ns", default="1,2,3,4,6,8,12", help="numbers of new readings, comma-separated")
    ap.add_argument("--noise-mm", type=float, default=NOISE * 1e3, help="reading noise σ (default: the authors' file's)")
    ap.add_argument("--between", action="store_true", help="plan between the truth and its named rival only")
    ap.add_argument("--weak", action="store_true", help="half-size effects (more often confounded)")
    ap.add_argument("--cases", default=",".join(CASES), help="truth effects to run, comma-separated")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--pitch-deg", help="pitches the plan and the random readings may use (default: design's, "
                    "0, 45, 90°)")
    ap.add_argument("--point-estimates", action="store_true",
                    help="score at the rivals' fitted parameters only (not averaged over their posterior)")
    ap.add_argument("--progress", help="append each seed's result to this file (JSON lines)")
    ap.add_argument("--table", nargs="+", help="only print the table of these --progress files")
    ap.add_argument("--poses", metavar="DIR", help="the pose acceptance instead, end to end through the CLI "
                    "(measure-poses --plan on the sim backend), its files in DIR")
    args = ap.parse_args(argv)
    ns = sorted({int(x) for x in args.ns.split(",")})
    if args.table:
        rows = [json.loads(line) for f in args.table for line in Path(f).read_text().splitlines() if line.strip()]
        for r in rows:
            r["planned"], r["random"] = ({int(k): v for k, v in r[c].items()} for c in ("planned", "random"))
        print_table(summarise(pd.DataFrame(rows), ns), ns)
        return 0
    if args.poses:
        cases = [c for c in args.cases.split(",") if c in POSE_CASES] or list(POSE_CASES)
        for s in range(args.first_seed, args.first_seed + args.seeds):
            for e in cases:
                import resource

                ru = resource.getrusage(resource.RUSAGE_CHILDREN)
                row = pose_trial(e, s, Path(args.poses))
                ru2 = resource.getrusage(resource.RUSAGE_CHILDREN)
                row["cpu_s"] = ru2.ru_utime + ru2.ru_stime - ru.ru_utime - ru.ru_stime  # the CLI runs (children)
                print(json.dumps(row), flush=True)
                if args.progress:
                    with open(args.progress, "a") as fh:
                        fh.write(json.dumps(row) + "\n")
        return 0
    conditions = read_measurements(AUTHORS).frame[["length_m", "load_n", "pitch_deg"]]
    limit_options = {"pitches_deg": [float(p) for p in args.pitch_deg.split(",")]} if args.pitch_deg else None
    t0 = time.time()
    rows = []
    for e in args.cases.split(","):
        for s in range(args.first_seed, args.first_seed + args.seeds):
            t_seed = time.process_time()
            rows.append(trial(e, s, ns, conditions, args.between, args.weak, args.noise_mm * 1e-3, limit_options,
                              not args.point_estimates))
            rows[-1]["cpu_s"] = time.process_time() - t_seed
            if args.progress:  # one JSON line per seed: a long run's partial results survive
                with open(args.progress, "a") as fh:
                    fh.write(json.dumps(rows[-1]) + "\n")
    df = pd.DataFrame(rows)
    summary = summarise(df, ns)
    out = {"ns": ns, "noise_m": args.noise_mm * 1e-3, "between": args.between, "weak": args.weak, "cases": summary,
           "wall_s": time.time() - t0}
    if args.json:
        print(json.dumps(out))
    else:
        print_table(summary, ns)
        print(f"planned / random, {args.seeds} seeds each, σ = {args.noise_mm:g} mm ({out['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
