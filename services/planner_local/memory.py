"""Perception memory: which returns are unknown obstacles, and the unknown static ones seen lately.

[decision] The grid of one scan forgets what the next one cannot see (an obstacle hidden behind another, a
side seen only from one angle); A* then flips between routes and the vehicle dithers. Unknown static
returns are remembered for memory_s on the known map's grid; those of a moving obstacle, or of one perception
found where a beam saw free space, are not; and a remembered cell a beam has passed through since is forgotten.
"""

from __future__ import annotations

import math

import numpy as np

from services.planner_local.local_grid import KnownLayers
from services.planner_local.params import LocalParams


class ObstacleMemory:
    def __init__(self, known: KnownLayers, params: LocalParams):
        self.known = known
        self.params = params
        self._expiry = np.full(known.grid.shape, -np.inf, dtype=np.float64)  # per cell: remembered until

    def unknown_mask(self, hits: np.ndarray) -> np.ndarray:
        """Returns not explained by a known obstacle (farther than known_margin_m from every known cell)."""
        if len(hits) == 0:
            return np.zeros(0, dtype=bool)
        return self.known.distance_at(hits, outside=np.inf) > self.params.known_margin_m

    def remember(self, t_s: float, xy, static_hits: np.ndarray, free_space=None) -> np.ndarray:
        """Keep this scan's unknown static returns; the cell centres of those seen within memory_s but not now,
        less those a beam has passed through since (`free_space`, perception.FreeSpace)."""
        P = self.params
        g = self.known.grid
        if P.memory_s <= 0:
            return np.zeros((0, 2))
        ny, nx = g.shape
        half = int(math.ceil(0.5 * P.map_size_m / g.cell_m))
        cx, cy = g.cell_of(xy)
        x0, x1, y0, y1 = max(cx - half, 0), min(cx + half + 1, nx), max(cy - half, 0), min(cy + half + 1, ny)
        iy, ix = np.nonzero(self._expiry[y0:y1, x0:x1] >= t_s)
        old = np.column_stack([ix + x0, iy + y0])
        if free_space is not None and len(old):
            gone = free_space.seen_after(old, self._expiry[old[:, 1], old[:, 0]] - P.memory_s)
            self._expiry[old[gone, 1], old[gone, 0]] = -np.inf
            old = old[~gone]
        cells = np.floor((static_hits - g.origin) / g.cell_m).astype(np.int64)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        cells = cells[inside]
        if len(old) and len(cells):
            now = np.zeros(self._expiry.shape, dtype=bool)
            now[cells[:, 1], cells[:, 0]] = True
            old = old[~now[old[:, 1], old[:, 0]]]
        self._expiry[cells[:, 1], cells[:, 0]] = t_s + P.memory_s
        return g.centres(old) if len(old) else np.zeros((0, 2))


def off_moving_tracks(points: np.ndarray, tracks, P: LocalParams) -> np.ndarray:
    """Which points are not on a moving track (farther than its radius + track_exclusion_m from it)."""
    keep = np.ones(len(points), dtype=bool)
    for tr in tracks:
        if math.hypot(*tr.velocity) >= P.dyn_min_speed_mps:
            away = np.hypot(*(points - np.asarray(tr.position, dtype=float)[:2]).T)
            keep &= away > tr.radius_m + P.track_exclusion_m
    return keep
