"""What a worker does: run one chunk of a grid's trials on one open driver.

A chunk is trials of one design (``GridSpec.chunks``; speeds may mix). A backend with
lockstep batches (``supports_batch``: the simulator) steps the whole chunk at once (a
trial that has finished its lap waits, masked, for the slowest); one without
(the real robot) runs its trials one by one on one open driver, each handed back as soon
as it is finished. The worker asks the backend's capabilities (``supports_batch``,
``supports_design``, ``design_model``), never its name. ``RunContext`` is plain data
(picklable for processes and Dask) and carries the run's effects choice
(``--effects-file``/``--trust-effects``), which a worker process applies before it loads
a model or a truth file.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..control.reference import BatchPath, plan_square, square_points
from ..control.task import ControlGains
from ..control.trial import INTERRUPTED, TrialPlan, TrialResult, TrialsInterrupted, run_trials
from ..drivers import registry
from ..errors import ConfigError, HardwareError, LongreachError
from ..physics.arm import Arm
from ..physics.model import BoomModel, load_static_model
from ..robot import Robot
from .gridspec import REFERENCE_ID, GridSpec, Trial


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
    effects_files: tuple = ()  # the run's --effects-file (absolute paths): every worker loads them
    trust_effects: bool = False  # the run's --trust-effects


def controller_model(robot: Robot, model_file: str | None) -> BoomModel:
    """What the controller believes: a calibration file, or the robot description's boom."""
    if model_file:
        return load_static_model(model_file)
    return BoomModel.from_robot(robot)


def plans_for(spec: GridSpec, arm, trials: list[Trial]) -> list[TrialPlan]:
    p = spec.path
    pitch = np.radians([t.pitch_deg for t in trials])
    d3 = np.array([t.length_m for t in trials])
    _, qs, T_bt, R_te, corners = plan_square(arm, pitch, d3, np.radians(p["wrist_deg"]), p["standoff_m"], p["size_m"])
    pts = square_points(p["size_m"], (0.0, 0.0, -p["standoff_m"]), laps=p["laps"])
    return [TrialPlan(t.trial_id, qs[i], T_bt[i], BatchPath(pts, t.speed_mm_s / 1000.0), R_te[i], t.seed)
            for i, t in enumerate(trials)]


def use_run_effects(ctx: RunContext) -> None:
    """This process sees the run's effects choice (a remote Dask worker did not inherit it)."""
    from ..physics.model import session_effects_files, trusting_named_effects, use_effects_files

    if list(ctx.effects_files) != session_effects_files() or bool(ctx.trust_effects) != trusting_named_effects():
        use_effects_files(list(ctx.effects_files), trust_named=bool(ctx.trust_effects))


class _Throttled:
    """``on_motion`` for a worker: at most one event a ``every_s`` of wall time to ``sink.put``."""

    def __init__(self, sink, every_s: float = 0.25):
        self.sink, self.every_s, self._last = sink, every_s, -1e9

    def __call__(self, key, seconds):
        now = time.monotonic()
        if now - self._last >= self.every_s:
            self._last = now
            try:
                self.sink.put((key, float(seconds)))
            except Exception:  # progress is a courtesy: a lost event never fails a trial
                pass


def run_chunk(ctx: RunContext, trials: list[Trial], events=None) -> list[tuple[dict, "object"]]:
    """Run one chunk of trials (one design): [(trial row, samples DataFrame)] in the chunk's order.
    ``events.put((trial_id, seconds))``, if given, hears the lap motion done so far (progress)."""
    use_run_effects(ctx)
    on_motion = None if events is None else _Throttled(events)
    return [item for batch in iter_chunk(ctx, trials, on_motion) for item in batch]


def _chunk_setup(ctx: RunContext, trials: list[Trial]):
    """(spec, robot, driver class, its options, controller arm, gains) for one chunk."""
    from ..physics.fastarm import FastArm

    spec = GridSpec.from_dict(ctx.spec, ctx.spec_source)
    robot = Robot.load(ctx.robot_file)
    design = dict(trials[0].design)
    if any(dict(t.design) != design for t in trials):
        raise LongreachError("a chunk must hold trials of one design")
    _, cls, options = registry.resolve(ctx.backend, dict(ctx.backend_options))
    if design and not cls.supports_design:
        raise ConfigError(f"backend '{ctx.backend}' cannot change the robot's design ({', '.join(design)})")
    # the controller's model of this design: the backend says how its design axes change it
    arm = FastArm(Arm(robot, cls.design_model(controller_model(robot, ctx.model_file), design)))
    if design:
        options["design"] = design
    return spec, robot, cls, options, arm, ControlGains().updated(**{**_truth_controller(options), **spec.controller})


def _truth_controller(options: dict) -> dict:
    """The controller settings a sim truth was fitted with ([experiment] controller), for the keys the
    spec's [controller] does not set: a fitted twin runs with the experiment it was fitted on."""
    if options.get("truth") is None:
        return {}
    from ..drivers.sim.truth import load_truth

    return load_truth(options["truth"]).controller


def iter_chunk(ctx: RunContext, trials: list[Trial], on_motion=None):
    """Run one chunk, yielding lists of finished (trial row, samples) as they finish: the
    whole chunk at once on a lockstep backend (written when its slowest trial ends; a Ctrl-C
    meanwhile keeps the trials that had ended and raises KeyboardInterrupt after them), one
    trial at a time on a one-robot backend (so a crash or Ctrl-C there loses at most the
    trial that was running). ``on_motion(trial_id, seconds)``, if given, hears once per
    second of controller time how much lap motion the trials running with ``trial_id``
    have done so far (for a progress bar between finished trials)."""
    spec, robot, cls, options, arm, gains = _chunk_setup(ctx, trials)
    plans = plans_for(spec, arm, trials)
    duration = 4 * spec.path["size_m"] * spec.path["laps"]

    def item(t: Trial, res: TrialResult, fault: str = ""):
        row = t.row() | {"backend": ctx.backend, "status": res.status, "reason": res.reason,
                         "reference_id": REFERENCE_ID, "sample_source": res.stats.get("source", ""),
                         "duration_s": duration / (t.speed_mm_s / 1000), "fault": fault}
        row.update({k: v for k, v in res.stats.items() if k != "source"})
        return row, res.samples

    if cls.supports_batch:  # B robots in lockstep: the whole chunk at once
        stopped = None
        with cls(robot, batch=len(plans), **options) as driver:
            try:
                results = run_trials(driver, plans, arm, gains, spec.timing,
                                     progress=_motion_ticker(on_motion, trials, spec))
            except TrialsInterrupted as exc:  # Ctrl-C: the trials that had ended are kept
                results, stopped = exc.results, exc
        ended = [item(t, res) for t, res in zip(trials, results) if res.reason != INTERRUPTED]
        if ended:
            yield ended
        if stopped is not None:
            raise KeyboardInterrupt
        return
    with cls(robot, **options) as driver:  # one robot: the trials one after the other
        yield from _one_by_one(ctx, driver, trials, plans, arm, gains, spec, item, on_motion)


def _one_by_one(ctx, driver, trials, plans, arm, gains, spec, item, on_motion):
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


def _motion_ticker(on_motion, trials: list[Trial], spec: GridSpec):
    """run_trials' once-a-second ``progress(t_s)`` → lap motion done by ``trials`` (running
    together, each at its own speed), counted from the end of the hold on the start corner."""
    if on_motion is None:
        return None
    laps = np.array([spec.trial_duration_s(t) for t in trials])
    key, hold = trials[0].trial_id, spec.timing.hold_s
    return lambda t_s: on_motion(key, float(np.minimum(max(t_s - hold, 0.0), laps).sum()))
