"""Path tracking: where the vehicle is along the global path, what lies ahead of it, and the way back (Fig. 18)."""

from __future__ import annotations

import math

import numpy as np

from services.planner_local.local_grid import LocalGrid
from services.planner_local.params import LocalParams
from shared.world.geometry import resample_polyline


class GlobalPathTracker:
    """The global path as waypoints every global_spacing_m (its last one is the goal) and a monotone progress
    index: the nearest waypoint, never behind the last one."""

    def __init__(self, params: LocalParams):
        self.params = params
        self.wps: np.ndarray | None = None
        self.s: np.ndarray | None = None  # arc length at each waypoint
        self.goal: np.ndarray | None = None
        self.progress = 0

    def set_path(self, path_xy: np.ndarray) -> None:
        path = np.asarray(path_xy, dtype=float)[:, :2]
        self.wps = resample_polyline(path, self.params.global_spacing_m)
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.wps, axis=0).T))])
        self.goal = self.wps[-1].copy()
        self.progress = 0

    def advance(self, xy: np.ndarray) -> None:
        """Move the progress index to the nearest waypoint within l_m of path ahead."""
        s0 = self.s[self.progress]
        hi = int(np.searchsorted(self.s, s0 + self.params.map_size_m, side="right"))
        window = self.wps[self.progress:hi]
        self.progress += int(np.argmin(np.hypot(*(window - xy).T)))

    def at_goal(self, xy: np.ndarray) -> bool:
        """Within goal_tol_m of the goal, with no more than d_G of path left."""
        P = self.params
        return math.hypot(*(xy - self.goal)) <= P.goal_tol_m and self.s[-1] - self.s[self.progress] <= P.d_G

    def off_path(self, xy: np.ndarray) -> bool:
        """No waypoint ahead lies within d_G (Fig. 18: return to the path)."""
        return float(np.min(np.hypot(*(self.wps[self.progress:] - xy).T))) > self.params.d_G

    def attracting(self) -> np.ndarray:
        """The waypoints that attract a plain-following rollout: from the progress index to d_G + l_m / 2 on."""
        P = self.params
        hi = int(np.searchsorted(self.s, self.s[self.progress] + P.d_G + P.map_size_m / 2))
        return self.wps[self.progress:max(hi, self.progress + 2)]

    def ahead(self, grid: LocalGrid) -> tuple[np.ndarray, np.ndarray]:
        """Waypoints ahead of the progress index (indices, points), up to where the path leaves the local map."""
        idx = np.arange(self.progress, len(self.wps))
        wps = self.wps[idx]
        half = 0.5 * grid.size * grid.cell_m
        inside = np.all(np.abs(wps - grid.center) < half - grid.cell_m, axis=1)
        if not inside.all():
            first_out = int(np.argmin(inside))
            idx, wps = idx[:first_out], wps[:first_out]
        return idx, wps

    def return_target(self, xy, grid: LocalGrid, min_ahead_m: float = 0.0) -> np.ndarray | None:
        """Fig. 18: the path point return_gain x d_N ahead of the nearest one (the first free one from there)."""
        P = self.params
        d_n = float(np.hypot(*(self.wps[self.progress] - xy)))
        s_target = self.s[self.progress] + max(P.return_gain * d_n, min_ahead_m)
        idx, wps = self.ahead(grid)
        if len(idx) == 0:
            return None
        free = ~grid.blocked_at(wps)
        beyond = free & (self.s[idx] >= s_target)
        if beyond.any():
            return wps[int(np.argmax(beyond))].copy()
        return wps[np.nonzero(free)[0][-1]].copy() if free.any() else None

    def forward(self, xy, v) -> np.ndarray:
        """The unit direction of travel: the velocity's, or towards the path ahead when hovering."""
        if math.hypot(*v[:2]) > 0.1:
            return v[:2] / math.hypot(*v[:2])
        ahead = self.wps[min(self.progress + 5, len(self.wps) - 1)] - xy
        n = math.hypot(*ahead)
        return ahead / n if n > 1e-9 else np.array([1.0, 0.0])
