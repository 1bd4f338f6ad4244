"""The local planner in a 3-D flight (docs/algorithm.md §5.2): the height to fly, and the plane it plans in.

A 3-D global path (x, y, z; planner_global's VolumeMap) is flown as the paper's local planner flies a 2-D one,
in the horizontal plane, with the height taken from the path:

- `HeightProfile`: the path's height at each of the tracker's waypoints (the highest of the path's points
  within half a spacing of it, so that a vertical stretch of the path is flown at its top), and the height
  to climb or sink to: the profile `z_lead_m` of path ahead of the progress index, so that the vehicle is
  at a roof's or a wall's height before it gets there.
- `Column`: where the body may be above and below the vehicle: the known obstacles and what the 3-D LiDAR
  found (the node's voxel map), each danger_m from the centre, with the world's floor and ceiling. The height
  the vehicle climbs or sinks to is clamped to the free stretch of its column that holds it: it never climbs
  into a deck above it because the path rises again beyond it.
- `KnownSlices`: the known map's layers (local_grid.KnownLayers) for the heights the body spans now, between
  the vehicle and its setpoint (cached by the obstacles they hold): the obstacles the local planner avoids in the
  plane are those at the height it flies. The LiDAR's scan is taken at the vehicle's height in any case (a
  3-D LiDAR's flight band follows the vehicle), and the envelope bounds the speed by its returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.planner_local.local_grid import KnownLayers
from shared.planning.grid import BandRaster
from shared.planning.grid3d import voxelize
from shared.world.model import FLIGHT_BAND_M, VEHICLE_RADIUS_M

SLICE_M = 0.25  # spheres' known layers are cut on this height lattice; the layers built ahead lie a step on
COLUMN_CELL_M = 0.2  # the known obstacles' voxels of the column check


class HeightProfile:
    def __init__(self, wps_s: np.ndarray, path: np.ndarray, spacing_m: float):
        """`wps_s`: the tracker's waypoints' arc lengths (horizontal); `path`: the global path (N, 3)."""
        path = np.asarray(path, dtype=float)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path[:, :2], axis=0).T))])
        s *= wps_s[-1] / max(s[-1], 1e-9)  # the tracker's resampling: the same length, end to end
        bins = np.clip(np.round(s / max(spacing_m, 1e-9)).astype(np.int64), 0, len(wps_s) - 1)
        z = np.interp(wps_s, s, path[:, 2])
        np.maximum.at(z, bins, path[:, 2])
        self.s, self.z = wps_s, z
        self.goal_z = float(path[-1, 2])

    def ahead(self, progress: int, lead_m: float) -> float:
        """The height of the path lead_m ahead of waypoint `progress` (the goal's at the end)."""
        s = self.s[progress] + lead_m
        return self.goal_z if s >= self.s[-1] else float(np.interp(s, self.s, self.z))


class Column:
    def __init__(self, world, clearance_m: float, voxels=None):
        """`clearance_m`: how far the body's centre keeps from an obstacle vertically (danger_m); `voxels`: a
        function giving the node's voxel map (shared.voxels.VoxelMap) or None."""
        self.clearance_m, self.voxels = clearance_m, voxels
        lo = [float(world.bounds_min[0]), float(world.bounds_min[1]), 0.0]
        hi = [float(world.bounds_max[0]), float(world.bounds_max[1]), float(world.top_m)]
        self.known = voxelize(world.known_static, lo, hi, COLUMN_CELL_M, clearance_m)
        self.world = world
        self.ceiling = world.top_m - VEHICLE_RADIUS_M

    def _solid_heights(self, xy) -> np.ndarray:
        """Heights (m) that the body's centre at xy may not reach: the known obstacles' voxels in its column (they
        are inflated by the clearance, across and up and down), and the voxel map's within the clearance across,
        less and plus the clearance."""
        g = self.known
        ix, iy = (int(math.floor((xy[i] - g.origin[i]) / g.cell_m)) for i in range(2))
        nz, ny, nx = g.shape
        column = g.inflated[:, min(max(iy, 0), ny - 1), min(max(ix, 0), nx - 1)]
        zs = g.origin[2] + (np.nonzero(column)[0] + 0.5) * g.cell_m
        vm = self.voxels() if self.voxels is not None else None
        if vm is not None:
            z = np.arange(vm.lo[2] + 0.5 * vm.cell_m, vm.lo[2] + vm.shape[2] * vm.cell_m, vm.cell_m)
            pts = self._disc(vm, xy, z).reshape(-1, 3)
            hit = pts[vm.occupied_at(pts)]
            if len(hit):
                zs = np.concatenate([zs, hit[:, 2] - self.clearance_m, hit[:, 2] + self.clearance_m])
        return zs

    def _disc(self, vm, xy, z: np.ndarray) -> np.ndarray:
        """Points (len(z), K, 3) on the voxel map's lattice within the clearance across xy, at each height z."""
        r = self.clearance_m
        xs = np.arange(xy[0] - r, xy[0] + r + 1e-9, vm.cell_m)
        ys = np.arange(xy[1] - r, xy[1] + r + 1e-9, vm.cell_m)
        X, Y = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))
        keep = np.hypot(X - xy[0], Y - xy[1]) <= r
        X, Y = X[keep], Y[keep]
        return np.stack([np.broadcast_to(X, (len(z), len(X))), np.broadcast_to(Y, (len(z), len(X))),
                         np.broadcast_to(np.asarray(z, dtype=float)[:, None], (len(z), len(X)))], axis=-1)

    def seen_down_to(self, xy, z_from: float, z_to: float) -> float:
        """The lowest height, z_to or above, to which the body's centre at xy may sink from z_from through space
        the 3-D LiDAR has seen: every voxel within the clearance across, from the body's underside at z_from down
        to FLIGHT_BAND_M below that height, observed (free, or an obstacle, which `clamp` keeps off). z_to
        without a voxel map."""
        vm = self.voxels() if self.voxels is not None else None
        if vm is None or z_to >= z_from:
            return z_to
        c = vm.cell_m
        top, bottom = z_from - VEHICLE_RADIUS_M, max(z_to - FLIGHT_BAND_M, float(vm.lo[2]))
        z = np.arange(top - 0.5 * c, bottom - c, -c)  # the voxel levels from under the body down
        if len(z) == 0:
            return z_to
        unseen = (vm.log_odds_at(self._disc(vm, xy, z)) == 0).reshape(len(z), -1).any(axis=1)
        if not unseen.any():
            return z_to
        k = int(np.argmax(unseen))  # the highest level with a voxel no ray has reached
        level_top = float(vm.lo[2]) + (math.floor((z[k] - vm.lo[2]) / c) + 1) * c
        return max(z_to, min(z_from, level_top + FLIGHT_BAND_M))

    def clamp(self, xy, z_now: float, z_want: float) -> float:
        """z_want, within the floor, the ceiling and the free stretch of the column at xy that holds z_now."""
        lo, hi = float(self.world.floor_at(xy[0], xy[1])), self.ceiling
        zs = self._solid_heights(np.asarray(xy, dtype=float))
        below, above = zs[zs <= z_now], zs[zs > z_now]
        half = 0.5 * self.known.cell_m
        if len(below):
            lo = max(lo, float(below.max()) + half)
        if len(above):
            hi = min(hi, float(above.min()) - half)
        if lo > hi:  # no free stretch holds the vehicle (it stands in a zone): stay where it is
            return z_now
        return float(min(max(z_want, lo), hi))


class KnownSlices:
    def __init__(self, world, cell_m: float, inflate_m: float, danger_m: float):
        self.world, self.cell_m, self.inflate_m, self.danger_m = world, cell_m, inflate_m, danger_m
        self._cache: dict[tuple[int, int], KnownLayers] = {}
        self._raster = BandRaster(world.known_static, world.bounds_min, world.bounds_max, cell_m, inflate_m)

    def layers(self, z_lo: float, z_hi: float) -> tuple[tuple, KnownLayers]:
        """The known layers of every obstacle met by a body whose centre is between z_lo and z_hi (FLIGHT_BAND_M
        below and above), and their key (BandRaster.key: the boxes exactly, spheres on the SLICE_M lattice).

        [decision] The band was cut outward to the SLICE_M lattice for every obstacle: up to 0.25 m of terrain
        below the body counted as met. Over a goal flown at min_agl 0.62 m above a terrace (at 4.2 m, the lattice's
        band began at 3.5 m, the terrace's top) the goal's own cell was an obstacle, and the vehicle held 0.45 m
        short of it for 372 s (terrain suite, seed 83)."""
        key = self._raster.key(z_lo - FLIGHT_BAND_M, z_hi + FLIGHT_BAND_M, SLICE_M)
        return key, self._build(key)

    def build(self, z_lo: float, z_hi: float) -> None:
        """Build (and cache) the layers of the heights z_lo..z_hi ahead of the cycle that asks for them."""
        self.layers(z_lo, z_hi)

    def _build(self, key: tuple) -> KnownLayers:
        if key not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = KnownLayers.build(self._raster.grid_of(key), self.danger_m)
        return self._cache[key]


def planned_heights(tracker, profile: HeightProfile, pts: np.ndarray, reach_m: float) -> np.ndarray:
    """The path's height at the waypoint nearest each point (K, 2), among those from reach_m behind the progress
    index to reach_m ahead of it."""
    s0 = tracker.s[tracker.progress]
    lo = int(np.searchsorted(tracker.s, s0 - reach_m))
    hi = max(int(np.searchsorted(tracker.s, s0 + reach_m, side="right")), lo + 1)
    wps = tracker.wps[lo:hi]
    d2 = (pts[:, None, 0] - wps[None, :, 0]) ** 2 + (pts[:, None, 1] - wps[None, :, 1]) ** 2
    return profile.z[lo:hi][np.argmin(d2, axis=1)]


def passed_by(voxels, pts: np.ndarray, heights: np.ndarray, clearance_m: float) -> np.ndarray:
    """Which returns (K, 2) the path passes over or under: the voxel map holds no obstacle along the body's height
    at the path's height there (heights +- clearance_m, every half voxel).

    [decision] Space the map has not seen counts as free here: a LiDAR's rays into the open sky bring no return,
    so the air above a low wall stays unseen. What makes it safe is the scan: it is taken at the vehicle's own
    height, and the envelope bounds the speed by all of its returns, so the vehicle reaches a return only at a
    height where the scan no longer sees it (then it is in the map, and no longer passed by)."""
    if voxels is None or len(pts) == 0:
        return np.zeros(len(pts), dtype=bool)
    offsets = np.arange(-clearance_m, clearance_m + 1e-9, 0.5 * voxels.cell_m)
    z = heights[:, None] + offsets[None, :]
    xyz = np.column_stack([np.repeat(pts, len(offsets), axis=0), z.ravel()])
    free = ~voxels.occupied_at(xyz)
    return free.reshape(len(pts), len(offsets)).all(axis=1)


@dataclass
class Vertical:
    """What a local planner needs for a 3-D flight."""

    slices: KnownSlices
    column: Column

    def passed(self, tracker, profile: HeightProfile, pts: np.ndarray, clearance_m: float,
               reach_m: float, at_least_m: float | None = None, also_at: tuple | None = None) -> np.ndarray:
        """Which of the scan's returns (K, 2) the 3-D path passes over or under (`passed_by`, at
        `planned_heights`, raised to at_least_m: the height the vehicle is kept at when it may not sink to the
        path's): not obstacles of the plan. The envelope still bounds the speed by every return, so the vehicle
        only comes near one at the height the path passes it.

        [decision] Judged at the path's height alone, a return the path passes under was passed while the
        vehicle, kept from sinking back after a low wall (`local.unseen_wait_s`), flew 0.35 m above the path into
        it (3d suite, seed 59). A dodge of a mover flies off the path's height: a return is then passed only if
        it is passed at each height of `also_at` too (the vehicle's and the dodge's)."""
        vm = self.column.voxels() if self.column.voxels is not None else None
        if vm is None or len(pts) == 0:
            return np.zeros(len(pts), dtype=bool)
        heights = planned_heights(tracker, profile, pts, reach_m)
        if at_least_m is not None:
            heights = np.maximum(heights, at_least_m)
        passed = passed_by(vm, pts, heights, clearance_m)
        for z in also_at or ():
            passed &= passed_by(vm, pts, np.full(len(pts), z), clearance_m)
        return passed

    @classmethod
    def build(cls, world, known_grid, danger_m: float, voxels=None) -> "Vertical":
        """For `world`, with the known map's lattice (known_grid: cell and protective zone) and the node's voxel
        map (`voxels()`, or None)."""
        return cls(KnownSlices(world, known_grid.cell_m, known_grid.inflate_m, danger_m),
                   Column(world, danger_m, voxels))
