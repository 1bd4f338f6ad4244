"""FCL geometry of the world and clearance queries (python-fcl)."""

from __future__ import annotations

import math

import fcl
import numpy as np

from shared.world.model import Obstacle


def _yaw_rotation(yaw_deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def fcl_geometry(obstacle: Obstacle):
    """The FCL shape of an obstacle (cylinder axis along z, as FCL's is)."""
    if obstacle.shape == "box":
        return fcl.Box(*map(float, obstacle.size))
    if obstacle.shape == "cylinder":
        return fcl.Cylinder(obstacle.radius, obstacle.height)
    return fcl.Sphere(obstacle.radius)


def fcl_object(obstacle: Obstacle, t_s: float = 0.0) -> fcl.CollisionObject:
    """An FCL collision object at the obstacle's pose at time `t_s`."""
    tf = fcl.Transform(_yaw_rotation(obstacle.yaw_deg), obstacle.center_at(t_s))
    return fcl.CollisionObject(fcl_geometry(obstacle), tf)


class Clearance:
    """Distance queries against a set of obstacles at one time, through FCL's broad phase."""

    def __init__(self, obstacles, t_s: float = 0.0):
        self._objects = [fcl_object(o, t_s) for o in obstacles]
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        if self._objects:
            self._manager.registerObjects(self._objects)
        self._manager.setup()
        self._probe = fcl.CollisionObject(fcl.Sphere(1e-6), fcl.Transform())

    def point(self, xyz) -> float:
        """Distance (m) from a point to the nearest obstacle surface; 0 inside; inf with no obstacles."""
        if not self._objects:
            return math.inf
        self._probe.setTranslation(np.asarray(xyz, dtype=float))
        data = fcl.DistanceData()
        self._manager.distance(self._probe, data, fcl.defaultDistanceCallback)
        return max(float(data.result.min_distance), 0.0)

    def path(self, xy, altitude_m: float, spacing_m: float = 0.05) -> float:
        """Minimum clearance (m) along a 2-D polyline flown at `altitude_m`, sampled every `spacing_m`."""
        points = resample_polyline(np.asarray(xy, dtype=float), spacing_m)
        return min((self.point((p[0], p[1], altitude_m)) for p in points), default=math.inf)


class WorldClearance:
    """Clearance to a world's obstacles at any time: static ones through the broad phase, moving ones posed at t."""

    def __init__(self, obstacles):
        self.static = Clearance([o for o in obstacles if not o.is_moving])
        self._moving = [(o, fcl_object(o, 0.0)) for o in obstacles if o.is_moving]
        self._probe = fcl.CollisionObject(fcl.Sphere(1e-6), fcl.Transform())

    @property
    def has_moving(self) -> bool:
        return bool(self._moving)

    def moving(self, xyz, t_s: float) -> float:
        """Distance (m) to the nearest moving obstacle's surface at time t (inf without any)."""
        best = math.inf
        self._probe.setTranslation(np.asarray(xyz, dtype=float))
        for o, obj in self._moving:
            obj.setTranslation(o.center_at(t_s))
            result = fcl.DistanceResult()
            d = fcl.distance(self._probe, obj, fcl.DistanceRequest(), result)
            best = min(best, max(float(d), 0.0))
        return best

    def point(self, xyz, t_s: float) -> float:
        """Distance (m) to the nearest obstacle surface, static or moving, at time t."""
        return min(self.static.point(xyz), self.moving(xyz, t_s))


def resample_polyline(xy: np.ndarray, spacing_m: float, keep_end: bool = True) -> np.ndarray:
    """Points at uniform arc length `spacing_m` along a polyline.

    With `keep_end` the polyline's last point is appended after the last uniform
    sample (so the spacing of the final pair may be shorter).
    """
    if len(xy) < 2:
        return xy.copy()
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0.0:
        return xy[:1].copy()
    n = max(int(math.floor(s[-1] / spacing_m)), 1)
    samples = np.linspace(0.0, n * spacing_m, n + 1)
    if keep_end and samples[-1] < s[-1] - 1e-12:
        samples = np.append(samples, s[-1])
    return np.column_stack([np.interp(samples, s, xy[:, 0]), np.interp(samples, s, xy[:, 1])])
