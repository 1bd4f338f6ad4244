"""A geofence in the world's ENU: the areas a ground station uploads as the fence plan, and where they allow flight.

As PX4's Geofence.cpp: polygons and circles, each inclusion or exclusion (the plan's MAVLink items:
services/vehicle_sim/missions.py). A point is inside when it lies in at least one inclusion area (if there is
any) and in no exclusion area. The fence is 2-D: it holds at every height.

Who uses it: the internal autopilot enforces it (GF_ACTION); vehicle_sim downloads it from the autopilot and
publishes it on `agpf/<vid>/mission/fence`, where the planners take it as a boundary (`outside_cells`) and the
setpoint guard refuses a setpoint beyond it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_VERTICES = 2048  # in all of a fence's polygons: what a planner takes (a map's cells x these, once per change)


@dataclass(frozen=True)
class Area:
    """One fence area: a polygon ((x, y) vertices) or a circle (centre, radius), inclusion or exclusion."""

    inclusion: bool
    polygon: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] | None = None
    radius_m: float = 0.0

    def contains(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Whether each point (xs[i], ys[i]) lies in the area (any shape of arrays; even-odd rule for polygons)."""
        if self.center is not None:
            return (xs - self.center[0]) ** 2 + (ys - self.center[1]) ** 2 <= self.radius_m ** 2
        inside = np.zeros(np.broadcast(xs, ys).shape, dtype=bool)
        n = len(self.polygon)
        for k in range(n):  # ray casting towards +x, one edge at a time
            (x1, y1), (x2, y2) = self.polygon[k], self.polygon[(k + 1) % n]
            if y1 == y2:
                continue
            crosses = (y1 > ys) != (y2 > ys)
            inside ^= crosses & (xs < x1 + (ys - y1) * (x2 - x1) / (y2 - y1))
        return inside

    def contains_grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """contains() on the lattice xs (nx,) by ys (ny,) -> (ny, nx), a polygon by scanlines: each row's edge
        crossings sorted once, then counted right of every x (O(rows x edges log edges + cells))."""
        if self.center is not None or len(self.polygon) == 0:
            return self.contains(xs[None, :], ys[:, None])
        v = np.asarray(self.polygon, dtype=float)
        x1, y1 = v[:, 0], v[:, 1]
        x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
        spans = (y1[None, :] > ys[:, None]) != (y2[None, :] > ys[:, None])  # (ny, E)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1[None, :] + (ys[:, None] - y1[None, :]) * ((x2 - x1) / (y2 - y1))[None, :]
        xc = np.sort(np.where(spans, xc, np.inf), axis=1)
        n = spans.sum(axis=1)
        out = np.empty((len(ys), len(xs)), dtype=bool)
        for row in range(len(ys)):  # crossings right of x: odd = inside (x < crossing, as contains())
            out[row] = (n[row] - np.searchsorted(xc[row, :n[row]], xs, side="right")) % 2 == 1
        return out

    def payload(self) -> dict:
        d: dict = {"kind": "inclusion" if self.inclusion else "exclusion"}
        if self.center is not None:
            d.update(center=list(self.center), radius_m=self.radius_m)
        else:
            d["polygon"] = [list(v) for v in self.polygon]
        return d


@dataclass(frozen=True)
class Fence:
    """The areas, and PX4's distance limits from home (GF_MAX_HOR_DIST, GF_MAX_VER_DIST; 0: none)."""

    areas: tuple[Area, ...] = ()
    home: tuple[float, float, float] | None = None  # where the limits are measured from (HOME_POSITION)
    max_hor_m: float = 0.0
    max_ver_m: float = 0.0

    @classmethod
    def with_limits(cls, areas, home, max_hor_m: float, max_ver_m: float) -> "Fence":
        """The areas, and GF_MAX_HOR_DIST / GF_MAX_VER_DIST from home when either is set (> 0) and home is known."""
        if home is None or (max_hor_m <= 0 and max_ver_m <= 0):
            return cls(tuple(areas))
        return cls(tuple(areas), tuple(float(v) for v in home), float(max_hor_m), float(max_ver_m))

    @property
    def empty(self) -> bool:
        return not self.areas and self.home is None

    @property
    def ceiling_m(self) -> float | None:
        """The highest height the vehicle may reach (home + GF_MAX_VER_DIST), None without one."""
        return self.home[2] + self.max_ver_m if self.home is not None and self.max_ver_m > 0 else None

    def _within_reach(self, xs, ys) -> np.ndarray | bool:
        if self.home is None or self.max_hor_m <= 0:
            return True
        return (xs - self.home[0]) ** 2 + (ys - self.home[1]) ** 2 <= self.max_hor_m ** 2

    def _allowed(self, shape, inside, reach) -> np.ndarray:
        """In an inclusion area (when there is one), in no exclusion area and within GF_MAX_HOR_DIST of home;
        inside(area) -> mask of `shape`, `reach` the last."""
        include = [a for a in self.areas if a.inclusion]
        ok = np.zeros(shape, dtype=bool) if include else np.ones(shape, dtype=bool)
        for a in include:
            ok |= inside(a)
        for a in self.areas:  # the exclusions after every inclusion: none lets back in what one forbids
            if not a.inclusion:
                ok &= ~inside(a)
        return ok & reach

    def allows_points(self, xs, ys) -> np.ndarray:
        """Whether each point may be flown."""
        xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
        return self._allowed(np.broadcast(xs, ys).shape, lambda a: a.contains(xs, ys), self._within_reach(xs, ys))

    def _allows_grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """allows_points on the lattice xs (nx,) by ys (ny,) -> (ny, nx)."""
        return self._allowed((len(ys), len(xs)), lambda a: a.contains_grid(xs, ys),
                             self._within_reach(xs[None, :], ys[:, None]))

    def allows(self, x: float, y: float, z: float | None = None) -> bool:
        """Whether (x, y) may be flown (and height z, when given, is within the ceiling)."""
        if self.empty:
            return True
        if z is not None and self.ceiling_m is not None and z > self.ceiling_m:
            return False
        return bool(self.allows_points(np.float64(x), np.float64(y)))

    def outside_cells(self, origin, cell_m: float, shape: tuple[int, int]) -> np.ndarray:
        """(ny, nx) bool: the cells of a grid (its corner `origin`) that the fence does not allow, judged at
        each cell's centre and corners (a cell the boundary cuts counts as outside)."""
        ny, nx = shape
        xs = origin[0] + np.arange(nx + 1) * cell_m
        ys = origin[1] + np.arange(ny + 1) * cell_m
        corners = self._allows_grid(xs, ys)
        centres = self._allows_grid(xs[:-1] + 0.5 * cell_m, ys[:-1] + 0.5 * cell_m)
        ok = centres & corners[:-1, :-1] & corners[1:, :-1] & corners[:-1, 1:] & corners[1:, 1:]
        return ~ok

    def payload(self, stamp: float, source: str, version: int) -> dict:
        """The agpf.Fence message (agpf/<vid>/mission/fence)."""
        out = {"stamp": stamp, "seq": 0, "source": source, "version": version,
               "areas": [a.payload() for a in self.areas]}
        if self.home is not None:
            out.update(home=list(self.home), max_hor_dist_m=self.max_hor_m, max_ver_dist_m=self.max_ver_m)
        return out

    @staticmethod
    def problem(msg: dict) -> str | None:
        """Why a planner refuses an agpf.Fence message the schema let through (None: take it)."""
        n = sum(len(a.get("polygon", ())) for a in msg["areas"])
        return f"{n} polygon vertices: more than {MAX_VERTICES}" if n > MAX_VERTICES else None

    @classmethod
    def from_payload(cls, msg: dict) -> "Fence":
        areas = []
        for a in msg["areas"]:
            inclusion = a["kind"] == "inclusion"
            if "center" in a:
                areas.append(Area(inclusion, center=(float(a["center"][0]), float(a["center"][1])),
                                  radius_m=float(a["radius_m"])))
            else:
                areas.append(Area(inclusion, polygon=tuple((float(x), float(y)) for x, y in a["polygon"])))
        if msg.get("home") is None:
            return cls(tuple(areas))
        return cls(tuple(areas), tuple(float(v) for v in msg["home"]), float(msg.get("max_hor_dist_m", 0.0)),
                   float(msg.get("max_ver_dist_m", 0.0)))

    def describe(self) -> str:
        if self.empty:
            return "no geofence"
        kinds = [("inclusion " if a.inclusion else "exclusion ") + ("circle" if a.center else "polygon")
                 for a in self.areas]
        if self.home is not None and self.max_hor_m > 0:
            kinds.append(f"within {self.max_hor_m:g} m of home (GF_MAX_HOR_DIST)")
        if self.ceiling_m is not None:
            kinds.append(f"at most {self.max_ver_m:g} m above home (GF_MAX_VER_DIST)")
        return ", ".join(kinds)


def distance_to_outside(outside: np.ndarray, cell_m: float) -> np.ndarray:
    """Distance (m) from each cell's centre to the nearest True cell of `outside` (the cells a fence does not
    allow, or a map's obstacle cells); inf everywhere without one."""
    from scipy.ndimage import distance_transform_edt

    if not outside.any():
        return np.full(outside.shape, math.inf)
    return distance_transform_edt(~outside) * cell_m
