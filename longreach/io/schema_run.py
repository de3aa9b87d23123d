"""The schema of a RUN's ``run.toml`` (what ``run-grid`` was started with; read by ``--resume``).

``seed``, ``backend``, ``spec`` (the grid spec as given, checked as a grid spec), ``robot``
and ``model`` (``{path, sha256}``), ``backend_options`` (a table), and one ``{path, sha256}``
table per file option of the backend (the sim's ``truth``; a backend of a lab may have
others, so any further key must be such a table).
"""

from __future__ import annotations

from typing import Any

from pydantic import ConfigDict, create_model, model_validator

from .schema import _Table, schema


class FileIdent(_Table):
    path: str
    sha256: str


class _RunBase(_Table):
    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False)

    seed: int
    backend: str
    robot: FileIdent
    model: FileIdent
    backend_options: dict[str, Any] = {}

    @model_validator(mode="after")
    def _file_options(self):
        for key, value in (self.model_extra or {}).items():
            try:
                FileIdent.model_validate(value)
            except Exception:
                raise ValueError(f"{key} must be a table {{path, sha256}} (a file option of the backend)") from None
        return self


def run_file():
    """The run.toml model: its ``spec`` is checked as a grid spec."""
    return create_model("RunFile", __base__=_RunBase, spec=(schema("grid"), ...))
