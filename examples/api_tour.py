"""A tour of longreach's Python API, notebook-style: each ``# %%`` is a cell (Jupyter, VS Code,
Spyder run them one by one; ``python examples/api_tour.py OUT_DIR`` runs them all).

The authors' data are read in place from ``../shared/data/giraf`` (or ``$LONGREACH_GIRAF``);
everything written goes under OUT_DIR (default: a temporary folder). docs/api.md explains
each function; tests/api/test_tour.py runs this file.
"""

# %% Setup: where the data are, where the outputs go
import os
import sys
import tempfile
from pathlib import Path

import longreach as lr

HERE = Path(__file__).resolve().parent
GIRAF = Path(os.environ.get("LONGREACH_GIRAF", HERE.parents[1] / "shared" / "data" / "giraf"))
OUT = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="longreach_tour_"))
OUT.mkdir(parents=True, exist_ok=True)
DEFLECTION = GIRAF / "cantilever_deflection" / "deflection_test_040425.csv"

# %% Calibrate EI on the authors' cantilever test (their end cap 0.025484 kg, ρ = 0.188 kg/m)
cal = lr.calibrate_ei(DEFLECTION, tip_mass_kg=0.025484, rho_kg_m=0.188)
print(cal)                      # the short repr: EI, RMS, n
print(cal.report())             # the text `longreach calibrate-ei` prints
print(f"EI = {cal.EI_Nm2:.3f} N·m² (95% CI {cal.EI_ci95_Nm2[0]:.2f}–{cal.EI_ci95_Nm2[1]:.2f}), "
      f"RMS {cal.rms_m * 1e3:.2f} mm")

# %% Which effect is the base model missing? (the same end cap and density)
diag = lr.diagnose(DEFLECTION, tip_mass_kg=0.025484, rho_kg_m=0.188)
print(diag)
print(diag.report())

# %% A 2-trial grid on the simulator: one pitch, one length, two speeds, one repetition
spec = lr.grid_spec(pitch_deg=[0], length_m=[0.6], speed_mm_s=[17, 80], repetitions=1)
grid = lr.run_grid(OUT / "run", spec, seed=0)
print(grid.report())

# %% Task tubes and task error per condition, and the fastest speed under ē = 4 mm
tubes = lr.tube_report(grid)
print(tubes.report())
speed = lr.pick_speed(tubes, 0.004, pitch_deg=0, length_m=0.6)
print(speed.report())

# %% Figures drawn into axes the caller owns (no pyplot: a Figure made with matplotlib.figure)
from matplotlib.figure import Figure

fig = Figure(figsize=(11, 8), layout="constrained")
axes = fig.subplots(2, 2)
cal.plot(ax=axes[0, 0])
diag.plot(ax=axes[0, 1])
tubes.plot(ax=axes[1, 0])
speed.plot(ax=axes[1, 1])
fig.savefig(OUT / "api_tour.png", dpi=100)
print(f"wrote {OUT / 'api_tour.png'}")

# %% Everything as plain data: each result's to_dict() is its command's --json body
summary = {"EI_Nm2": cal.to_dict()["EI_Nm2"], "selected": diag.to_dict()["selected"],
           "n_ok": grid.to_dict()["n_ok"], "e_m": [c["e_m"] for c in tubes.to_dict()["conditions"]],
           "speed_mm_s": speed.to_dict()["speed_mm_s"]}
print(summary)
