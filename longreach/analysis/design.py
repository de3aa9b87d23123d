"""Which measurement next: plan the deflection readings that separate rival models.

When ``diagnose`` finds several effect sets that explain the data almost equally well
(within ΔBIC 10), more of the same readings will not decide between them: the rivals
were fitted to agree there. This module proposes *where* to measure next.

Rivals: the model ``diagnose`` selects and every model that swaps one of its effects
for another candidate, fitted under the same physical constraints, kept when plausible
and within ΔBIC 10 of the best (or the effects the user names with ``between``).

Criterion: T-optimal design for model discrimination (Atkinson & Fedorov 1975), with
the expected ΔBIC as the score. If rival A is true, a new reading at x is
f_A(x) + noise, and rival B, refitted to old + new data, misses it by what its
parameters cannot absorb. Linearised about B's current fit (Jacobian J on the new
points, information M = J_oldᵀJ_old/σ² of the old data), B's extra squared error is

    χ²_extra = min_δ δᵀMδ + ‖d − Jδ‖² = dᵀ(I + J M⁻¹ Jᵀ)⁻¹ d,   d = (f_A − f_B)/σ

(refit-aware: a difference that B's EI or offset can soak up earns nothing; without
the refit this is the plain Σ(f_A − f_B)²/σ²). A is known only to its posterior
N(û_A, M_A⁻¹), so d is taken at 2p sigma points of it and the pair's expected ΔBIC is the
mean over them (the Bayesian T-criterion; ``posterior=False``: at û_A only). The expected BIC of B minus that of A
on the augmented data follows from the residual sums (n log RSS_B/RSS_A + Δk log n),
so the data already in hand count too. Either rival may be the truth, so every ordered
pair is scored; points are added greedily to maximise the sum over pairs of
min(ΔBIC, 10) — a soft maximin: a pair counts until it is decided, and a pair that no
reading within the limits can separate does not freeze the plan. The reported figure
is the worst pair's. Each grid point is used once (a plan repeats no condition). The first N of the greedy sequence is the plan for N, so
the smallest N whose worst-pair expected ΔBIC reaches 10 is read off the same run.

Noise σ: the best rival's residual RMS (n − k degrees of freedom), floored at the
data's reading resolution's rounding noise (step/√12: whole-mm readings are never
better than 0.29 mm).

Limits (where the plan may go): cantilever lengths from the robot's d3 range minus
the part the deployer swallows (``boom_length_offset_m``), pitches as asked (default:
0, 45, 90° within the robot's pitch range, and the data's own: gravity scales with
cos θ2, pre-curvature does not), loads from 0 to a maximum (twice the data's largest,
and no more root moment than the data applied), and at each length no more load than
bends the boom (by the best rival) to the largest deflection/length ratio the data
reached: linear beam theory holds there, and it is a load the experimenter already dared.
"""

from __future__ import annotations

from .design_deflection import (GRID_LENGTHS, GRID_LOAD_STEPS, PLAN_COLUMNS, PLAN_UNITS, Limits, Plan,  # noqa: F401
                                candidate_grid, limits_for, load_limit, plan_deflection, plan_limits, plot_plan,
                                random_plan, robot_limits)
from .design_plans import read_measurement_files, read_plan, write_plan  # noqa: F401
from .design_rivals import Rival, noise_estimate, reading_resolution, rival_models  # noqa: F401
from .design_search import MAX_PLAN, TARGET_DELTA_BIC, expected_extra_chi2, plan_from_rivals  # noqa: F401
