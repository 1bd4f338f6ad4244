"""Static avoidance (Scenario 2): the unknown obstacles on the global path ahead and the local target behind
them by Fig. 12's cases, latched so that it never moves back along the path while the avoidance lasts."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_dilation, label

from services.planner_local.local_grid import LocalGrid
from services.planner_local.params import Case, LocalParams
from services.planner_local.tracking import GlobalPathTracker

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class Blocking:
    """An unknown obstacle (a connected blob of returns) whose protective zone covers waypoints ahead."""

    first: int  # the first and last global-waypoint index it covers
    last: int
    edge: bool  # it reaches the observed disc's edge (Case 2)
    dist: float  # from the vehicle to its nearest return


class StaticAvoidance:
    def __init__(self, params: LocalParams, path: GlobalPathTracker):
        self.params = params
        self.path = path
        self._latched = -1  # global-waypoint index of the target, kept while the avoidance lasts

    def reset(self) -> None:
        self._latched = -1

    def blocking(self, xy, grid: LocalGrid, pts: np.ndarray) -> list[Blocking]:
        """The unknown obstacles on the path ahead; none ends the latch."""
        out = self._blocking(xy, grid, pts)
        if not out:
            self._latched = -1
        return out

    def _blocking(self, xy, grid: LocalGrid, pts: np.ndarray) -> list[Blocking]:
        if len(pts) == 0:
            return []
        idx, wps = self.path.ahead(grid)
        if len(idx) == 0:
            return []
        n = grid.size
        cells = np.floor((pts - grid.origin) / grid.cell_m).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < n), axis=1)
        pts, cells = pts[inside], cells[inside]
        mask = np.zeros((n, n), dtype=bool)
        mask[cells[:, 1], cells[:, 0]] = True
        blobs, count = label(binary_dilation(mask, _EIGHT), _EIGHT)
        labels = blobs[cells[:, 1], cells[:, 0]]
        reach = self.params.inflate_m + 0.5 * grid.cell_m
        edge = self.params.lidar_range_m - self.params.edge_margin_m
        out = []
        for lab in range(1, count + 1):
            blob = pts[labels == lab]
            if len(blob) == 0:
                continue
            d = np.min(np.hypot(wps[:, None, 0] - blob[None, :, 0], wps[:, None, 1] - blob[None, :, 1]), axis=1)
            on = d <= reach
            if on.any():
                r = np.hypot(*(blob - xy).T)
                out.append(Blocking(int(idx[on][0]), int(idx[on][-1]), bool(r.max() >= edge), float(r.min())))
        return out

    def target(self, xy, grid: LocalGrid, blocking: list[Blocking]) -> tuple[np.ndarray | None, Case]:
        """Fig. 12 with the latch.

        [decision] An obstacle seen once may hide behind another in the next scan; without the latch the
        target would jump between the two and the vehicle dither between them.
        """
        target, case, index = self._fig12(xy, grid, blocking)
        latched = self._latched
        if latched > self.path.progress and (index is None or latched > index):
            w = self.path.wps[latched]
            if grid.inside(w) and not grid.is_blocked(w):
                return w.copy(), case
        self._latched = -1 if index is None else index
        return target, case

    def _fig12(self, xy, grid: LocalGrid, blocking: list[Blocking]) -> tuple[np.ndarray | None, Case, int | None]:
        """Behind the (farthest) blocking obstacle; in the unobserved ring when it meets the disc's edge."""
        P = self.params
        last = max(b.last for b in blocking)
        touches_edge = any(b.edge for b in blocking)
        idx, wps = self.path.ahead(grid)
        after = idx > last
        past = self.path.s[idx] - self.path.s[last] >= P.behind_margin_m
        dist = np.hypot(*(wps - xy).T)
        free = ~grid.blocked_at(wps)
        several = len(blocking) > 1
        if not touches_edge:
            ok = after & past & free & (dist <= P.lidar_range_m)
            if ok.any():
                k = int(np.argmax(ok))
                return wps[k].copy(), (Case.SEVERAL if several else Case.BEHIND), int(idx[k])
        ring = after & free & (dist > P.lidar_range_m)
        if ring.any():
            k = int(np.argmax(ring))
            return wps[k].copy(), (Case.SEVERAL if several else Case.EDGE), int(idx[k])
        ok = after & past & free
        if ok.any():
            k = int(np.argmax(ok))
            return wps[k].copy(), (Case.SEVERAL if several else Case.BEHIND), int(idx[k])
        return None, Case.NONE, None
