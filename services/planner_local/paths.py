"""Making a local path: the AGPF rollout along attracting waypoints (Eq. 13 repulsion, Eq. 21 velocity-aligned
force), and local A* to a target with the rollout along its waypoints (A* itself when the rollout fails)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from services.planner_local.local_grid import LocalGrid
from services.planner_local.params import LocalParams
from shared.errors import NoPath
from shared.fence import distance_to_outside
from shared.planning.astar import astar
from shared.planning.rollout import AGPF, rollout
from shared.world.geometry import resample_polyline


def _no_further_in(grid: LocalGrid, start, window, danger_m: float) -> np.ndarray:
    """The cells of `window` (x0, x1, y0, y1) no nearer an occupied cell than the start cell is, none occupied.

    [decision] The way out of a danger zone the vehicle stands in: only its own cell used to be opened, so one
    more than a cell deep it had no way out and held (a mover stopped 0.46 m beside the vehicle at 3 m/s, whose
    danger zone is 0.5 m: movers seed 31 held 140 s). Opened, the cells never lead further in."""
    x0, x1, y0, y1 = window
    pad = int(math.ceil(danger_m / grid.cell_m)) + 1
    n = grid.size
    X0, X1, Y0, Y1 = max(x0 - pad, 0), min(x1 + pad, n), max(y0 - pad, 0), min(y1 + pad, n)
    dist = distance_to_outside(grid.occupied[Y0:Y1, X0:X1], grid.cell_m)
    here = dist[start[1] - Y0, start[0] - X0]
    inner = dist[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0]
    return (inner >= here) & ~grid.occupied[y0:y1, x0:x1]


class PathMaker:
    def __init__(self, params: LocalParams):
        self.params = params
        self._rp = params.rollout_params()

    def rollout(self, xy, wps, cloud, grid: LocalGrid, v_dir, d_A: float, goal) -> tuple[np.ndarray, str]:
        """local_path_length_m of AGPF rollout attracted by `wps` within d_A; a colliding end is cut off."""
        P = self.params
        rp = self._rp if d_A == self._rp.d_A else dataclasses.replace(self._rp, d_A=d_A)
        steps = int(round(P.local_path_length_m / P.delta_m))
        if math.hypot(*(xy - goal)) < P.local_path_length_m + P.d_G:
            # [decision] no velocity-aligned force on the final approach: near a single attracting
            # waypoint it would outweigh K_A * rho and circle the goal instead of stopping there
            v_dir = np.zeros(2)
        path, why = rollout(AGPF, xy, wps[-1], wps, cloud, grid.danger, grid.origin, grid.cell_m, rp, steps,
                            K_V=P.K_V, v_dir=v_dir)
        if why == "collision":
            path = path[:-1]
        return path, why

    def via_astar(self, xy, grid: LocalGrid, cloud, v_dir, target, goal) -> tuple[np.ndarray, np.ndarray, str] | None:
        """(A* waypoints, path, why) to the target, or None when A* finds no way."""
        P = self.params
        start = grid.cell_of(xy)
        end = grid.cell_of(target)
        n = grid.size
        if not (0 <= end[0] < n and 0 <= end[1] < n):
            return None
        blocked = grid.blocked.copy()
        # the vehicle may stand inside a protective zone: clear it around the start, never the obstacles
        r = int(math.ceil(P.inflate_m / grid.cell_m)) + 1
        x0, x1, y0, y1 = max(start[0] - r, 0), min(start[0] + r + 1, n), max(start[1] - r, 0), min(start[1] + r + 1, n)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        disc = (xx - start[0]) ** 2 + (yy - start[1]) ** 2 <= r * r
        window = blocked[y0:y1, x0:x1]
        window[disc & ~grid.danger[y0:y1, x0:x1]] = False
        if not grid.occupied[start[1], start[0]]:
            blocked[start[1], start[0]] = False  # inside a danger zone, A* must still find the way out
            if grid.danger[start[1], start[0]]:
                window[disc & _no_further_in(grid, start, (x0, x1, y0, y1), P.danger_m)] = False
        if blocked[end[1], end[0]]:
            return None
        try:
            cells, _, _ = astar(blocked, start, end, "euclidean")
        except NoPath:
            return None
        wps = grid.centres(cells)
        wps[0] = xy
        wps[-1] = target
        if len(wps) < 2:
            wps = np.vstack([xy, target])
        path, why = self.rollout(xy, wps, cloud, grid, v_dir, P.d_A, goal)
        if why == "collision" or len(path) < 2:
            path = resample_polyline(wps, P.delta_m)
            s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
            path = path[s <= P.local_path_length_m]
            why = "astar"
        return wps, path, why
