"""Checks of command-line values before any work starts: numbers, choices, paths.

Every check raises :class:`OptionError` (a ``LongreachError``: one line, exit 2) that
names the option and says what it must be, so a command refuses bad input before it
reads a file or writes one. Commands call these first; nothing is half-done after.

Outputs: an existing file at an output path is replaced only with ``--overwrite``,
except a command's *default* output (not named by the user) that the toolkit itself
wrote before (a parquet file carrying longreach metadata): re-running a command over
its own result is normal, replacing a user's file silently is not.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Optional, Sequence

from ..errors import ConfigError
from ..resources import resolve
from ..io.files import is_own  # the one test of "the toolkit wrote this"


class OptionError(ConfigError):
    """A command-line value is unusable (not finite, out of range, wrong kind of path)."""


def _fmt(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def number(option: str, value, *, gt: float | None = None, ge: float | None = None, lt: float | None = None,
           le: float | None = None, unit: str = "", why: str = ""):
    """``value`` (or None) if finite and inside the bounds, else an OptionError naming ``option``."""
    if value is None:
        return None
    u = f" {unit}" if unit else ""
    tail = f" ({why})" if why else ""
    if not math.isfinite(float(value)):
        raise OptionError(f"{option} {_fmt(value)}: must be a finite number{f' ({unit})' if unit else ''}{tail}")
    for bound, ok, word in ((gt, lambda v, b: v > b, ">"), (ge, lambda v, b: v >= b, "≥"),
                            (lt, lambda v, b: v < b, "<"), (le, lambda v, b: v <= b, "≤")):
        if bound is not None and not ok(value, bound):
            raise OptionError(f"{option} {_fmt(value)}: must be {word} {_fmt(bound)}{u}{tail}")
    return value


def positive(option: str, value, unit: str = "", why: str = ""):
    return number(option, value, gt=0, unit=unit, why=why)


def nonnegative(option: str, value, unit: str = "", why: str = ""):
    return number(option, value, ge=0, unit=unit, why=why)


def choice(option: str, value: Optional[str], choices: Sequence[str]) -> Optional[str]:
    if value is not None and value not in choices:
        raise OptionError(f"{option} '{value}': must be one of {', '.join(choices)}")
    return value


def model_options(tip_mass_kg: float | None, rho_kg_m: float | None) -> None:
    """The shared boom options: a tip mass is ≥ 0 kg, a linear density > 0 kg/m."""
    nonnegative("--tip-mass-kg", tip_mass_kg, "kg")
    positive("--rho-kg-m", rho_kg_m, "kg/m")


# ------------------------------------------------------------------------------ paths

def _file_ancestor(path: Path) -> Path | None:
    """The first existing ancestor of ``path`` that is a file (so nothing can go under it)."""
    for parent in path.parents:
        if parent.exists():
            return parent if not parent.is_dir() else None
    return None


# options that take the bare name of a file longreach ships (longreach.resources)
SHIPPED_NAMES = ("--spec", "--truth", "TRUTH")


def writable(option: str, path: Optional[Path]) -> Optional[Path]:
    """Can ``path`` be written (made, with its missing folders)? Asked of its nearest existing
    folder (``access``: the permissions, a read-only disk, an immutable folder), without
    writing anything. Checked before the work, so a command with two outputs never writes the
    first and then fails on the second."""
    import os

    if path is None:
        return None
    folder = next((p for p in [path, *path.parents] if p.is_dir()), None)
    if folder is not None and not os.access(folder, os.W_OK | os.X_OK):
        raise OptionError(f"{option} {path}: cannot write in {folder} (permission denied); choose another {option}")
    return path


def input_file(option: str, path: Optional[Path], what: str = "file") -> Optional[Path]:
    if path is None:
        return None
    if path.is_dir():
        raise OptionError(f"{option} {path}: is a folder; give the {what}")
    if not path.is_file() and option in SHIPPED_NAMES and resolve(path).is_file():
        return resolve(path)  # a shipped spec or truth named bare, e.g. --spec grid_375
    if not path.is_file():
        raise OptionError(f"{option} {path}: no such file (the {what})")
    return path


def input_files(option: str, paths: Iterable[Path], what: str = "file") -> None:
    for p in paths or []:
        input_file(option, p, what)


def input_dir(option: str, path: Optional[Path], what: str = "folder") -> Optional[Path]:
    if path is None:
        return None
    if path.exists() and not path.is_dir():
        raise OptionError(f"{option} {path}: is a file; give the {what}")
    if not path.is_dir():
        raise OptionError(f"{option} {path}: no such folder (the {what})")
    return path


def output_dir(option: str, path: Optional[Path]) -> Optional[Path]:
    """A folder to write into (made when absent): neither a file nor under one."""
    if path is None:
        return None
    if path.exists() and not path.is_dir():
        raise OptionError(f"{option} {path}: exists and is not a folder (a file); give a folder")
    anc = _file_ancestor(path)
    if anc is not None:
        raise OptionError(f"{option} {path}: {anc} is a file, so no folder can be made under it")
    return writable(option, path)


def _file_path(option: str, path: Path) -> None:
    """``path`` can be a file: not a folder, and not under an existing file."""
    if path.is_dir():
        raise OptionError(f"{option} {path}: is a folder; give a file path")
    anc = _file_ancestor(path)
    if anc is not None:
        raise OptionError(f"{option} {path}: {anc} is a file, so nothing can be written under it")


def output_file(option: str, path: Optional[Path], overwrite: bool, suffixes: Sequence[str] | None = None,
                default: bool = False) -> Optional[Path]:
    """A file to write: not a folder, not under a file, of a known suffix, and not an
    existing file unless ``overwrite`` (or ``default`` and the toolkit's own output)."""
    if path is None:
        return None
    _file_path(option, path)
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise OptionError(f"{option} {path}: unknown output format '{path.suffix}' "
                          f"(use {' or '.join(sorted(set(suffixes)))})")
    if path.exists() and not overwrite and not (default and is_own(path)):
        raise OptionError(f"{option} {path}: exists; pass --overwrite to replace it, or choose another path")
    return writable(option, path)


def own_or_new(option: str, path: Optional[Path], what: str, own_header: bytes | None = None) -> Optional[Path]:
    """An output the toolkit writes again on every run (a fitted truth and its history, a
    written effect): absent, or a file longreach wrote itself (``is_own``, or a file that
    starts with ``own_header``). A user's file of that name is never replaced, and a folder
    or a path under a file is refused here, before any work."""
    if path is None:
        return None
    _file_path(option, path)
    if path.exists() and not is_own(path):
        mine = False
        if own_header is not None and path.is_file():
            with open(path, "rb") as fh:
                mine = fh.read(len(own_header)) == own_header
        if not mine:
            article = "an" if what[:1] in "aeiou" else "a"
            raise OptionError(f"{option} {path}: exists and is not {article} {what} longreach wrote; it is never replaced "
                              f"(choose another {option})")
    writable(option, path)
    return path
