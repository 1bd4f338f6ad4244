"""3-D global planning on voxels (docs/algorithm.md §5): the known world and what the LiDAR found, A* in 26
directions, the AGPF rollout in 3-D along its waypoints.

`VolumeMap` voxelizes the known static obstacles (grid3d.voxelize, inflated by inflate_m like the 2-D map) in
the world's bounds from the ground to its ceiling, and blocks what the vehicle may not fly: below the world's
floor and where the body would reach above its ceiling. Observed voxels (planner_local's `world/voxels`, at the
voxel map's own cell) join it, each inflated by inflate_m + margin_m as an observed 2-D cell is (route.py).
`plan(start, goal)` is A* (astar3d, `climb_cost` making a metre up or down dearer than a level one; on a grid of
more than GUIDED_VOXELS, guided by a search at twice the voxel, corridor_astar3d) with the zone round start and
goal cleared (never the obstacles), or with engine "dstar" (planner_global's replans) one 3-D D* Lite per goal
(dstar_lite.py), told of what changed in that grid and repaired from where the vehicle is (on a large grid the
goal's first plan is the guided A*, and its D* Lite's first search comes with the first replan); then the rollout
(rollout3d: attraction to the waypoints, only the perpendicular part of the repulsion, Eq. 9-15), its collision
check on the occupied voxels. The result's path is (N, 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from shared.errors import NoPath, ParameterError
from shared.fence import distance_to_outside
from shared.planning.astar3d import Workspace3d, astar3d, corridor_astar3d
from shared.planning.dstar_lite import DStarLite
from shared.planning.grid3d import VoxelGrid, dilate_cube, voxelize
from shared.planning.params import PlannerParams
from shared.planning.planners import Result, path_length, step_budget
from shared.planning.rollout3d import rollout3d, surface_cloud
from shared.world.model import VEHICLE_RADIUS_M, World


GUIDED_VOXELS = 2_000_000  # a search grid larger than this is searched coarse first (corridor_astar3d)
GUIDE_RADIUS = 3  # ... within this many coarse voxels of the coarse path (city 0 at 0.25 m: the optimal cost)


@dataclass(frozen=True)
class VolumeParams:
    """3-D global planning (`--set global.NAME=VALUE`)."""

    dims: str = "auto"  # 2 (the paper's plane at the altitude), 3 (the volume), auto: 3 when the world asks
    #                     for it (a goal at another height than the altitude, a `ceiling` or a `terrain`)
    voxel_m: float = 0.25  # the 3-D search's voxel
    climb_cost: float = 0.5  # a metre up or down costs 1 + this (level: 1)

    def validate(self) -> "VolumeParams":
        if self.dims not in ("auto", "2", "3"):
            raise ParameterError("global.dims", f"must be auto, 2 or 3, got {self.dims!r}")
        if not (math.isfinite(self.voxel_m) and 0.05 <= self.voxel_m <= 2.0):
            raise ParameterError("global.voxel_m", f"must be within [0.05, 2] m, got {self.voxel_m}")
        if not (math.isfinite(self.climb_cost) and self.climb_cost >= 0):
            raise ParameterError("global.climb_cost", f"must be a finite number >= 0, got {self.climb_cost}")
        return self

    def flies_volume(self, world: World) -> bool:
        """Whether planner_global plans in 3-D for this world."""
        if self.dims != "auto":
            return self.dims == "3"
        return world.goal_off_altitude or world.ceiling_m is not None or world.terrain is not None


class VolumeMap:
    def __init__(self, world: World, params: PlannerParams, volume: VolumeParams, margin_m: float = 0.3,
                 engine: str = "astar"):
        if engine not in ("dstar", "astar"):
            raise ValueError(f"engine must be dstar or astar, got {engine!r}")
        self.world, self.params, self.volume, self.engine = world, params, volume, engine
        lo = [float(world.bounds_min[0]), float(world.bounds_min[1]), 0.0]
        hi = [float(world.bounds_max[0]), float(world.bounds_max[1]), float(world.top_m)]
        self.known = voxelize(world.known_static, lo, hi, volume.voxel_m, params.inflate_m)
        g = self.known
        zc = g.origin[2] + (np.arange(g.shape[0]) + 0.5) * g.cell_m
        # [decision] the floor and the ceiling are limits of the centre, not obstacles: no protective zone
        self._zc = zc
        self._floor = self._floor_columns()
        self._out_of_band = self._band(world.top_m)
        self.reach_m = params.inflate_m + margin_m + 0.5 * g.cell_m  # an observed voxel's zone
        self.observed = np.zeros(g.shape, dtype=bool)  # observed obstacle voxels, at the plan's cell
        self._observed_zone = np.zeros(g.shape, dtype=bool)  # their protective zone (kept by _update_zone)
        self._voxels_key = None  # the observed map's grid (origin, cell, shape)
        self._seen = np.zeros((0, 0, 0), dtype=bool)  # its occupied voxels, [i, j, k]
        self._counts = np.zeros(self.known.shape, dtype=np.int32)  # per plan voxel: the seen voxels it holds
        # a voxel of a known obstacle's surface may fall a voxel outside its own: the known map's too
        self._near_known = dilate_cube(g.occupied) if g.occupied.any() \
            else np.zeros(g.shape, dtype=bool)
        self.fence_out = np.zeros(g.shape[1:], dtype=bool)  # (ny, nx) columns the geofence does not allow
        self._fence_zone = np.zeros(g.shape[1:], dtype=bool)  # ... and those within reach_m of one
        self._workspace, self._coarse_workspace = Workspace3d(), Workspace3d()
        self._dstar: tuple | None = None  # (goal voxel, its D* Lite)
        self._guided_goal = None  # the goal voxel whose first plan was the guided A*
        self.expanded = 0  # by the last plan's search
        self.cost = math.inf  # of the last plan's search, in voxels (climb included)

    @property
    def count(self) -> int:
        return int(self.observed.sum())

    def apply(self, origin, cell_m: float, shape, added, removed, full: bool = False) -> bool:
        """A `world/voxels` message (voxels (i, j, k) of its own grid: origin, cell, shape (nx, ny, nz)); returns
        whether the plan's map changed. The known obstacles' voxels in it (and their surface's, a voxel off) are
        the known map's.

        Each plan voxel counts the seen voxels whose centres it holds; a message changes the counts of the voxels
        it names only (a full message: of those whose state it changes), so that an update costs what it names,
        not the grid (rebuilt from every seen voxel, it took ~24 ms a message on valley's 1 M voxels)."""
        key = (tuple(float(v) for v in origin), float(cell_m), tuple(int(v) for v in shape))
        if key != self._voxels_key:  # another map (a restart): the new one only
            self._voxels_key, self._seen = key, np.zeros(key[2], dtype=bool)
            self._counts = np.zeros(self.known.shape, dtype=np.int32)
            full = True
        seen = self._seen

        def inside(cells) -> np.ndarray:
            c = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
            return c[np.all((c >= 0) & (c < np.array(seen.shape)), axis=1)]

        if full:
            now = np.zeros_like(seen)
            c = inside(added)
            now[c[:, 0], c[:, 1], c[:, 2]] = True
            on, off = np.argwhere(now & ~seen), np.argwhere(seen & ~now)
        else:
            def flat_unique(cells):
                c = inside(cells)
                return np.unique(np.ravel_multi_index(c.T, seen.shape)) if len(c) else np.zeros(0, np.int64)
            new, gone = flat_unique(added), flat_unique(removed)  # (the added win: they go after the removed)
            flat = seen.ravel()
            gone = gone[flat[gone] & ~np.isin(gone, new)]
            new = new[~flat[new]]
            on = np.column_stack(np.unravel_index(new, seen.shape)) if len(new) else np.zeros((0, 3), np.int64)
            off = np.column_stack(np.unravel_index(gone, seen.shape)) if len(gone) else np.zeros((0, 3), np.int64)
        seen[on[:, 0], on[:, 1], on[:, 2]] = True
        seen[off[:, 0], off[:, 1], off[:, 2]] = False
        touched = []
        for cells, delta in ((on, 1), (off, -1)):
            idx = self._plan_voxels(key, cells)
            np.add.at(self._counts, (idx[:, 0], idx[:, 1], idx[:, 2]), delta)
            touched.append(idx)
        idx = np.unique(np.concatenate(touched), axis=0)
        if not len(idx):
            return False
        z, y, x = idx[:, 0], idx[:, 1], idx[:, 2]
        value = (self._counts[z, y, x] > 0) & ~self._near_known[z, y, x]
        changed = value != self.observed[z, y, x]
        if not changed.any():
            return False
        self.observed[z[changed], y[changed], x[changed]] = value[changed]
        self._update_zone(idx[changed])
        return True

    def _plan_voxels(self, key: tuple, cells: np.ndarray) -> np.ndarray:
        """The plan's voxels (k, j, i) holding the centres of the observed map's voxels (i, j, k), those in the grid."""
        g = self.known
        centres = np.asarray(key[0]) + (cells + 0.5) * key[1]
        idx = np.floor((centres - g.origin) / g.cell_m).astype(np.int64)
        nz, ny, nx = g.shape
        ok = np.all((idx >= 0) & (idx < np.array([nx, ny, nz])), axis=1)
        return idx[ok][:, ::-1]

    def _update_zone(self, changed: np.ndarray) -> None:
        """The protective zone recomputed where the `changed` voxels (k, j, i: turned on or off) can change it: a
        distance transform over their bounding box grown by the zone's reach, twice (the voxels it reaches, and the
        observed ones that reach those), so an update costs what the change's neighbourhood holds, not the grid."""
        r = int(math.ceil(self.reach_m / self.known.cell_m)) + 1
        lo, hi = changed.min(axis=0), changed.max(axis=0) + 1
        shape = np.array(self.observed.shape)
        inner_lo, inner_hi = np.maximum(lo - r, 0), np.minimum(hi + r, shape)
        outer_lo, outer_hi = np.maximum(inner_lo - r, 0), np.minimum(inner_hi + r, shape)
        outer = tuple(slice(a, b) for a, b in zip(outer_lo, outer_hi))
        cut = tuple(slice(a - o, b - o) for a, b, o in zip(inner_lo, inner_hi, outer_lo))
        part = self.observed[outer]
        zone = distance_transform_edt(~part)[cut] * self.known.cell_m <= self.reach_m if part.any() \
            else np.zeros(tuple(b - a for a, b in zip(inner_lo, inner_hi)), dtype=bool)
        self._observed_zone[tuple(slice(a, b) for a, b in zip(inner_lo, inner_hi))] = zone

    def set_fence(self, fence) -> bool:
        """The geofence (shared.fence.Fence) as a boundary at every height: its columns are never entered, their
        protective zone reaches as an observed voxel's; returns whether it changed (the search starts over)."""
        g = self.known
        shape = g.shape[1:]
        out = fence.outside_cells(g.origin[:2], g.cell_m, shape)
        top = min(self.world.top_m, fence.ceiling_m if fence.ceiling_m is not None else math.inf)
        band = self._band(top)  # GF_MAX_VER_DIST's ceiling
        if np.array_equal(out, self.fence_out) and np.array_equal(band, self._out_of_band):
            return False
        self.fence_out, self._out_of_band = out, band
        self._fence_zone = distance_to_outside(out, g.cell_m) <= self.reach_m
        self._dstar, self._guided_goal = None, None
        return True

    def _floor_columns(self) -> np.ndarray:
        """The floor (World.floor_at) of each column (ny, nx), or (1, 1) where it is the same everywhere."""
        w, g = self.world, self.known
        if w.terrain is None:
            return np.full((1, 1), w.floor_m)
        nz, ny, nx = g.shape
        xc = g.origin[0] + (np.arange(nx) + 0.5) * g.cell_m
        yc = g.origin[1] + (np.arange(ny) + 0.5) * g.cell_m
        return w.floor_at(xc[None, :], yc[:, None])

    def _band(self, top_m: float) -> np.ndarray:
        """Where the centre may not be but to take off and land, (nz, 1, 1) or (nz, ny, nx): below the floor (over
        terrain, min_agl above it), and where the body would reach above top_m."""
        return (self._zc[:, None, None] < self._floor[None]) | (self._zc[:, None, None] > top_m - VEHICLE_RADIUS_M)

    def _zone(self) -> np.ndarray:
        """Where an observed voxel's protective zone reaches (its centre within reach_m of an observed voxel's)."""
        return self._observed_zone

    def blocked(self) -> np.ndarray:
        """Where the vehicle's centre may not be: the known zone, the observed one, below the floor, above the
        ceiling."""
        out = self.known.inflated | self._zone()
        if self._fence_zone.any():
            out |= self._fence_zone[None, :, :]
        out |= self._out_of_band
        return out

    def crosses(self, path: np.ndarray, from_xyz=None, skip_m: float = 0.0) -> bool:
        """Whether an observed voxel's zone meets the path (N, 3) beyond skip_m from from_xyz."""
        if not self.observed.any() or len(path) == 0:
            return False
        pts = np.asarray(path, dtype=float)
        if from_xyz is not None:
            pts = pts[np.linalg.norm(pts - np.asarray(from_xyz, float), axis=1) > skip_m]
        g = self.known
        idx = np.floor((pts - g.origin) / g.cell_m).astype(np.int64)
        nz, ny, nx = g.shape
        idx = np.clip(idx, 0, [nx - 1, ny - 1, nz - 1])
        return bool(self._zone()[idx[:, 2], idx[:, 1], idx[:, 0]].any())

    def _free_voxel(self, blocked: np.ndarray, p, name: str) -> tuple[int, int, int]:
        """The voxel of p, its protective zone cleared (never an obstacle): the vehicle may stand in a zone."""
        g = self.known
        v = tuple(int(c) for c in np.clip(g.voxel_of(p), 0, np.array(g.shape[::-1]) - 1))
        if self.fence_out[v[1], v[0]]:
            raise NoPath(f"the {name} ({', '.join(f'{c:.2f}' for c in p)}) lies outside the geofence")
        n = int(math.ceil(self.params.inflate_m / g.cell_m)) + 1
        sl = tuple(slice(max(v[2 - a] - n, 0), min(v[2 - a] + n + 1, blocked.shape[a])) for a in range(3))
        # the window's solid voxels only (a grid-sized OR cost more in fresh pages than the whole search)
        solid = g.occupied[sl] | self.observed[sl] | self.fence_out[None, sl[1], sl[2]]
        if solid[v[2] - sl[0].start, v[1] - sl[1].start, v[0] - sl[2].start]:
            raise NoPath(f"the {name} ({', '.join(f'{c:.2f}' for c in p)}) lies in an obstacle")
        zz, yy, xx = np.mgrid[sl]
        ball = (xx - v[0]) ** 2 + (yy - v[1]) ** 2 + (zz - v[2]) ** 2 <= n * n
        window = blocked[sl]
        window[ball & ~solid & ~np.broadcast_to(self._out_of_band, blocked.shape)[sl]] = False
        blocked[v[2], v[1], v[0]] = False  # the vehicle stands there (on the ground, below the floor: take-off)
        return v

    def _search(self, blocked: np.ndarray, s, e) -> tuple[np.ndarray, float, int]:
        """The voxels from s to e: D* Lite repaired (engine dstar, once the goal has one), or A* (guided on a large
        grid)."""
        climb = self.volume.climb_cost
        large = blocked.size > GUIDED_VOXELS
        if self.engine == "dstar":
            if self._dstar is not None and self._dstar[0] == e:
                self._dstar[1].set_grid(blocked)
                return self._dstar[1].plan(s)
            if not large or self._guided_goal == e:
                self._dstar = (e, DStarLite(blocked, e, climb_cost=climb))
                return self._dstar[1].plan(s)
            self._dstar, self._guided_goal = None, e
        if large:  # a large world: coarse first, then the corridor (astar3d.py)
            return corridor_astar3d(blocked, s, e, climb, GUIDE_RADIUS, self._workspace, self._coarse_workspace)
        return astar3d(blocked, s, e, climb, self._workspace)

    def plan(self, start, goal) -> Result:
        """AGPF in 3-D from start to goal (m, ENU); on failure a Result with success False and the reason."""
        start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
        blocked = self.blocked()
        try:
            s = self._free_voxel(blocked, start, "start")
            e = self._free_voxel(blocked, goal, "goal")
            cells, self.cost, self.expanded = self._search(blocked, s, e)
        except NoPath as why:
            return Result("agpf3d", False, "no_path: " + str(why), start[None, :])
        wps = self.known.centres(cells)
        wps[0] = start
        P = self.params
        solid = self.known.occupied | self.observed if self.observed.any() else self.known.occupied
        cloud = surface_cloud(VoxelGrid(self.known.origin, self.known.cell_m, solid, self.known.inflated,
                                        self.known.inflate_m), P.d_O, P.cloud_spacing_m)
        # the geofence stops the rollout like an obstacle, but does not repel (as the 2-D route's observed cells)
        grid = VoxelGrid(self.known.origin, self.known.cell_m, solid | self.fence_out[None, :, :] if
                         self.fence_out.any() else solid, self.known.inflated, self.known.inflate_m)
        path, reason = rollout3d(start, goal, wps, cloud, grid, P, step_budget(P, path_length(wps)))
        if reason != "reached":
            # [decision] unlike the 2-D plan, a rollout that stalls (on the voxels' steps) leaves the A* waypoints
            # as the path: they keep the protective zone, and the reason says which was flown
            return Result("agpf3d", True, f"astar ({reason})", wps, wps, self.expanded)
        return Result("agpf3d", True, "reached", path, wps, self.expanded)

