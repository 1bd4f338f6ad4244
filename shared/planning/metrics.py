"""Path metrics (docs/algorithm.md §2, "Smoothness"): length, jerk, heading change, clearance."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.world.geometry import Clearance, resample_polyline
from shared.planning.planners import path_length

JERK_DS_M = 0.05  # resampling step along the path
JERK_SPEED_MPS = 1.0  # constant traversal speed


def jerk_samples(xy: np.ndarray, ds_m: float = JERK_DS_M, speed_mps: float = JERK_SPEED_MPS) -> np.ndarray:
    """|third finite difference| / dt^3 of the path resampled at uniform arc length (m/s^3)."""
    pts = resample_polyline(np.asarray(xy, dtype=float), ds_m, keep_end=False)
    if len(pts) < 4:
        return np.zeros(0)
    dt = ds_m / speed_mps
    third = pts[3:] - 3 * pts[2:-1] + 3 * pts[1:-2] - pts[:-3]
    return np.hypot(third[:, 0], third[:, 1]) / dt**3


def max_heading_change_deg_per_m(xy: np.ndarray, ds_m: float = JERK_DS_M) -> float:
    """Largest change of heading between consecutive resampled segments, per metre of path."""
    pts = resample_polyline(np.asarray(xy, dtype=float), ds_m, keep_end=False)
    if len(pts) < 3:
        return 0.0
    seg = np.diff(pts, axis=0)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.abs((np.diff(heading) + math.pi) % (2 * math.pi) - math.pi)
    return float(np.degrees(turn.max()) / ds_m)


@dataclass(frozen=True)
class PathMetrics:
    length_m: float
    jerk_p50: float
    jerk_p95: float
    jerk_max: float
    max_heading_change_deg_per_m: float
    min_clearance_m: float

    def as_dict(self) -> dict:
        return {"jerk_p50": self.jerk_p50, "jerk_p95": self.jerk_p95, "jerk_max": self.jerk_max,
                "max_heading_change_deg_per_m": self.max_heading_change_deg_per_m,
                "min_clearance_m": self.min_clearance_m}


def path_metrics(xy: np.ndarray, clearance: Clearance | None = None, altitude_m: float = 0.0) -> PathMetrics:
    """All metrics of a path; clearance (m, through FCL) when a `Clearance` is given, else NaN."""
    jerk = jerk_samples(xy)
    p50, p95, jmax = (float(np.percentile(jerk, q)) for q in (50, 95, 100)) if len(jerk) else (0.0, 0.0, 0.0)
    clear = clearance.path(xy, altitude_m) if clearance is not None else math.nan
    return PathMetrics(path_length(xy), p50, p95, jmax, max_heading_change_deg_per_m(xy), clear)


def latency_summary(samples, scale: float = 1.0) -> dict:
    """{p50, p99, max} of samples x scale (1e3: seconds -> ms); None each when there are none. The one summary
    of cycle times and latencies that sim, up and the benchmarks report."""
    a = scale * np.asarray(list(samples), dtype=float)
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = map(float, np.percentile(a, [50, 99]))
    return {"p50": p50, "p99": p99, "max": float(a.max())}
