"""The error map e(θ2, d3, s) of paper eq. 11: trilinear interpolation of the task
error measured on the grid of conditions (scipy ``RegularGridInterpolator``).

Axes are in the units the grid is specified in: pitch (deg), boom length (m), task
speed (mm/s); e is in metres. A query outside the measured grid is refused
(:class:`OutOfGrid`) unless ``extrapolate=True``, which extrapolates linearly from
the edge cells as the authors' code did (``fill_value=None``). An axis with a
single measured value (a grid run at one pitch only) accepts only that value
unless extrapolating, in which case e is taken as constant along it.

Saved as parquet: one row per grid node (``pitch_deg, length_m, speed_mm_s, e_m``
and, when known, ``spread_m`` — the run-to-run standard deviation — and
``n_points``), with the axes, the metric and provenance in the schema metadata.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from scipy.interpolate import RegularGridInterpolator

from ..errors import DataError
from ..io import write_parquet

AXES = ("pitch_deg", "length_m", "speed_mm_s")
AXIS_TEXT = {"pitch_deg": ("pitch", "°"), "length_m": ("length", " m"), "speed_mm_s": ("speed", " mm/s")}
KIND = "longreach.error_map"
_TOL = 1e-9


class OutOfGrid(DataError):
    """A query lies outside the measured grid of an error map."""


@dataclass
class ErrorMap:
    pitch_deg: np.ndarray
    length_m: np.ndarray
    speed_mm_s: np.ndarray
    e_m: np.ndarray                                   # (n_pitch, n_length, n_speed)
    metric: str = "point95"
    spread_m: np.ndarray | None = None
    n_points: np.ndarray | None = None
    provenance: dict = field(default_factory=dict)
    source: str = ""
    suspect: list = field(default_factory=list)      # conditions whose e tube-report flagged as absurd

    def __post_init__(self):
        self.pitch_deg = np.asarray(self.pitch_deg, float)
        self.length_m = np.asarray(self.length_m, float)
        self.speed_mm_s = np.asarray(self.speed_mm_s, float)
        self.e_m = np.asarray(self.e_m, float)
        shape = (len(self.pitch_deg), len(self.length_m), len(self.speed_mm_s))
        if self.e_m.shape != shape:
            raise DataError(f"error map values have shape {self.e_m.shape}, axes need {shape}")
        for name in AXES:
            ax = getattr(self, name)
            if len(ax) > 1 and not np.all(np.diff(ax) > 0):
                raise DataError(f"error map axis {name} must be strictly increasing: {ax.tolist()}")
        if not np.isfinite(self.e_m).all():
            raise DataError("error map has NaN values (a condition without a task error)")
        self._live = [i for i, name in enumerate(AXES) if len(getattr(self, name)) > 1]
        values = self.e_m.squeeze(axis=tuple(i for i in range(3) if i not in self._live)) if len(self._live) < 3 else self.e_m
        if self._live:
            self._interp = RegularGridInterpolator(tuple(getattr(self, AXES[i]) for i in self._live), values,
                                                   method="linear", bounds_error=False, fill_value=None)
        else:
            self._interp = None

    # ------------------------------------------------------------------ build
    @classmethod
    def from_table(cls, df: pd.DataFrame, metric: str = "point95", source: str = "") -> "ErrorMap":
        """From one row per condition: ``pitch_deg, length_m, speed_mm_s`` and ``e_m``
        (or ``e_mm``); the conditions must fill a full grid."""
        df = df.copy()
        e_col = "e_m" if "e_m" in df.columns else "e_mm"
        if "e_m" not in df.columns and "e_mm" in df.columns:
            df["e_m"] = df["e_mm"].astype(float) / 1000.0
        missing = [c for c in (*AXES, "e_m") if c not in df.columns]
        if missing:
            raise DataError(f"{source or 'table'}: missing column(s) {', '.join(missing)} for an error map")
        for c in AXES:
            df[c] = df[c].astype(float).round(9)
        dup = df.duplicated(list(AXES))
        if dup.any():
            r = df[dup].iloc[0]
            raise DataError(f"{source or 'table'}: condition pitch {r.pitch_deg:g}°, length {r.length_m:g} m, "
                            f"speed {r.speed_mm_s:g} mm/s appears more than once")
        bad = ~np.isfinite(df["e_m"].astype(float))
        if bad.any():
            r = df[bad].iloc[0]
            raise DataError(f"{source or 'table'}: condition pitch {r.pitch_deg:g}°, length {r.length_m:g} m, speed "
                            f"{r.speed_mm_s:g} mm/s has no task error (too few points?); re-run it or drop it")
        # e is a distance (a percentile of point-to-path distances): below zero it is a
        # sign slip or a column of something else, and a map built on it picks nonsense speeds
        neg = df["e_m"].astype(float) < 0
        if neg.any():
            r = df[neg].iloc[0]
            raise DataError(f"{source or 'table'}: column '{e_col}': condition pitch {r.pitch_deg:g}°, length "
                            f"{r.length_m:g} m, speed {r.speed_mm_s:g} mm/s has a negative task error "
                            f"({r.e_m * 1000:g} mm); a task error is a distance, ≥ 0")
        axes = [np.unique(df[c].to_numpy()) for c in AXES]
        full = pd.MultiIndex.from_product(axes, names=list(AXES))
        ind = df.set_index(list(AXES))
        absent = full.difference(ind.index)
        if len(absent):
            p, L, s = absent[0]
            raise DataError(f"{source or 'table'}: the conditions do not fill a grid: {len(absent)} missing, e.g. "
                            f"pitch {p:g}°, length {L:g} m, speed {s:g} mm/s (a trilinear map needs every combination)")
        ind = ind.reindex(full)
        shape = tuple(len(a) for a in axes)
        spread = ind["spread_m"].to_numpy(float).reshape(shape) if "spread_m" in ind.columns else None
        npts = ind["n_points"].to_numpy(float).reshape(shape) if "n_points" in ind.columns else None
        return cls(*axes, e_m=ind["e_m"].to_numpy(float).reshape(shape), metric=metric,
                   spread_m=spread, n_points=npts, source=source)

    @classmethod
    def from_tubes(cls, path: str | os.PathLike) -> "ErrorMap":
        """From ``tubes.parquet`` (tube-report's output): its condition rows."""
        path = Path(path)
        if not path.is_file():
            raise DataError(f"{path}: no such file (make it with tube-report)")
        if path.suffix.lower() in (".csv", ".txt"):
            from ..io import read_table

            df = read_table(path)
            return cls.from_table(df, metric=str(df["metric"].iloc[0]) if "metric" in df.columns else "point95",
                                  source=str(path))
        try:
            df = pd.read_parquet(path)
        except Exception as exc:  # pyarrow raises several types for a non-parquet file
            raise DataError(f"{path}: cannot be read as parquet: {str(exc).splitlines()[0]}") from None
        if "level" in df.columns:
            df = df[df["level"] == "condition"]
        if df.empty:
            raise DataError(f"{path}: no condition rows (is it a tube-report output?)")
        metric = str(df["metric"].iloc[0]) if "metric" in df.columns else "point95"
        m = cls.from_table(df, metric=metric, source=str(path))
        if "suspect" in df.columns:  # tube-report flagged these e as not a task error
            bad = df[df["suspect"].fillna(False).astype(bool)]
            m.suspect = [{c: float(r[c]) for c in AXES} for _, r in bad.iterrows()]
        return m

    # ------------------------------------------------------------------ query
    def check_in_grid(self, pitch_deg, length_m, speed_mm_s) -> None:
        for name, q in zip(AXES, (pitch_deg, length_m, speed_mm_s)):
            ax = getattr(self, name)
            q = np.atleast_1d(np.asarray(q, float))
            lo, hi = ax.min(), ax.max()
            bad = (q < lo - _TOL * max(1, abs(lo))) | (q > hi + _TOL * max(1, abs(hi))) | ~np.isfinite(q)
            if bad.any():
                word, unit = AXIS_TEXT[name]
                v = q[bad][0]
                span = f"{lo:g}{unit}" if len(ax) == 1 else f"{lo:g}…{hi:g}{unit}"
                raise OutOfGrid(f"{word} {v:g}{unit} is outside the measured grid ({span}); measure there, "
                                "or pass --extrapolate to extrapolate linearly")

    def __call__(self, pitch_deg, length_m, speed_mm_s, extrapolate: bool = False) -> np.ndarray:
        """e (m) at the query points (broadcast together; any shape)."""
        p, L, s = np.broadcast_arrays(np.asarray(pitch_deg, float), np.asarray(length_m, float),
                                      np.asarray(speed_mm_s, float))
        if not extrapolate:
            self.check_in_grid(p, L, s)
        if self._interp is None:
            return np.full(p.shape, float(self.e_m.ravel()[0]))
        q = np.stack([x.ravel() for x in (p, L, s)], axis=-1)[:, self._live]
        return self._interp(q).reshape(p.shape)

    @property
    def axes(self) -> dict[str, list[float]]:
        return {name: getattr(self, name).tolist() for name in AXES}

    # ------------------------------------------------------------------ io
    def table(self) -> pd.DataFrame:
        P, L, S = np.meshgrid(self.pitch_deg, self.length_m, self.speed_mm_s, indexing="ij")
        df = pd.DataFrame({"pitch_deg": P.ravel(), "length_m": L.ravel(), "speed_mm_s": S.ravel(),
                           "e_m": self.e_m.ravel()})
        if self.spread_m is not None:
            df["spread_m"] = self.spread_m.ravel()
        if self.n_points is not None:
            df["n_points"] = self.n_points.ravel()
        return df

    def save(self, path: str | os.PathLike, provenance: dict | None = None) -> None:
        prov = dict(provenance or self.provenance or {})
        prov["error_map"] = {"kind": KIND, "metric": self.metric, "axes": self.axes, "interpolation": "trilinear",
                             "suspect_conditions": list(self.suspect)}
        write_parquet(self.table(), path, provenance=prov,
                      units={"pitch_deg": "deg", "length_m": "m", "speed_mm_s": "mm/s", "e_m": "m", "spread_m": "m"})

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ErrorMap":
        """Read a map saved by :meth:`save` (or build one from a tubes/conditions file)."""
        path = Path(path)
        if not path.is_file():
            raise DataError(f"{path}: no such error map file (make one with build-map)")
        if path.suffix.lower() not in (".parquet", ".pq"):
            return cls.from_tubes(path)
        try:
            meta = json.loads((pq.read_schema(path).metadata or {}).get(b"longreach", b"{}"))
        except Exception as exc:
            raise DataError(f"{path}: cannot be read as parquet: {str(exc).splitlines()[0]}") from None
        info = meta.get("provenance", {}).get("error_map")
        if not info:
            return cls.from_tubes(path)
        df = pd.read_parquet(path)
        m = cls.from_table(df, metric=info.get("metric", "point95"), source=str(path))
        m.provenance = meta.get("provenance", {})
        m.suspect = list(info.get("suspect_conditions", []))
        return m


def compare_maps(before: ErrorMap, after: ErrorMap, extrapolate: bool = False) -> pd.DataFrame:
    """Both maps at BEFORE's grid nodes: ``e_before_m, e_after_m, ratio`` (after/before)
    and ``worse_than_spread`` (after exceeds before by more than the larger run-to-run
    spread known for that node). Nodes outside AFTER's grid are dropped unless
    ``extrapolate``."""
    t = before.table()
    keep = np.ones(len(t), bool)
    if not extrapolate:
        for name in AXES:
            ax = getattr(after, name)
            keep &= (t[name] >= ax.min() - 1e-9) & (t[name] <= ax.max() + 1e-9)
    t = t[keep].reset_index(drop=True)
    if t.empty:
        raise OutOfGrid("the two maps share no conditions (their grids do not overlap); pass --extrapolate to compare anyway")
    e_after = after(t["pitch_deg"], t["length_m"], t["speed_mm_s"], extrapolate=True)
    out = pd.DataFrame({"pitch_deg": t["pitch_deg"], "length_m": t["length_m"], "speed_mm_s": t["speed_mm_s"],
                        "e_before_m": t["e_m"], "e_after_m": e_after})
    out["ratio"] = out["e_after_m"] / out["e_before_m"]
    spread_b = t["spread_m"].to_numpy(float) if "spread_m" in t.columns else np.full(len(t), np.nan)
    spread_a = np.full(len(t), np.nan)
    if after.spread_m is not None:
        sa = ErrorMap(after.pitch_deg, after.length_m, after.speed_mm_s, np.nan_to_num(after.spread_m))
        spread_a = sa(t["pitch_deg"], t["length_m"], t["speed_mm_s"], extrapolate=True)
    spread = np.fmax(spread_b, spread_a)
    out["spread_m"] = spread
    out["worse_than_spread"] = (out["e_after_m"] - out["e_before_m"]) > np.where(np.isfinite(spread), spread, 0.0)
    return out


def comparison_summary(comparison: pd.DataFrame) -> dict:
    """The numbers of a ``compare_maps`` table: medians before/after, the median ratio, the
    reduction (median before / median after) and how many conditions got better, worse, or
    worse by more than their run-to-run spread."""
    med_b, med_a = float(comparison["e_before_m"].median()), float(comparison["e_after_m"].median())
    return {"median_before_m": med_b, "median_after_m": med_a, "median_ratio": float(comparison["ratio"].median()),
            "reduction_x": med_b / med_a if med_a > 0 else None, "n_better": int((comparison["ratio"] < 1).sum()),
            "n_worse": int((comparison["ratio"] > 1).sum()),
            "n_worse_than_spread": int(comparison["worse_than_spread"].sum())}
