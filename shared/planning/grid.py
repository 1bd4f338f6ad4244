"""Occupancy grid of the known map at the flight altitude (docs/algorithm.md §1.1).

Cell (ix, iy) covers [origin + i*cell, origin + (i+1)*cell) and stands for its
centre. Arrays are indexed [iy, ix] (row = y), so `imshow(origin="lower")` draws
them the right way up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.world.model import FLIGHT_BAND_M, Obstacle


_EPS_M = 1e-9  # a face exactly on a cell boundary does not spill into the next cell


@dataclass(frozen=True)
class Grid:
    """Occupied cells (the obstacles themselves) and the inflated ones A* must avoid."""

    origin: np.ndarray  # (2,) m: the corner of cell (0, 0)
    cell_m: float
    occupied: np.ndarray  # bool (ny, nx): an obstacle meets the cell
    inflated: np.ndarray  # bool (ny, nx): occupied, or within inflate_m of an obstacle
    inflate_m: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    def cell_of(self, xy) -> tuple[int, int]:
        """(ix, iy) of the cell containing point xy (may lie outside the grid)."""
        ix = math.floor((xy[0] - self.origin[0]) / self.cell_m)
        iy = math.floor((xy[1] - self.origin[1]) / self.cell_m)
        return ix, iy

    def contains_cell(self, ix: int, iy: int) -> bool:
        ny, nx = self.shape
        return 0 <= ix < nx and 0 <= iy < ny

    def centres(self, cells: np.ndarray) -> np.ndarray:
        """Centres (m) of an (N, 2) array of (ix, iy) cells."""
        return self.origin + (np.asarray(cells, dtype=float) + 0.5) * self.cell_m

    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) for imshow."""
        ny, nx = self.shape
        return (self.origin[0], self.origin[0] + nx * self.cell_m,
                self.origin[1], self.origin[1] + ny * self.cell_m)


def rasterize(obstacles: tuple[Obstacle, ...] | list[Obstacle], bounds_min, bounds_max, altitude_m: float,
              cell_m: float = 0.1, inflate_m: float = 0.5, t_s: float = 0.0, band_m: float = FLIGHT_BAND_M) -> Grid:
    """Rasterise obstacles' footprints in the flight band round `altitude_m` (poses at `t_s`): each obstacle's
    widest cross-section within `band_m` of the altitude (Obstacle.band_sdf), so that a known beam just above
    the flight altitude is an obstacle of the map as much as a wall through it.

    A cell is occupied when its centre lies within half a cell of the section
    (signed distance < cell/2; a face on a cell boundary stays out) and
    inflated when within `inflate_m` more: the paper's gray protective cells
    (section 4.2).
    """
    origin, shape = _lattice(bounds_min, bounds_max, cell_m)
    occupied, inflated = np.zeros(shape, dtype=bool), np.zeros(shape, dtype=bool)
    for obstacle in obstacles:
        if obstacle.band_height(altitude_m, band_m, t_s) is None:  # above or below the band
            continue
        cut = _section_cells(obstacle, origin, shape, cell_m, inflate_m, lambda x, y: obstacle.band_sdf(
            x, y, altitude_m, band_m, t_s), t_s)
        if cut is not None:
            window, occ, infl = cut
            occupied[window] |= occ
            inflated[window] |= infl
    return Grid(origin=origin, cell_m=cell_m, occupied=occupied, inflated=inflated, inflate_m=inflate_m)


def _lattice(bounds_min, bounds_max, cell_m: float) -> tuple[np.ndarray, tuple[int, int]]:
    origin = np.asarray(bounds_min, dtype=float)[:2]
    span = np.asarray(bounds_max, dtype=float)[:2] - origin
    nx, ny = (int(math.ceil(v / cell_m - 1e-9)) for v in span)
    return origin, (ny, nx)


def _section_cells(obstacle: Obstacle, origin, shape, cell_m: float, inflate_m: float, sdf, t_s: float = 0.0):
    """The window of cells an obstacle's section can reach, and its occupied and inflated cells there (sdf(x, y):
    the section's signed distance); None when the window misses the grid."""
    ny, nx = shape
    reach = 0.5 * cell_m + inflate_m
    c = obstacle.center_at(t_s)
    r = obstacle.section_radius_bound() + reach + cell_m
    ix0 = max(int((c[0] - r - origin[0]) / cell_m), 0)
    ix1 = min(int((c[0] + r - origin[0]) / cell_m) + 1, nx)
    iy0 = max(int((c[1] - r - origin[1]) / cell_m), 0)
    iy1 = min(int((c[1] + r - origin[1]) / cell_m) + 1, ny)
    if ix0 >= ix1 or iy0 >= iy1:
        return None
    xs = origin[0] + (np.arange(ix0, ix1) + 0.5) * cell_m
    ys = origin[1] + (np.arange(iy0, iy1) + 0.5) * cell_m
    d = sdf(xs[None, :], ys[:, None])
    return (slice(iy0, iy1), slice(ix0, ix1)), d < 0.5 * cell_m - _EPS_M, d < reach - _EPS_M


class BandRaster:
    """`rasterize` of the same static obstacles for many bands (the local planner's layers as its height
    changes): a box's or a cylinder's section is the same at every height it has, so its cells are found once,
    and a band only gathers those of the obstacles it meets; a sphere's are found for each band. The same Grid as
    rasterize(obstacles, bounds_min, bounds_max, z, cell_m, inflate_m, band_m=band_m) for the band's boxes and
    cylinders (`key`, `grid_of`)."""

    def __init__(self, obstacles, bounds_min, bounds_max, cell_m: float, inflate_m: float):
        self.bounds, self.cell_m, self.inflate_m = (bounds_min, bounds_max), cell_m, inflate_m
        self.origin, self.shape = _lattice(bounds_min, bounds_max, cell_m)
        self.spheres = [o for o in obstacles if o.shape == "sphere"]
        self.prisms = []  # (window, occupied, inflated) of each box and cylinder that meets the grid
        z = []
        for o in obstacles:
            if o.shape == "sphere":
                continue
            cut = _section_cells(o, self.origin, self.shape, cell_m, inflate_m,
                             lambda x, y, o=o: o.section_sdf(x, y, float(o.center[2])))
            if cut is not None:
                self.prisms.append(cut)
                z.append(o.z_range)
        self.z = np.array(z, dtype=float).reshape(-1, 2)

    def key(self, lo: float, hi: float, step: float) -> tuple:
        """What the layers of the height band [lo, hi] hold, as a cache key (`grid_of`): the boxes and cylinders
        that reach into it (exactly: one whose top or bottom face is at an edge stays out) and, in a world with
        spheres, the band widened outward to the `step` lattice (a sphere's section changes with the height)."""
        prisms = tuple(np.nonzero((self.z[:, 0] < hi) & (self.z[:, 1] > lo))[0].tolist())
        band = (math.floor(lo / step), math.ceil(hi / step)) if self.spheres else None
        return prisms, band, step

    def grid_of(self, key: tuple) -> Grid:
        """The Grid of a `key`: the spheres of its lattice band and its boxes' and cylinders' cells."""
        prisms, band, step = key
        if band is None:
            g = rasterize((), *self.bounds, 0.0, self.cell_m, self.inflate_m)
        else:
            g = rasterize(self.spheres, *self.bounds, 0.5 * (band[0] + band[1]) * step, self.cell_m, self.inflate_m,
                          band_m=0.5 * (band[1] - band[0]) * step)
        for i in prisms:
            window, occ, infl = self.prisms[i]
            g.occupied[window] |= occ
            g.inflated[window] |= infl
        return g
