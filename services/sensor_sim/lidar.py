"""LiDAR simulation core (docs/algorithm.md §3.1, paper Table 3): pure, clock-free.

A 2-D scanning LiDAR at the vehicle's pose casts horizontal rays at its
altitude. Every shape of the world is a vertical extrusion or a sphere, so a
horizontal ray meets the 3-D solid exactly where it meets the solid's
cross-section at that height: the narrow phase is analytic (ray vs circle, ray
vs rotated rectangle), exact to floating point. FCL's dynamic AABB tree culls
what lies beyond the range first (a sphere of radius R_L around the sensor).
"""

from __future__ import annotations

import math

import fcl
import numpy as np

from shared.world.geometry import fcl_object
from shared.lidar import LidarParams
from shared.world.model import VEHICLE_RADIUS_M, World


def ray_circle(ox: float, oy: float, dx: np.ndarray, dy: np.ndarray, cx: float, cy: float, r: float) -> np.ndarray:
    """Distance along unit rays (dx, dy) from (ox, oy) to a circle; 0 from inside; inf on a miss."""
    fx, fy = ox - cx, oy - cy
    c = fx * fx + fy * fy - r * r
    if c <= 0.0:
        return np.zeros_like(dx)
    b = fx * dx + fy * dy
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0.0) & (t >= 0.0), t, np.inf)


def ray_box(ox: float, oy: float, dx: np.ndarray, dy: np.ndarray, cx: float, cy: float, hx: float, hy: float,
            yaw_rad: float) -> np.ndarray:
    """Distance along unit rays to a rectangle of half sizes (hx, hy) rotated by yaw (slab method)."""
    cs, sn = math.cos(yaw_rad), math.sin(yaw_rad)
    px, py = cs * (ox - cx) + sn * (oy - cy), -sn * (ox - cx) + cs * (oy - cy)
    if abs(px) <= hx and abs(py) <= hy:
        return np.zeros_like(dx)
    ux, uy = cs * dx + sn * dy, -sn * dx + cs * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        t1x, t2x = (-hx - px) / ux, (hx - px) / ux
        t1y, t2y = (-hy - py) / uy, (hy - py) / uy
    # a ray parallel to a slab: inside it for all t, or never
    in_x = abs(px) <= hx
    in_y = abs(py) <= hy
    tminx = np.where(ux == 0.0, -np.inf if in_x else np.inf, np.minimum(t1x, t2x))
    tmaxx = np.where(ux == 0.0, np.inf if in_x else -np.inf, np.maximum(t1x, t2x))
    tminy = np.where(uy == 0.0, -np.inf if in_y else np.inf, np.minimum(t1y, t2y))
    tmaxy = np.where(uy == 0.0, np.inf if in_y else -np.inf, np.maximum(t1y, t2y))
    t_in = np.maximum(tminx, tminy)
    t_out = np.minimum(tmaxx, tmaxy)
    return np.where((t_in <= t_out) & (t_in >= 0.0), t_in, np.inf)


class LidarSim:
    """Scans of one world at any time t (moving obstacles at their pose at t)."""

    def __init__(self, world: World, params: LidarParams | None = None, probe_m: float | None = None):
        """`probe_m`: how far the broad phase looks (default the scan's range; a 3-D sensor's own range)."""
        self.world = world
        self.params = (params or LidarParams()).validate()
        self.obstacles = world.obstacles  # with their centres at the last time posed and the moving ones' indices:
        # what CloudSim casts its rays against (read them after candidates(t), which poses them)
        self._objects = [fcl_object(o, 0.0) for o in self.obstacles]
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        if self._objects:
            self._manager.registerObjects(self._objects)
        self._manager.setup()
        self.moving_ids = [i for i, o in enumerate(self.obstacles) if o.is_moving]
        self._probe = fcl.CollisionObject(fcl.Sphere(probe_m or self.params.range_m), fcl.Transform())
        self.centres = np.array([o.center_at(0.0) for o in self.obstacles]).reshape(-1, 3)
        self._t_posed = 0.0
        self._index = None  # (the time of the poses, centre -> indices)
        self._angles = self.params.beam_angles_rad()

    def _pose_at(self, t_s: float) -> None:
        if t_s == self._t_posed or not self.moving_ids:
            return
        for i in self.moving_ids:
            self.centres[i] = self.obstacles[i].center_at(t_s)
            self._objects[i].setTranslation(self.centres[i])
            self._manager.update(self._objects[i])
        self._t_posed = t_s

    def candidates(self, t_s: float, position) -> list[int]:
        """Indices of obstacles whose bounding boxes reach within R_L of the sensor (FCL broad phase)."""
        self._pose_at(t_s)
        self._probe.setTranslation(np.asarray(position, dtype=float))
        found: list[np.ndarray] = []

        def collect(o1, o2, _data):
            found.append(o1.getTranslation())
            found.append(o2.getTranslation())
            return False

        self._manager.collide(self._probe, fcl.CollisionData(), collect)
        if not found:
            return []
        # the callback hands back fresh wrappers: identify objects by their centre, the very floats set on them
        by_centre = self._by_centre()
        out = set()
        for c in found:
            out.update(by_centre.get(tuple(c.tolist()), ()))
        return sorted(out)

    def _by_centre(self) -> dict:
        """centre (x, y, z) -> indices of the obstacles there, for the poses set last."""
        if self._index is None or self._index[0] != self._t_posed:
            index: dict = {}
            for i, c in enumerate(self.centres.tolist()):
                index.setdefault(tuple(c), []).append(i)
            self._index = (self._t_posed, index)
        return self._index[1]

    def true_ranges(self, t_s: float, position, yaw_rad: float = 0.0, peers=()) -> np.ndarray:
        """Exact range of every beam (m) before quantisation and noise; inf = no return within R_L.

        `peers`: the centres (x, y, z) of the other vehicles of a fleet, each a sphere of VEHICLE_RADIUS_M."""
        x, y, z = (float(v) for v in position)
        world_angles = self._angles + yaw_rad
        dx, dy = np.cos(world_angles), np.sin(world_angles)
        ranges = np.full(self.params.n_beams, np.inf)
        for i in self.candidates(t_s, (x, y, z)):
            o = self.obstacles[i]
            c = self.centres[i]
            if not c[2] - o.half_height <= z <= c[2] + o.half_height:  # its height at t (a mover may climb)
                continue
            if o.shape == "box":
                hit = ray_box(x, y, dx, dy, c[0], c[1], o.size[0] / 2, o.size[1] / 2, math.radians(o.yaw_deg))
            else:
                r = o.radius if o.shape == "cylinder" else math.sqrt(max(o.radius**2 - (z - c[2]) ** 2, 0.0))
                hit = ray_circle(x, y, dx, dy, c[0], c[1], r)
            np.minimum(ranges, hit, out=ranges)
        for c in peers:
            dz = z - float(c[2])
            if abs(dz) >= VEHICLE_RADIUS_M or math.hypot(c[0] - x, c[1] - y) > self.params.range_m + VEHICLE_RADIUS_M:
                continue
            np.minimum(ranges, ray_circle(x, y, dx, dy, float(c[0]), float(c[1]),
                                          math.sqrt(VEHICLE_RADIUS_M**2 - dz**2)), out=ranges)
        ranges[ranges > self.params.range_m] = np.inf
        return ranges

    def scan(self, t_s: float, position, yaw_rad: float = 0.0, rng: np.random.Generator | None = None,
             peers=()) -> np.ndarray:
        """One scan: ranges quantised to the range resolution, with optional noise and dropout (needs rng)."""
        ranges = measured(self.true_ranges(t_s, position, yaw_rad, peers), self.params, rng)
        ranges[ranges > self.params.range_m] = np.inf
        return ranges


def measured(ranges: np.ndarray, params: LidarParams, rng: np.random.Generator | None) -> np.ndarray:
    """Exact ranges as the sensor reports them: Gaussian noise and dropout (with rng), quantised to the range
    resolution, never negative; inf stays inf."""
    if rng is not None and params.noise_std_m > 0:
        ranges = ranges + rng.normal(0.0, params.noise_std_m, ranges.shape)
    if rng is not None and params.dropout > 0:
        ranges[rng.random(ranges.shape) < params.dropout] = np.inf
    finite = np.isfinite(ranges)
    step = params.range_resolution_m
    ranges[finite] = np.maximum(np.round(ranges[finite] / step) * step, 0.0)
    return ranges
