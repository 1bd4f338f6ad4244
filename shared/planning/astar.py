"""A* on an 8-connected grid (docs/algorithm.md §1.1), compiled with numba.

Step cost 1 or sqrt(2) cells; diagonal moves may not cut a blocked corner.
The heuristic is `octile` (default: the exact free-space distance of the
8-connected grid, so the search expands far fewer nodes) or `euclidean`
(the paper's); both are admissible and consistent, so the path is optimal
either way. Ties in f go to the node nearer the goal.

Numba, not pure Python: a heapq A* costs ~180 ms on a 1000 x 1000 grid, this
compiled one ~40 ms; `cache=True` keeps the ~3 s compile out of every later
process. (Jump point search was tried: fewer heap operations, but its row scans
made it slower on these maps.)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared.errors import NoPath

SQRT2 = math.sqrt(2.0)
HEURISTICS = ("octile", "euclidean")
_TIE = 1e-9  # f + _TIE * h: prefers deeper nodes, far below any real difference of path costs


@njit(cache=True, inline="always")
def _h(ix, iy, gx, gy, octile):
    dx = abs(ix - gx)
    dy = abs(iy - gy)
    if octile:
        return max(dx, dy) + (SQRT2 - 1.0) * min(dx, dy)
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True, inline="always")
def _sift_up(keys, nodes, pos, i):
    """4-ary heap: move entry i up to its place, keeping pos[node] = its index."""
    k = keys[i]
    n = nodes[i]
    while i > 0:
        parent = (i - 1) >> 2
        if keys[parent] <= k:
            break
        keys[i] = keys[parent]
        nodes[i] = nodes[parent]
        pos[nodes[i]] = i
        i = parent
    keys[i] = k
    nodes[i] = n
    pos[n] = i


@njit(cache=True, inline="always")
def _sift_down(keys, nodes, pos, size):
    """4-ary heap: move the root down to its place."""
    k = keys[0]
    n = nodes[0]
    i = 0
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        best = c
        bk = keys[c]
        for j in range(c + 1, min(c + 4, size)):
            if keys[j] < bk:
                bk = keys[j]
                best = j
        if bk >= k:
            break
        keys[i] = bk
        nodes[i] = nodes[best]
        pos[nodes[i]] = i
        i = best
    keys[i] = k
    nodes[i] = n
    pos[n] = i


@njit(cache=True, inline="always")
def _pop(keys, nodes, pos, size):
    """The 4-ary heap's root node, and the heap's new size."""
    node = nodes[0]
    size -= 1
    if size > 0:
        keys[0] = keys[size]
        nodes[0] = nodes[size]
        _sift_down(keys, nodes, pos, size)
    return node, size


@njit(cache=True, inline="always")
def _push(keys, nodes, pos, size, key, node):
    """Node into the heap at key (the caller has room for it: `_grown`); returns the heap's new size."""
    keys[size] = key
    nodes[size] = node
    _sift_up(keys, nodes, pos, size)
    return size + 1


@njit(cache=True)
def _grown(keys, nodes):
    """The heap's arrays, twice as long."""
    size = keys.shape[0]
    keys2 = np.empty(2 * size)
    nodes2 = np.empty(2 * size, nodes.dtype)
    keys2[:size] = keys
    nodes2[:size] = nodes
    return keys2, nodes2


@njit(cache=True)
def _search(blocked, sx, sy, gx, gy, octile, state, g, parent, mark, pos, gen, keys, nodes):
    """A* over `blocked[iy, ix] == False` in the caller's workspace (all flat, with a one-cell border):
    `state` (1 open, 0 blocked; the border stays 0), `mark` (2 gen: `g` and `parent` valid, the node open;
    2 gen + 1: closed; anything else: not reached in this search), the open list a 4-ary heap (`keys`,
    `nodes`) with each open node's index in `pos`.
    Returns (cells (N, 2) of (ix, iy), cost in cells, expanded, the heap arrays, grown if they had to be); an
    empty path when the goal cannot be reached.

    [decision] The workspace outlives the call, and a generation stamp says what this search wrote: filling g
    and parent for 1000 x 1000 cells took 6 ms of every search (pyastar2d's whole search takes 9). A node
    found cheaper while open moves up the heap (decrease-key) instead of entering it again: half the heap's
    work, which was most of the time; 4 children a node halve its depth; one mark array for open and closed.
    35 ms -> 14 ms on 1000 x 1000."""
    ny, nx = blocked.shape
    width = nx + 2
    for y in range(ny):
        row = (y + 1) * width + 1
        for x in range(nx):
            state[row + x] = 0 if blocked[y, x] else 1
    start = (sy + 1) * width + sx + 1
    goal = (gy + 1) * width + gx + 1
    opened, done = 2 * gen, 2 * gen + 1
    g[start] = 0.0
    mark[start] = opened
    parent[start] = -1
    keys[0] = 0.0
    nodes[0] = start
    pos[start] = 0
    size = 1
    expanded = 0
    offsets = np.array([1, -1, width, -width, width + 1, -width + 1, width - 1, -width - 1])
    x_part = np.array([0, 0, 0, 0, 1, 1, -1, -1])  # the x step of each diagonal move
    gxb, gyb = gx + 1, gy + 1
    while size > 0:  # (the heap's pop and push written out here: as _pop and _push, 2-D searches took 7 % longer)
        node = nodes[0]
        size -= 1
        if size > 0:
            keys[0] = keys[size]
            nodes[0] = nodes[size]
            _sift_down(keys, nodes, pos, size)
        mark[node] = done
        expanded += 1
        if node == goal:
            break
        g_node = g[node]
        for k in range(8):
            nb = node + offsets[k]
            m = mark[nb]
            if state[nb] == 0 or m == done:
                continue
            if k >= 4:  # diagonal: both orthogonal neighbours must be free (no corner cutting)
                if state[node + x_part[k]] == 0 or state[nb - x_part[k]] == 0:
                    continue
                cand = g_node + SQRT2
            else:
                cand = g_node + 1.0
            if m != opened:
                g[nb] = cand
                mark[nb] = opened
                parent[nb] = node
                y = nb // width
                if size == keys.shape[0]:
                    keys, nodes = _grown(keys, nodes)
                keys[size] = cand + _h(nb - y * width, y, gxb, gyb, octile) * (1.0 + _TIE)
                nodes[size] = nb
                _sift_up(keys, nodes, pos, size)
                size += 1
            elif cand < g[nb]:  # open already: up the heap from where it is
                y = nb // width
                g[nb] = cand
                parent[nb] = node
                i = pos[nb]
                keys[i] = cand + _h(nb - y * width, y, gxb, gyb, octile) * (1.0 + _TIE)
                _sift_up(keys, nodes, pos, i)
    if mark[goal] != done:
        return np.empty((0, 2), np.int64), np.inf, expanded, keys, nodes
    count = 1
    node = goal
    while node != start:
        node = parent[node]
        count += 1
    cells = np.empty((count, 2), np.int64)
    node = goal
    for i in range(count - 1, -1, -1):
        y = node // width
        cells[i, 0] = node - y * width - 1
        cells[i, 1] = y - 1
        node = parent[node]
    return cells, g[goal], expanded, keys, nodes


class _Workspace:
    """The search arrays of one grid shape and their generation counter; one search uses one at a time."""

    def __init__(self):
        self.shape: tuple = ()
        self.gen = 0

    def get(self, shape: tuple[int, int]) -> "_Workspace":
        if self.shape != shape or self.gen >= 2**30 - 2:
            n = (shape[0] + 2) * (shape[1] + 2)
            self.shape = shape
            self.state = np.zeros(n, np.uint8)
            self.g = np.empty(n)
            self.parent = np.empty(n, np.int32)
            self.mark = np.zeros(n, np.int32)
            self.pos = np.empty(n, np.int32)
            self.keys, self.nodes = np.empty(1 << 14), np.empty(1 << 14, np.int32)
            self.gen = 0
        self.gen += 1
        return self


_FREE: dict[tuple, list[_Workspace]] = {}  # idle workspaces by grid shape: a search takes one (or makes one) and
#                                            gives it back; dict.setdefault, list.pop and append are atomic, so
#                                            searches in two threads never share one


def astar_cells(blocked, sx, sy, gx, gy, octile):
    """Optimal 8-connected path from (sx, sy) to (gx, gy) over `blocked[iy, ix] == False`.

    Returns (cells (N, 2) int64 of (ix, iy) from start to goal, cost in cells, expanded node count); an empty
    path when the goal cannot be reached.
    """
    free = _FREE.setdefault(blocked.shape, [])
    try:
        w = free.pop()
    except IndexError:
        w = _Workspace()
    try:
        w.get(blocked.shape)
        cells, cost, expanded, w.keys, w.nodes = _search(blocked, sx, sy, gx, gy, octile, w.state, w.g, w.parent,
                                                         w.mark, w.pos, w.gen, w.keys, w.nodes)
    finally:
        free.append(w)
    return cells, cost, expanded


def astar(blocked: np.ndarray, start_cell: tuple[int, int], goal_cell: tuple[int, int],
          heuristic: str = "octile") -> tuple[np.ndarray, float, int]:
    """A* over a boolean grid; returns (cells, cost in cells, expansions). Raises NoPath."""
    if heuristic not in HEURISTICS:
        raise ValueError(f"heuristic must be one of {HEURISTICS}")
    cells, cost, expanded = astar_cells(np.ascontiguousarray(blocked, dtype=np.bool_),
                                        int(start_cell[0]), int(start_cell[1]),
                                        int(goal_cell[0]), int(goal_cell[1]), heuristic == "octile")
    if len(cells) == 0:
        raise NoPath(f"no path from cell {tuple(start_cell)} to cell {tuple(goal_cell)} ({expanded} cells searched)")
    return cells, float(cost), int(expanded)
