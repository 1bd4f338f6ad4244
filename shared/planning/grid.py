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
    origin = np.asarray(bounds_min, dtype=float)[:2]
    span = np.asarray(bounds_max, dtype=float)[:2] - origin
    nx, ny = (int(math.ceil(v / cell_m - 1e-9)) for v in span)
    occupied = np.zeros((ny, nx), dtype=bool)
    inflated = np.zeros((ny, nx), dtype=bool)
    reach = 0.5 * cell_m + inflate_m
    for obstacle in obstacles:
        c = obstacle.center_at(t_s)
        r = obstacle.section_radius_bound() + reach + cell_m
        ix0 = max(int((c[0] - r - origin[0]) / cell_m), 0)
        ix1 = min(int((c[0] + r - origin[0]) / cell_m) + 1, nx)
        iy0 = max(int((c[1] - r - origin[1]) / cell_m), 0)
        iy1 = min(int((c[1] + r - origin[1]) / cell_m) + 1, ny)
        if ix0 >= ix1 or iy0 >= iy1:
            continue
        xs = origin[0] + (np.arange(ix0, ix1) + 0.5) * cell_m
        ys = origin[1] + (np.arange(iy0, iy1) + 0.5) * cell_m
        sdf = obstacle.band_sdf(xs[None, :], ys[:, None], altitude_m, band_m, t_s)
        occupied[iy0:iy1, ix0:ix1] |= sdf < 0.5 * cell_m - _EPS_M
        inflated[iy0:iy1, ix0:ix1] |= sdf < reach - _EPS_M
    return Grid(origin=origin, cell_m=cell_m, occupied=occupied, inflated=inflated, inflate_m=inflate_m)
