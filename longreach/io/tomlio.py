"""TOML for the small human-edited files (robot, calibrations, truths, specs)."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import tomli_w

from ..errors import ConfigError
from .files import atomic_write_text


def load_toml(path: str | os.PathLike) -> dict:
    """The parsed TOML file; any unreadable file (missing, binary, not UTF-8, bad syntax) is
    one ConfigError line naming it. Schemas: ``longreach.io.schema.load_checked``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file" + (" (it is a folder)" if path.is_dir() else ""))
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    if b"\x00" in raw:
        raise ConfigError(f"{path}: not a TOML file (binary content: a NUL byte at offset {raw.index(0)})")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line}); "
                          "TOML files are UTF-8") from None
    try:
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _plain(obj):
    """numpy scalars/arrays and tuples → TOML-serialisable python values."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_plain(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def save_toml(path: str | os.PathLike, data: dict, header: str = "") -> None:
    text = tomli_w.dumps(_plain(data))
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + "\n" + text
    atomic_write_text(path, text)
