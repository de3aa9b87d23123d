"""Reading and writing: tables with units, TOML files, atomic outputs, provenance."""

from .files import atomic_path, atomic_write_bytes, atomic_write_text, claim_output, file_sha256, provenance
from .tables import read_table, require_columns, write_parquet, write_table, read_parquet_meta
from .tomlio import load_toml, save_toml

__all__ = [
    "atomic_path", "atomic_write_bytes", "atomic_write_text", "claim_output", "file_sha256", "provenance",
    "read_table", "require_columns", "write_parquet", "write_table", "read_parquet_meta",
    "load_toml", "save_toml",
]
