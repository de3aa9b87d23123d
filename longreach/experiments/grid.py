"""The trial grid (paper §VI): spec, trials, seeds, and running it resumably anywhere.

A grid spec (``experiments/grid_375.toml``) names the axes of the experiment —
``pitch_deg × length_m × speed_mm_s × repetitions`` and optional design axes
(``g_m_s2``, ``end_mass_kg``, ``EI_scale``) that change the robot itself — the
reference path, the trial timing, controller settings and the batch size. Every
trial gets an id from its condition and a seed derived from the run seed and that
id alone, so a trial's numbers never depend on which other trials ran, in which
order, on how many workers, or how often the run was interrupted.

``run_grid`` writes finished trials atomically into the RUN directory
(``experiments.trials.write_trials``: each trial's samples file, then the index once
per batch), skips trials already there on ``resume``, and executes chunks of trials
serially, on local processes (``workers``) or on a Dask cluster (``scheduler``). A
chunk is trials of one speed and design: the simulator steps a chunk in lockstep (one
batched plant, written as one batch), a backend without lockstep batches (the real
robot) runs its trials one by one on one open driver, and each is written as soon as
it is finished. The runner and the trial loop use capability flags
(``supports_batch``, ``supports_design``), never backend names.

Backend options (``run-grid --option KEY=VALUE``, ``--truth``) go only to the backend
that knows them (``option_names()`` of its class, else its constructor's arguments):
options of another backend are left out (reported in ``ignored_options``), an option
no backend knows is an error naming it.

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

import importlib
import inspect
import itertools
import logging
import math
import os
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.reference import BatchPath, densify, plan_square, square_points
from ..control.task import ControlGains
from ..control.trial import TrialPlan, TrialResult, TrialTiming, run_trials
from ..drivers.base import BACKENDS
from ..errors import ConfigError, HardwareError, LongreachError
from ..io import file_sha256, load_toml, provenance, save_toml
from ..io.schema import validate
from ..physics.arm import Arm
from ..physics.model import BoomModel, load_static_model
from ..robot import Robot
from . import trials as trials_io

log = logging.getLogger(__name__)

DESIGN_AXES = ("g_m_s2", "end_mass_kg", "EI_scale")
ON_FAULT = ("continue", "stop")
RUNNER_OPTIONS = {"batch", "design", "robot"}  # the runner sets these itself
RUN_FILE = "run.toml"
REFERENCE_ID = "square"


@dataclass(frozen=True)
class Trial:
    trial_id: str
    pitch_deg: float
    length_m: float
    speed_mm_s: float
    rep: int
    seed: int
    design: tuple = ()  # ((axis, value), ...)

    def row(self) -> dict:
        return {"trial_id": self.trial_id, "pitch_deg": self.pitch_deg, "length_m": self.length_m,
                "speed_mm_s": self.speed_mm_s, "rep": self.rep, "seed": self.seed, **dict(self.design)}


@dataclass
class GridSpec:
    name: str
    axes: dict  # pitch_deg, length_m, speed_mm_s → lists
    repetitions: int
    design: dict  # design axis → list of values
    path: dict  # size_m, standoff_m, wrist_deg, laps
    timing: TrialTiming
    controller: dict
    batch: int
    source: str = ""
    raw: dict = field(default_factory=dict)

    @classmethod
    def load(cls, path) -> "GridSpec":
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"{path}: grid spec not found")
        return cls.from_dict(load_toml(path), str(path))

    @classmethod
    def from_dict(cls, data: dict, source: str = "grid spec") -> "GridSpec":
        validate("grid", data, source)  # longreach.io.schema: unknown keys, types, ranges
        g = data.get("grid")
        if not isinstance(g, dict):
            raise ConfigError(f"{source}: missing [grid] table (pitch_deg, length_m, speed_mm_s, repetitions)")
        axes = {}
        for key in ("pitch_deg", "length_m", "speed_mm_s"):
            vals = g.get(key)
            if not isinstance(vals, list) or not vals:
                raise ConfigError(f"{source}: [grid] {key} must be a non-empty list of numbers")
            try:
                axes[key] = [float(v) for v in vals]
            except (TypeError, ValueError):
                raise ConfigError(f"{source}: [grid] {key} must hold numbers, not {vals!r}") from None
        if any(v <= 0 for v in axes["speed_mm_s"]):
            raise ConfigError(f"{source}: [grid] speed_mm_s must be > 0")
        reps = g.get("repetitions", 1)
        if not isinstance(reps, int) or reps < 1:
            raise ConfigError(f"{source}: [grid] repetitions must be an integer >= 1")
        design = {}
        for key in DESIGN_AXES:
            if key in g:
                vals = g[key] if isinstance(g[key], list) else [g[key]]
                try:
                    design[key] = [float(v) for v in vals]
                except (TypeError, ValueError):
                    raise ConfigError(f"{source}: [grid] {key} must hold numbers") from None
        unknown = set(g) - {"name", "pitch_deg", "length_m", "speed_mm_s", "repetitions", *DESIGN_AXES}
        if unknown:
            raise ConfigError(f"{source}: [grid] has unknown key(s) {sorted(unknown)} "
                              f"(axes: pitch_deg, length_m, speed_mm_s, repetitions, {', '.join(DESIGN_AXES)})")
        p = dict(data.get("path", {}))
        if p.get("kind", "square") != "square":
            raise ConfigError(f"{source}: [path] kind must be 'square'")
        path = {"size_m": float(p.get("size_m", 0.1)), "standoff_m": float(p.get("standoff_m", 0.278)),
                "wrist_deg": [float(x) for x in p.get("wrist_deg", [90.0, 120.0, 0.0])], "laps": int(p.get("laps", 1))}
        if path["size_m"] <= 0 or path["laps"] < 1 or len(path["wrist_deg"]) != 3:
            raise ConfigError(f"{source}: [path] needs size_m > 0, laps >= 1 and three wrist_deg")
        t = data.get("trial", {})
        try:
            timing = TrialTiming(**{k: float(v) for k, v in t.items()})
        except TypeError as exc:
            raise ConfigError(f"{source}: [trial] {exc}") from None
        controller = dict(data.get("controller", {}))
        ControlGains().updated(**controller)  # validate now
        run = data.get("run", {})
        batch = int(run.get("batch", 75))
        if batch < 1:
            raise ConfigError(f"{source}: [run] batch must be >= 1")
        return cls(name=str(g.get("name", Path(source).stem)), axes=axes, repetitions=reps, design=design,
                   path=path, timing=timing, controller=controller, batch=batch, source=source, raw=data)

    def trials(self, seed: int) -> list[Trial]:
        """Every trial in a fixed order (design, pitch, length, speed, rep), with its seed."""
        out = []
        dkeys = list(self.design)
        for dvals in itertools.product(*[self.design[k] for k in dkeys]):
            design = tuple(zip(dkeys, dvals))
            suffix = "".join(f"_{_short(k)}{v:g}" for k, v in design)
            for p, L, s in itertools.product(self.axes["pitch_deg"], self.axes["length_m"], self.axes["speed_mm_s"]):
                for rep in range(self.repetitions):
                    tid = f"p{p:g}_L{L:g}_s{s:g}_r{rep}{suffix}"
                    out.append(Trial(tid, p, L, s, rep, trial_seed(seed, tid), design))
        ids = [t.trial_id for t in out]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"{self.source}: grid values collide in trial ids (repeated values on an axis?)")
        return out

    def chunks(self, trials: list[Trial]) -> list[list[Trial]]:
        """Trials of one (design, speed) together, at most ``batch`` per chunk, in a fixed order."""
        groups: dict = {}
        for t in trials:
            groups.setdefault((t.design, t.speed_mm_s), []).append(t)
        out = []
        for _, grp in groups.items():
            for i in range(0, len(grp), self.batch):
                out.append(grp[i:i + self.batch])
        return out

    def reference_points(self) -> np.ndarray:
        return densify(square_points(self.path["size_m"], (0.0, 0.0, -self.path["standoff_m"])), 200)

    def motion_time_s(self, trials: list[Trial] | None = None) -> float:
        trials = self.trials(0) if trials is None else trials
        per = 4 * self.path["size_m"] * self.path["laps"]
        return float(sum(per / (t.speed_mm_s / 1000) for t in trials))


def _short(key: str) -> str:
    return {"g_m_s2": "g", "end_mass_kg": "m", "EI_scale": "EI"}[key]


def trial_seed(run_seed: int, trial_id: str) -> int:
    """A trial's seed from the run seed and its id only (stable across Python versions)."""
    ss = np.random.SeedSequence([int(run_seed) & 0xFFFFFFFF, zlib.crc32(trial_id.encode())])
    return int(ss.generate_state(1, np.uint32)[0])


# ---- what a worker needs ----------------------------------------------------------------------

@dataclass(frozen=True)
class RunContext:
    """Everything a worker needs to run a chunk (plain data: picklable for processes and Dask)."""

    spec: dict
    spec_source: str
    backend: str = "sim"
    robot_file: str | None = None
    model_file: str | None = None
    backend_options: tuple = ()  # ((key, value), ...), e.g. (("truth", "truth.toml"),)
    on_fault: str = "continue"  # or "stop": a one-robot chunk ends at its first failed trial


def controller_model(robot: Robot, model_file: str | None) -> BoomModel:
    """What the controller believes: a calibration file, or the robot description's boom."""
    if model_file:
        return load_static_model(model_file)
    return BoomModel(kind="static", params={"gravity_bending": {"EI": robot.EI_Nm2}}, rho=robot.rho_kg_m,
                     end_mass=robot.end_mass_kg, g=robot.g)


def _design_model(model: BoomModel, design: dict) -> BoomModel:
    from ..drivers.sim.truth import scale_model

    if not design:
        return model
    return scale_model(model, design.get("g_m_s2"), design.get("end_mass_kg"), design.get("EI_scale"))


def _driver_class(backend: str):
    target = BACKENDS.get(backend)
    if target is None:
        raise ConfigError(f"unknown backend '{backend}' (available: {', '.join(BACKENDS)})")
    module, _, cls = target.partition(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except ImportError as exc:
        raise ConfigError(f"backend '{backend}' cannot be loaded: {exc}") from None


def backend_option_names(backend: str) -> frozenset | None:
    """The options ``backend`` takes (None: it takes any keyword)."""
    cls = _driver_class(backend)
    names = getattr(cls, "option_names", None)
    if callable(names):
        return frozenset(names())
    params = inspect.signature(cls.__init__).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return None
    return frozenset(params) - {"self", "robot"}


def route_options(backend: str, options: dict | None) -> tuple[dict, dict]:
    """Split ``options`` into (those ``backend`` knows, {option: [backends that know it]}).

    An option that no registered backend knows is a ``ConfigError`` naming it and what
    ``backend`` knows; options the runner sets itself (``batch``, ``design``) are refused.
    """
    options = dict(options or {})
    reserved = sorted(set(options) & RUNNER_OPTIONS)
    if reserved:
        raise ConfigError(f"backend option(s) {', '.join(reserved)} are set by the runner, not by --option")
    mine_names = backend_option_names(backend)
    mine, others, unknown = {}, {}, []
    for key, value in options.items():
        if mine_names is None or key in mine_names:
            mine[key] = value
            continue
        owners = []
        for other in BACKENDS:
            if other == backend:
                continue
            try:
                names = backend_option_names(other)
            except ConfigError:  # a backend whose SDK is missing knows nothing here
                continue
            if names is not None and key in names:
                owners.append(other)
        if owners:
            others[key] = owners
        else:
            unknown.append(key)
    if unknown:
        known = "any" if mine_names is None else ", ".join(sorted(mine_names - RUNNER_OPTIONS))
        raise ConfigError(f"backend option(s) {', '.join(unknown)}: no backend knows them "
                          f"(backend '{backend}' takes: {known})")
    if others:
        log.warning("backend '%s': ignoring option(s) of other backends: %s", backend,
                    ", ".join(f"{k} ({'/'.join(v)})" for k, v in others.items()))
    return mine, others


def plans_for(spec: GridSpec, arm, trials: list[Trial]) -> list[TrialPlan]:
    p = spec.path
    pitch = np.radians([t.pitch_deg for t in trials])
    d3 = np.array([t.length_m for t in trials])
    _, qs, T_bt, R_te, corners = plan_square(arm, pitch, d3, np.radians(p["wrist_deg"]), p["standoff_m"], p["size_m"])
    pts = square_points(p["size_m"], (0.0, 0.0, -p["standoff_m"]), laps=p["laps"])
    return [TrialPlan(t.trial_id, qs[i], T_bt[i], BatchPath(pts, t.speed_mm_s / 1000.0), R_te[i], t.seed)
            for i, t in enumerate(trials)]


def run_chunk(ctx: RunContext, trials: list[Trial]) -> list[tuple[dict, "object"]]:
    """Run one chunk of trials (one design): [(trial row, samples DataFrame)] in the chunk's order."""
    return [item for batch in iter_chunk(ctx, trials) for item in batch]


def iter_chunk(ctx: RunContext, trials: list[Trial]):
    """Run one chunk, yielding lists of finished (trial row, samples) as they finish: the
    whole chunk at once on a lockstep backend, one trial at a time on a one-robot backend
    (so a crash or Ctrl-C there loses at most the trial that was running)."""
    from ..physics.fastarm import FastArm

    spec = GridSpec.from_dict(ctx.spec, ctx.spec_source)
    robot = Robot.load(ctx.robot_file)
    design = dict(trials[0].design)
    if any(dict(t.design) != design for t in trials):
        raise LongreachError("a chunk must hold trials of one design")
    arm = FastArm(Arm(robot, _design_model(controller_model(robot, ctx.model_file), design)))
    gains = ControlGains().updated(**spec.controller)
    options = dict(ctx.backend_options)
    cls = _driver_class(ctx.backend)
    if design and getattr(cls, "supports_design", False):
        options["design"] = design
    elif design:
        raise ConfigError(f"backend '{ctx.backend}' cannot change the robot's design ({', '.join(design)})")
    plans = plans_for(spec, arm, trials)
    duration = 4 * spec.path["size_m"] * spec.path["laps"]

    def item(t: Trial, res: TrialResult, fault: str = ""):
        row = t.row() | {"backend": ctx.backend, "status": res.status, "reason": res.reason,
                         "reference_id": REFERENCE_ID, "sample_source": res.stats.get("source", ""),
                         "duration_s": duration / (t.speed_mm_s / 1000), "fault": fault}
        row.update({k: v for k, v in res.stats.items() if k != "source"})
        return row, res.samples

    if getattr(cls, "supports_batch", False):  # B robots in lockstep: the whole chunk at once
        with cls(robot, batch=len(plans), **options) as driver:
            results = run_trials(driver, plans, arm, gains, spec.timing)
        yield [item(t, res) for t, res in zip(trials, results)]
        return
    # one robot: the chunk's trials one after the other on one open driver
    with cls(robot, **options) as driver:
        for t, plan in zip(trials, plans):
            if driver.fault:  # the last trial ended in a fault: the devices start afresh
                try:
                    driver.enable()
                except HardwareError as exc:
                    why = f"{ctx.backend}: could not enable the robot again after a fault: {exc}"
                    yield [item(t, TrialResult(t.trial_id, "failed", why, _no_samples(), {}), str(exc))]
                    if ctx.on_fault == "stop":
                        return
                    continue
            res = run_trials(driver, [plan], arm, gains, spec.timing)[0]
            fault = driver.fault or ""  # what the devices reported, if anything
            if res.status == "failed" and not fault:
                # a failed trial leaves the robot safe-stopped (zero velocity, motor mode left)
                driver.safe_stop(f"trial {t.trial_id} failed: {res.reason}")
            yield [item(t, res, fault)]
            if res.status == "failed" and ctx.on_fault == "stop":
                return


def _no_samples():
    import pandas as pd

    return pd.DataFrame({c: pd.Series(dtype=float) for c in ("t_s", "x_m", "y_m", "z_m")})


# ---- executors ------------------------------------------------------------------------------

def _serial(ctx, chunks):
    import contextlib

    for i, ch in enumerate(chunks):
        # closed at once when the run stops early: the open driver shuts down there and then
        with contextlib.closing(iter_chunk(ctx, ch)) as batches:
            for batch in batches:
                yield i, batch


def _processes(ctx, chunks, workers):
    import concurrent.futures as cf
    import multiprocessing as mp

    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futs = {pool.submit(run_chunk, ctx, ch): i for i, ch in enumerate(chunks)}
        try:
            for f in cf.as_completed(futs):
                yield futs[f], f.result()
        except BaseException:
            for f in futs:
                f.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _dask(ctx, chunks, address):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed: pip install 'longreach[cluster]'") from None
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        futs = [client.submit(run_chunk, ctx, ch, pure=False, key=f"longreach-chunk-{i}-{os.getpid()}-{time.time_ns()}")
                for i, ch in enumerate(chunks)]
        index = {f.key: i for i, f in enumerate(futs)}
        try:
            for f in as_completed(futs):
                yield index[f.key], f.result()
        except BaseException:
            client.cancel(futs)
            raise
    finally:
        client.close()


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


def _run_config(spec: GridSpec, ctx: RunContext, seed: int) -> dict:
    def ident(path):
        return {"path": str(path), "sha256": file_sha256(path)} if path else {"path": "", "sha256": ""}

    opts = dict(ctx.backend_options)
    truth = opts.get("truth")
    return {"seed": int(seed), "backend": ctx.backend, "spec": spec.raw,
            "robot": ident(ctx.robot_file), "model": ident(ctx.model_file),
            "truth": ident(truth) if isinstance(truth, (str, os.PathLike)) and Path(truth).is_file()
            else {"path": str(truth or ""), "sha256": ""},
            "backend_options": {k: v for k, v in opts.items() if k != "truth"}}


def run_grid(spec: GridSpec, out, seed: int = 0, backend: str = "sim", robot_file=None, model_file=None,
             truth=None, resume: bool = False, workers: int = 1, scheduler: str | None = None,
             backend_options: dict | None = None, progress=None, limit: int | None = None,
             on_fault: str = "continue") -> GridRunResult:
    """Run (or resume) the grid into ``out``; see the module docstring.

    ``progress(done, total, motion_done_s)`` is called after every written trial.
    ``limit`` runs at most that many of the missing trials (for tests and trial runs).
    ``on_fault``: ``"continue"`` past failed trials, or ``"stop"`` at the first one.
    """
    out = Path(out)
    if on_fault not in ON_FAULT:
        raise ConfigError(f"on_fault must be one of {', '.join(ON_FAULT)}, not {on_fault!r}")
    _driver_class(backend)
    opts = dict(backend_options or {})
    if truth is not None:
        opts["truth"] = str(truth)
    opts, ignored = route_options(backend, opts)
    ctx = RunContext(spec=spec.raw, spec_source=spec.source, backend=backend,
                     robot_file=str(robot_file) if robot_file else None,
                     model_file=str(model_file) if model_file else None,
                     backend_options=tuple(sorted(opts.items())), on_fault=on_fault)
    cfg = _run_config(spec, ctx, seed)
    cfg_path = out / RUN_FILE
    done: set[str] = set()
    if out.exists() and any(out.iterdir()):
        if not resume:
            raise ConfigError(f"{out}: already holds a run; pass --resume to finish it, or choose another --out")
        if cfg_path.is_file():
            old = load_toml(cfg_path)
            for key in ("seed", "backend", "spec", "robot", "model", "truth", "backend_options"):
                if old.get(key) != cfg.get(key):
                    raise ConfigError(f"{out}: --resume with a different {key} than the run was started with "
                                      f"(see {cfg_path}); use another --out")
        # a killed writer leaves its temporary file (never a half-written trial): clear them
        for stale in [*out.glob(".*.tmp"), *(out / trials_io.SAMPLES_DIR).glob(".*.tmp"),
                      *(out / trials_io.REFERENCES_DIR).glob(".*.tmp")]:
            stale.unlink(missing_ok=True)
        if (out / trials_io.SAMPLES_DIR).is_dir() or (out / trials_io.TRIALS_FILE).is_file():
            trials_df, _ = trials_io.read_run(out, columns=[])
            # a trial the devices faulted in (CAN, motor, mocap …) is run again once they are fixed;
            # a trial that failed on its own (diverged, start not reached) is a result and stays
            faulted = trials_df["fault"].fillna("").astype(str) != "" if "fault" in trials_df else False
            done = set(trials_df.loc[~faulted, "trial_id"].astype(str))
    fresh = not out.exists() or not any(out.iterdir())
    out.mkdir(parents=True, exist_ok=True)
    save_toml(cfg_path, cfg, header="longreach run-grid: what this RUN was started with (checked by --resume)")
    if REFERENCE_ID not in trials_io.list_references(out):
        trials_io.write_reference(out, REFERENCE_ID, spec.reference_points())
    all_trials = spec.trials(seed)
    todo = [t for t in all_trials if t.trial_id not in done]
    n_skipped = len(all_trials) - len(todo)
    if limit is not None:
        todo = todo[: int(limit)]
    chunks = spec.chunks(todo)
    prov = provenance([p for p in (spec.source, robot_file, model_file, truth) if p and Path(str(p)).is_file()],
                      seed=seed, backend=backend, grid=spec.name)
    workers = max(1, int(workers))
    if scheduler:
        gen = _dask(ctx, chunks, scheduler)
    elif workers > 1 and len(chunks) > 1:
        gen = _processes(ctx, chunks, workers)
    else:
        gen = _serial(ctx, chunks)
    t0 = time.perf_counter()
    counts = {"done": 0, "ok": 0, "failed": 0, "motion": 0.0}

    def write(results):  # one writer thread, in submission order; each trial's write is atomic
        trials_io.write_trials(out, [r for r, _ in results], [s for _, s in results], provenance=prov)
        for row, _ in results:
            counts["done"] += 1
            counts["ok" if row["status"] == "ok" else "failed"] += 1
            counts["motion"] += float(row["duration_s"])
            if progress is not None:
                progress(counts["done"], len(todo), counts["motion"])

    import concurrent.futures as cf

    writer = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="run-grid-writer")
    pending = []
    stopped = None
    try:
        for _, results in gen:
            if results:
                pending.append(writer.submit(write, results))
            while pending and pending[0].done():  # surface write errors early
                pending.pop(0).result()
            bad = [row for row, _ in results if row["status"] == "failed"]
            if bad and on_fault == "stop":
                stopped = {"trial_id": bad[0]["trial_id"], "reason": bad[0]["reason"]}
                log.warning("run-grid: stopping after trial %s failed (%s)", stopped["trial_id"], stopped["reason"])
                break
    except BaseException:
        # a run that could not start (no robot answering, bad backend option) leaves no RUN
        # behind that a second try would have to --resume
        gen.close()
        writer.shutdown(wait=True)
        if fresh and counts["done"] == 0 and not any((out / trials_io.SAMPLES_DIR).glob("*.parquet")):
            import shutil

            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        gen.close()  # a stopped run cancels what is still queued (workers, Dask)
        # finish what was computed (a Ctrl-C keeps every finished trial), then re-raise
        writer.shutdown(wait=True)
    for f in pending:
        f.result()
    n_done, n_ok, n_failed, motion = counts["done"], counts["ok"], counts["failed"], counts["motion"]
    wall = time.perf_counter() - t0
    return GridRunResult(out, len(all_trials), n_done, n_skipped, n_ok, n_failed, motion, wall, stopped, ignored)
