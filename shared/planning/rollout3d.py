"""The AGPF rollout in 3-D (docs/algorithm.md §1.4 and §2; Eq. 9-15 with vectors in x, y, z), compiled.

`x_{k+1} = x_k + delta F / |F|`, F the attraction to the A* waypoints within d_A not yet passed (Eq. 9 and the
progress rule of §2) plus only the part of the repulsion perpendicular to it (Eq. 11-13). The repulsion is that
of the obstacles' surface (Eq. 6, `F = K_O l_O (x - p) exp(-l_O |x - p|^2)` within d_O), here the centres of the
occupied voxels with a free face, each weighted by (voxel / cloud_spacing_m)^2: the number of the 2-D planner's
surface points (0.1 m apart) it stands for, so that the field is as strong as in 2-D. Points are bucketed on a
d_O grid for the neighbour query. The rollout stops at the goal, in a voxel an obstacle meets (collision), at a
stall or after max_steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from shared.planning.grid3d import VoxelGrid
from shared.planning.rollout import COLLISION, LOCAL_MINIMUM, MAX_STEPS, REACHED, REASONS


@dataclass(frozen=True)
class SurfaceCloud:
    """The occupied voxels' centres with a free face, sorted into d_O buckets (`bucket_start` offsets)."""

    points: np.ndarray  # (P, 3)
    bucket_origin: np.ndarray  # (3,)
    bucket_m: float
    shape: tuple[int, int, int]  # buckets (nx, ny, nz)
    bucket_start: np.ndarray  # (nx ny nz + 1,)
    weight: float  # each point's share of the field


@njit(cache=True)
def _surface_voxels(occ) -> np.ndarray:
    """The occupied voxels (ix, iy, iz) with a free face or on the grid's border, in C order of occ[iz, iy, ix]
    (one pass to count, one to fill: no grid-sized temporaries, whose fresh pages cost more than the loop)."""
    nz, ny, nx = occ.shape
    out = np.empty((0, 3), np.int64)
    for fill in range(2):
        n = 0
        for z in range(nz):
            for y in range(ny):
                for x in range(nx):
                    if not occ[z, y, x]:
                        continue
                    if 0 < z < nz - 1 and 0 < y < ny - 1 and 0 < x < nx - 1 and occ[z - 1, y, x] \
                            and occ[z + 1, y, x] and occ[z, y - 1, x] and occ[z, y + 1, x] and occ[z, y, x - 1] \
                            and occ[z, y, x + 1]:
                        continue
                    if fill:
                        out[n, 0], out[n, 1], out[n, 2] = x, y, z
                    n += 1
        if not fill:
            out = np.empty((n, 3), np.int64)
    return out


def surface_cloud(grid: VoxelGrid, d_O: float, spacing_m: float = 0.1) -> SurfaceCloud:
    occ = grid.occupied
    pts = grid.centres(_surface_voxels(np.ascontiguousarray(occ)))
    origin = grid.origin.astype(float)
    extent = np.array(occ.shape[::-1]) * grid.cell_m
    shape = tuple(int(v) for v in np.maximum(np.ceil(extent / d_O), 1).astype(int))
    b = np.minimum(((pts - origin) / d_O).astype(np.int64), np.array(shape) - 1)
    flat = b[:, 0] + shape[0] * (b[:, 1] + shape[1] * b[:, 2])
    order = np.argsort(flat, kind="stable")
    start = np.searchsorted(flat[order], np.arange(shape[0] * shape[1] * shape[2] + 1))
    return SurfaceCloud(np.ascontiguousarray(pts[order]), origin, float(d_O), shape, start.astype(np.int64),
                        (grid.cell_m / spacing_m) ** 2)


@njit(cache=True)
def _repulsion(x, pts, start, origin, bm, nbx, nby, nbz, w, K_O, l_O, d_O):
    f = np.zeros(3)
    bx = int(math.floor((x[0] - origin[0]) / bm))
    by = int(math.floor((x[1] - origin[1]) / bm))
    bz = int(math.floor((x[2] - origin[2]) / bm))
    d2max = d_O * d_O
    for kz in range(max(bz - 1, 0), min(bz + 2, nbz)):
        for ky in range(max(by - 1, 0), min(by + 2, nby)):
            for kx in range(max(bx - 1, 0), min(bx + 2, nbx)):
                b = kx + nbx * (ky + nby * kz)
                for i in range(start[b], start[b + 1]):
                    d0 = x[0] - pts[i, 0]
                    d1 = x[1] - pts[i, 1]
                    d2 = x[2] - pts[i, 2]
                    r2 = d0 * d0 + d1 * d1 + d2 * d2
                    if r2 <= d2max:
                        s = w * K_O * l_O * math.exp(-l_O * r2)
                        f[0] += s * d0
                        f[1] += s * d1
                        f[2] += s * d2
    return f


@njit(cache=True)
def _rollout3d(start, goal, wps, pts, bstart, borigin, bm, nbx, nby, nbz, w, occupied, origin, cell, K_O, l_O,
               d_O, K_A, d_A, delta, goal_tol, stall_window, stall_tol, max_steps, window):
    path = np.empty((max_steps + 2, 3))
    x = start.copy()
    path[0] = x
    n, p, reason = 1, 0, MAX_STEPS
    nz, ny, nx = occupied.shape
    for _ in range(max_steps):
        if np.sum((x - goal) ** 2) <= goal_tol * goal_tol:
            path[n] = goal
            n += 1
            reason = REACHED
            break
        best, best_d2 = p, np.inf  # progress: the nearest waypoint among p .. p + window
        for j in range(p, min(p + window + 1, wps.shape[0])):
            e0, e1, e2 = wps[j, 0] - x[0], wps[j, 1] - x[1], wps[j, 2] - x[2]
            d2 = e0 * e0 + e1 * e1 + e2 * e2
            if d2 < best_d2:
                best, best_d2 = j, d2
        p = best
        q = p
        if p < wps.shape[0] - 1 and np.sum((x - wps[p]) * (wps[p + 1] - wps[p])) >= 0.0:
            q = p + 1  # level with or past waypoint p
        att = np.zeros(3)
        found = False
        for j in range(q, wps.shape[0]):  # (in scalars: a vector per waypoint and step was most of the time)
            r0, r1, r2 = wps[j, 0] - x[0], wps[j, 1] - x[1], wps[j, 2] - x[2]
            if r0 * r0 + r1 * r1 + r2 * r2 <= d_A * d_A:
                att[0] += K_A * r0
                att[1] += K_A * r1
                att[2] += K_A * r2
                found = True
        if not found:
            att = K_A * (wps[q] - x)
        rep = _repulsion(x, pts, bstart, borigin, bm, nbx, nby, nbz, w, K_O, l_O, d_O)
        an = math.sqrt(np.sum(att * att))
        if an > 0.0:  # AGPF: only the repulsion perpendicular to the attraction (Eq. 11-13)
            u = att / an
            rep -= np.sum(rep * u) * u
        f = att + rep
        fn = math.sqrt(np.sum(f * f))
        if fn < 1e-9:
            reason = LOCAL_MINIMUM
            break
        x = x + delta * f / fn
        path[n] = x
        n += 1
        ix = int(math.floor((x[0] - origin[0]) / cell))
        iy = int(math.floor((x[1] - origin[1]) / cell))
        iz = int(math.floor((x[2] - origin[2]) / cell))
        if ix < 0 or iy < 0 or iz < 0 or ix >= nx or iy >= ny or iz >= nz or occupied[iz, iy, ix]:
            reason = COLLISION
            break
        if n > stall_window and np.sum((x - path[n - 1 - stall_window]) ** 2) < stall_tol * stall_tol:
            reason = LOCAL_MINIMUM
            break
    return path[:n].copy(), reason


def rollout3d(start, goal, waypoints: np.ndarray, cloud: SurfaceCloud, grid: VoxelGrid, params,
              max_steps: int) -> tuple[np.ndarray, str]:
    """The AGPF path from start to goal along the A* waypoints (N, 3: voxel centres, the last one replaced by
    the goal itself); returns (path (M, 3), reason)."""
    P = params
    wps = np.array(waypoints, dtype=float)
    wps[-1] = goal
    path, reason = _rollout3d(
        np.asarray(start, float), np.asarray(goal, float), wps,
        cloud.points, cloud.bucket_start, cloud.bucket_origin, cloud.bucket_m, *cloud.shape, cloud.weight,
        np.ascontiguousarray(grid.occupied), grid.origin.astype(float), float(grid.cell_m), P.K_O, P.l_O, P.d_O,
        P.K_A, P.d_A, P.delta_m, P.goal_tol_m, int(P.stall_window), P.stall_tol_m, int(max_steps),
        int(P.progress_window))
    return path, REASONS[reason]
