"""A 3-D occupancy map in voxels (docs/algorithm.md §3.1): log-odds from point clouds, free space by 3-D ray
traversal, known obstacles at any height. Pure, clock-free.

Storage is paged as OctoMap's and voxblox's are, so that memory follows what was seen rather than the world's
volume: blocks of BLOCK^3 voxels (int8 log-odds, 4 kB each) allocated when a ray first reaches them, found through a
dense table of block slots (int32, one per block of the world). `memory_bytes(size, cell)` states both layouts.

Update (OctoMap's `insertPointCloud` with a maximum range): each ray from the sensor to a point lowers the
log-odds of every voxel it passes through (`L_MISS`) and raises its end voxel's (`L_HIT`), clamped to
[L_MIN, L_MAX] so that a voxel can change its mind; a ray longer than `max_range_m` only clears space up to there.
Misses of a scan go before its hits, so a surface is not cleared by the rays that graze it in the same scan. A
voxel is occupied when its log-odds is above 0; a known voxel (KNOWN, from the world's known obstacles) never
changes. `integrate` returns the voxels whose occupancy changed (added, removed): what `world/observed` sends.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

BLOCK = 16  # voxels along each side of a block
L_HIT, L_MISS, L_MIN, L_MAX = 9, 4, -20, 35  # log-odds in tenths: p(hit) 0.71, p(miss) 0.40, clamp 0.12 / 0.97
KNOWN = 127  # a known obstacle's voxel (from the world file): never cleared


@njit(cache=True, inline="always")
def _slot(table, i, j, k):
    """The block slot of voxel (i, j, k) (-1: not allocated or outside)."""
    bi, bj, bk = i // BLOCK, j // BLOCK, k // BLOCK
    if i < 0 or j < 0 or k < 0 or bi >= table.shape[0] or bj >= table.shape[1] or bk >= table.shape[2]:
        return -1
    return table[bi, bj, bk]


@njit(cache=True)
def _walk(o, e, cells_out, limit: int) -> int:
    """The voxels a segment passes through from grid point o to grid point e (Amanatides & Woo), its end voxel
    last, into cells_out (at most `limit`); returns how many."""
    i, j, k = int(math.floor(o[0])), int(math.floor(o[1])), int(math.floor(o[2]))
    ei, ej, ek = int(math.floor(e[0])), int(math.floor(e[1])), int(math.floor(e[2]))
    d0, d1, d2 = e[0] - o[0], e[1] - o[1], e[2] - o[2]
    si = 1 if d0 > 0 else -1
    sj = 1 if d1 > 0 else -1
    sk = 1 if d2 > 0 else -1
    inf = np.inf
    t_dx = abs(1.0 / d0) if d0 != 0 else inf
    t_dy = abs(1.0 / d1) if d1 != 0 else inf
    t_dz = abs(1.0 / d2) if d2 != 0 else inf
    t_x = ((i + 1 - o[0]) if d0 > 0 else (o[0] - i)) * t_dx if d0 != 0 else inf
    t_y = ((j + 1 - o[1]) if d1 > 0 else (o[1] - j)) * t_dy if d1 != 0 else inf
    t_z = ((k + 1 - o[2]) if d2 > 0 else (o[2] - k)) * t_dz if d2 != 0 else inf
    n = 0
    while n < limit:
        cells_out[n, 0], cells_out[n, 1], cells_out[n, 2] = i, j, k
        n += 1
        if i == ei and j == ej and k == ek:
            break
        if t_x <= t_y and t_x <= t_z:
            if t_x > 1.0:
                break
            i += si
            t_x += t_dx
        elif t_y <= t_z:
            if t_y > 1.0:
                break
            j += sj
            t_y += t_dy
        else:
            if t_z > 1.0:
                break
            k += sk
            t_z += t_dz
    return n


@njit(cache=True)
def _blocks_touched(table, origin, ends, out) -> int:
    """Block indices (into `out`) of the unallocated blocks the segments origin -> ends pass through, walked on the
    block grid; each once (its slot is marked -2, pending, until the caller allocates it)."""
    cells = np.empty((4 * (table.shape[0] + table.shape[1] + table.shape[2]) + 8, 3), np.int64)
    n_out = 0
    o = origin / BLOCK
    for r in range(ends.shape[0]):
        n = _walk(o, ends[r] / BLOCK, cells, cells.shape[0])
        for c in range(n):
            bi, bj, bk = cells[c, 0], cells[c, 1], cells[c, 2]
            if 0 <= bi < table.shape[0] and 0 <= bj < table.shape[1] and 0 <= bk < table.shape[2] \
                    and table[bi, bj, bk] == -1:
                table[bi, bj, bk] = -2
                out[n_out, 0], out[n_out, 1], out[n_out, 2] = bi, bj, bk
                n_out += 1
    return n_out


@njit(cache=True, inline="always")
def _update(table, pool, i: int, j: int, k: int, delta: int, events, n_ev: int):
    """Voxel (i, j, k)'s log-odds moved by delta within [L_MIN, L_MAX] (a known one stays); a change of occupancy
    appended to events. Returns (events written, 1 when the voxel had no block)."""
    s = _slot(table, i, j, k)
    if s < 0:
        return n_ev, 1
    v = pool[s, i % BLOCK, j % BLOCK, k % BLOCK]
    if v == KNOWN:
        return n_ev, 0
    w = min(max(v + delta, L_MIN), L_MAX)
    pool[s, i % BLOCK, j % BLOCK, k % BLOCK] = w
    if (v > 0) != (w > 0) and n_ev < events.shape[0]:
        events[n_ev, 0], events[n_ev, 1], events[n_ev, 2], events[n_ev, 3] = i, j, k, 1 if w > 0 else 0
        n_ev += 1
    return n_ev, 0


@njit(cache=True)
def _integrate(table, pool, origin, ends, hit, events) -> tuple:
    """Misses along every segment, then a hit at each end marked `hit`; each change of occupancy appended to
    events (i, j, k, now occupied). Returns (events written, voxels skipped in unallocated blocks).

    The misses walk each segment (Amanatides & Woo, as `_walk`) and update as they go, the block's slot looked up
    only when the walk enters another block."""
    n_ev, skipped = 0, 0
    nbi, nbj, nbk = table.shape[0], table.shape[1], table.shape[2]
    for r in range(ends.shape[0]):
        ox, oy, oz = origin[0], origin[1], origin[2]
        ex, ey, ez = ends[r, 0], ends[r, 1], ends[r, 2]
        i, j, k = int(math.floor(ox)), int(math.floor(oy)), int(math.floor(oz))
        ei, ej, ek = int(math.floor(ex)), int(math.floor(ey)), int(math.floor(ez))
        d0, d1, d2 = ex - ox, ey - oy, ez - oz
        si = 1 if d0 > 0 else -1
        sj = 1 if d1 > 0 else -1
        sk = 1 if d2 > 0 else -1
        t_dx = abs(1.0 / d0) if d0 != 0 else np.inf
        t_dy = abs(1.0 / d1) if d1 != 0 else np.inf
        t_dz = abs(1.0 / d2) if d2 != 0 else np.inf
        t_x = ((i + 1 - ox) if d0 > 0 else (ox - i)) * t_dx if d0 != 0 else np.inf
        t_y = ((j + 1 - oy) if d1 > 0 else (oy - j)) * t_dy if d1 != 0 else np.inf
        t_z = ((k + 1 - oz) if d2 > 0 else (oz - k)) * t_dz if d2 != 0 else np.inf
        block = (-1, -1, -1)
        s = -1
        while True:
            # the walk's last voxel (the end's, or where it leaves the segment) is a return's: hit below, not missed
            if i == ei and j == ej and k == ek:
                step = -1
            elif t_x <= t_y and t_x <= t_z:
                step = 0 if t_x <= 1.0 else -1
            elif t_y <= t_z:
                step = 1 if t_y <= 1.0 else -1
            else:
                step = 2 if t_z <= 1.0 else -1
            if step >= 0 or not hit[r]:
                b = (i // BLOCK, j // BLOCK, k // BLOCK)
                if b != block:
                    block = b
                    s = table[b[0], b[1], b[2]] if 0 <= i and 0 <= j and 0 <= k and b[0] < nbi and b[1] < nbj \
                        and b[2] < nbk else -1
                if s < 0:
                    skipped += 1
                else:
                    li, lj, lk = i % BLOCK, j % BLOCK, k % BLOCK
                    v = pool[s, li, lj, lk]
                    if v != KNOWN:
                        w = max(v - L_MISS, L_MIN)
                        pool[s, li, lj, lk] = w
                        if v > 0 and w <= 0 and n_ev < events.shape[0]:
                            events[n_ev, 0], events[n_ev, 1], events[n_ev, 2], events[n_ev, 3] = i, j, k, 0
                            n_ev += 1
            if step < 0:
                break
            if step == 0:
                i += si
                t_x += t_dx
            elif step == 1:
                j += sj
                t_y += t_dy
            else:
                k += sk
                t_z += t_dz
    for r in range(ends.shape[0]):
        if hit[r]:
            i, j, k = int(math.floor(ends[r, 0])), int(math.floor(ends[r, 1])), int(math.floor(ends[r, 2]))
            n_ev, missed = _update(table, pool, i, j, k, L_HIT, events, n_ev)
            skipped += missed
    return n_ev, skipped


def memory_bytes(size_m, cell_m: float, occupied_fraction: float | None = None) -> dict:
    """What a map of size_m (x, y, z) at cell_m holds: dense (one int8 per voxel) and paged (the block table, and
    4 kB per block allocated; all of them, or `occupied_fraction` of them)."""
    voxels = [int(math.ceil(s / cell_m - 1e-9)) for s in size_m]
    blocks = [int(math.ceil(v / BLOCK)) for v in voxels]
    n_blocks = int(np.prod(blocks))
    table = 4 * n_blocks
    out = {"voxels": int(np.prod(voxels)), "dense_bytes": int(np.prod(voxels)), "block_table_bytes": table,
           "paged_full_bytes": table + n_blocks * BLOCK**3}
    if occupied_fraction is not None:
        out["paged_bytes"] = int(table + occupied_fraction * n_blocks * BLOCK**3)
    return out


class VoxelMap:
    """Occupancy over a box of the world: `lo` (x, y, z corner), `size_m` (x, y, z), voxels of `cell_m`."""

    def __init__(self, lo, size_m, cell_m: float = 0.2, max_range_m: float = 8.0):
        self.lo = np.asarray(lo, dtype=float)
        self.cell_m = float(cell_m)
        self.max_range_m = float(max_range_m)
        self.shape = tuple(int(math.ceil(s / cell_m - 1e-9)) for s in size_m)
        blocks = tuple(int(math.ceil(v / BLOCK)) for v in self.shape)
        self.table = np.full(blocks, -1, dtype=np.int32)
        self.pool = np.zeros((16, BLOCK, BLOCK, BLOCK), dtype=np.int8)
        self.blocks = 0
        self.skipped = 0  # voxel updates that found no block (none expected: a guard)
        self.version = 0

    @property
    def memory_bytes(self) -> int:
        """Bytes held now: the block table and the blocks allocated."""
        return self.table.nbytes + self.blocks * BLOCK**3

    def _grid(self, xyz) -> np.ndarray:
        return (np.asarray(xyz, dtype=float) - self.lo) / self.cell_m

    def _allocate(self, blocks: np.ndarray) -> None:
        for bi, bj, bk in blocks:
            if self.table[bi, bj, bk] >= 0:
                continue
            if self.blocks == len(self.pool):
                self.pool = np.concatenate([self.pool, np.zeros_like(self.pool)])
            self.table[bi, bj, bk] = self.blocks
            self.blocks += 1

    def integrate(self, origin, points, ground_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One scan: `points` (n, 3) in the world frame, seen from `origin`. Returns the voxels (i, j, k) that
        became occupied and those that became free (net over the scan).

        With `ground_m`, a point below that height is the ground's (octomap_server's ground filter): its ray
        clears space down to it, its end voxel included, and marks nothing. The ground's rays are many and
        close (a VLP-16 puts ~10^4 on the ground within 12 m), so one ray per end voxel is walked."""
        origin = np.asarray(origin, dtype=float)
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        rel = points - origin
        dist = np.linalg.norm(rel, axis=1)
        hit = dist <= self.max_range_m
        ends = np.where(hit[:, None], points, origin + rel * (self.max_range_m / np.maximum(dist, 1e-9))[:, None])
        ground = np.zeros(len(points), dtype=bool) if ground_m is None else points[:, 2] < ground_m
        o, e = self._grid(origin), self._grid(ends)
        lo, hi = np.zeros(3), np.asarray(self.shape, dtype=float) - 1e-6
        if not np.all((o >= lo) & (o <= hi)):
            return np.zeros((0, 3), np.int64), np.zeros((0, 3), np.int64)  # the sensor is off the map
        e[ground, 2] = np.maximum(e[ground, 2], 1e-6)  # (a return just under the map's floor: its lowest voxel)
        hit &= ~ground
        inside = np.all((e >= lo) & (e <= hi), axis=1)  # [decision] a ray that leaves the map is dropped whole
        e, hit, ground = e[inside], hit[inside], ground[inside]
        if ground.any():  # one ground ray per end voxel (of the map: an index off it would alias one on it)
            voxel = np.ravel_multi_index(np.floor(e[ground]).astype(np.int64).T, self.shape)
            keep = ~ground
            keep[np.flatnonzero(ground)[np.unique(voxel, return_index=True)[1]]] = True
            e, hit = e[keep], hit[keep]
        missing = np.empty((self.table.size, 3), np.int64)
        n = _blocks_touched(self.table, o, e, missing)
        if n:
            self._allocate(missing[:n])
        events = np.empty((4 * len(e) + 64, 4), np.int64)
        n_ev, skipped = _integrate(self.table, self.pool, o, e, hit, events)
        self.skipped += skipped
        return self._net(events[:n_ev])

    def _net(self, events: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The voxels whose occupancy differs at the end of the scan from its start."""
        if not len(events):
            return np.zeros((0, 3), np.int64), np.zeros((0, 3), np.int64)
        self.version += 1
        ids = np.ravel_multi_index(events[:, :3].T, self.shape)
        _, first = np.unique(ids, return_index=True)
        _, last_rev = np.unique(ids[::-1], return_index=True)
        last = len(ids) - 1 - last_rev
        before, after = 1 - events[first, 3], events[last, 3]
        changed = before != after
        cells = events[last[changed], :3]
        now = after[changed].astype(bool)
        return cells[now], cells[~now]

    def log_odds(self, cells) -> np.ndarray:
        """The log-odds (tenths) of voxels (i, j, k); 0 (unknown) in a block never reached, or outside the map."""
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
        inside = np.all((cells >= 0) & (cells < np.array(self.shape)), axis=1)
        b = np.where(inside[:, None], cells, 0) // BLOCK  # (a negative index would read another block)
        slots = np.where(inside, self.table[b[:, 0], b[:, 1], b[:, 2]], -1)
        out = np.zeros(len(cells), dtype=np.int16)
        ok = slots >= 0
        loc = cells[ok] % BLOCK
        out[ok] = self.pool[slots[ok], loc[:, 0], loc[:, 1], loc[:, 2]]
        return out

    def log_odds_at(self, xyz) -> np.ndarray:
        """The log-odds of the voxels holding the points xyz (n, 3) (0: no ray reached it)."""
        return self.log_odds(np.floor(self._grid(np.asarray(xyz, dtype=float).reshape(-1, 3))).astype(np.int64))

    def occupied_at(self, xyz) -> np.ndarray:
        """Whether the voxels holding the points xyz (n, 3) are occupied."""
        return self.log_odds_at(xyz) > 0

    def occupied(self) -> np.ndarray:
        """Every occupied voxel (i, j, k)."""
        slots = np.flatnonzero(self.table.ravel() >= 0)
        out = []
        for flat in slots:
            s = self.table.ravel()[flat]
            block = np.array(np.unravel_index(flat, self.table.shape)) * BLOCK
            local = np.argwhere(self.pool[s] > 0)
            if len(local):
                out.append(local + block)
        return np.concatenate(out) if out else np.zeros((0, 3), np.int64)

    def centres(self, cells) -> np.ndarray:
        return self.lo + (np.asarray(cells, dtype=float) + 0.5) * self.cell_m

    def mark_known(self, obstacles, t_s: float = 0.0) -> int:
        """Known obstacles' voxels (those whose centres lie inside the solid), at any height; returns how many."""
        count = 0
        for o in obstacles:
            c = o.center_at(t_s)
            r = o.section_radius_bound()
            lo = np.floor(self._grid([c[0] - r, c[1] - r, c[2] - o.half_height])).astype(int)
            hi = np.ceil(self._grid([c[0] + r, c[1] + r, c[2] + o.half_height])).astype(int)
            lo, hi = np.maximum(lo, 0), np.minimum(hi, self.shape)
            if np.any(hi <= lo):
                continue
            axes = [np.arange(a, b) for a, b in zip(lo, hi)]
            ii, jj, kk = np.meshgrid(*axes, indexing="ij")
            cells = np.column_stack([ii.ravel(), jj.ravel(), kk.ravel()])
            inside = solid_contains(o, c, self.centres(cells))
            cells = cells[inside]
            if not len(cells):
                continue
            self._allocate(np.unique(cells // BLOCK, axis=0))
            b = cells // BLOCK
            slots = self.table[b[:, 0], b[:, 1], b[:, 2]]
            loc = cells % BLOCK
            self.pool[slots, loc[:, 0], loc[:, 1], loc[:, 2]] = KNOWN
            count += len(cells)
        return count


def solid_contains(o, centre, pts: np.ndarray) -> np.ndarray:
    """Whether points (n, 3) lie inside obstacle o posed at `centre`."""
    d = pts - centre
    if o.shape == "sphere":
        return np.einsum("ij,ij->i", d, d) <= o.radius**2
    inside_z = np.abs(d[:, 2]) <= o.half_height
    if o.shape == "cylinder":
        return inside_z & (d[:, 0] ** 2 + d[:, 1] ** 2 <= o.radius**2)
    yaw = math.radians(o.yaw_deg)
    u = math.cos(yaw) * d[:, 0] + math.sin(yaw) * d[:, 1]
    v = -math.sin(yaw) * d[:, 0] + math.cos(yaw) * d[:, 1]
    return inside_z & (np.abs(u) <= o.size[0] / 2) & (np.abs(v) <= o.size[1] / 2)
