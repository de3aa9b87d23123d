"""Lazy package exports (PEP 562): a package's names are imported on first use, so that
importing one small submodule — or ``longreach.cli`` to parse a command line — does not
import every heavy sibling (scipy, pandas, pyarrow, numba) first."""

from __future__ import annotations

import importlib
import importlib.util
import sys


def lazy_exports(package: str, table: dict[str, str]):
    """``__getattr__, __dir__`` for ``package``: ``name`` comes from the submodule ``table[name]``
    (relative to ``package``) the first time it is asked for, and is then cached."""

    def __getattr__(name: str):
        if name not in table:  # a submodule the eager __init__ used to import as a side effect
            if name.startswith("__") or importlib.util.find_spec(f"{package}.{name}") is None:
                raise AttributeError(f"module {package!r} has no attribute {name!r}")
            return importlib.import_module(f"{package}.{name}")
        value = getattr(importlib.import_module(table[name], package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(table))

    return __getattr__, __dir__
