"""`import longreach` stays cheap: no matplotlib, no backend change; the API arrives on first use."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_import_does_not_import_matplotlib_or_the_api():
    out = _run("import sys, longreach as lr; print(sorted(m for m in sys.modules if m.startswith(('matplotlib', "
               "'longreach.api', 'longreach.results', 'longreach.cli'))))")
    assert out.strip() == "[]"


def test_api_names_are_lazy_and_listed():
    out = _run("import sys, longreach as lr; f = lr.calibrate_ei; print(f.__module__, 'calibrate_ei' in dir(lr), "
               "'matplotlib' in sys.modules, lr.CalibrationResult.__module__)")
    assert out.split() == ["longreach.api", "True", "False", "longreach.results"]
    import longreach

    with pytest.raises(AttributeError, match="no attribute 'calibrate_eye'"):
        longreach.calibrate_eye  # noqa: B018


def test_plotting_keeps_the_users_backend_and_no_pyplot(giraf):
    """A figure from a result leaves a notebook's backend alone and never starts pyplot."""
    sheet = giraf / "cantilever_deflection" / "deflection_test_040425.csv"
    code = ("import sys, matplotlib; matplotlib.use('svg'); import longreach as lr; "
            f"r = lr.calibrate_ei({str(sheet)!r}); fig = r.plot(); "
            "print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules, type(fig).__name__)")
    assert _run(code).split() == ["svg", "False", "Figure"]
