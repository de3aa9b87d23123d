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
per batch), skips trials already there on ``resume`` (and first writes back into the
index the rows a kill between a samples file and the index left only in the samples
files), and executes chunks of trials serially, on local processes (``workers``) or on
a Dask cluster (``scheduler``). A chunk is trials of one speed and design: the
simulator steps a chunk in lockstep (one batched plant; its trials start together and
run paths of one duration, so they finish on the same tick and are written then, as
one batch), a backend without lockstep batches (the real robot) runs its trials one by
one on one open driver, and each is written as soon as it is finished. The runner and
the trial loop use capability flags (``supports_batch``, ``supports_design``), never
backend names.

The RUN is the toolkit's own (``io.files``): it carries the marker ``.longreach-run``
and ``resume`` writes only into a folder with it (or with run-grid's own ``run.toml``,
a RUN of older versions); while a run writes RUN it holds ``RUN/.longreach-lock``, so
a second run on the same RUN is refused; a run that could not start leaves the folder
as it found it. Ctrl-C ends with ``GridInterrupted`` saying how many finished trials
were kept; worker processes leave Ctrl-C to the parent.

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

import contextlib
import importlib
import inspect
import itertools
import logging
import math
import os
import threading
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
from ..resources import resolve
from ..io import file_sha256, load_toml, provenance, save_toml
from ..io.files import LOCK, MARKER, RunLock, dir_marker, is_own, mark_dir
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
MAX_TRIALS = 100_000  # 267× the paper's grid: beyond it a spec is a typo (repetitions = 1e9), not a plan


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
        path = resolve(Path(path), "experiments")  # a bare name may be a shipped spec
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
        if not isinstance(reps, int) or isinstance(reps, bool) or reps < 1:
            raise ConfigError(f"{source}: [grid] repetitions must be an integer >= 1, not {reps!r}")
        for key, vals in axes.items():
            if not all(math.isfinite(v) for v in vals):
                raise ConfigError(f"{source}: [grid] {key} must hold finite numbers, not {vals!r}")
        design = {}
        for key in DESIGN_AXES:
            if key in g:
                vals = g[key] if isinstance(g[key], list) else [g[key]]
                try:
                    design[key] = [float(v) for v in vals]
                except (TypeError, ValueError):
                    raise ConfigError(f"{source}: [grid] {key} must hold numbers") from None
        n_trials = reps * math.prod(len(v) for v in axes.values()) * math.prod(len(v) for v in design.values())
        if n_trials > MAX_TRIALS:
            raise ConfigError(f"{source}: [grid] expands to {n_trials:,} trials (more than {MAX_TRIALS:,}); "
                              "fewer values or repetitions, or split the grid into several specs")
        unknown = set(g) - {"name", "pitch_deg", "length_m", "speed_mm_s", "repetitions", *DESIGN_AXES}
        if unknown:
            raise ConfigError(f"{source}: [grid] has unknown key(s) {sorted(unknown)} "
                              f"(axes: pitch_deg, length_m, speed_mm_s, repetitions, {', '.join(DESIGN_AXES)})")
        p = dict(data.get("path", {}))
        if p.get("kind", "square") != "square":
            raise ConfigError(f"{source}: [path] kind must be 'square'")
        try:
            path = {"size_m": float(p.get("size_m", 0.1)), "standoff_m": float(p.get("standoff_m", 0.278)),
                    "wrist_deg": [float(x) for x in p.get("wrist_deg", [90.0, 120.0, 0.0])],
                    "laps": _count(p.get("laps", 1))}
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: [path] size_m, standoff_m must be numbers, wrist_deg three numbers, "
                              "laps an integer") from None
        if (not path["size_m"] > 0 or not math.isfinite(path["size_m"] + path["standoff_m"]) or path["laps"] < 1
                or len(path["wrist_deg"]) != 3):
            raise ConfigError(f"{source}: [path] needs size_m > 0, laps >= 1 and three wrist_deg")
        t = data.get("trial", {})
        try:
            timing = TrialTiming(**{k: float(v) for k, v in t.items()})
        except TypeError as exc:
            raise ConfigError(f"{source}: [trial] {exc}") from None
        controller = dict(data.get("controller", {}))
        ControlGains().updated(**controller)  # validate now
        run = data.get("run", {})
        try:
            batch = _count(run.get("batch", 75))
        except (TypeError, ValueError):
            batch = 0
        if batch < 1:
            raise ConfigError(f"{source}: [run] batch must be an integer >= 1, not {run.get('batch')!r}")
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


def _count(value) -> int:
    """An integer setting: 3 or 3.0, not 2.5, True or "3"."""
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
            or value != int(value)):
        raise ValueError(value)
    return int(value)


def check_runner_options(workers: int = 1, limit: int | None = None) -> None:
    """The runner's own numbers (``--workers``, ``--limit``), refused with the option's name."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers must be an integer >= 1 (local worker processes), not {workers!r}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 0):
        raise ConfigError(f"--limit must be an integer >= 0 (at most this many missing trials), not {limit!r}")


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


def iter_chunk(ctx: RunContext, trials: list[Trial], on_motion=None):
    """Run one chunk, yielding lists of finished (trial row, samples) as they finish: the
    whole chunk at once on a lockstep backend (its trials finish on the same tick), one
    trial at a time on a one-robot backend (so a crash or Ctrl-C there loses at most the
    trial that was running). ``on_motion(trial_id, seconds)``, if given, hears once per
    second of controller time how much lap motion the trials running with ``trial_id``
    have done so far (for a progress bar between finished trials)."""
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
            results = run_trials(driver, plans, arm, gains, spec.timing,
                                 progress=_motion_ticker(on_motion, trials, spec))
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
            res = run_trials(driver, [plan], arm, gains, spec.timing,
                             progress=_motion_ticker(on_motion, [t], spec))[0]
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

def _motion_ticker(on_motion, trials: list[Trial], spec: GridSpec):
    """run_trials' once-a-second ``progress(t_s)`` → lap motion done by ``trials`` (running
    together: one speed), counted from the end of the hold on the start corner."""
    if on_motion is None:
        return None
    lap_s = 4 * spec.path["size_m"] * spec.path["laps"] / (trials[0].speed_mm_s / 1000)
    key, n, hold = trials[0].trial_id, len(trials), spec.timing.hold_s
    return lambda t_s: on_motion(key, n * min(max(t_s - hold, 0.0), lap_s))


def _serial(ctx, chunks, on_motion=None):
    for i, ch in enumerate(chunks):
        # closed at once when the run stops early: the open driver shuts down there and then
        with contextlib.closing(iter_chunk(ctx, ch, on_motion)) as batches:
            for batch in batches:
                yield i, batch


def _quiet_worker() -> None:
    """Worker start-up: Ctrl-C is the parent's to handle (it cancels, keeps what finished
    and ends the workers), so a worker neither dies of it nor prints a traceback."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextlib.contextmanager
def _ctrl_c_deferred():
    """Hold a Ctrl-C back (yielded list: non-empty if one came) while worker processes start.

    The main thread blocks SIGINT (its children inherit the block) and, because the
    kernel then hands a Ctrl-C to another thread of the process (numpy's BLAS threads),
    Python's handler is swapped for one that only notes it."""
    import signal

    interrupted: list = []
    main = threading.current_thread() is threading.main_thread()
    old_handler = signal.signal(signal.SIGINT, lambda *_: interrupted.append(1)) if main else None
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield interrupted
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        if main:
            signal.signal(signal.SIGINT, old_handler)


def _processes(ctx, chunks, workers):
    import concurrent.futures as cf
    import multiprocessing as mp

    with _ctrl_c_deferred() as interrupted:
        # the workers are spawned here with SIGINT blocked: they start with it blocked (the mask
        # survives exec) until _quiet_worker ignores it, so a Ctrl-C while they import cannot
        # kill them with a traceback, nor interrupt a spawn before the child got its data
        pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                      initializer=_quiet_worker)
        futs = {pool.submit(run_chunk, ctx, ch): i for i, ch in enumerate(chunks)}
    seen = set()
    try:
        if interrupted:
            raise KeyboardInterrupt
        for f in cf.as_completed(futs):
            seen.add(f)
            yield futs[f], f.result()
    except KeyboardInterrupt:
        # chunks that finished while we were waiting are kept: hand them over before stopping
        for f in futs:
            if f not in seen and f.done() and not f.cancelled() and f.exception() is None:
                seen.add(f)
                yield futs[f], f.result()
        raise
    finally:
        if len(seen) == len(futs):
            pool.shutdown(wait=True)
        else:  # stopped early (Ctrl-C, --on-fault stop, an error): running chunks are abandoned
            workers_alive = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in workers_alive:
                proc.terminate()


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


class GridInterrupted(KeyboardInterrupt):
    """Ctrl-C ended a run: what was kept (every trial finished before it)."""

    def __init__(self, run_dir: Path, n_run: int, n_skipped: int, kept: bool = True):
        super().__init__(f"{n_run} trial(s) finished")
        self.run_dir, self.n_run, self.n_skipped, self.kept = Path(run_dir), n_run, n_skipped, kept

    def message(self) -> str:
        if not self.kept:
            return f"interrupted before any trial finished; nothing was written to {self.run_dir}"
        before = f" (beside {self.n_skipped} from before)" if self.n_skipped else ""
        return (f"interrupted: the {self.n_run} trial(s) this run finished are kept in {self.run_dir}{before}; "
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

    ``progress(done, total, motion_done_s, motion_total_s)`` is called at the start, after
    every written trial and, in a serial run, once a second of controller time between
    them (``motion_done_s`` then counts the lap motion of the running trials too).
    ``limit`` runs at most that many of the missing trials (for tests and trial runs).
    ``on_fault``: ``"continue"`` past failed trials, or ``"stop"`` at the first one.
    """
    out = Path(out)
    if on_fault not in ON_FAULT:
        raise ConfigError(f"on_fault must be one of {', '.join(ON_FAULT)}, not {on_fault!r}")
    check_runner_options(workers, limit)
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
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder (a RUN is a folder)")
    lock = RunLock(out, "run-grid")
    if out.is_dir():
        lock.refuse_if_held()  # a run writing this folder right now comes first, whatever else it holds
    if out.is_dir() and any(p.name != LOCK for p in out.iterdir()):
        if not resume:
            raise ConfigError(f"{out}: already holds a run; pass --resume to finish it, or choose another --out")
        if not _is_grid_run(out):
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
    prov = provenance([p for p in (spec.source, robot_file, model_file, truth) if p and Path(str(p)).is_file()],
                      seed=seed, backend=backend, grid=spec.name)
    try:
        return _run_locked(spec, out, ctx, cfg, seed, resume, created, workers, scheduler, progress, limit,
                           on_fault, ignored, prov)
    finally:
        lock.release()
        if created and out.is_dir() and not any(out.iterdir()):
            _rmdir_quietly(out)  # a run that could not start leaves no folder behind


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


def _run_locked(spec, out, ctx, cfg, seed, resume, created, workers, scheduler, progress, limit, on_fault,
                ignored, prov) -> GridRunResult:
    cfg_path = out / RUN_FILE
    done: set[str] = set()
    fresh = not any(p.name != LOCK for p in out.iterdir())
    if not fresh:
        if cfg_path.is_file():
            old = load_toml(cfg_path)
            for key in ("seed", "backend", "spec", "robot", "model", "truth", "backend_options"):
                if old.get(key) != cfg.get(key):
                    raise ConfigError(f"{out}: --resume with a different {key} than the run was started with "
                                      f"(see {cfg_path}); use another --out")
        # a killed writer leaves its temporary file (never a half-written trial): clear them;
        # only run-grid's own folders, only the names its writer gives them (.<name>.<random>.tmp)
        top = [f".{name}.*.tmp" for name in (trials_io.TRIALS_FILE, RUN_FILE, MARKER)]
        for stale in [*(p for pat in top for p in out.glob(pat)), *(out / trials_io.SAMPLES_DIR).glob(".*.parquet.*.tmp"),
                      *(out / trials_io.REFERENCES_DIR).glob(".*.parquet.*.tmp")]:
            stale.unlink(missing_ok=True)
        if (out / trials_io.SAMPLES_DIR).is_dir() or (out / trials_io.TRIALS_FILE).is_file():
            # a kill between a samples file and the index: the index gets those rows back for good
            trials_io.repair_index(out, provenance=prov)
            trials_df, _ = trials_io.read_run(out, columns=[])
            # a trial the devices faulted in (CAN, motor, mocap …) is run again once they are fixed;
            # a trial that failed on its own (diverged, start not reached) is a result and stays
            faulted = trials_df["fault"].fillna("").astype(str) != "" if "fault" in trials_df else False
            done = set(trials_df.loc[~faulted, "trial_id"].astype(str))
    all_trials = spec.trials(seed)  # (refused specs write nothing)
    todo = [t for t in all_trials if t.trial_id not in done]
    n_skipped = len(all_trials) - len(todo)
    if limit is not None:
        todo = todo[: int(limit)]
    chunks = spec.chunks(todo)
    mark_dir(out, "run-grid")
    save_toml(cfg_path, cfg, header="longreach run-grid: what this RUN was started with (checked by --resume)")
    if REFERENCE_ID not in trials_io.list_references(out):
        trials_io.write_reference(out, REFERENCE_ID, spec.reference_points())
    t0 = time.perf_counter()
    counts = {"done": 0, "ok": 0, "failed": 0, "motion": 0.0}
    motion_total = spec.motion_time_s(todo)
    in_flight: dict = {}  # lap motion of running trials (serial runs hear it once a controller second)
    report_lock = threading.Lock()

    def report():
        if progress is not None:
            with report_lock:
                done, motion = counts["done"], counts["motion"] + sum(in_flight.values())
            progress(done, len(todo), min(motion, motion_total), motion_total)

    def on_motion(key, seconds):
        with report_lock:
            in_flight[key] = seconds
        report()

    if scheduler:
        gen = _dask(ctx, chunks, scheduler)
    elif workers > 1 and len(chunks) > 1:
        gen = _processes(ctx, chunks, workers)
    else:
        gen = _serial(ctx, chunks, on_motion if progress is not None else None)
    report()  # the totals are known before the first trial ends

    def write(results):  # one writer thread, in submission order; each trial's write is atomic
        trials_io.write_trials(out, [r for r, _ in results], [s for _, s in results], provenance=prov)
        keys = [row["trial_id"] for row, _ in results if row["trial_id"] in in_flight]
        for row, _ in results:
            with report_lock:
                counts["done"] += 1
                counts["ok" if row["status"] == "ok" else "failed"] += 1
                counts["motion"] += float(row["duration_s"])
                for key in keys:  # the trial's motion moves from in flight to done: the bar never steps back
                    in_flight[key] = max(0.0, in_flight[key] - float(row["duration_s"]))
            report()
        with report_lock:
            for key in keys:
                in_flight.pop(key, None)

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
    except BaseException as exc:
        # a run that could not start (no robot answering, bad backend option) leaves no RUN
        # behind that a second try would have to --resume, and a folder that was there is as it was
        gen.close()
        writer.shutdown(wait=True)
        undone = fresh and counts["done"] == 0 and not any((out / trials_io.SAMPLES_DIR).glob("*.parquet"))
        if undone:
            _undo_start(out)
        if isinstance(exc, KeyboardInterrupt):
            raise GridInterrupted(out, counts["done"], n_skipped, kept=not undone) from None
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
