"""Coverage of the 95% intervals over 240 fits (60 seeds × 4 cases of calibration/coverage.py).

Two nearly confounded pairs (shoulder_compliance + length_offset, precurvature +
tip_mass_offset) and two single effects, 0.5 mm noise. value = the fraction of
intervals holding the truth (target 0.88–0.99), baseline = the same fits' linearised
(Jacobian) intervals only. About a minute on the 2-core machine.
"""

from __future__ import annotations

from unittest import mock

from longreach.calibration import fit as fitmod
from longreach.calibration.coverage import CASES, interval_coverage

SEEDS = range(60)


def run(seed: int = 0) -> list[dict]:
    honest = interval_coverage(SEEDS)
    original = fitmod.fit_model
    with mock.patch.object(fitmod, "fit_model", lambda *a, **kw: original(*a, **{**kw, "intervals": "jacobian"})), \
            mock.patch("longreach.analysis.measurements.fit_model",
                       lambda *a, **kw: original(*a, **{**kw, "intervals": "jacobian"})):
        linear = interval_coverage(SEEDS)
    rows = [{"name": f"95% interval coverage, {honest.fits} fits, all", "value": honest.rate, "unit": "1",
             "baseline": linear.rate, "ratio": honest.rate / linear.rate, "target": "0.88–0.99"}]
    for case in CASES:
        name = " + ".join(case)
        h, t = honest.by_case[name]
        hl, tl = linear.by_case[name]
        rows.append({"name": f"  {name}", "value": h / t, "unit": "1", "baseline": hl / tl,
                     "ratio": (h / t) / (hl / tl), "target": "0.88–0.99"})
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
