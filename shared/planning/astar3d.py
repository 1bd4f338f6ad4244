"""A* on a 26-connected voxel grid (the 3-D global search; docs/algorithm.md §1.4), compiled with numba.

A move steps one voxel along any of x, y, z at once: its cost is its length (1, sqrt 2 or sqrt 3 voxels) plus
`climb_cost` per voxel of height changed (climbing and descending cost more than level flight; 0: pure
length). A move may not cut a blocked edge or corner: every voxel of the unit cube it spans must be free. The
heuristic is the exact free-space cost of the 26-connected grid, a + (sqrt 2 - 1) b + (sqrt 3 - sqrt 2) c for the
sorted |steps| a >= b >= c, plus climb_cost |dz|: admissible and consistent (each term bounds its own part of
the step cost), so the path is optimal. Ties in f go to the node nearer the goal.

The workspace (flat arrays with a one-voxel border, a generation stamp for what this search wrote) is that of
the 2-D search (astar.py), in 3-D: one search of 400 x 400 x 120 voxels holds ~420 MB.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared.errors import NoPath
from shared.planning.astar import _grown, _pop, _push, _sift_up

SQRT2, SQRT3 = math.sqrt(2.0), math.sqrt(3.0)
_TIE = 1e-9


def _moves() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 26 moves (dx, dy, dz), their lengths, and for each the other corners of the cube it spans (up to 6,
    padded with the move itself)."""
    moves = [(dx, dy, dz) for dz in (-1, 0, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dx, dy, dz) != (0, 0, 0)]
    corners = np.zeros((26, 6, 3), np.int64)
    for k, m in enumerate(moves):
        axes = [i for i in range(3) if m[i]]
        sub = []
        for mask in range(1, 2 ** len(axes) - 1):  # proper, non-empty subsets of the move's axes
            c = [0, 0, 0]
            for j, axis in enumerate(axes):
                if mask >> j & 1:
                    c[axis] = m[axis]
            sub.append(c)
        sub += [list(m)] * (6 - len(sub))
        corners[k] = sub
    arr = np.array(moves, np.int64)
    return arr, np.sqrt(np.abs(arr).sum(axis=1)).astype(np.float64), corners


MOVES, LENGTHS, CORNERS = _moves()


@njit(cache=True, inline="always")
def _h(x, y, z, gx, gy, gz, climb):
    a, b, c = abs(x - gx), abs(y - gy), abs(z - gz)
    dz = c
    if a < b:
        a, b = b, a
    if b < c:
        b, c = c, b
    if a < b:
        a, b = b, a
    return a + (SQRT2 - 1.0) * b + (SQRT3 - SQRT2) * c + climb * dz


@njit(cache=True)
def _search(blocked, allowed, start, goal, climb, moves, lengths, corners, state, g, parent, mark, pos, gen, keys,
            nodes):
    """A* over `blocked[iz, iy, ix] == False` (the workspace as astar._search's, flat with a border), within
    `allowed` (a grid at twice the voxel: a voxel is searched when its coarse voxel is allowed; of shape
    (0, 0, 0): everywhere). Returns (voxels (N, 3) of (ix, iy, iz), cost, expanded, the heap arrays)."""
    nz, ny, nx = blocked.shape
    wx, wy = nx + 2, ny + 2
    plane = wx * wy
    corridor = allowed.shape[0] > 0
    for z in range(nz):
        for y in range(ny):
            row = (z + 1) * plane + (y + 1) * wx + 1
            if corridor:
                for x in range(nx):
                    state[row + x] = 0 if blocked[z, y, x] or not allowed[z >> 1, y >> 1, x >> 1] else 1
            else:
                for x in range(nx):
                    state[row + x] = 0 if blocked[z, y, x] else 1
    offsets = moves[:, 0] + moves[:, 1] * wx + moves[:, 2] * plane
    corner_off = corners[:, :, 0] + corners[:, :, 1] * wx + corners[:, :, 2] * plane
    climbs = np.abs(moves[:, 2]) * climb
    s = (start[2] + 1) * plane + (start[1] + 1) * wx + start[0] + 1
    t = (goal[2] + 1) * plane + (goal[1] + 1) * wx + goal[0] + 1
    gx, gy, gz = goal[0] + 1, goal[1] + 1, goal[2] + 1
    opened, done = 2 * gen, 2 * gen + 1
    g[s] = 0.0
    mark[s] = opened
    parent[s] = -1
    keys[0] = 0.0
    nodes[0] = s
    pos[s] = 0
    size = 1
    expanded = 0
    while size > 0:
        node, size = _pop(keys, nodes, pos, size)
        mark[node] = done
        expanded += 1
        if node == t:
            break
        g_node = g[node]
        for k in range(26):
            nb = node + offsets[k]
            m = mark[nb]
            if state[nb] == 0 or m == done:
                continue
            cut = False
            for j in range(6):
                if state[node + corner_off[k, j]] == 0:
                    cut = True
                    break
            if cut:
                continue
            cand = g_node + lengths[k] + climbs[k]
            if m != opened or cand < g[nb]:
                z = nb // plane
                y = (nb - z * plane) // wx
                x = nb - z * plane - y * wx
                key = cand + _h(x, y, z, gx, gy, gz, climb) * (1.0 + _TIE)
                g[nb] = cand
                parent[nb] = node
                if m != opened:
                    mark[nb] = opened
                    if size == keys.shape[0]:
                        keys, nodes = _grown(keys, nodes)
                    size = _push(keys, nodes, pos, size, key, nb)
                else:  # open already: up the heap from where it is
                    i = pos[nb]
                    keys[i] = key
                    _sift_up(keys, nodes, pos, i)
    if mark[t] != done:
        return np.empty((0, 3), np.int64), np.inf, expanded, keys, nodes
    count = 1
    node = t
    while node != s:
        node = parent[node]
        count += 1
    out = np.empty((count, 3), np.int64)
    node = t
    for i in range(count - 1, -1, -1):
        z = node // plane
        y = (node - z * plane) // wx
        out[i, 0] = node - z * plane - y * wx - 1
        out[i, 1] = y - 1
        out[i, 2] = z - 1
        node = parent[node]
    return out, g[t], expanded, keys, nodes


class Workspace3d:
    """The search arrays of one voxel-grid shape (kept between searches: filling them is most of a small one)."""

    def __init__(self):
        self.shape: tuple = ()
        self.gen = 0

    def get(self, shape: tuple[int, int, int]) -> "Workspace3d":
        if self.shape != shape or self.gen >= 2**30 - 2:
            n = (shape[0] + 2) * (shape[1] + 2) * (shape[2] + 2)
            self.shape = shape
            self.state = np.zeros(n, np.uint8)
            self.g = np.empty(n)
            self.parent = np.empty(n, np.int32)
            self.mark = np.zeros(n, np.int32)
            self.pos = np.empty(n, np.int32)
            self.keys, self.nodes = np.empty(1 << 16), np.empty(1 << 16, np.int32)
            self.gen = 0
        self.gen += 1
        return self

    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.state, self.g, self.parent, self.mark, self.pos, self.keys, self.nodes))


_WORKSPACE = Workspace3d()


_EVERYWHERE = np.zeros((0, 0, 0), dtype=np.bool_)


def astar3d(blocked: np.ndarray, start, goal, climb_cost: float = 0.0,
            workspace: Workspace3d | None = None, allowed: np.ndarray | None = None) -> tuple[np.ndarray, float, int]:
    """Optimal 26-connected path over `blocked[iz, iy, ix] == False` from voxel start (ix, iy, iz) to goal
    (within `allowed`: a grid at twice the voxel, corridor_astar3d's); returns (voxels (N, 3) of (ix, iy, iz),
    cost in voxels, expansions). Raises NoPath."""
    if not climb_cost >= 0:
        raise ValueError(f"climb_cost must be >= 0, got {climb_cost}")
    blocked = np.ascontiguousarray(blocked, dtype=np.bool_)
    for name, v in (("start", start), ("goal", goal)):
        if not all(0 <= int(v[i]) < blocked.shape[2 - i] for i in range(3)):
            raise NoPath(f"the {name} voxel {tuple(int(c) for c in v)} is outside the grid")
        if blocked[int(v[2]), int(v[1]), int(v[0])]:
            raise NoPath(f"the {name} voxel {tuple(int(c) for c in v)} is blocked")
    w = (workspace or _WORKSPACE).get(blocked.shape)
    allowed = _EVERYWHERE if allowed is None else np.ascontiguousarray(allowed, dtype=np.bool_)
    cells, cost, expanded, w.keys, w.nodes = _search(
        blocked, allowed, np.asarray(start, np.int64), np.asarray(goal, np.int64), float(climb_cost), MOVES,
        LENGTHS, CORNERS, w.state, w.g, w.parent, w.mark, w.pos, w.gen, w.keys, w.nodes)
    if len(cells) == 0:
        raise NoPath(f"no path from voxel {tuple(start)} to voxel {tuple(goal)} ({expanded} voxels searched)")
    return cells, float(cost), int(expanded)


def coarse_blocked(blocked: np.ndarray) -> np.ndarray:
    """The grid at twice the voxel: a coarse voxel is blocked when any of its 2 x 2 x 2 is (odd sides padded
    blocked-free)."""
    nz, ny, nx = blocked.shape
    out = np.zeros(((nz + 1) // 2, (ny + 1) // 2, (nx + 1) // 2), dtype=bool)
    for dz in (0, 1):  # eight strided views ORed in place: a tenth of the time of a reshape and any()
        for dy in (0, 1):
            for dx in (0, 1):
                part = blocked[dz::2, dy::2, dx::2]
                out[:part.shape[0], :part.shape[1], :part.shape[2]] |= part
    return out


def corridor_astar3d(blocked: np.ndarray, start, goal, climb_cost: float = 0.0, radius: int = 3,
                     workspace: Workspace3d | None = None,
                     coarse_workspace: Workspace3d | None = None) -> tuple[np.ndarray, float, int]:
    """A* on a large grid, guided: first at twice the voxel (`coarse_blocked`), then at full resolution within
    `radius` coarse voxels of that path; from scratch on the whole grid when either finds nothing (the coarse
    grid closes passages one voxel wide). Not optimal: the best path within the corridor (bench 3d measures the
    difference). Returns astar3d's (voxels, cost, expanded: of both searches)."""
    coarse = coarse_blocked(blocked)
    cs = tuple(int(v) // 2 for v in start)
    cg = tuple(int(v) // 2 for v in goal)
    coarse[cs[2], cs[1], cs[0]] = coarse[cg[2], cg[1], cg[0]] = False  # where the fine start and goal are free
    try:
        guide, _, n_coarse = astar3d(coarse, cs, cg, climb_cost, coarse_workspace or Workspace3d())
    except NoPath:
        return astar3d(blocked, start, goal, climb_cost, workspace)
    allowed = np.zeros(coarse.shape, dtype=bool)
    for x, y, z in guide:
        allowed[max(z - radius, 0):z + radius + 1, max(y - radius, 0):y + radius + 1,
                max(x - radius, 0):x + radius + 1] = True
    try:
        cells, cost, n_fine = astar3d(blocked, start, goal, climb_cost, workspace, allowed)
    except NoPath:
        return astar3d(blocked, start, goal, climb_cost, workspace)
    return cells, cost, n_coarse + n_fine
