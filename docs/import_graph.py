"""The package's import graph, from the code (ast): which layer imports which.

    python docs/import_graph.py            # rewrite the drawing in docs/architecture.md
    python docs/import_graph.py --check    # exit 1 if the drawing is not the code's

Every import counts, the ones inside functions too (lazy imports are still dependencies).
Nodes are the layers (``longreach/<layer>/`` or a top-level module); an edge A → B means
some module of A imports one of B. tests/test_architecture.py checks the edges against
the layer order and that the committed drawing is current.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "longreach"
DOC = ROOT / "docs" / "architecture.md"
BEGIN, END = "<!-- import-graph: begin (docs/import_graph.py writes this) -->", "<!-- import-graph: end -->"

# the layer order: a layer may import the ones before it, never one after it
LAYERS = ["kinematics", "physics", "calibration", "drivers", "control", "experiments", "analysis", "cli"]
# importable from every layer: errors, files and tables, the robot description, figure style, lazy exports
FOUNDATION = ["errors", "io", "robot", "robot_defaults", "resources", "plotting", "_lazy", "__init__"]
# above every layer: the demo script and `python -m longreach`
TOP = ["demo", "__main__", "api", "results", "results_runs"]  # the Python API beside the CLI


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Absolute names of the longreach modules ``path`` imports (anywhere in it)."""
    me = module_name(path)
    pkg = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "longreach"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] == "longreach":
                out.add(mod)
                out |= {f"{mod}.{a.name}" for a in node.names}  # `from . import checks` is a module
    return {m for m in out if _exists(m)}


def _exists(mod: str) -> bool:
    p = PKG.parent / Path(*mod.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


# top-level modules that belong to a layer: the plain-text reports and the model builder
# are analysis (the CLI prints through them; the Python API returns them)
ALIASES = {"reports": "analysis", "modelbuild": "analysis"}


def layer_of(mod: str) -> str:
    parts = mod.split(".")
    layer = parts[1] if len(parts) > 1 else "__init__"
    return ALIASES.get(layer, layer)


def module_edges() -> set[tuple[str, str]]:
    """(importer, imported) module pairs inside the package."""
    edges = set()
    for path in sorted(PKG.rglob("*.py")):
        me = module_name(path)
        edges |= {(me, m) for m in imports_of(path) if m != me}
    return edges


def layer_edges() -> set[tuple[str, str]]:
    return {(layer_of(a), layer_of(b)) for a, b in module_edges() if layer_of(a) != layer_of(b)}


def rank(layer: str) -> int:
    if layer in FOUNDATION:
        return -1
    if layer in TOP:
        return len(LAYERS)
    return LAYERS.index(layer)


def mermaid() -> str:
    edges = sorted(layer_edges(), key=lambda e: (rank(e[0]), e[0], rank(e[1]), e[1]))
    base = {b for a, b in edges if b in FOUNDATION}
    lines = ["```mermaid", "flowchart TD"]
    for layer in LAYERS + TOP:
        if any(layer in e for e in edges):
            lines.append(f"    {layer.strip('_')}[{layer}]")
    lines.append("    subgraph foundation [importable from every layer]")
    lines += [f"        {b.strip('_')}[{b}]" for b in FOUNDATION if b in base]
    lines.append("    end")
    for a, b in edges:
        if b in FOUNDATION:
            continue  # every layer may: drawn once as the foundation box, not as 30 arrows
        arrow = " -. against the order .-> " if rank(b) > rank(a) else " --> "  # tests/test_architecture.py
        lines.append(f"    {a.strip('_')}{arrow}{b.strip('_')}")
    lines.append("```")
    return "\n".join(lines)


def drawing() -> str:
    return f"{BEGIN}\n{mermaid()}\n{END}"


def main(argv: list[str]) -> int:
    text = DOC.read_text(encoding="utf-8")
    if BEGIN not in text or END not in text:
        print(f"{DOC}: no import-graph markers", file=sys.stderr)
        return 2
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new = head + drawing() + tail
    if "--check" in argv:
        if new != text:
            print(f"{DOC}: the import graph is not the code's (run python docs/import_graph.py)", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new, encoding="utf-8")
    print(f"wrote the import graph into {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
