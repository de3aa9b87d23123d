"""The samples files of a RUN (``RUN/samples/``), in their two forms, read in one go.

A RUN's ``samples/`` folder is one dataset of parquet files, every one with a
``trial_id`` column (DuckDB: ``read_parquet('RUN/samples/*.parquet', union_by_name = true)``):

``<trial_id>.parquet``   one trial, written whole (renamed into place) while a run goes
                         on, its own trial row as JSON in the metadata (``longreach_trial``).
``@compacted.parquet``   many trials, one after the other in index order, written when a
                         run has finished (``compact``); the metadata holds every trial's
                         row (``longreach_trials``) and its number of rows in the file
                         (``longreach_runs``: ``[[trial_id, n], …]``). ``@`` never occurs in
                         a trial id, so the name cannot be a trial's.

A trial that has a file of its own is read from it even when the compacted file holds it
too (a trial written again after the compaction; or a compaction killed between its
rename and the removal of the files it merged: both copies are then the same). Old runs
(one file per trial only) read as they are.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import DataError

COMPACTED = "@compacted.parquet"


def _unreadable(path: Path, exc: Exception) -> DataError:
    return DataError(f"{path}: cannot be read as parquet: {str(exc).splitlines()[0]}")


@dataclass
class Layout:
    """What ``samples/`` holds: the one-trial files and the compacted file's trials."""

    files: dict[str, Path] = field(default_factory=dict)           # trial_id → its own file
    compacted: Path | None = None
    compacted_rows: list[dict] = field(default_factory=list)       # the compacted file's trial rows
    runs: dict[str, tuple[int, int]] = field(default_factory=dict)  # trial_id → (first row, n) in it

    def ids(self) -> set[str]:
        return set(self.files) | set(self.runs)

    def has(self, trial_id: str) -> bool:
        return trial_id in self.files or trial_id in self.runs


def layout(sdir: Path) -> Layout:
    """List ``sdir`` (a RUN's samples folder; it may not exist)."""
    out = Layout()
    if not sdir.is_dir():
        return out
    for p in sdir.glob("*.parquet"):
        if p.name == COMPACTED:
            out.compacted = p
        elif not p.name.startswith("."):
            out.files[p.stem] = p
    if out.compacted is not None:
        try:
            meta = pq.read_metadata(out.compacted).metadata or {}
            runs = json.loads(meta[b"longreach_runs"])
            out.compacted_rows = json.loads(meta[b"longreach_trials"])
        except (pa.ArrowInvalid, OSError, KeyError, ValueError) as exc:
            raise _unreadable(out.compacted, exc) from None
        start = 0
        for tid, n in runs:
            out.runs[str(tid)] = (start, int(n))
            start += int(n)
    return out


def _parquet(path: Path, dictionary: tuple) -> pq.ParquetFile:
    """The file opened with those of the ``dictionary`` columns it has dictionary-encoded
    (its footer parsed once). Without pyarrow's pre-buffering: its asynchronous coalesced
    reads cost more CPU than they save on a local disk (3,460 one-trial files: 1.85 → 1.04 s;
    the 90 MB compacted file's three columns: about half), and the table read is the same."""
    pf = pq.ParquetFile(path, pre_buffer=False)
    enc = [c for c in dictionary if c in pf.schema_arrow.names]
    return pq.ParquetFile(path, read_dictionary=enc, metadata=pf.metadata, pre_buffer=False) if enc else pf


def _open(path: Path, want: list[str] | None, dictionary: tuple = ()) -> pa.Table:
    """One trial's file: only the ``want`` columns it has (all when None), without ``trial_id``;
    the ``dictionary`` columns dictionary-encoded (pandas: Categorical)."""
    try:
        pf = _parquet(path, dictionary)
        names = [c for c in pf.schema_arrow.names if c != "trial_id"]
        cols = names if want is None else [c for c in want if c in names]
        table = pf.read(columns=cols, use_threads=False).replace_schema_metadata(None)
        if not cols:  # no column: a table of the file's length (a read of none may give 0 rows)
            table = pa.table({"_": pa.nulls(pf.metadata.num_rows)}).drop_columns(["_"])
        return table
    except (pa.ArrowInvalid, OSError) as exc:  # cut short or not parquet: not the atomic writer's
        raise _unreadable(path, exc) from None


def _read_compacted(lay: Layout, want: list[str] | None, dictionary: tuple = ()) -> pa.Table | None:
    if lay.compacted is None:
        return None
    try:
        pf = _parquet(lay.compacted, dictionary)
        names = [c for c in pf.schema_arrow.names if c != "trial_id"]
        cols = names if want is None else [c for c in want if c in names]
        if not cols:
            return pa.table({"_": pa.nulls(pf.metadata.num_rows)}).drop_columns(["_"])
        return pf.read(columns=cols, use_threads=True).replace_schema_metadata(None)
    except (pa.ArrowInvalid, OSError) as exc:
        raise _unreadable(lay.compacted, exc) from None


def read_samples(lay: Layout, trial_ids: list[str], want: list[str] | None,
                 dictionary: tuple = ()) -> tuple[pa.Table | None, np.ndarray, np.ndarray]:
    """The samples of ``trial_ids`` (those with samples), in that order, without ``trial_id``:
    (table or None when no trial has a file, the trials read, their row counts).

    One-trial files are read on a few threads (pyarrow lets go of the GIL while it reads);
    the compacted file in one read, cut by its runs only where the order asks for it.
    """
    order = [t for t in trial_ids if lay.has(t)]
    own = [t for t in order if t in lay.files]
    with ThreadPoolExecutor(max_workers=min(8, (os.cpu_count() or 1) + 2)) as pool:
        tables = dict(zip(own, pool.map(lambda t: _open(lay.files[t], want, dictionary), own)))
    comp = _read_compacted(lay, want, dictionary) if any(t not in lay.files for t in order) else None
    parts, counts, seg = [], np.zeros(len(order), np.int64), None  # seg: a stretch of the compacted file
    for k, t in enumerate(order):
        if t in tables:
            if seg is not None:
                parts.append(comp.slice(*seg))
                seg = None
            parts.append(tables[t])
            counts[k] = tables[t].num_rows
            continue
        start, n = lay.runs[t]
        counts[k] = n
        if seg is not None and seg[0] + seg[1] == start:
            seg = (seg[0], seg[1] + n)
        else:
            if seg is not None:
                parts.append(comp.slice(*seg))
            seg = (start, n)
    if seg is not None:
        parts.append(comp.slice(*seg) if seg != (0, comp.num_rows) else comp)
    if not parts or not any(p.num_columns for p in parts):  # nothing, or no column asked for
        return None, np.array(order, dtype=object), counts
    table = parts[0] if len(parts) == 1 else pa.concat_tables(parts, promote_options="default")
    return table, np.array(order, dtype=object), counts


def trial_id_column(order: np.ndarray, counts: np.ndarray, ids: str):
    """The samples' ``trial_id`` column from the trials read and their row counts: an arrow
    string array (``ids="str"``, what pandas makes its ``str`` column of) or a pandas
    Categorical (``"category"``: no string per row at all)."""
    codes = np.repeat(np.arange(len(order), dtype=np.int32), counts)
    if ids == "category":
        import pandas as pd

        return pd.Categorical.from_codes(codes, categories=pd.Index(list(order), dtype=object))
    return pa.array(list(order), type=pa.string()).take(pa.array(codes))


def compact(run_dir: Path, index_ids: list[str], write_table) -> int:
    """Merge every one-trial file into ``@compacted.parquet`` (with the trials it already
    holds), in ``index_ids`` order then any others by name, and remove the merged files.

    The new compacted file is renamed into place whole before any file it merged is
    removed: a kill at any moment leaves every trial readable, with the same samples.
    ``write_table(table, path)`` writes atomically. Returns the number of files merged.
    """
    sdir = run_dir / "samples"
    lay = layout(sdir)
    if not lay.files:
        return 0
    rows = {str(r["trial_id"]): r for r in lay.compacted_rows}
    for t, p in lay.files.items():
        try:
            meta = pq.read_schema(p).metadata or {}
        except (pa.ArrowInvalid, OSError) as exc:
            raise _unreadable(p, exc) from None
        if b"longreach_trial" not in meta:
            raise DataError(f"{p}: a samples file without its trial row (not written by longreach); not compacted")
        rows[t] = json.loads(meta[b"longreach_trial"])
    known = set(index_ids)
    order = [t for t in index_ids if lay.has(t)] + sorted(lay.ids() - known)
    table, order, counts = read_samples(lay, order, None)
    ids_col = trial_id_column(order, counts, "str")
    table = table.add_column(0, "trial_id", ids_col) if table is not None else pa.table({"trial_id": ids_col})
    meta = {b"longreach_runs": json.dumps([[t, int(n)] for t, n in zip(order, counts)]).encode(),
            b"longreach_trials": json.dumps([rows[t] for t in order]).encode()}
    write_table(table.replace_schema_metadata(meta), sdir / COMPACTED)
    for t, p in lay.files.items():
        p.unlink(missing_ok=True)
    return len(lay.files)


def parquet_options(schema: pa.Schema) -> dict:
    """How a samples table is written (every samples file, one-trial or compacted): dictionary
    pages for its text columns only. A trajectory's floats hardly ever repeat, and pyarrow's
    default tries a dictionary for every column before it falls back to plain pages: on a sim
    chunk (98 k rows × 16 columns) that took 85 ms of CPU for 10.2 MB, text-only 27 ms for
    8.7 MB, read back in 14 ms instead of 30 (the same values)."""
    text = [f.name for f in schema
            if pa.types.is_string(f.type) or pa.types.is_large_string(f.type) or pa.types.is_dictionary(f.type)]
    return {"use_dictionary": text}


def encode(table: pa.Table) -> pa.Buffer:
    """``table`` as the bytes of a parquet file (``parquet_options``), for an atomic write."""
    out = pa.BufferOutputStream()
    pq.write_table(table, out, **parquet_options(table.schema))
    return out.getvalue()


def _conform(table: pa.Table, schema: pa.Schema) -> pa.Table | None:
    """``table`` with ``schema``'s columns (missing ones null), or None when it cannot have them."""
    if table.schema.equals(schema):
        return table
    if set(table.column_names) - set(schema.names):
        return None
    try:
        cols = [table[f.name].cast(f.type) if f.name in table.column_names else pa.nulls(table.num_rows, f.type)
                for f in schema]
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None
    return pa.Table.from_arrays(cols, schema=schema)


class Sink:
    """The compacted file of a fresh run, written as its batches are written (beside each
    trial's own file, on the run's writer thread) into a temporary file: at the end of the
    run ``finish`` renames it into place, and the run needs no second read of its samples.

    Anything it cannot follow (a trial whose columns differ from the first one's, a trial
    written twice, a write error) turns it off; ``compact`` then does the work from the
    files. A killed run leaves its temporary file (``.@compacted.parquet.*.tmp``), which
    ``run-grid --resume`` clears with the other temporary files.
    """

    FLUSH_ROWS = 65_536  # about a batch of a sim grid: little left to write at the end

    def __init__(self, sdir: Path):
        self.sdir, self.writer, self.tmp, self.schema = sdir, None, None, None
        self.runs: list[list] = []
        self.rows: list[dict] = []
        self.pending: list[pa.Table] = []
        self.n_pending = 0
        self.ok = True

    def add(self, rows: list[dict], tables: list[pa.Table]) -> None:
        if not self.ok:
            return
        try:
            for row, table in zip(rows, tables):
                table = table.replace_schema_metadata(None)
                if self.schema is None:
                    self.schema = table.schema
                table = _conform(table, self.schema)
                if table is None:
                    return self.discard()
                self.pending.append(table)
                self.n_pending += table.num_rows
                self.runs.append([row["trial_id"], table.num_rows])
                self.rows.append(row)
            if self.n_pending >= self.FLUSH_ROWS:
                self._flush()
        except (pa.ArrowException, OSError):
            self.discard()

    def _flush(self) -> None:
        if self.writer is None:
            import tempfile

            self.sdir.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{COMPACTED}.", suffix=".tmp", dir=self.sdir)
            os.close(fd)
            self.tmp = Path(tmp)
            self.writer = pq.ParquetWriter(self.tmp, self.schema, **parquet_options(self.schema))
        if self.pending:
            self.writer.write_table(pa.concat_tables(self.pending))
        self.pending, self.n_pending = [], 0

    def finish(self, index_ids: list[str]) -> int:
        """Put the compacted file in place when it holds exactly the index's trials, in its
        order, and remove their own files; returns how many (0: not done, the caller compacts)."""
        ids = [r for r, _ in self.runs]
        if not self.ok or not ids or ids != list(index_ids) or layout(self.sdir).compacted is not None:
            self.discard()
            return 0
        from ..io.files import normal_mode

        try:
            self._flush()
            self.writer.add_key_value_metadata({"longreach_runs": json.dumps(self.runs),
                                                "longreach_trials": json.dumps(self.rows)})
            self.writer.close()
            self.writer = None
            normal_mode(self.tmp)
            os.replace(self.tmp, self.sdir / COMPACTED)
        except (pa.ArrowException, OSError):
            self.discard()
            return 0
        for t in ids:
            (self.sdir / f"{t}.parquet").unlink(missing_ok=True)
        return len(ids)

    def discard(self) -> None:
        self.ok = False
        self.pending = []
        if self.writer is not None:
            try:
                self.writer.close()
            except (pa.ArrowException, OSError):
                pass
            self.writer = None
        if self.tmp is not None:
            self.tmp.unlink(missing_ok=True)
