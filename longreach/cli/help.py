"""What every command's ``--help`` shows besides its options: the panel it sits in on
``longreach --help``, and a worked example (the README's own commands).

The help is rendered by rich: ``[plant]`` in a help text would be read as markup, so
every help text is escaped here once, where the command is registered.
"""

from __future__ import annotations

import inspect
import re
import typing
from pathlib import Path

PANELS = {
    "Calibrate": ("calibrate-ei", "fit-vibration", "calibrate-camera"),
    "Explain": ("simulate", "compare", "diagnose", "history", "loop", "design"),
    "Evaluate": ("import-trials", "tube-report", "build-map", "pick-speed", "compare-maps"),
    "Run": ("run-grid", "boom-test", "route"),
    "Dynamic model": ("compare-grid", "fit-plant", "fit-blossoming", "design-grid"),
    "Hardware": ("doctor", "measure-poses"),
}

DATA = "../shared/data/giraf"
CANTILEVER = f"{DATA}/cantilever_deflection/deflection_test_040425.csv"

EXAMPLES = {
    "calibrate-ei": f"longreach calibrate-ei {CANTILEVER} --tip-mass-kg 0.025484 --rho-kg-m 0.188 --json",
    "fit-vibration": f"longreach fit-vibration {DATA}/resonance_step_velocity/*_trial1.csv --out freqs.csv",
    "calibrate-camera": f"longreach calibrate-camera {DATA}/camera_calibration/*.png --board 8x5 "
                        "--square-mm 9.56 --save oakd.toml",
    "simulate deflection": "longreach simulate deflection hidden_shoulder --at plan.csv --out plan_results.csv",
    "simulate vibration": "longreach simulate vibration hidden_shoulder --out freqs.csv",
    "simulate poses": "longreach simulate poses hidden_shoulder --out poses.csv",
    "compare": f"longreach compare {CANTILEVER} --model cal.toml",
    "diagnose": f"longreach diagnose {CANTILEVER} --tip-mass-kg 0.025484 --rho-kg-m 0.188 --save cal.toml",
    "history": "longreach history cal.toml",
    "loop": "longreach loop --truth hidden_shoulder --out out/loop",
    "design": f"longreach design {CANTILEVER} --tip-mass-kg 0.025484 --rho-kg-m 0.188 --n 8 --out plan.csv",
    "import-trials": f"longreach import-trials {DATA}/grid/processed/*.csv --mapping experiments/giraf_grid.toml "
                     "--out RUN",
    "tube-report": "longreach tube-report RUN",
    "build-map": "longreach build-map RUN/tubes.parquet --out RUN/error_map.parquet",
    "pick-speed": "longreach pick-speed --map RUN/error_map.parquet --hooks experiments/giraf_hooks.csv "
                  "--max-error-mm 15",
    "compare-maps": "longreach compare-maps BEFORE/error_map.parquet AFTER/error_map.parquet",
    "run-grid": "longreach run-grid --out out/run --workers 2",
    "boom-test": "longreach boom-test --pi off --plot out/boom",
    "route": "longreach route --max-error-mm 15 --plot out/route",
    "doctor": "longreach doctor",
    "measure-poses": "longreach measure-poses --out poses.csv",
    "compare-grid": "longreach compare-grid RUN --truth experiments/giraf_twin.toml",
    "fit-plant": "longreach fit-plant RUN --out twin.toml",
    "design-grid": "longreach design-grid RUN --between twin_a.toml,twin_b.toml --n 6 --out plan_grid.toml",
    "fit-blossoming": f"longreach fit-blossoming {DATA}/deployer_blossoming/*.csv --out blossoming.toml",
}


def _plant_effects() -> str:
    from .dynamic import _effects_help

    return _effects_help()


# placeholders in help texts that are costly to fill (they import a registry): filled when a
# --help is drawn, so parsing a command line never pays for them
LAZY = {"{plant_effects}": _plant_effects}


def fill_lazy(command) -> None:
    """Replace the LAZY placeholders in ``command``'s option help texts (once)."""
    for param in getattr(command, "params", []):
        text = getattr(param, "help", None)
        if text:
            for key, fill in LAZY.items():
                if key in text:
                    text = text.replace(key, escape(fill()))
            param.help = text


def panel(name: str) -> str | None:
    for title, names in PANELS.items():
        if name in names:
            return title
    return None


def example(label: str) -> str | None:
    return EXAMPLES.get(label)


def _metavar(annotation) -> str | None:
    """A plain metavar for the option's type (``PATH``, not ``<list[Path]>``)."""
    origin = typing.get_origin(annotation)
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if origin in (list, typing.List) and args:
        inner = _metavar(args[0])
        return inner and f"{inner}…"
    if origin is typing.Union and len(args) == 1:
        return _metavar(args[0])
    return {Path: "PATH", float: "NUMBER", int: "INT", str: "TEXT"}.get(annotation)


_ESCAPED: set[int] = set()


# rich.markup.escape's rule, without importing rich when a command is registered (rich is
# imported only to draw a --help): a backslash before every "[" that would open a tag
_TAG = re.compile(r"(\\*)(\[[a-z#/@][^[]*?])")


def escape(text: str) -> str:
    return _TAG.sub(lambda m: m.group(1) * 2 + "\\" + m.group(2), text)


def prepare(fn, label: str) -> dict:
    """Escape the help texts of ``fn``'s options for rich, give them plain metavars, and
    return the keyword arguments (panel, epilog) the command is registered with."""
    hints = typing.get_type_hints(fn)
    for pname, param in inspect.signature(fn).parameters.items():
        info = param.default
        if not hasattr(info, "help") or id(info) in _ESCAPED:
            continue
        _ESCAPED.add(id(info))  # option objects are shared between commands: escape once
        if info.help:
            info.help = escape(info.help)
        if type(info).__name__ == "OptionInfo" and getattr(info, "metavar", None) is None:
            info.metavar = "" if hints.get(pname) is bool else _metavar(hints.get(pname))
    extra = {}
    if example(label):
        extra["epilog"] = escape(f"Example:  {example(label)}")
    if panel(label.split()[0]) and " " not in label:
        extra["rich_help_panel"] = panel(label)
    if fn.__doc__:  # paragraphs kept, the docstring's line breaks not
        paragraphs = inspect.cleandoc(fn.__doc__).split("\n\n")
        extra["help"] = escape("\n\n".join(" ".join(p.split()) for p in paragraphs))
    return extra
