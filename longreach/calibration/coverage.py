"""How often the 95% intervals of ``fit_model`` hold the truth, on data with known parameters.

Simulated deflection data (``simulate_deflection``, the default design, Gaussian noise)
of a truth with planted effects whose values are drawn per seed from physical ranges;
the right model is fitted and each parameter's interval checked against its true value.
Used by the test of the intervals and by ``bench/bench_intervals.py`` (the full count).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..physics.model import BoomModel
from ..robot_defaults import default

EI, END_MASS, RHO = default("EI_Nm2"), default("end_mass_kg"), default("rho_kg_m")

# planted effects: parameter → (low, high) drawn log-uniform; the first two pairs are nearly
# confounded (a negative length offset is a shoulder spring to first order; an end mass and a
# pre-curvature both bend the boom more at zero load), the case of a missed truth
CASES: dict[tuple[str, ...], dict[str, tuple[float, float]]] = {
    ("shoulder_compliance", "length_offset"): {"shoulder_compliance.k": (400.0, 800.0),
                                               "length_offset.L0": (0.02, 0.12)},
    ("precurvature", "tip_mass_offset"): {"precurvature.kappa0": (0.002, 0.008), "tip_mass_offset.dm": (0.02, 0.1)},
    ("shoulder_compliance",): {"shoulder_compliance.k": (400.0, 800.0)},
    ("length_offset",): {"length_offset.L0": (0.02, 0.12)},
}


@dataclass
class Coverage:
    """Counts of intervals holding the truth, per case and method, and the misses."""

    hits: int = 0
    total: int = 0
    fits: int = 0
    by_case: dict = field(default_factory=dict)
    by_method: dict = field(default_factory=dict)
    misses: list = field(default_factory=list)

    @property
    def rate(self) -> float:
        return self.hits / self.total if self.total else float("nan")


def truth_for(effects: tuple[str, ...], seed: int) -> tuple[BoomModel, dict[str, float]]:
    rng = np.random.default_rng(seed)
    truth = BoomModel("static", end_mass=END_MASS, rho=RHO, params={"gravity_bending": {"EI": EI}})
    values = {"gravity_bending.EI": EI}
    for key, (lo, hi) in CASES[effects].items():
        e, p = key.split(".")
        v = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        truth = truth.with_effect(e, {p: v})
        values[key] = v
    return truth, values


def interval_coverage(seeds, cases=None, noise_m: float = 0.5e-3) -> Coverage:
    """Fit the true model to simulated data for every case × seed; count intervals that hold the truth."""
    from ..analysis.measurements import measurements_from_frame
    from ..analysis.simulate import simulate_deflection

    out = Coverage()
    for effects in cases or CASES:
        name = " + ".join(effects)
        for seed in seeds:
            truth, values = truth_for(effects, seed)
            data = measurements_from_frame(simulate_deflection(truth, noise_m=noise_m, seed=seed))
            start = BoomModel("static", end_mass=END_MASS, rho=RHO)
            for e in effects:
                start = start.with_effect(e)
            res = data.fit(start)
            out.fits += 1
            for p in res.params:
                ok = p.ci95[0] <= values[p.key] <= p.ci95[1]
                out.hits += ok
                out.total += 1
                for book, key in ((out.by_case, name), (out.by_method, p.ci_method)):
                    h, t = book.get(key, (0, 0))
                    book[key] = (h + ok, t + 1)
                if not ok:
                    out.misses.append((name, seed, p.key, values[p.key], tuple(p.ci95), p.ci_method))
    return out
