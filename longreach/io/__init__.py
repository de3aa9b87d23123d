"""Reading and writing: tables with units, TOML files, atomic outputs, provenance.

The names below are imported from their submodules on first use (``longreach._lazy``):
``io.files`` and ``io.tomlio`` cost no pandas or pyarrow."""

from .._lazy import lazy_exports

__all__ = [
    "atomic_path", "atomic_write_bytes", "atomic_write_text", "claim_output", "file_sha256", "provenance",
    "read_table", "require_columns", "write_parquet", "write_table", "read_parquet_meta",
    "load_toml", "save_toml",
]
__getattr__, __dir__ = lazy_exports(__name__, {
    **dict.fromkeys(["atomic_path", "atomic_write_bytes", "atomic_write_text", "claim_output", "file_sha256",
                     "provenance"], ".files"),
    **dict.fromkeys(["read_table", "require_columns", "write_parquet", "write_table", "read_parquet_meta"], ".tables"),
    **dict.fromkeys(["load_toml", "save_toml"], ".tomlio"),
})
