"""The route on the known map plus the observed one: what planner_global replans on (issue: replanning).

`RouteMap` holds the observed cells planner_local shares (`agpf/<vid>/world/observed`, observed.py there),
inflated by the known map's protective zone like a known obstacle, and one D* Lite search (dstar_lite.py) per
goal, repaired on every change of the map and every move of the vehicle instead of redone. A plan is AGPF's
(paper section 3.1): the rollout attracted to the D* Lite waypoints, repelled by the known obstacles, its
collision check on the known and observed cells. A geofence (`set_fence`: the cells it does not allow) is a
boundary like an obstacle: its cells are never entered and its protective zone reaches as an observed one's.
"""

from __future__ import annotations

import math

import numpy as np

from shared.errors import NoPath
from shared.fence import Fence, distance_to_outside
from shared.planning.astar import astar
from shared.planning.dstar_lite import DStarLite
from shared.planning.planners import KnownMap, Result, clearing_disc, search_mask, step_budget
from shared.planning.rollout import AGPF, rollout


class RouteMap:
    def __init__(self, known: KnownMap, engine: str = "dstar", margin_m: float = 0.3):
        if engine not in ("dstar", "astar"):
            raise ValueError(f"engine must be dstar or astar, got {engine!r}")
        self.known, self.engine = known, engine
        g = known.grid
        self.on = np.zeros(g.shape, dtype=bool)  # observed obstacle cells
        self._cover = np.zeros(g.shape, dtype=np.uint16)  # observed cells whose protective zone covers each cell
        # a cell's centre within inflate_m + margin_m of the observed cell's square
        # [decision] the margin: a route planned at the known zone's 0.5 m passed an observed wall just inside
        # planner_local's own zone (speed-scaled, measured from its returns), which then found the route blocked,
        # held, asked again and got the same route (blocked suite, seed 58, for 130 s)
        self.reach_m = g.inflate_m + margin_m + g.cell_m  # how far an observed cell's zone reaches
        r = self.reach_m / g.cell_m
        n = int(math.ceil(r))
        yy, xx = np.mgrid[-n:n + 1, -n:n + 1]
        self._disc = (xx * xx + yy * yy < r * r).astype(np.uint16)
        self._n = n
        self._goal = None  # (goal cell, its base mask, its D* Lite, its zone: cells an observed zone leaves free)
        self.fence_out = np.zeros(g.shape, dtype=bool)  # cells the geofence does not allow
        self._fence_zone = np.zeros(g.shape, dtype=bool)  # ... and those within reach_m of one
        self.expanded = 0  # by the last plan's search

    @property
    def count(self) -> int:
        return int(self.on.sum())

    def apply(self, added, removed, full: bool = False) -> int:
        """Observed cells on (`added`) and off (`removed`); `full`: `added` is the whole map. Returns how many
        cells changed."""
        g = self.known.grid
        ny, nx = g.shape
        added = np.asarray(added, dtype=np.int64).reshape(-1, 2)
        removed = np.asarray(removed, dtype=np.int64).reshape(-1, 2)
        if full:
            want = np.zeros(g.shape, dtype=bool)
            ok = (added[:, 0] >= 0) & (added[:, 0] < nx) & (added[:, 1] >= 0) & (added[:, 1] < ny)
            want[added[ok, 1], added[ok, 0]] = True
            iy, ix = np.nonzero(want & ~self.on)
            added = np.column_stack([ix, iy])
            iy, ix = np.nonzero(self.on & ~want)
            removed = np.column_stack([ix, iy])
        touched = []
        for cells, value in ((added, True), (removed, False)):
            for ix, iy in cells:
                if not (0 <= ix < nx and 0 <= iy < ny) or self.on[iy, ix] == value:
                    continue
                self.on[iy, ix] = value
                n = self._n
                x0, x1, y0, y1 = max(ix - n, 0), min(ix + n + 1, nx), max(iy - n, 0), min(iy + n + 1, ny)
                disc = self._disc[y0 - iy + n:y1 - iy + n, x0 - ix + n:x1 - ix + n]
                if value:
                    self._cover[y0:y1, x0:x1] += disc
                else:
                    self._cover[y0:y1, x0:x1] -= disc
                touched.append((x0, x1, y0, y1))
        if touched and self._goal is not None:
            self._repair(touched)
        return len(touched)

    def set_fence(self, fence: Fence) -> bool:
        """The geofence as a boundary; returns whether the cells it leaves out changed (the search starts over)."""
        g = self.known.grid
        out = fence.outside_cells(g.origin, g.cell_m, g.shape)
        if np.array_equal(out, self.fence_out):
            return False
        self.fence_out = out
        self._fence_zone = distance_to_outside(out, g.cell_m) <= self.reach_m
        self._goal = None
        return True

    def _mask_window(self, x0, x1, y0, y1) -> np.ndarray:
        _, base, _, zone = self._goal
        w = np.s_[y0:y1, x0:x1]
        return base[w] | ((self._cover[w] > 0) & ~(zone[w] & ~self.on[w])) | \
            (self._fence_zone[w] & ~(zone[w] & ~self.fence_out[w]))

    def _repair(self, windows) -> None:
        """The goal's D* Lite told of the cells whose blocked value the change may have changed."""
        search = self._goal[2]
        if search is None:
            return
        for x0, x1, y0, y1 in windows:
            mask = self._mask_window(x0, x1, y0, y1)
            yy, xx = np.mgrid[y0:y1, x0:x1]
            search.set_blocked(np.column_stack([xx.ravel(), yy.ravel()]), mask.ravel())

    def blocked(self) -> np.ndarray:
        """The grid the search sees for the current goal: the known and observed protective zones, both cleared
        round the goal as A* clears them (planners.search_mask), never an obstacle's own cells."""
        ny, nx = self.known.grid.shape
        return self._mask_window(0, nx, 0, ny)

    def occupied(self) -> np.ndarray:
        return self.known.grid.occupied | self.on | self.fence_out

    def crosses(self, path_xy: np.ndarray, from_xy=None, skip_m: float = 0.0) -> bool:
        """Whether an observed obstacle's protective zone covers the path (ahead of the point nearest `from_xy`,
        beyond skip_m of it)."""
        if not self.on.any() or len(path_xy) == 0:
            return False
        pts = np.asarray(path_xy, dtype=float)
        if from_xy is not None:
            d = np.hypot(*(pts - np.asarray(from_xy, dtype=float)[:2]).T)
            k = int(np.argmin(d))
            pts = pts[k:]
            pts = pts[np.hypot(*(pts - pts[0]).T) > skip_m]
        g = self.known.grid
        cells = np.floor((pts - g.origin) / g.cell_m).astype(np.int64)
        ny, nx = g.shape
        ok = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        cells = cells[ok]
        return bool((self._cover[cells[:, 1], cells[:, 0]] > 0).any())

    def _for_goal(self, goal_xy) -> tuple:
        g = self.known.grid
        cell = g.cell_of(goal_xy)
        if self._goal is None or self._goal[0] != cell:
            base = search_mask(self.known, [cell])
            zone = np.zeros(g.shape, dtype=bool)
            ny, nx = g.shape
            window, disc = clearing_disc(g, min(max(cell[0], 0), nx - 1), min(max(cell[1], 0), ny - 1))
            zone[window] = disc
            self._goal = (cell, base, None, zone)
        return self._goal

    def _start_cell(self, blocked: np.ndarray, start_xy) -> tuple[int, int]:
        """The start's cell, or the nearest free one within the protective zone's reach when the vehicle stands
        in a zone (as A* clears the zone round its start, planners.search_mask)."""
        g = self.known.grid
        ix, iy = g.cell_of(start_xy)
        ny, nx = g.shape
        ix, iy = min(max(ix, 0), nx - 1), min(max(iy, 0), ny - 1)
        if not blocked[iy, ix]:
            return ix, iy
        n = int(math.ceil(g.inflate_m / g.cell_m)) + 2
        x0, x1, y0, y1 = max(ix - n, 0), min(ix + n + 1, nx), max(iy - n, 0), min(iy + n + 1, ny)
        yy, xx = np.nonzero(~blocked[y0:y1, x0:x1])
        if len(xx) == 0:
            raise NoPath(f"the vehicle at ({start_xy[0]:.2f}, {start_xy[1]:.2f}) stands in blocked space")
        k = int(np.argmin((xx + x0 - ix) ** 2 + (yy + y0 - iy) ** 2))
        return int(xx[k] + x0), int(yy[k] + y0)

    def route(self, start_xy, goal_xy) -> np.ndarray:
        """Waypoints from start to goal on the known and observed map (D* Lite, or A* from scratch). Raises
        NoPath."""
        g = self.known.grid
        start_xy, goal_xy = np.asarray(start_xy, dtype=float)[:2], np.asarray(goal_xy, dtype=float)[:2]
        goal_cell, base, search, zone = self._for_goal(goal_xy)
        gx, gy = goal_cell
        if self.on[gy, gx]:
            raise NoPath("the goal lies in an observed obstacle")
        if self.fence_out[gy, gx]:
            raise NoPath("the goal lies outside the geofence")
        blocked = self.blocked()
        s = self._start_cell(blocked, start_xy)
        if self.engine == "astar":
            cells, _, self.expanded = astar(blocked, s, goal_cell, self.known.params.heuristic)
        else:
            if search is None:
                search = DStarLite(blocked, goal_cell, self.known.params.heuristic)
                self._goal = (goal_cell, base, search, zone)
            cells, _, self.expanded = search.plan(s)
        wps = g.centres(cells)
        wps[-1] = goal_xy
        if g.cell_of(start_xy) == tuple(cells[0]):
            wps[0] = start_xy
        else:  # the search began at the nearest free cell: the vehicle's position before it
            wps = np.vstack([start_xy, wps])
        return wps if len(wps) > 1 else np.vstack([start_xy, goal_xy])

    def plan(self, start_xy, goal_xy) -> Result:
        """AGPF along the route (paper section 3.1); success=False with reason no_path when there is none."""
        start_xy, goal_xy = np.asarray(start_xy, dtype=float)[:2], np.asarray(goal_xy, dtype=float)[:2]
        try:
            wps = self.route(start_xy, goal_xy)
        except NoPath:
            return Result("agpf", False, "no_path", start_xy[None, :].copy())
        P, g = self.known.params, self.known.grid
        length = float(np.hypot(*np.diff(wps, axis=0).T).sum())
        path, reason = rollout(AGPF, start_xy, goal_xy, wps, self.known.cloud, self.occupied(), g.origin, g.cell_m, P,
                               step_budget(P, length))
        if reason == "collision":
            # [decision] observed obstacles do not repel (the cloud is the known map's), so the rollout may cut a
            # corner into one: the route itself is collision-free by its protective zones, and is flown instead
            return Result("agpf", True, "route (the rollout met an observed obstacle)", wps, wps, self.expanded)
        return Result("agpf", reason == "reached", reason, path, wps, self.expanded)
