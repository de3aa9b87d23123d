"""The package's shape (docs/architecture.md): imports follow the layer order, one
quaternion convention, and a command line that parses without the heavy libraries."""

from __future__ import annotations

import ast
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "longreach"

spec = importlib.util.spec_from_file_location("import_graph", ROOT / "docs" / "import_graph.py")
graph = importlib.util.module_from_spec(spec)
spec.loader.exec_module(graph)

# imports against the layer order that were there before this test; each is a lazy import in
# a function (a dependency all the same). A new one fails the test: move the code, not the list.
KNOWN_UPWARD = {
    # the robot file's schema builds the [trial]/[controller]/[plant] tables from the dataclasses
    ("longreach.io.schema", "longreach.control.task"),
    ("longreach.io.schema", "longreach.control.trial"),
    ("longreach.io.schema", "longreach.drivers.sim.truth"),
    # calibrate-ei's coverage check simulates readings with analysis' simulator
    ("longreach.calibration.coverage", "longreach.analysis.measurements"),
    ("longreach.calibration.coverage", "longreach.analysis.simulate"),
}

HEAVY = ("pandas", "scipy", "pyarrow", "matplotlib", "numba", "pydantic", "rich")


def upward(edges):
    return {(a, b) for a, b in edges if graph.rank(graph.layer_of(b)) > graph.rank(graph.layer_of(a))}


def test_every_module_is_in_a_layer():
    layers = {graph.layer_of(graph.module_name(p)) for p in PKG.rglob("*.py")}
    assert layers <= set(graph.LAYERS + graph.FOUNDATION + graph.TOP), layers - set(graph.LAYERS)


def test_imports_follow_the_layer_order():
    edges = graph.module_edges()
    assert ("longreach.control.trial", "longreach.kinematics.rotation") in edges  # the scan sees imports
    assert ("longreach.drivers.sim.robot", "longreach.kinematics.rotation") in edges
    bad = upward(edges) - KNOWN_UPWARD
    assert not bad, "imports against kinematics → physics → calibration → drivers → control → experiments " \
                    f"→ analysis → cli: {sorted(bad)}"
    assert not KNOWN_UPWARD - upward(edges), "an exception that no longer exists: drop it from KNOWN_UPWARD"


def test_the_layer_check_catches_an_upward_import():
    assert upward({("longreach.drivers.hardware.emulators.world", "longreach.control.reference")})
    assert not upward({("longreach.control.reference", "longreach.kinematics.rotation")})


def test_the_committed_import_graph_is_the_codes():
    r = subprocess.run([sys.executable, str(ROOT / "docs" / "import_graph.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


# ---- one quaternion convention ------------------------------------------------------------
ROTATION = PKG / "kinematics" / "rotation.py"
ROTATION_KERNELS = PKG / "kinematics" / "rotation_kernels.py"  # its compiled twin, the same order
OTHER_ORDER = re.compile(r"\(\s*w\s*,\s*x\s*,\s*y\s*,\s*z\s*\)|scalar[ _-]first|\bwxyz\b", re.I)


def convention_problems(path: Path, text: str) -> list[str]:
    """What in a module (outside kinematics/rotation.py) makes or orders quaternions itself."""
    out = []
    for node in ast.walk(ast.parse(text)):
        # a name that starts a word with "quat" (not "adequate"), or slerp
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and re.search(r"(?<![a-z])quat|slerp", node.name, re.I):
            out.append(f"{path}:{node.lineno}: defines {node.name}() (quaternions live in kinematics/rotation.py)")
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            if any(m.startswith("scipy.spatial.transform") for m in mods):
                out.append(f"{path}:{node.lineno}: imports scipy.spatial.transform (use kinematics/rotation.py)")
    out += [f"{path}: mentions another quaternion order: {m.group(0)!r}" for m in OTHER_ORDER.finditer(text)]
    return out


def test_one_quaternion_convention_in_the_package():
    problems = []
    for path in sorted(PKG.rglob("*.py")):
        if path not in (ROTATION, ROTATION_KERNELS):
            problems += convention_problems(path.relative_to(ROOT), path.read_text(encoding="utf-8"))
    assert not problems, "\n".join(problems)
    assert "(x, y, z, w)" in ROTATION.read_text(encoding="utf-8")  # the one order, documented
    assert "(x, y, z, w)" in ROTATION_KERNELS.read_text(encoding="utf-8")


def test_the_convention_search_finds_a_second_convention():
    snippet = ('"""Quaternions are (w, x, y, z)."""\nfrom scipy.spatial.transform import Rotation\n'
               "def mat_to_quat(R):\n    pass\n")
    assert len(convention_problems(Path("x.py"), snippet)) == 3


# ---- start-up -----------------------------------------------------------------------------
def _heavy_after(code: str, env=None) -> list[str]:
    probe = (f"import sys\ntry:\n    {code}\nexcept SystemExit:\n    pass\n"
             f"print('HEAVY=' + ','.join(m for m in {HEAVY!r} if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    line = [x for x in r.stdout.splitlines() if x.startswith("HEAVY=")][-1]
    return [m for m in line[len("HEAVY="):].split(",") if m]


def test_importing_the_cli_imports_no_heavy_library():
    assert _heavy_after("import longreach.cli") == []
    assert _heavy_after("import longreach") == []


def test_help_and_completion_import_no_heavy_library():
    import os

    # --help is drawn by rich (panels, examples): rich, and nothing heavier
    assert _heavy_after("sys.argv = ['longreach', '--help']; import longreach.cli; longreach.cli.main()") == ["rich"]
    # its effect list (the plant registry, with its schema) is filled in only now
    assert _heavy_after("sys.argv = ['longreach', 'fit-plant', '--help']; import longreach.cli; "
                        "longreach.cli.main()") == ["pydantic", "rich"]
    env = {**os.environ, "_LONGREACH_COMPLETE": "complete_bash", "COMP_WORDS": "longreach run-grid --sp",
           "COMP_CWORD": "2"}
    heavy = _heavy_after("sys.argv = ['longreach']; import longreach.cli; longreach.cli.main()", env)
    assert [m for m in heavy if m != "pydantic"] == []  # typer's completion itself imports pydantic


def test_the_start_up_probe_sees_a_heavy_import():
    assert "pandas" in _heavy_after("import longreach.io.tables")
