"""The Typer app and the little every command shares: errors, JSON, paths.

Commands live in the sibling modules (one per area) and only parse, call the
library and print. ``command`` wraps each so that a ``LongreachError`` becomes one
line on stderr and exit code 2, and Ctrl-C exits 130 without a traceback.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np
import typer
from rich.console import Console

from ..errors import LongreachError

app = typer.Typer(
    name="longreach",
    help="Calibrate, run, evaluate and explain long-reach deployable-boom manipulators.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

console = Console()
err_console = Console(stderr=True)

DEFAULT_ROBOT = Path(__file__).resolve().parents[2] / "calibrations" / "giraf.toml"


def command(name: str, parent: typer.Typer | None = None, label: str | None = None, **kwargs) -> Callable:
    """Register ``fn`` as ``longreach NAME`` (or NAME of a sub-app ``parent``, shown as
    ``label`` in messages) with the toolkit's error handling."""
    label = label or name

    def decorate(fn: Callable) -> Callable:
        @functools.wraps(fn)
        def wrapper(*args, **kw):
            try:
                return fn(*args, **kw)
            except LongreachError as exc:
                err_console.print(f"longreach {label}: error: {exc}", markup=False, highlight=False, soft_wrap=True)
                raise typer.Exit(exc.exit_code) from None
            except KeyboardInterrupt:
                err_console.print(f"longreach {label}: interrupted", markup=False)
                raise typer.Exit(130) from None
            finally:
                # the effects files one command was allowed to run are not the next one's
                from ..physics.model import use_effects_files

                use_effects_files()

        (parent or app).command(name, **kwargs)(wrapper)
        return wrapper

    return decorate


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def emit_json(payload: dict) -> None:
    """Print exactly one JSON object on stdout."""
    sys.stdout.write(json.dumps(_jsonable(payload)) + "\n")
    sys.stdout.flush()


def split_names(text: str | None) -> list[str]:
    """'a,b , c' → ['a', 'b', 'c']; None/'' → []."""
    if not text:
        return []
    return [t.strip() for t in text.split(",") if t.strip()]


@app.callback()
def _root(verbose: bool = typer.Option(False, "--verbose", "-v", help="log what the library does")) -> None:
    """Calibrate, run, evaluate and explain long-reach deployable-boom manipulators."""
    import logging

    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
