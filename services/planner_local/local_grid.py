"""The vehicle-centred local grid map (docs/algorithm.md §3.1, paper Fig. 8 and 24, Eq. 16-17).

A square of side l_m around the vehicle, axes aligned with the world, cells on
the known map's lattice (so known cells copy across exactly). Cells within R_L
are observed; the ring beyond is unobserved: free for targets, unknown for
obstacles. Known obstacles come from the global map everywhere; LiDAR returns
mark their cells. Three masks are derived:
`occupied` (obstacle cells), `blocked` (A*: the protective zone `inflate_m`
around every obstacle cell, and everything outside the world's bounds) and
`danger` (cells within `danger_m`, and outside the bounds: a rollout that enters one has collided).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from shared.fence import distance_to_outside
from shared.planning.grid import Grid


@dataclass(frozen=True)
class KnownLayers:
    """The known map's masks, precomputed once for every local grid cut from it."""

    grid: Grid
    distance_m: np.ndarray  # distance from each cell centre to the nearest known obstacle cell
    danger: np.ndarray  # distance <= danger_m

    @classmethod
    def build(cls, grid: Grid, danger_m: float) -> "KnownLayers":
        dist = distance_to_outside(grid.occupied, grid.cell_m)  # to the nearest obstacle cell
        return cls(grid, dist, dist <= danger_m)

    def distance_at(self, points: np.ndarray, outside: float) -> np.ndarray:
        """distance_m at the cell of each of (K, 2) points; `outside` where a point leaves the known map."""
        g = self.grid
        cells = np.floor((np.asarray(points, dtype=float).reshape(-1, 2) - g.origin) / g.cell_m).astype(np.int64)
        ny, nx = g.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        out = np.full(len(cells), float(outside))
        out[inside] = self.distance_m[cells[inside, 1], cells[inside, 0]]
        return out


@dataclass(frozen=True)
class LocalGrid:
    origin: np.ndarray  # (2,) corner of cell (0, 0)
    cell_m: float
    center: np.ndarray  # (2,) the vehicle
    observed_radius_m: float
    occupied: np.ndarray  # (n, n) bool
    blocked: np.ndarray  # (n, n) bool, for A*
    danger: np.ndarray  # (n, n) bool, for the rollout's collision check

    @property
    def size(self) -> int:
        return self.occupied.shape[0]

    def cell_of(self, xy) -> tuple[int, int]:
        return (int(math.floor((xy[0] - self.origin[0]) / self.cell_m)),
                int(math.floor((xy[1] - self.origin[1]) / self.cell_m)))

    def inside(self, xy) -> bool:
        ix, iy = self.cell_of(xy)
        return 0 <= ix < self.size and 0 <= iy < self.size

    def is_blocked(self, xy) -> bool:
        ix, iy = self.cell_of(xy)
        return not (0 <= ix < self.size and 0 <= iy < self.size) or bool(self.blocked[iy, ix])

    def blocked_at(self, points: np.ndarray) -> np.ndarray:
        """is_blocked for each of (K, 2) points at once."""
        cells = np.floor((np.asarray(points, dtype=float).reshape(-1, 2) - self.origin) / self.cell_m).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < self.size), axis=1)
        out = np.ones(len(cells), dtype=bool)
        out[inside] = self.blocked[cells[inside, 1], cells[inside, 0]]
        return out

    def centres(self, cells: np.ndarray) -> np.ndarray:
        return self.origin + (np.asarray(cells, dtype=float) + 0.5) * self.cell_m

    def extent(self) -> tuple[float, float, float, float]:
        n = self.size * self.cell_m
        return self.origin[0], self.origin[0] + n, self.origin[1], self.origin[1] + n


def _window(arr: np.ndarray, ix0: int, iy0: int, n: int, fill) -> np.ndarray:
    """arr[iy0:iy0+n, ix0:ix0+n], padded with `fill` where the window leaves arr."""
    out = np.full((n, n), fill, dtype=arr.dtype)
    ny, nx = arr.shape
    x0, x1 = max(ix0, 0), min(ix0 + n, nx)
    y0, y1 = max(iy0, 0), min(iy0 + n, ny)
    if x0 < x1 and y0 < y1:
        out[y0 - iy0:y1 - iy0, x0 - ix0:x1 - ix0] = arr[y0:y1, x0:x1]
    return out


@njit(cache=True)
def stamp_discs(mask, cells, radius_cells):
    """Set every cell within radius_cells (Euclidean, in cells) of each (ix, iy) in `cells`."""
    n_y, n_x = mask.shape
    r = int(math.floor(radius_cells))
    r2 = radius_cells * radius_cells
    for k in range(cells.shape[0]):
        cx, cy = cells[k, 0], cells[k, 1]
        for dy in range(-r, r + 1):
            y = cy + dy
            if y < 0 or y >= n_y:
                continue
            for dx in range(-r, r + 1):
                x = cx + dx
                if 0 <= x < n_x and dx * dx + dy * dy <= r2:
                    mask[y, x] = True


@dataclass(frozen=True)
class FenceLayers:
    """A geofence on the known map's lattice, as an obstacle's cells would be: `blocked` within inflate_m of a
    cell it does not allow, `danger` within danger_m."""

    blocked: np.ndarray
    danger: np.ndarray

    @classmethod
    def build(cls, fence, grid: Grid, inflate_m: float, danger_m: float) -> "FenceLayers | None":
        if fence.empty:
            return None
        dist = distance_to_outside(fence.outside_cells(grid.origin, grid.cell_m, grid.shape), grid.cell_m)
        return cls(dist <= inflate_m, dist <= danger_m)


def build_local_grid(known: KnownLayers, center_xy, hits_xy: np.ndarray, size_m: float, observed_radius_m: float,
                     inflate_m: float, danger_m: float, bounds_min, bounds_max,
                     fence: FenceLayers | None = None) -> LocalGrid:
    """The local grid around `center_xy` with the LiDAR returns `hits_xy` (world frame); a geofence's layers
    block and endanger as the world's bounds do."""
    g = known.grid
    cell = g.cell_m
    n = int(math.ceil(size_m / cell - 1e-9))
    ix0 = int(math.floor((center_xy[0] - g.origin[0]) / cell)) - n // 2
    iy0 = int(math.floor((center_xy[1] - g.origin[1]) / cell)) - n // 2
    origin = g.origin + np.array([ix0, iy0]) * cell
    occupied = _window(g.occupied, ix0, iy0, n, False)
    blocked = _window(g.inflated, ix0, iy0, n, False)
    danger = _window(known.danger, ix0, iy0, n, False)
    # outside the world's bounds: A* may not go there, nor a rollout
    # [decision] a rollout that left the map made setpoints the guard (node._safe_setpoint) replaced by a hold:
    # on a route along the map's edge the vehicle stood there, following, for 70 s (blocked suite, seed 38)
    xs = origin[0] + (np.arange(n) + 0.5) * cell
    ys = origin[1] + (np.arange(n) + 0.5) * cell
    out_x = (xs < bounds_min[0]) | (xs > bounds_max[0])
    out_y = (ys < bounds_min[1]) | (ys > bounds_max[1])
    outside = out_y[:, None] | out_x[None, :]
    blocked |= outside
    danger |= outside
    if fence is not None:
        blocked |= _window(fence.blocked, ix0, iy0, n, False)
        danger |= _window(fence.danger, ix0, iy0, n, False)
    if len(hits_xy):
        cells = np.floor((hits_xy - origin) / cell).astype(np.int64)
        keep = np.all((cells >= 0) & (cells < n), axis=1)
        cells = np.ascontiguousarray(cells[keep])
        occupied[cells[:, 1], cells[:, 0]] = True
        stamp_discs(blocked, cells, (inflate_m + 0.5 * cell) / cell)
        stamp_discs(danger, cells, (danger_m + 0.5 * cell) / cell)
    return LocalGrid(origin=origin, cell_m=cell, center=np.asarray(center_xy, dtype=float)[:2].copy(),
                     observed_radius_m=observed_radius_m, occupied=occupied, blocked=blocked, danger=danger)
