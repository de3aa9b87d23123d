"""The Typer app and the little every command shares: errors, JSON, paths.

Commands live in the sibling modules (one per area) and only parse, call the
library and print. ``command`` wraps each so that a ``LongreachError`` becomes one
line on stderr and exit code 2, and Ctrl-C exits 130 (SIGTERM 143) without a traceback; the
``Group`` does the same for click's usage errors (a bad value type, an unknown or
missing option). Values are checked before any work in :mod:`longreach.cli.checks`.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any, Callable

import typer
from typer.core import TyperCommand, TyperGroup

try:  # newer typer vendors click: its usage errors are then typer's own copies of click's
    from typer._click import exceptions as click_errors
    from typer._click.utils import echo
except ImportError:  # pragma: no cover - typer on the public click
    from click import exceptions as click_errors
    from click.utils import echo

from ..errors import LongreachError
from ..resources import resource


class OneLineUsageError(click_errors.UsageError):
    """A usage error (unknown option, bad value type, missing option) told the way every
    other bad input is: one line naming the command and the option, exit 2."""

    def show(self, file=None) -> None:
        where = self.ctx.command_path if self.ctx is not None else "longreach"
        echo(f"{where}: error: {self.format_message()}", file=file or sys.stderr)


def _rich_help(obj, ctx) -> None:
    """--help drawn by rich (panels, the example) while errors keep click's one line:
    typer ties both to one markup mode, so the help asks for rich itself."""
    from typer import rich_utils

    rich_utils.rich_format_help(obj=obj, ctx=ctx, markup_mode="rich")


class Command(TyperCommand):
    """A command whose --help is drawn by rich (see :func:`_rich_help`)."""

    def format_help(self, ctx, formatter) -> None:
        from .help import fill_lazy

        fill_lazy(self)
        _rich_help(self, ctx)


class Group(TyperGroup):
    """The toolkit's command group: click's usage errors (several lines of usage and a
    hint) become one line, as the promise for bad input is one line, exit 2."""

    def format_help(self, ctx, formatter) -> None:
        _rich_help(self, ctx)

    def _one_line(self, exc: click_errors.UsageError) -> click_errors.UsageError:
        if isinstance(exc, (OneLineUsageError, click_errors.NoArgsIsHelpError)):
            return exc
        return OneLineUsageError(exc.format_message(), ctx=exc.ctx)

    def make_context(self, *args, **kwargs):
        try:
            return super().make_context(*args, **kwargs)
        except click_errors.UsageError as exc:
            raise self._one_line(exc) from None

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except click_errors.UsageError as exc:
            raise self._one_line(exc) from None


app = typer.Typer(
    cls=Group,
    name="longreach",
    help="Calibrate, run, evaluate and explain long-reach deployable-boom manipulators.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # errors stay one line (click's show); help is drawn by rich below
)

class _LazyConsole:
    """A rich ``Console`` made on first use: importing rich costs ~0.1 s, and parsing a
    command line (``--help``, shell completion, a usage error) never prints through it."""

    def __init__(self, **kwargs):
        self._kwargs = kwargs
        self._console = None

    def _real(self):
        if self._console is None:
            from rich.console import Console

            self._console = Console(**self._kwargs)
        return self._console

    def __getattr__(self, name: str):
        return getattr(self._real(), name)

    def __enter__(self):  # special methods bypass __getattr__ (rich's Live enters its console)
        return self._real().__enter__()

    def __exit__(self, *exc):
        return self._real().__exit__(*exc)


console = _LazyConsole()
err_console = _LazyConsole(stderr=True)

DEFAULT_ROBOT = resource("calibrations/giraf.toml")  # shipped with the package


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
                _error_line(label, str(exc))
                raise typer.Exit(exc.exit_code) from None
            except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError,
                    FileExistsError) as exc:
                # a path the checks before the work did not foresee (a folder vanished, a
                # read-only disk): still one line naming the path, never a traceback
                _error_line(label, f"{exc.filename or ''}: {exc.strerror or exc}")
                raise typer.Exit(2) from None
            except OSError as exc:
                # what the system refused on the way (a full disk, a folder that another
                # process filled meanwhile): one line naming the path, never a traceback
                where = f"{exc.filename}: " if exc.filename else ""
                _error_line(label, f"{where}{exc.strerror or exc}")
                raise typer.Exit(2) from None
            except KeyboardInterrupt:  # a Ctrl-C, or a SIGTERM taken as one (io.stops)
                from ..io.stops import outcome

                word, code = outcome()
                err_console.print(f"longreach {label}: {word}", markup=False)
                raise typer.Exit(code) from None
            finally:
                # the effects files one command was allowed to run are not the next one's (a
                # command that never loaded the model has none to forget)
                if "longreach.physics.model" in sys.modules:
                    sys.modules["longreach.physics.model"].use_effects_files()

        from .help import prepare  # the panel, the example and rich-safe help texts

        (parent or app).command(name, cls=Command, **{**prepare(fn, label), **kwargs})(wrapper)
        return wrapper

    return decorate


def _error_line(label: str, text: str) -> None:
    text = " ".join(str(text).split())  # one line, whatever the message held
    err_console.print(f"longreach {label}: error: {text}", markup=False, highlight=False, soft_wrap=True)


def _jsonable(obj: Any) -> Any:
    np = sys.modules.get("numpy")  # never imported for a command that made no array
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if np is not None and isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if np is not None and isinstance(obj, np.generic):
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


def _print_version(value: bool) -> None:
    if value:
        from .. import __version__

        typer.echo(f"longreach {__version__}")
        raise typer.Exit()


@app.callback()
def _root(verbose: bool = typer.Option(False, "--verbose", "-v", help="log what the library does"),
          version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                       help="print the version and exit")) -> None:
    """Calibrate, run, evaluate and explain long-reach deployable-boom manipulators."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s",
                        handlers=[_StderrHandler()])


class _StderrHandler(logging.StreamHandler):
    """A logging handler writing to whatever ``sys.stderr`` is *now*. ``basicConfig``'s own
    keeps the stream of the first command; a second command in the same process (a test's
    CliRunner, a notebook) then logged into a closed stream: a '--- Logging error ---'
    traceback on stderr instead of the one warning line."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):  # StreamHandler.__init__ sets it; the property always answers sys.stderr
        pass
