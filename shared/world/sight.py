"""What a 3-D LiDAR's vertical field of view lets it see, before the vehicle gets there, of the unknown obstacles
its route runs into (a check before a flight: `agpf sim` and `agpf up` warn; docs/algorithm.md §5.2).

A VLP-16 sees ±15°: an eave the route climbs into, or a ledge it sinks onto, may stay above or below every
channel from everywhere the vehicle flies before it is there, and the planners never learn of it in time (there
is no look-around manoeuvre). The check is optimistic: occlusion is not counted, and any one surface point in view
from any point of the route at least LOOK_M before it counts as seen.
"""

from __future__ import annotations

import math

import numpy as np

from shared.world.geometry import Clearance
from shared.world.model import VEHICLE_RADIUS_M, Obstacle

LOOK_M = 2.0  # an obstacle must come into view from at least this far back along the route (to stop or turn)
SPACING_M = 0.1  # between the route's points and the surface's samples


def surface_points(o: Obstacle, spacing_m: float = SPACING_M) -> np.ndarray:
    """Points on an obstacle's surface (its pose at t = 0), about spacing_m apart (at most 60 per edge)."""
    n = lambda length: min(max(int(math.ceil(length / spacing_m)) + 1, 2), 60)  # noqa: E731
    if o.shape == "sphere":
        k = max(n(math.pi * o.radius) ** 2, 16)
        i = np.arange(k) + 0.5
        z = 1 - 2 * i / k
        phi = math.pi * (1 + 5 ** 0.5) * i
        r = np.sqrt(1 - z * z)
        return o.center + o.radius * np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    if o.shape == "cylinder":
        a = np.linspace(0, 2 * math.pi, n(2 * math.pi * o.radius), endpoint=False)
        zs = np.linspace(-o.height / 2, o.height / 2, n(o.height))
        A, Z = np.meshgrid(a, zs)
        side = np.column_stack([o.radius * np.cos(A.ravel()), o.radius * np.sin(A.ravel()), Z.ravel()])
        return o.center + side
    half = np.asarray(o.size, dtype=float) / 2
    axes = [np.linspace(-h, h, n(2 * h)) for h in half]
    faces = []
    for k in range(3):  # the two faces square to axis k
        u, v = (axes[j] for j in range(3) if j != k)
        U, V = np.meshgrid(u, v)
        for sign in (-1.0, 1.0):
            f = np.zeros((U.size, 3))
            f[:, k] = sign * half[k]
            f[:, [j for j in range(3) if j != k]] = np.column_stack([U.ravel(), V.ravel()])
            faces.append(f)
    c, s = math.cos(math.radians(o.yaw_deg)), math.sin(math.radians(o.yaw_deg))
    pts = np.concatenate(faces)
    return o.center + pts @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def unseen_on_route(world, route: np.ndarray, elevations_deg, range_m: float, look_m: float = LOOK_M,
                    reach_m: float = VEHICLE_RADIUS_M + 0.1) -> list[str]:
    """Ids of the unknown static obstacles that the route (N, 3) runs into (its centre within reach_m) and that a
    LiDAR with channels at elevations_deg (within range_m) sees from no point of the route at least look_m
    before: from each of them, every surface point lies above the highest channel or below the lowest."""
    route = np.asarray(route, dtype=float)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    s = np.arange(0.0, arc[-1] + 1e-9, SPACING_M)
    dense = np.column_stack([np.interp(s, arc, route[:, k]) for k in range(3)])
    lo, hi = math.radians(min(elevations_deg)), math.radians(max(elevations_deg))
    out = []
    for o in world.obstacles:
        if o.known or o.is_moving:
            continue
        near = Clearance([o])
        hit = next((i for i, p in enumerate(dense) if near.point(p) <= reach_m), None)  # where it runs into it
        if hit is None:
            continue
        before = dense[: max(int(np.searchsorted(s, s[hit] - look_m, side="right")), 1)]
        d = surface_points(o)[None, :, :] - before[:, None, :]
        dist = np.linalg.norm(d, axis=2)
        elevation = np.arctan2(d[:, :, 2], np.hypot(d[:, :, 0], d[:, :, 1]))
        if not ((dist <= range_m) & (elevation >= lo) & (elevation <= hi)).any():
            out.append(o.id)
    return out


def unseen_on_first_route(world, params, volume, margin_m: float, engine: str, elevations_deg,
                          range_m: float) -> list[str]:
    """`unseen_on_route` along the route planner_global flies first (shared.planning.volume.VolumeMap with its
    settings: planner params, volume params, observed margin, replan engine): from the start at the altitude to
    the goal at the height it is flown to. None when there is no route."""
    from shared.planning.volume import VolumeMap

    route = VolumeMap(world, params, volume, margin_m, engine).plan(
        [*world.start[:2], world.altitude_m], [*world.goal[:2], world.goal_height(world.goal)])
    return unseen_on_route(world, route.path, elevations_deg, range_m) if route.success else []


def out_of_view(world, settings) -> list[str]:
    """`unseen_on_first_route` with a flight's settings tree (services.settings: global, lidar, perception), the
    range the voxel map records; none with a planar LiDAR."""
    params, replan, volume = settings.get("global")
    sensor = settings.get("lidar").spinning
    if sensor is None:
        return []
    return unseen_on_first_route(world, params, volume, replan.observed_margin_m, replan.replan_engine,
                                 sensor.elevations_deg, min(sensor.range_m, settings.get("perception").voxel_range_m))
