"""The trials dataset (SPEC §4): tip trajectories in the task frame, one trial per
run of the reference path, whoever wrote them (``import-trials``, ``run-grid``).

A RUN is a directory::

    RUN/
      trials.parquet               one row per trial (the index; see TRIAL_COLUMNS)
      samples/<trial_id>.parquet   that trial's samples, in time order (while a run goes on)
      samples/@compacted.parquet   a finished run's samples, all trials in index order
      references/<ref_id>.parquet  reference paths (ordered x_m, y_m, z_m), optional

``samples/`` is one parquet dataset in either form (every file has ``trial_id``): a
finished ``run-grid`` leaves one compacted file, read in one read (``samples_files``
has its rules: a trial's own file wins over the compacted copy); runs of older
versions, imports and runs still going have one file per trial, read on threads.

``trials.parquet`` columns (more are kept as they are):

============== ======= ==========================================================
trial_id       str     unique; also the samples file name (no ``/``, no spaces)
pitch_deg      float   θ2 of the condition (0 = horizontal)
length_m       float   boom length coordinate of the condition (the grid's d3)
speed_mm_s     float   nominal task speed of the condition
rep            int     repetition number within the condition, from 0
seed           int     simulator seed, −1 when none (imported data)
backend        str     ``sim``, ``hardware``, ``import`` …
status         str     ``ok``, ``partial`` (kept, flagged: e.g. an incomplete lap),
                       ``failed`` (no usable samples; skipped by the metrics)
reason         str     why the status is not ``ok`` ('' otherwise)
reference_id   str     the reference path in ``references/`` ('' = none stored)
n_samples      int     rows in the samples file
============== ======= ==========================================================

Samples files have ``trial_id, t_s, x_m, y_m, z_m`` and, when the runner knows
them, the reference point being tracked ``x_ref_m, y_ref_m, z_ref_m`` and joint
columns (``q1_rad``, ``q2_rad``, ``d3_m`` …). Every samples file also carries its
own trial row as JSON in the parquet metadata, so the dataset survives a crash
between the two writes of :func:`write_trial`: :func:`read_run` re-adds trials
whose samples exist but whose row never reached ``trials.parquet``.

A runner writes one trial at a time with :func:`write_trial` (atomic: the
samples file is renamed into place, then the index is rewritten atomically), or a
batch with :func:`write_trials` (every samples file, then the index once: the same
guarantees at a fraction of the cost for many trials), and may store its reference
path once with :func:`write_reference`. Readers call
:func:`read_run` → ``(trials_df, samples_df)``; :func:`repair_index` writes the rows
that :func:`read_run` recovers back into ``trials.parquet`` for good (``run-grid
--resume`` does). A RUN written whole (:func:`write_run`) or by ``run-grid`` carries the
marker ``.longreach-run`` (``io.files``): only such a RUN is ever replaced.
:func:`compact_samples` merges the one-trial files of a finished run into the compacted
file (``run-grid`` does it at the end of a whole grid, from the file its
:func:`compaction_sink` wrote along the way); the compacted file carries every trial's row
too, so the index is rebuilt from it as from the one-trial files.
"""

from __future__ import annotations

import io
import json
import logging
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import DataError
from ..io import atomic_path, write_parquet
from ..io.files import LOCK, MARKER, is_own, make_temp_dir, mark_dir
from . import samples_files

log = logging.getLogger(__name__)

TRIALS_FILE = "trials.parquet"
SAMPLES_DIR = "samples"
REFERENCES_DIR = "references"

TRIAL_COLUMNS: dict[str, object] = {
    "trial_id": "", "pitch_deg": np.nan, "length_m": np.nan, "speed_mm_s": np.nan,
    "rep": 0, "seed": -1, "backend": "", "status": "ok", "reason": "",
    "reference_id": "", "n_samples": 0,
}
SAMPLE_COLUMNS = ("trial_id", "t_s", "x_m", "y_m", "z_m")
REFERENCE_COLUMNS = ("x_ref_m", "y_ref_m", "z_ref_m")
STATUSES = ("ok", "partial", "failed")
CONDITION = ("pitch_deg", "length_m", "speed_mm_s")

_SAFE_ID = re.compile(r"^[A-Za-z0-9._+=-]+$")

UNITS = {"pitch_deg": "deg", "length_m": "m", "speed_mm_s": "mm/s", "t_s": "s",
         "x_m": "m", "y_m": "m", "z_m": "m"}


def check_trial_id(trial_id: str) -> str:
    trial_id = str(trial_id)
    if not _SAFE_ID.match(trial_id):
        raise DataError(f"trial_id '{trial_id}' must be letters, digits and . _ + = - only "
                        "(it names the samples file)")
    return trial_id


def normalise_trial_row(row: dict) -> dict:
    """Fill defaults and coerce types of one trial row; check the required fields."""
    out = dict(TRIAL_COLUMNS)
    out.update({k: v for k, v in row.items() if v is not None})
    out["trial_id"] = check_trial_id(out["trial_id"])
    for col in ("pitch_deg", "length_m", "speed_mm_s"):
        try:
            out[col] = float(out[col])
        except (TypeError, ValueError):
            raise DataError(f"trial {out['trial_id']}: {col} = {out[col]!r} is not a number") from None
    for col in ("rep", "seed", "n_samples"):
        out[col] = int(out[col])
    if out["status"] not in STATUSES:
        raise DataError(f"trial {out['trial_id']}: status '{out['status']}' is not one of {', '.join(STATUSES)}")
    for col in ("backend", "reason", "reference_id"):
        out[col] = str(out[col])
    return out


def _check_samples(samples: pd.DataFrame | None, trial_id: str) -> pd.DataFrame:
    if samples is None:
        samples = pd.DataFrame({c: pd.Series(dtype=float) for c in SAMPLE_COLUMNS[1:]})
    samples = samples.copy()
    missing = [c for c in SAMPLE_COLUMNS[1:] if c not in samples.columns]
    if missing:
        raise DataError(f"trial {trial_id}: samples lack column(s) {', '.join(missing)} "
                        f"(need {', '.join(SAMPLE_COLUMNS)})")
    if "trial_id" in samples.columns and len(samples) and (samples["trial_id"].astype(str) != trial_id).any():
        raise DataError(f"trial {trial_id}: samples carry a different trial_id")
    samples["trial_id"] = trial_id
    cols = ["trial_id"] + [c for c in samples.columns if c != "trial_id"]
    return samples[cols].reset_index(drop=True)


def _samples_table(samples: pd.DataFrame, row: dict, prov: dict | None) -> pa.Table:
    table = pa.Table.from_pandas(samples, preserve_index=False, nthreads=1)  # no thread pool per trial
    return _with_metadata(table, row, prov)


def _with_metadata(table: pa.Table, row: dict, prov: dict | None) -> pa.Table:
    meta = dict(table.schema.metadata or {})
    meta[b"longreach"] = json.dumps({"provenance": prov or {}, "units": UNITS}).encode()
    meta[b"longreach_trial"] = json.dumps(_jsonable_row(row)).encode()
    return table.replace_schema_metadata(meta)


def _samples_tables(samples_list: list, rows: list[dict], prov: dict | None) -> list[pa.Table]:
    """Each trial's samples table (``_samples_table(_check_samples(…))``), the trials whose
    samples have the first one's columns and dtypes converted together: one pandas → arrow
    conversion for a batch (a slice of it per trial, the same schema and numbers), not one
    per trial (a lockstep chunk brings hundreds)."""
    tables: list = [None] * len(rows)
    same, first = [], None
    for i, (samples, row) in enumerate(zip(samples_list, rows)):
        if samples is not None and len(samples) and "trial_id" not in samples.columns:
            kind = tuple(zip(samples.columns, samples.dtypes))
            first = kind if first is None else first
            if kind == first and all(c in samples.columns for c in SAMPLE_COLUMNS[1:]):
                same.append(i)
                continue
        tables[i] = _samples_table(_check_samples(samples, row["trial_id"]), row, prov)
    if len(same) == 1:
        i = same[0]
        tables[i] = _samples_table(_check_samples(samples_list[i], rows[i]["trial_id"]), rows[i], prov)
    elif same:
        counts = [len(samples_list[i]) for i in same]
        big = pd.concat([samples_list[i] for i in same], ignore_index=True)
        probe = pd.DataFrame({"x": [0.0]})
        probe["trial_id"] = rows[same[0]]["trial_id"]  # the dtype _check_samples gives the column
        ids = np.repeat(np.array([rows[i]["trial_id"] for i in same], dtype=object), counts)
        big.insert(0, "trial_id", pd.array(ids, dtype=probe["trial_id"].dtype))
        whole = pa.Table.from_pandas(big, preserve_index=False, nthreads=1)
        offset = 0
        for i, n in zip(same, counts):
            tables[i] = _with_metadata(whole.slice(offset, n), rows[i], prov)
            offset += n
    return tables


def _jsonable_row(row: dict) -> dict:
    out = {}
    for k, v in row.items():
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float) and not np.isfinite(v):
            v = None
        out[str(k)] = v
    return out


def write_trial(run_dir: str | os.PathLike, trial_row: dict, samples_df: pd.DataFrame | None,
                provenance: dict | None = None) -> dict:
    """Write one trial: ``samples/<trial_id>.parquet`` then the row in ``trials.parquet``.

    Both writes are atomic (temporary file + rename); a trial already present is
    replaced, so a resumed runner may write a trial again. ``samples_df`` may be None
    or empty for a ``failed`` trial. Returns the normalised row.

    Not safe for two processes writing the same RUN at the same instant (the index
    is read-modified-written); a lost index row is recovered by :func:`read_run`
    from the samples file's own metadata.
    """
    return write_trials(run_dir, [trial_row], [samples_df], provenance=provenance)[0]


def write_trials(run_dir: str | os.PathLike, trial_rows: list[dict], samples_list: list,
                 provenance: dict | None = None, sink: samples_files.Sink | None = None,
                 last: bool = False) -> list[dict]:
    """Write many trials at once: every samples file, then the index rewritten once.

    Each trial is as atomic and crash-safe as with :func:`write_trial`: its samples
    file (carrying its own row in the parquet metadata) is renamed into place whole,
    and only then is the index rewritten (atomically) with all the batch's rows. A
    crash anywhere leaves each trial either absent or complete; trials whose samples
    landed before the index did are recovered by :func:`read_run` (so ``--resume``
    skips them and loses nothing). Every row and samples table is checked before
    anything is written: bad input writes nothing. Returns the normalised rows.
    ``sink`` (:func:`compaction_sink`) also gets the batch, for the run's compacted file.
    ``last=True`` (with a ``sink``): this batch completes the run, so the sink's compacted
    file is put in place with it instead of one file per trial of the batch (then the
    index): still each trial on disk whole or not at all — the file is renamed into place
    whole, and an index lost after it is rebuilt from its metadata (``repair_index``).

    The same as ``write_encoded(run_dir, encode_trials(trial_rows, samples_list, provenance), …)``.
    """
    return write_encoded(run_dir, encode_trials(trial_rows, samples_list, provenance), provenance, sink, last)


class EncodedTrials:
    """A batch of trials checked and encoded, ready for :func:`write_encoded`: the normalised
    rows, each trial's samples file as parquet bytes and its samples as an arrow table (for the
    run's compacted file). Made where the trials ran (a Dask worker encodes its chunk, so the
    run's one writer only writes bytes); it travels as bytes (pickle sends each table as an
    arrow IPC stream of its own rows, not the batch's buffers a slice points into)."""

    def __init__(self, rows: list[dict], files: list, tables: list):
        self.rows, self.files, self.tables = rows, files, tables

    def __getstate__(self):
        def ipc(table):
            out = pa.BufferOutputStream()
            with pa.ipc.new_stream(out, table.schema) as w:
                w.write_table(table)
            return out.getvalue()

        return {"rows": self.rows, "files": self.files, "tables": [ipc(t) for t in self.tables]}

    def __setstate__(self, state):
        self.rows, self.files = state["rows"], state["files"]
        self.tables = [pa.ipc.open_stream(b).read_all() for b in state["tables"]]


def encode_trials(trial_rows: list[dict], samples_list: list, provenance: dict | None = None) -> EncodedTrials:
    """Check and encode a batch of trials (no file touched): see :class:`EncodedTrials`. Bad
    input (a row, a samples table, a trial twice) raises ``DataError`` here, before any write."""
    trial_rows = list(trial_rows)
    samples_list = list(samples_list)
    if len(trial_rows) != len(samples_list):
        raise DataError(f"write_trials: {len(trial_rows)} trial rows but {len(samples_list)} samples tables")
    rows = [normalise_trial_row(trial_row) for trial_row in trial_rows]
    for row, samples in zip(rows, samples_list):
        row["n_samples"] = 0 if samples is None else int(len(samples))  # in each file's own row too
    tables = _samples_tables(samples_list, rows, provenance)
    ids = [r["trial_id"] for r in rows]
    if len(set(ids)) != len(ids):
        dup = next(t for t in ids if ids.count(t) > 1)
        raise DataError(f"write_trials: trial '{dup}' appears twice in one batch")
    return EncodedTrials(rows, [samples_files.encode(t) for t in tables], tables)


def write_encoded(run_dir: str | os.PathLike, enc: EncodedTrials, provenance: dict | None = None,
                  sink: samples_files.Sink | None = None, last: bool = False) -> list[dict]:
    """Write an encoded batch (:func:`encode_trials`) as :func:`write_trials` does: each trial's
    samples file renamed into place whole, then the index once; returns the rows."""
    run_dir = Path(run_dir)
    rows, tables = enc.rows, enc.tables
    ids = [r["trial_id"] for r in rows]
    if not rows:
        return []
    trials = _read_index(run_dir)
    new = pd.DataFrame(rows)
    if trials is not None and len(trials):
        trials = trials[~trials["trial_id"].astype(str).isin(set(ids))]
        trials = pd.concat([trials, new], ignore_index=True)
    else:
        trials = new
    in_sink = False
    if sink is not None and last:  # the run's last batch: straight into the compacted file
        sink.add([_jsonable_row(r) for r in rows], tables)
        in_sink = sink.finish(list(trials["trial_id"].astype(str))) > 0
    if not in_sink:
        for row, data in zip(rows, enc.files):
            with atomic_path(run_dir / SAMPLES_DIR / f"{row['trial_id']}.parquet") as tmp:
                with open(tmp, "wb") as fh:
                    fh.write(data)
    write_parquet(trials, run_dir / TRIALS_FILE, provenance=provenance, units=UNITS)
    if sink is not None and not last:
        sink.add([_jsonable_row(r) for r in rows], tables)
    return rows


def compaction_sink(run_dir: str | os.PathLike) -> samples_files.Sink:
    """For a run that starts with no samples: its compacted file written along the way
    (give it to every :func:`write_trials`, then to :func:`compact_samples`)."""
    return samples_files.Sink(Path(run_dir) / SAMPLES_DIR)


def write_run(run_dir: str | os.PathLike, trials_df: pd.DataFrame, samples_df: pd.DataFrame,
              references: dict[str, np.ndarray] | None = None, provenance: dict | None = None,
              overwrite: bool = False, kind: str = "import-trials") -> Path:
    """Write a whole dataset at once, all or nothing (built in a temporary directory
    beside ``run_dir`` and renamed into place), marked as the toolkit's own.

    An existing non-empty ``run_dir`` is replaced only with ``overwrite`` and only when
    it is a RUN the toolkit wrote (its marker file, ``io.files.is_own``): a folder of
    the user's is never removed. Nothing outside ``run_dir`` is touched either (the old
    RUN is moved aside under a fresh name, never onto a path that may exist).
    """
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise DataError(f"{run_dir}: exists and is not a folder (choose another --out)")
    if run_dir.exists() and any(run_dir.iterdir()):
        if not is_own(run_dir) and not _legacy_run(run_dir):
            raise DataError(f"{run_dir}: exists, is not empty and is not a RUN longreach wrote; it is never "
                            "replaced (choose another --out)")
        if not overwrite:
            raise DataError(f"{run_dir}: already exists and is not empty (choose another --out or pass --overwrite)")
        check_replaceable(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = make_temp_dir(f".{run_dir.name}.", run_dir.parent)
    try:
        rows = [normalise_trial_row(r) for r in trials_df.to_dict("records")]
        if len({r["trial_id"] for r in rows}) != len(rows):
            raise DataError("trial_id values are not unique")
        groups = dict(tuple(samples_df.groupby("trial_id", sort=False))) if len(samples_df) else {}
        for row in rows:
            s = _check_samples(groups.get(row["trial_id"]), row["trial_id"])
            row["n_samples"] = int(len(s))
            # plain writes inside the fresh hidden folder: it is renamed into place whole
            table = _samples_table(s, row, provenance)
            pq.write_table(table, _mkparent(tmp / SAMPLES_DIR / f"{row['trial_id']}.parquet"),
                           **samples_files.parquet_options(table.schema))
        for ref_id, pts in (references or {}).items():
            write_reference(tmp, ref_id, pts)
        write_parquet(pd.DataFrame(rows), tmp / TRIALS_FILE, provenance=provenance, units=UNITS)
        mark_dir(tmp, kind)
        if run_dir.exists():
            old = make_temp_dir(f".{run_dir.name}.old.", run_dir.parent)  # fresh and empty: rename may replace it
            os.replace(run_dir, old)
            os.replace(tmp, run_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, run_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return run_dir


RUN_ENTRIES = {TRIALS_FILE, SAMPLES_DIR, REFERENCES_DIR, "run.toml", "tubes.parquet", "error_map.parquet",
               MARKER, LOCK}


def foreign_entries(run_dir: str | os.PathLike) -> list[Path]:
    """What a RUN folder holds beside the RUN's own entries: a user's notes, figures, a copy …
    (the toolkit's temporary files aside). ``--overwrite`` replaces the folder whole, so these
    would go with it."""
    run_dir = Path(run_dir)
    out = []
    for p in sorted(run_dir.iterdir()):
        if p.name.startswith(".") and p.name.endswith(".tmp"):
            continue
        if p.name not in RUN_ENTRIES or p.is_symlink():  # a link is the user's (its target never ours)
            out.append(p)
        elif p.is_dir():  # samples/, references/: the toolkit's parquet files (and its writers' temporary files)
            out += [q for q in sorted(p.iterdir()) if not q.name.endswith(".tmp") and not _toolkit_parquet(q)]
        elif p.suffix == ".parquet" and not _toolkit_parquet(p):  # a table of the user's under a RUN's name
            out.append(p)
        elif p.suffix == ".toml" and not is_own(p):
            out.append(p)
    return out


def _toolkit_parquet(path: Path) -> bool:
    """A parquet file a longreach writer made: its metadata has a longreach key (a table's
    ``longreach``, a trial's ``longreach_trial``, the compacted samples' ``longreach_runs``)."""
    if path.is_symlink() or not path.is_file() or path.suffix != ".parquet":
        return False
    try:
        keys = pq.read_schema(path).metadata or {}
    except Exception:  # not parquet at all, unreadable: not something the toolkit wrote
        return False
    return any(k.startswith(b"longreach") for k in keys)


def check_replaceable(run_dir: str | os.PathLike) -> None:
    """An existing RUN may be replaced (``--overwrite``) only when it holds nothing but its own
    entries: a file of the user's inside it is never deleted with it."""
    if Path(run_dir).is_symlink():
        raise DataError(f"{run_dir}: is a link (to {os.readlink(run_dir)}), not a RUN folder; --overwrite never "
                        "replaces it: choose another --out")
    foreign = foreign_entries(run_dir)
    if foreign:
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        raise DataError(f"{run_dir}: holds {foreign[0].relative_to(run_dir)}{more}, not a file of a RUN; --overwrite "
                        "never deletes files longreach did not write: move them out, or choose another --out")


def _legacy_run(run_dir: Path) -> bool:
    """A RUN written before runs carried the marker: an index that names longreach as its
    writer and nothing beside the RUN's own entries (or a file of the user's would go too)."""
    index = run_dir / TRIALS_FILE
    if not (index.is_file() and is_own(index)):
        return False
    return all(p.name in RUN_ENTRIES or p.name.startswith(".") and p.name.endswith(".tmp") for p in run_dir.iterdir())


def is_run_dir(run_dir: str | os.PathLike) -> bool:
    """Is ``run_dir`` a RUN the toolkit wrote (marker, or an unmarked RUN of older versions)?"""
    run_dir = Path(run_dir)
    return run_dir.is_dir() and (is_own(run_dir) or _legacy_run(run_dir))


def _mkparent(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def write_reference(run_dir: str | os.PathLike, reference_id: str, points: np.ndarray) -> Path:
    """Store an ordered reference path (N×3, metres, task frame) as ``references/<id>.parquet``."""
    reference_id = check_trial_id(reference_id)
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3:
        raise DataError(f"reference '{reference_id}': need an N×3 array of points (N ≥ 3), got shape {pts.shape}")
    path = Path(run_dir) / REFERENCES_DIR / f"{reference_id}.parquet"
    write_parquet(pd.DataFrame(pts, columns=["x_m", "y_m", "z_m"]), path, units=UNITS)
    return path


def read_reference(run_dir: str | os.PathLike, reference_id: str) -> np.ndarray:
    path = Path(run_dir) / REFERENCES_DIR / f"{reference_id}.parquet"
    if not path.is_file():
        raise DataError(f"{path}: reference '{reference_id}' named in trials.parquet is missing")
    return pd.read_parquet(path)[["x_m", "y_m", "z_m"]].to_numpy(float)


def list_references(run_dir: str | os.PathLike) -> list[str]:
    d = Path(run_dir) / REFERENCES_DIR
    return sorted(p.stem for p in d.glob("*.parquet")) if d.is_dir() else []


def _read_index(run_dir: Path) -> pd.DataFrame | None:
    path = run_dir / TRIALS_FILE
    if not path.is_file():
        return None
    try:
        # one read of one file: a run being written replaces the index by a rename, and a reader
        # that opened the path twice (footer, then pages) could mix the old file with the new
        return pd.read_parquet(io.BytesIO(path.read_bytes()))
    except (pa.ArrowInvalid, OSError) as exc:
        raise DataError(f"{path}: cannot be read as parquet: {str(exc).splitlines()[0]}") from None


def _unindexed_rows(trials: pd.DataFrame | None, lay: samples_files.Layout) -> list[dict]:
    """Rows of trials whose samples exist but whose row never reached the index (a crash
    between the two writes): each one-trial file carries its own row, the compacted file all of its."""
    known = set(trials["trial_id"].astype(str)) if trials is not None else set()
    rows = []
    for tid in sorted(set(lay.files) - known):
        try:
            meta = pq.read_schema(lay.files[tid]).metadata or {}
        except (pa.ArrowInvalid, OSError) as exc:  # not written by the atomic writer: cut or foreign
            raise DataError(f"{lay.files[tid]}: cannot be read as parquet: {str(exc).splitlines()[0]}") from None
        if b"longreach_trial" in meta:
            rows.append(normalise_trial_row(json.loads(meta[b"longreach_trial"])))
    rows += [normalise_trial_row(r) for r in lay.compacted_rows
             if str(r["trial_id"]) not in known and str(r["trial_id"]) not in lay.files]
    return rows


def repair_index(run_dir: str | os.PathLike, provenance: dict | None = None) -> int:
    """Write the rows of trials that have samples but no index row into ``trials.parquet``
    (after a kill between a samples file and the index); returns how many were added."""
    run_dir = Path(run_dir)
    trials = _read_index(run_dir)
    rows = _unindexed_rows(trials, samples_files.layout(run_dir / SAMPLES_DIR))
    if not rows:
        return 0
    new = pd.DataFrame(rows)
    trials = new if trials is None or not len(trials) else pd.concat([trials, new], ignore_index=True)
    write_parquet(trials, run_dir / TRIALS_FILE, provenance=provenance, units=UNITS)
    log.info("%s: %d trial(s) found in %s/ written back into %s", run_dir, len(rows), SAMPLES_DIR, TRIALS_FILE)
    return len(rows)


def compact_samples(run_dir: str | os.PathLike, sink: samples_files.Sink | None = None) -> int:
    """Merge a RUN's one-trial samples files into ``samples/@compacted.parquet`` (in index
    order) and remove them: a finished run read in one read of one file. Crash-safe at any
    moment (``samples_files.compact``); returns the number of files merged (0: nothing to do).
    With the run's ``sink`` (:func:`compaction_sink`) the file it wrote along the way is used
    when it holds exactly the index's trials (no second read of the samples)."""
    run_dir = Path(run_dir)
    trials = _read_index(run_dir)
    ids = [] if trials is None else list(trials["trial_id"].astype(str))
    if sink is not None:
        n = sink.finish(ids)
        if n:
            return n

    def write(table, path):
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp, **samples_files.parquet_options(table.schema))

    return samples_files.compact(run_dir, ids, write)


def read_trials(run_dir: str | os.PathLike) -> tuple[pd.DataFrame, samples_files.Layout]:
    """The index of a RUN (with the rows recovered from samples files it lacks), checked:
    every trial that did not fail has samples. Also returns what ``samples/`` holds."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise DataError(f"{run_dir}: no such RUN directory (make one with import-trials or run-grid)")
    trials = _read_index(run_dir)
    lay = samples_files.layout(run_dir / SAMPLES_DIR)
    if trials is None and not lay.ids():
        raise DataError(f"{run_dir}: not a trials dataset (no {TRIALS_FILE} and no {SAMPLES_DIR}/)")
    recovered = _unindexed_rows(trials, lay)
    if recovered:
        log.warning("%s: %d trial(s) had samples but no row in %s; recovered from the samples files "
                    "(run-grid --resume writes them into the index)", run_dir, len(recovered), TRIALS_FILE)
        rec = pd.DataFrame(recovered)
        trials = rec if trials is None else pd.concat([trials, rec], ignore_index=True)
    for col, default in TRIAL_COLUMNS.items():
        if col not in trials.columns:
            trials[col] = default
    trials["trial_id"] = trials["trial_id"].astype(str)
    for col in (*CONDITION, "rep", "seed", "n_samples"):  # a table of the right columns but of text, flags …
        if len(trials) and trials[col].dtype.kind not in "iuf":
            raise DataError(f"{run_dir / TRIALS_FILE}: column {col} holds {trials[col].dtype} values (e.g. "
                            f"{trials[col].iloc[0]!r}), not numbers")
    status = dict(zip(trials["trial_id"], trials["status"].astype(str)))
    missing = [t for t in trials["trial_id"] if not lay.has(t) and status[t] != "failed"]
    if missing:
        raise DataError(f"{run_dir}: samples missing for {len(missing)} trial(s) listed in {TRIALS_FILE}, "
                        f"e.g. {missing[0]} (expected {SAMPLES_DIR}/{missing[0]}.parquet)")
    return trials.reset_index(drop=True), lay


def read_run(run_dir: str | os.PathLike, columns: list[str] | None = None,
             ids: str = "str") -> tuple[pd.DataFrame, pd.DataFrame]:
    """Read a RUN → ``(trials_df, samples_df)``; samples in trial order, then time order.

    ``columns`` limits the samples columns read (``trial_id`` is always included);
    ``ids="category"`` gives ``trial_id`` (and ``source``) as pandas Categoricals: no
    string per sample (what the tube metric reads its millions of points with); ``"str"``
    (default) as strings.
    """
    trials, lay = read_trials(run_dir)
    return trials, read_samples(trials, lay, columns, ids)


def read_samples(trials: pd.DataFrame, lay: samples_files.Layout, columns: list[str] | None = None,
                 ids: str = "str") -> pd.DataFrame:
    """The samples of ``trials`` (from :func:`read_trials`), as :func:`read_run` gives them."""
    want = None if columns is None else [c for c in columns if c != "trial_id"]
    table, order, counts = samples_files.read_samples(lay, list(trials["trial_id"]), want,
                                                      ("source",) if ids == "category" else ())
    if not len(order):
        return pd.DataFrame({c: pd.Series(dtype=float) for c in SAMPLE_COLUMNS})
    for name in SAMPLE_COLUMNS[1:]:  # the right columns, but text or flags: never taken as coordinates
        if table is not None and name in table.column_names:
            kind = table.schema.field(name).type
            if not (pa.types.is_floating(kind) or pa.types.is_integer(kind)):
                where = lay.compacted or next(iter(lay.files.values()), SAMPLES_DIR)
                raise DataError(f"{Path(where).parent if lay.ids() else SAMPLES_DIR}: column {name} of the samples "
                                f"holds {kind} values, not numbers")
    tid = samples_files.trial_id_column(order, counts, ids)
    if ids == "category":
        samples = table.to_pandas() if table is not None else pd.DataFrame(index=range(int(counts.sum())))
        samples.insert(0, "trial_id", tid)
        return samples
    table = table.add_column(0, "trial_id", tid) if table is not None else pa.table({"trial_id": tid})
    return table.to_pandas()
