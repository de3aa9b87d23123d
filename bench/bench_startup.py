"""Start-up: `longreach --help` and a shell completion against `python -c "import typer"`.

Every command, every spawned grid worker and every <TAB> pays the start-up; issue 12/14's
target is ≤ 0.3 s for both (typer alone: ~0.08 s on an idle 2-core machine). Measured as
the best of N runs in fresh processes (hyperfine's min), the baseline in the same run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent
RUNS = 7


def _best(cmd: list[str], env=None) -> float:
    best = float("inf")
    for _ in range(RUNS):
        t0 = time.perf_counter()
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, check=False)
        best = min(best, time.perf_counter() - t0)
    return best


def run() -> list[dict]:
    exe = str(BIN / "longreach") if (BIN / "longreach").exists() else None
    cli = [exe] if exe else [sys.executable, "-m", "longreach"]
    typer_s = _best([sys.executable, "-c", "import typer"])
    help_s = _best(cli + ["--help"])
    env = {**os.environ, "_LONGREACH_COMPLETE": "complete_bash", "COMP_WORDS": "longreach run-grid --sp",
           "COMP_CWORD": "2"}
    complete_s = _best(cli, env)
    return [
        {"name": "start-up: python -c 'import typer' (baseline)", "value": typer_s, "unit": "s",
         "baseline": typer_s, "ratio": 1.0, "target": None},
        {"name": "start-up: longreach --help", "value": help_s, "unit": "s", "baseline": typer_s,
         "ratio": help_s / typer_s, "target": "<= 0.3 s"},
        {"name": "start-up: shell completion (run-grid --sp<TAB>)", "value": complete_s, "unit": "s",
         "baseline": typer_s, "ratio": complete_s / typer_s, "target": "<= 0.3 s"},
    ]
