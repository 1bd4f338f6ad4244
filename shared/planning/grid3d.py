"""A voxel grid of a world's obstacles for the 3-D search (docs/algorithm.md §1.4).

Voxel (ix, iy, iz) covers [origin + i cell, origin + (i + 1) cell) and stands for its centre; arrays are indexed
[iz, iy, ix]. A voxel is occupied when an obstacle's cross-section at its height comes within half a voxel of
its centre, and inflated (what the search avoids) when one comes within `inflate_m` more, horizontally, at any
height within `inflate_m` + half a voxel of it: a superset of the true 3-D inflation (up to sqrt 2 x inflate_m at
an edge), never less.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.world.model import Obstacle

_EPS_M = 1e-9


@dataclass(frozen=True)
class VoxelGrid:
    origin: np.ndarray  # (3,) m: the corner of voxel (0, 0, 0)
    cell_m: float
    occupied: np.ndarray  # bool (nz, ny, nx)
    inflated: np.ndarray  # bool (nz, ny, nx): what the search avoids
    inflate_m: float

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.occupied.shape

    def voxel_of(self, p) -> tuple[int, int, int]:
        """(ix, iy, iz) of the voxel holding point p."""
        return tuple(int(math.floor((p[i] - self.origin[i]) / self.cell_m)) for i in range(3))

    def centres(self, voxels: np.ndarray) -> np.ndarray:
        """Centres (m) of (N, 3) voxels (ix, iy, iz)."""
        return self.origin + (np.asarray(voxels, dtype=float) + 0.5) * self.cell_m

    def nbytes(self) -> int:
        return self.occupied.nbytes + self.inflated.nbytes


def dilate_cube(occupied: np.ndarray) -> np.ndarray:
    """The voxels within one voxel of an occupied one, diagonals included (scipy's binary_dilation with a
    3 x 3 x 3 cube, as three one-axis passes: 0.18 s against 1.4 s on 19 M voxels)."""
    out = occupied
    for axis in range(3):
        src, out = out, out.copy()
        lo, hi = [slice(None)] * 3, [slice(None)] * 3
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        out[tuple(hi)] |= src[tuple(lo)]
        out[tuple(lo)] |= src[tuple(hi)]
    return out


def voxelize(obstacles, bounds_min, bounds_max, cell_m: float = 0.25, inflate_m: float = 0.5,
             t_s: float = 0.0) -> VoxelGrid:
    """The obstacles (posed at t_s) in a grid from bounds_min to bounds_max (3-D, m). A box or cylinder has one
    cross-section at every height it spans (computed once); a sphere's is computed per layer."""
    origin = np.asarray(bounds_min, dtype=float)
    n = [int(math.ceil((float(bounds_max[i]) - origin[i]) / cell_m - 1e-9)) for i in range(3)]
    nx, ny, nz = n
    occupied = np.zeros((nz, ny, nx), dtype=bool)
    inflated = np.zeros((nz, ny, nx), dtype=bool)
    half, reach = 0.5 * cell_m, 0.5 * cell_m + inflate_m
    zc = origin[2] + (np.arange(nz) + 0.5) * cell_m
    for o in obstacles:
        o: Obstacle
        c = o.center_at(t_s)
        bottom, top = o.z_range_at(t_s)
        r = o.section_radius_bound() + reach + cell_m
        ix0, iy0 = (max(int((c[i] - r - origin[i]) / cell_m), 0) for i in range(2))
        ix1 = min(int((c[0] + r - origin[0]) / cell_m) + 1, nx)
        iy1 = min(int((c[1] + r - origin[1]) / cell_m) + 1, ny)
        k_in = np.nonzero((zc >= bottom - reach) & (zc <= top + reach))[0]  # layers within reach of it
        if ix0 >= ix1 or iy0 >= iy1 or not len(k_in):
            continue
        xs = origin[0] + (np.arange(ix0, ix1) + 0.5) * cell_m
        ys = origin[1] + (np.arange(iy0, iy1) + 0.5) * cell_m
        k_on = k_in[(zc[k_in] >= bottom - half) & (zc[k_in] <= top + half)]  # layers it meets
        if o.shape != "sphere":
            sdf = o.section_sdf(xs[None, :], ys[:, None], float(np.clip(c[2], bottom, top)), t_s)
            inflated[k_in[0]:k_in[-1] + 1, iy0:iy1, ix0:ix1] |= sdf < reach - _EPS_M
            if len(k_on):
                occupied[k_on[0]:k_on[-1] + 1, iy0:iy1, ix0:ix1] |= sdf < half - _EPS_M
            continue
        for k in k_in:
            sdf = o.band_sdf(xs[None, :], ys[:, None], float(zc[k]), reach, t_s)
            inflated[k, iy0:iy1, ix0:ix1] |= sdf < reach - _EPS_M
            if k in k_on:
                occupied[k, iy0:iy1, ix0:ix1] |= o.band_sdf(xs[None, :], ys[:, None], float(zc[k]), half,
                                                            t_s) < half - _EPS_M
    return VoxelGrid(origin, cell_m, occupied, inflated, inflate_m)
