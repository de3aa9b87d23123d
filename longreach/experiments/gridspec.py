"""A grid spec and its trials (paper §VI): axes, design axes, seeds, chunks.

A grid spec (``experiments/grid_375.toml``) names the axes of the experiment —
``pitch_deg × length_m × speed_mm_s × repetitions`` and optional design axes
(``g_m_s2``, ``end_mass_kg``, ``EI_scale``) that change the robot itself — the
reference path, the trial timing, controller settings and the batch size. Every
trial gets an id from its condition and a seed derived from the run seed and that
id alone, so a trial's numbers never depend on which other trials ran, in which
order, on how many workers, or how often the run was interrupted.
"""

from __future__ import annotations

import itertools
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.reference import densify, square_points
from ..control.task import ControlGains
from ..control.trial import TrialTiming
from ..errors import ConfigError
from ..resources import resolve
from ..io import load_toml
from ..io.schema import validate
from ..robot_defaults import default

DESIGN_AXES = ("g_m_s2", "end_mass_kg", "EI_scale")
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
    conditions: tuple | None = None  # [grid] conditions: these (pitch, length, speed) only, not the product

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
        conditions = _conditions(g["conditions"], axes, source) if "conditions" in g else None
        unknown = set(g) - {"name", "pitch_deg", "length_m", "speed_mm_s", "repetitions", "conditions", *DESIGN_AXES}
        if unknown:
            raise ConfigError(f"{source}: [grid] has unknown key(s) {sorted(unknown)} "
                              f"(axes: pitch_deg, length_m, speed_mm_s, repetitions, {', '.join(DESIGN_AXES)})")
        p = dict(data.get("path", {}))
        if p.get("kind", "square") != "square":
            raise ConfigError(f"{source}: [path] kind must be 'square'")
        try:
            path = {"size_m": float(p.get("size_m", 0.1)), "standoff_m": float(p.get("standoff_m", default("standoff_m"))),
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
                   path=path, timing=timing, controller=controller, batch=batch, source=source, raw=data,
                   conditions=conditions)

    def trials(self, seed: int) -> list[Trial]:
        """Every trial in a fixed order (design, pitch, length, speed, rep), with its seed."""
        out = []
        dkeys = list(self.design)
        for dvals in itertools.product(*[self.design[k] for k in dkeys]):
            design = tuple(zip(dkeys, dvals))
            suffix = "".join(f"_{_short(k)}{v:g}" for k, v in design)
            for p, L, s in itertools.product(self.axes["pitch_deg"], self.axes["length_m"], self.axes["speed_mm_s"]):
                if self.conditions is not None and (p, L, s) not in self.conditions:
                    continue
                for rep in range(self.repetitions):
                    tid = f"p{p:g}_L{L:g}_s{s:g}_r{rep}{suffix}"
                    out.append(Trial(tid, p, L, s, rep, trial_seed(seed, tid), design))
        ids = [t.trial_id for t in out]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"{self.source}: grid values collide in trial ids (repeated values on an axis?)")
        return out

    def chunks(self, trials: list[Trial], parallel: int = 1) -> list[list[Trial]]:
        """The lockstep chunks: trials of one design, at most ``batch`` per chunk, at least
        ``parallel`` chunks when there are trials enough (one per worker), in a fixed order.

        A lockstep chunk costs about its longest trial's ticks (a fixed cost per tick)
        plus a small cost per trial and tick while the trial runs (an ended trial is
        retired), so within a design the trials are sorted by duration (slowest speed
        first) and cut into contiguous pieces of ``batch`` (trials of one speed stay
        together); a piece split further for ``parallel`` is cut into contiguous parts of
        equal estimated cost (``_balanced``): the slowest trials share one part's long run
        of ticks, the others more trials in fewer ticks. Which chunk a trial lands in never
        changes its numbers (``gridchunk``; the plant's noise streams are per trial)."""
        groups: dict = {}
        for t in trials:
            groups.setdefault(t.design, []).append(t)
        pieces = []
        for grp in groups.values():
            grp = sorted(grp, key=lambda t: -self.trial_duration_s(t))  # stable: the grid's order within a speed
            k = math.ceil(len(grp) / self.batch)
            size = math.ceil(len(grp) / k)
            pieces += [grp[i:i + size] for i in range(0, len(grp), size)]
        split = max(1, math.ceil(int(parallel) / max(1, len(pieces))))
        out = []
        for piece in pieces:
            out += self._balanced(piece, min(split, len(piece)))
        return out

    #: a lockstep tick's fixed cost in running trials' ticks (measured on the 375 grid, CPU:
    #: ~0.4 ms a tick for the trial loop and the plant, ~7 µs a running trial and tick) and a
    #: trial's own (its noise streams, its results table, sending them: ~1.3 ms) in seconds of
    #: a running trial
    TICK_COST_TRIALS = 60.0
    TRIAL_COST_S = 2.0

    def _balanced(self, piece: list[Trial], m: int) -> list[list[Trial]]:
        """``piece`` (sorted slowest first) cut into ``m`` contiguous non-empty parts whose largest
        estimated cost — ``TICK_COST_TRIALS`` × its longest trial + Σ (hold + lap + ``TRIAL_COST_S``) —
        is smallest (a greedy cut under a threshold found by bisection)."""
        if m <= 1:
            return [piece]
        run = [self.timing.hold_s + self.trial_duration_s(t) for t in piece]
        own = [r + self.TRIAL_COST_S for r in run]

        def cuts(limit: float) -> list[int] | None:
            starts, i = [], 0
            while i < len(piece):
                if len(starts) == m or len(piece) - i < m - len(starts):
                    return None
                starts.append(i)
                cost = self.TICK_COST_TRIALS * run[i] + own[i]
                i += 1
                # leave a trial for each part still to come
                while i < len(piece) and len(piece) - i > m - len(starts) and cost + own[i] <= limit:
                    cost += own[i]
                    i += 1
            return starts if len(starts) == m else None

        lo, hi = 0.0, self.TICK_COST_TRIALS * run[0] + sum(own)
        best = cuts(hi) or list(range(m))
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            c = cuts(mid)
            if c is None:
                lo = mid
            else:
                hi, best = mid, c
        return [piece[a:b] for a, b in zip(best, best[1:] + [len(piece)])]

    def trial_duration_s(self, trial: Trial) -> float:
        """The lap's duration (s) at the trial's speed."""
        return 4 * self.path["size_m"] * self.path["laps"] / (trial.speed_mm_s / 1000)

    def reference_points(self) -> np.ndarray:
        return densify(square_points(self.path["size_m"], (0.0, 0.0, -self.path["standoff_m"])), 200)

    def motion_time_s(self, trials: list[Trial] | None = None) -> float:
        trials = self.trials(0) if trials is None else trials
        return float(sum(self.trial_duration_s(t) for t in trials))


def _conditions(rows, axes: dict, source: str) -> tuple:
    """[grid] conditions (a plan, ``longreach design-grid``): [pitch, length, speed] rows on the axes, each once."""
    out: list = []
    for i, row in enumerate(rows if isinstance(rows, list) else []):
        t = tuple(float(v) for v in row)
        off = [k for k, v in zip(("pitch_deg", "length_m", "speed_mm_s"), t) if v not in axes[k]]
        if off:
            raise ConfigError(f"{source}: [grid] conditions row {i + 1} {list(t)}: {off[0]} is not on the {off[0]} axis")
        if t in out:
            raise ConfigError(f"{source}: [grid] conditions row {i + 1} repeats row {out.index(t) + 1}; "
                              "a plan lists each condition once")
        out.append(t)
    if not out:
        raise ConfigError(f"{source}: [grid] conditions is empty: list [pitch_deg, length_m, speed_mm_s] rows")
    return tuple(out)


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
