"""Running a trial grid (paper §VI) resumably anywhere: ``run_grid``.

The grid itself — spec, trials, seeds, chunks — is ``gridspec``; what a worker does with
a chunk is ``gridchunk``; where chunks run (serially, local processes, Dask) is
``gridexec``. This module is the run: the RUN folder, resume, writing, progress.

``run_grid`` writes finished trials atomically into the RUN directory
(``experiments.trials.write_trials``: each trial's samples file, then the index once
per batch), skips trials already there on ``resume`` (and first writes back into the
index the rows a kill between a samples file and the index left only in the samples
files), and executes chunks of trials serially, on local processes (``workers``) or on
a Dask cluster (``scheduler``). A chunk is trials of one design (``GridSpec.chunks``:
sorted by duration, at most ``[run] batch``, at least one per worker): the simulator
steps a chunk in lockstep (one batched plant; its trials start together, a trial that
finished its lap waits masked, and the chunk is written as one batch when its slowest
trial ends), a backend without lockstep batches (the real robot) runs its trials one by
one on one open driver, and each is written as soon as it is finished. The runner and
the trial loop ask the backend's capabilities (``RobotDriver.supports_batch``,
``supports_design``, ``design_model``, ``file_options``), never its name; the backend is
found by name in ``drivers.registry`` (entry points included).

The RUN is the toolkit's own (``io.files``): it carries the marker ``.longreach-run``
and ``resume`` writes only into a folder with it (or with run-grid's own ``run.toml``,
a RUN of older versions); while a run writes RUN it holds ``RUN/.longreach-lock``, so
a second run on the same RUN is refused; a run that could not start leaves the folder
as it found it. ``run.toml`` records what the run was started with (seed, backend,
spec, the robot, model and the backend's file options — the sim's truth — with their
sha256, the other backend options); ``resume`` checks it against its schema
(``io.schema`` kind ``run``) and against this run. Ctrl-C ends with ``GridInterrupted``
saying how many finished trials were kept; worker processes leave Ctrl-C to the parent.

Backend options (``run-grid --option KEY=VALUE``, ``--truth``) go only to the backend
that knows them (``registry.route_options``): options of another backend are left out
(reported in ``ignored_options``), an option no backend knows is an error naming it.
The run's ``--effects-file``/``--trust-effects`` go with every chunk to its worker
(local or remote).

Faults (``on_fault``): a trial that ends ``failed`` — a device fault (CAN timeout,
motor error, Dynamixel, mocap dropout, lost tags, watchdog, a safety limit) or a control
failure (start not reached, tracking diverged) — leaves a one-robot backend safe-stopped
with the reason; with ``"continue"`` (default) the next trial enables the robot again,
with ``"stop"`` the run ends there, every finished trial kept (``stopped`` says which
trial and why). The trials table's ``fault`` column holds what the devices reported
('' for none); ``resume`` runs such trials again (after the fault is fixed) and keeps
trials that failed without a device fault as the results they are.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..drivers import registry
from ..drivers.registry import RUNNER_OPTIONS, route_options  # noqa: F401  (the runner's API before the registry)
from ..errors import ConfigError
from ..io import file_sha256, load_toml, provenance, save_toml
from ..io.files import LOCK, MARKER, RunLock, dir_marker, is_own, mark_dir
from ..io.schema import validate
from . import trials as trials_io
from .gridchunk import RunContext, controller_model, iter_chunk, plans_for, run_chunk  # noqa: F401
from .gridexec import executor, parallelism
from .gridspec import (DESIGN_AXES, MAX_TRIALS, REFERENCE_ID, GridSpec, Trial,  # noqa: F401
                       check_runner_options, trial_seed)

log = logging.getLogger(__name__)

ON_FAULT = ("continue", "stop")
RUN_FILE = "run.toml"
_NO_FILE = {"path": "", "sha256": ""}


def backend_option_names(backend: str) -> frozenset | None:
    """The options ``backend`` takes (None: it takes any keyword); ``registry.option_names``."""
    return registry.option_names(backend)


class GridInterrupted(KeyboardInterrupt):
    """Ctrl-C ended a run: what was kept (every trial finished before it)."""

    def __init__(self, run_dir: Path, n_run: int, n_skipped: int, kept: bool = True):
        super().__init__(f"{n_run} trial(s) finished")
        self.run_dir, self.n_run, self.n_skipped, self.kept = Path(run_dir), n_run, n_skipped, kept

    def message(self) -> str:
        from ..io.stops import outcome

        word = outcome()[0]  # interrupted (Ctrl-C) or terminated (SIGTERM)
        if not self.kept:
            return f"{word} before any trial finished; nothing was written to {self.run_dir}"
        before = f" (beside {self.n_skipped} from before)" if self.n_skipped else ""
        return (f"{word}: the {self.n_run} trial(s) this run finished are kept in {self.run_dir}{before}; "
                "finish the grid with --resume")


@dataclass
class GridRunResult:
    run_dir: Path
    n_trials: int
    n_run: int
    n_skipped: int
    n_ok: int
    n_failed: int
    motion_s: float
    wall_s: float
    stopped: dict | None = None  # on_fault = "stop": {"trial_id", "reason"} of the trial that stopped the run
    ignored_options: dict = field(default_factory=dict)  # options left out: {option: [backends that take it]}

    @property
    def real_time_factor(self) -> float:
        return self.motion_s / self.wall_s if self.wall_s > 0 else math.inf



def _ident(path) -> dict:
    if isinstance(path, (str, os.PathLike)) and str(path) and Path(path).is_file():
        return {"path": str(path), "sha256": file_sha256(path)}
    return {"path": str(path or ""), "sha256": ""}


def _run_config(spec: GridSpec, ctx: RunContext, seed: int) -> dict:
    """What run.toml records: the backend's file options (the sim's truth) with their sha256."""
    opts = dict(ctx.backend_options)
    files = registry.resolve(ctx.backend, opts)[1].file_options
    def ident(path):  # the robot file and the controller's model: named files, or none
        return {"path": str(path), "sha256": file_sha256(path)} if path else dict(_NO_FILE)

    cfg = {"seed": int(seed), "backend": ctx.backend, "spec": spec.raw,
           "robot": ident(ctx.robot_file), "model": ident(ctx.model_file)}
    cfg.update({k: _ident(opts.get(k)) for k in files})
    cfg["backend_options"] = {k: v for k, v in opts.items() if k not in files}
    return cfg


def _same_start(old: dict, cfg: dict, out: Path, cfg_path: Path) -> None:
    """--resume only with what the run was started with (a file option not given = not there)."""
    def norm(d):
        return {k: v for k, v in d.items() if v != _NO_FILE}

    old, new = norm(old), norm(cfg)
    for key in sorted(set(old) | set(new)):
        if old.get(key) != new.get(key):
            raise ConfigError(f"{out}: --resume with a different {key} than the run was started with "
                              f"(see {cfg_path}); use another --out")


def _context(spec, backend, robot_file, model_file, truth, backend_options, on_fault):
    from ..physics.model import session_effects_files, trusting_named_effects

    registry.driver_class(backend)  # an unknown backend: one line naming the known ones
    opts = dict(backend_options or {})
    if truth is not None:  # the sim's --truth (a shorthand of backend_options={"truth": …})
        opts["truth"] = str(truth)
    opts, ignored = route_options(backend, opts)
    ctx = RunContext(spec=spec.raw, spec_source=spec.source, backend=backend,
                     robot_file=str(robot_file) if robot_file else None,
                     model_file=str(model_file) if model_file else None,
                     backend_options=tuple(sorted(opts.items())), on_fault=on_fault,
                     effects_files=tuple(session_effects_files()), trust_effects=trusting_named_effects())
    return ctx, ignored


def run_grid(spec: GridSpec, out, seed: int = 0, backend: str = "sim", robot_file=None, model_file=None,
             truth=None, resume: bool = False, workers: int = 1, scheduler: str | None = None,
             backend_options: dict | None = None, progress=None, limit: int | None = None,
             on_fault: str = "continue") -> GridRunResult:
    """Run (or resume) the grid into ``out``; see the module docstring.

    ``progress(done, total, motion_done_s, motion_total_s)`` is called at the start, after
    every written trial and, between them, about once a second of controller time of the
    running trials (serial runs, worker processes and Dask alike: ``motion_done_s`` then
    counts the lap motion of the running trials too). ``limit`` runs at most that many of
    the missing trials (for tests and trial runs). ``on_fault``: ``"continue"`` past
    failed trials, or ``"stop"`` at the first one. ``truth`` is the sim's truth file
    (the same as ``backend_options={"truth": truth}``).
    """
    out = Path(out)
    if on_fault not in ON_FAULT:
        raise ConfigError(f"on_fault must be one of {', '.join(ON_FAULT)}, not {on_fault!r}")
    check_runner_options(workers, limit)
    ctx, ignored = _context(spec, backend, robot_file, model_file, truth, backend_options, on_fault)
    cfg = _run_config(spec, ctx, seed)
    lock, created = _claim(out, resume)
    files = [cfg[k]["path"] for k in cfg if isinstance(cfg[k], dict) and k not in ("robot", "model", "spec",
                                                                                      "backend_options")]
    prov = provenance([p for p in (spec.source, robot_file, model_file, *files) if p and Path(str(p)).is_file()],
                      seed=seed, backend=backend, grid=spec.name)
    try:
        return _run_locked(spec, out, ctx, cfg, seed, created, workers, scheduler, progress, limit,
                           ignored, prov)
    finally:
        lock.release()
        if created and out.is_dir() and not any(out.iterdir()):
            _rmdir_quietly(out)  # a run that could not start leaves no folder behind


def _claim(out: Path, resume: bool):
    """(the RUN's lock, held; whether this run made the folder), or a ConfigError saying why not."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder (a RUN is a folder)")
    lock = RunLock(out, "run-grid")
    if out.is_dir():
        lock.refuse_if_held()  # a run writing this folder right now comes first, whatever else it holds
    if out.is_dir() and any(p.name != LOCK for p in out.iterdir()):
        if not resume:
            raise ConfigError(f"{out}: already holds a run; pass --resume to finish it, or choose another --out")
        if not _is_grid_run(out) and not _only_own_leftovers(out):
            raise ConfigError(f"--out {out}: holds files but is not a run-grid RUN (no {MARKER} or {RUN_FILE}); "
                              "nothing in it is touched: choose another --out")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        lock.acquire()
    except BaseException:
        if created:
            _rmdir_quietly(out)
        raise
    return lock, created


def _own_temp_files(out: Path) -> list[Path]:
    """The temporary files run-grid's writers leave in ``out`` when killed: only the names they
    give them (``.<name>.<random>.tmp`` of its index, run.toml and marker; samples and references
    ``.<file>.parquet.<random>.tmp``)."""
    top = [f".{name}.*.tmp" for name in (trials_io.TRIALS_FILE, RUN_FILE, MARKER)]
    return [*(p for pat in top for p in out.glob(pat)), *(out / trials_io.SAMPLES_DIR).glob(".*.parquet.*.tmp"),
            *(out / trials_io.REFERENCES_DIR).glob(".*.parquet.*.tmp")]


def _only_own_leftovers(out: Path) -> bool:
    """A folder holding only what a run-grid stopped before it finished any trial can leave when
    it is killed in the middle of undoing its start: its lock, its writers' temporary files and
    its ``samples``/``references`` folders holding nothing else. ``--resume`` starts it afresh."""
    temp = set(_own_temp_files(out))
    for p in out.iterdir():
        if p.name == LOCK or p in temp:
            continue
        if p.is_dir() and p.name in (trials_io.SAMPLES_DIR, trials_io.REFERENCES_DIR) \
                and all(c in temp for c in p.iterdir()):
            continue
        return False
    return True


def _is_grid_run(out: Path) -> bool:
    """A folder run-grid made: its marker, or (a RUN of older versions) its own run.toml."""
    marker = dir_marker(out)
    if marker is not None:
        return marker.get("kind") == "run-grid"
    return is_own(out / RUN_FILE)


def _rmdir_quietly(path: Path) -> None:
    try:
        path.rmdir()
    except OSError:
        pass


def _undo_start(out: Path) -> None:
    """Remove what a run that finished no trial wrote into ``out`` (its marker, run.toml,
    the reference, empty folders), so the folder is as it was before: only those names,
    never anything else in it."""
    import shutil

    for name in (RUN_FILE, MARKER):
        (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / trials_io.REFERENCES_DIR, ignore_errors=True)
    _rmdir_quietly(out / trials_io.SAMPLES_DIR)


def _trials_done(out: Path, cfg: dict, prov: dict) -> set[str]:
    """A RUN being resumed: its run.toml checked, stale temporary files cleared, the index
    repaired; the ids of the trials that need not run again."""
    cfg_path = out / RUN_FILE
    if cfg_path.is_file():
        _same_start(validate("run", load_toml(cfg_path), cfg_path), cfg, out, cfg_path)
    # a killed writer leaves its temporary file (never a half-written trial): clear them;
    # only run-grid's own folders, only the names its writer gives them (.<name>.<random>.tmp)
    for stale in _own_temp_files(out):
        stale.unlink(missing_ok=True)
    if not ((out / trials_io.SAMPLES_DIR).is_dir() or (out / trials_io.TRIALS_FILE).is_file()):
        return set()
    # a kill between a samples file and the index: the index gets those rows back for good
    trials_io.repair_index(out, provenance=prov)
    trials_df, _ = trials_io.read_run(out, columns=[])
    # a trial the devices faulted in (CAN, motor, mocap …) is run again once they are fixed;
    # a trial that failed on its own (diverged, start not reached) is a result and stays
    faulted = trials_df["fault"].fillna("").astype(str) != "" if "fault" in trials_df else False
    return set(trials_df.loc[~faulted, "trial_id"].astype(str))


class _Progress:
    """Counts of written trials and the lap motion of running ones, told to ``progress``."""

    def __init__(self, progress, n_todo: int, motion_total: float):
        self.progress, self.n_todo, self.motion_total = progress, n_todo, motion_total
        self.done = self.ok = self.failed = 0
        self.motion = 0.0
        self.in_flight: dict = {}  # trial id of a running group → its lap motion so far
        self.lock = threading.Lock()

    def report(self) -> None:
        if self.progress is not None:
            with self.lock:
                done, motion = self.done, self.motion + sum(self.in_flight.values())
            self.progress(done, self.n_todo, min(motion, self.motion_total), self.motion_total)

    def on_motion(self, key, seconds) -> None:
        with self.lock:
            self.in_flight[key] = seconds
        self.report()

    def written(self, rows) -> None:
        """These trials are written: their motion moves from in flight to done (never back)."""
        key = None
        for row in rows:
            with self.lock:
                key = row["trial_id"] if row["trial_id"] in self.in_flight else key
                self.done += 1
                self.ok += row["status"] == "ok"
                self.failed += row["status"] != "ok"
                self.motion += float(row["duration_s"])
                if key is not None:
                    self.in_flight[key] = max(0.0, self.in_flight[key] - float(row["duration_s"]))
            self.report()
        with self.lock:
            for row in rows:
                self.in_flight.pop(row["trial_id"], None)


def _start_files(spec: GridSpec, out: Path, cfg: dict) -> None:
    mark_dir(out, "run-grid")
    save_toml(out / RUN_FILE, cfg, header="longreach run-grid: what this RUN was started with (checked by --resume)")
    if REFERENCE_ID not in trials_io.list_references(out):
        trials_io.write_reference(out, REFERENCE_ID, spec.reference_points())


def _run_locked(spec, out, ctx, cfg, seed, created, workers, scheduler, progress, limit, ignored,
                prov) -> GridRunResult:
    fresh = _only_own_leftovers(out)
    if fresh:  # a killed start's temporary files (_claim let only those through)
        for stale in _own_temp_files(out):
            stale.unlink(missing_ok=True)
    done = set() if fresh else _trials_done(out, cfg, prov)
    all_trials = spec.trials(seed)  # (refused specs write nothing)
    todo = [t for t in all_trials if t.trial_id not in done]
    n_skipped = len(all_trials) - len(todo)
    if limit is not None:
        todo = todo[: int(limit)]
    chunks = spec.chunks(todo, parallel=parallelism(workers, scheduler))
    _start_files(spec, out, cfg)
    t0 = time.perf_counter()
    counts = _Progress(progress, len(todo), spec.motion_time_s(todo))
    gen = executor(ctx, chunks, workers, scheduler, counts.on_motion if progress is not None else None, prov)
    counts.report()  # the totals are known before the first trial ends
    sink = trials_io.compaction_sink(out) if fresh else None  # the compacted samples file, along the way
    try:
        whole = len(todo) if sink is not None and len(todo) == len(all_trials) else None
        stopped = _write_as_they_finish(gen, out, counts, ctx.on_fault, prov, sink, whole)
    except BaseException as exc:
        if sink is not None:
            sink.discard()
        # a run that could not start (no robot answering, bad backend option) leaves no RUN
        # behind that a second try would have to --resume, and a folder that was there is as it was
        undone = fresh and counts.done == 0 and not any((out / trials_io.SAMPLES_DIR).glob("*.parquet"))
        if undone:
            _undo_start(out)
        if isinstance(exc, KeyboardInterrupt):
            raise GridInterrupted(out, counts.done, n_skipped, kept=not undone) from None
        raise
    wall = time.perf_counter() - t0
    if stopped is None and counts.done + n_skipped == len(all_trials):  # the grid is whole: one samples file
        trials_io.compact_samples(out, sink)
    elif sink is not None:
        sink.discard()
    return GridRunResult(out, len(all_trials), counts.done, n_skipped, counts.ok, counts.failed, counts.motion,
                         wall, stopped, ignored)


def _rows(results) -> list[dict]:
    """The trial rows of a finished batch: [(row, samples)] or ``trials.EncodedTrials``."""
    return results.rows if isinstance(results, trials_io.EncodedTrials) else [row for row, _ in results]


def _write_as_they_finish(gen, out: Path, counts: _Progress, on_fault: str, prov: dict, sink=None,
                          whole: int | None = None) -> dict | None:
    """Write each finished batch (one writer thread, in the order they finish; each trial's write
    atomic); ``on_fault="stop"``: end at the first failed trial ({trial_id, reason}). ``whole``:
    the number of trials that make the run whole (a fresh run with its ``sink``): the batch
    that completes it goes straight into the compacted samples file."""
    import concurrent.futures as cf

    def write(results, last):
        if isinstance(results, trials_io.EncodedTrials):  # encoded where it ran (Dask)
            trials_io.write_encoded(out, results, provenance=prov, sink=sink, last=last)
        else:
            trials_io.write_trials(out, [r for r, _ in results], [s for _, s in results], provenance=prov,
                                   sink=sink, last=last)
        counts.written(_rows(results))

    writer = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="run-grid-writer")
    pending, stopped, queued = [], None, 0
    try:
        for _, results in gen:
            if _rows(results):
                queued += len(_rows(results))
                pending.append(writer.submit(write, results, whole is not None and queued == whole))
            while pending and pending[0].done():  # surface write errors early
                pending.pop(0).result()
            bad = [row for row in _rows(results) if row["status"] == "failed"]
            if bad and on_fault == "stop":
                stopped = {"trial_id": bad[0]["trial_id"], "reason": bad[0]["reason"]}
                log.warning("run-grid: stopping after trial %s failed (%s)", stopped["trial_id"], stopped["reason"])
                break
    finally:
        gen.close()  # a stopped run cancels what is still queued (workers, Dask)
        # finish what was computed (a Ctrl-C keeps every finished trial), then re-raise
        writer.shutdown(wait=True)
    for f in pending:
        f.result()
    return stopped
