"""Benchmark of diagnose's adequacy on hidden effects in and out of its library (issue 11).

    .venv/bin/python bench/open_world.py [SEEDS]

Out of library: the three generators of examples/open_world.py (independent
curvature integration), SEEDS seeds each at noise 0.2–1 mm, on the authors' design once
and measured twice. In library: every built-in effect hidden alone and every identifiable
pair (tests/analysis/test_diagnose_hidden.py's ranges), the share of correct fits judged
adequate. Prints one table; nothing is written.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "analysis"))
sys.path.insert(0, str(ROOT / "examples"))

from open_world import END_MASS, EI0, RHO, dataset  # noqa: E402
from test_diagnose_hidden import PAIRS, RANGES, run  # noqa: E402

from longreach.analysis.diagnose import diagnose  # noqa: E402
from longreach.analysis.form import write_effect  # noqa: E402
from longreach.analysis.measurements import measurements_from_frame  # noqa: E402
from longreach.physics import BoomModel, make_registry  # noqa: E402

EXPECTED = {"ei_length": (1, 4), "brazier": (3, 5), "play": None}


def base(reg=None):
    kw = {"registry": reg} if reg is not None else {}
    return BoomModel("static", end_mass=END_MASS, rho=RHO, params={"gravity_bending": {"EI": EI0}}, **kw)


def out_of_library(seeds: int, repeats: int) -> None:
    noises = np.linspace(0.2e-3, 1.0e-3, seeds)
    for kind in EXPECTED:
        inad = answer = law = fixed = 0
        for seed in range(seeds):
            df, _ = dataset(kind, seed, float(noises[seed]), repeats=repeats)
            data = measurements_from_frame(df)
            d = diagnose(data, base(), cv="none")
            inad += not d.adequacy.adequate
            answer += d.verdict == "explained"
            if d.form is not None and d.form.found:
                t = d.form.chosen[0].term
                law += (t.family == "root_tanh") if EXPECTED[kind] is None else (t.exponents == EXPECTED[kind])
                path = write_effect(d.form, Path(tempfile.mkdtemp()) / "missing_term.py")
                d2 = diagnose(data, base(make_registry([str(path)])), cv="none")
                fixed += d2.verdict == "explained"
        print(f"{kind:10s} repeats={repeats}: inadequate {inad}/{seeds}, presented as the answer {answer}/{seeds}, "
              f"scaling law right {law}/{seeds}, written effect → explained {fixed}/{seeds}", flush=True)


def in_library(seeds: int) -> None:
    correct = adequate = 0
    for e in RANGES:
        for s in range(seeds):
            d, _ = run((e,), s)
            if set(d.selected) == {e}:
                correct += 1
                adequate += d.adequacy.adequate
    for p in PAIRS:
        for s in range(max(seeds // 2, 1)):
            d, _ = run(p, s)
            if set(d.selected) == set(p):
                correct += 1
                adequate += d.adequacy.adequate
    print(f"in library: {adequate}/{correct} correct fits judged adequate ({adequate / max(correct, 1):.1%})")


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    out_of_library(n, 2)
    out_of_library(n, 1)
    in_library(n)
