"""The 3-D A* (shared/planning/astar3d.py): optimal against Dijkstra on the same 26-connected graph, never
through a blocked edge or corner, climbing priced."""

import itertools

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from shared.errors import NoPath
from shared.planning.astar3d import astar3d


def _dijkstra_cost(blocked, start, goal, climb):
    """The cheapest cost by Dijkstra over every allowed move (all voxels of the cube it spans free)."""
    nz, ny, nx = blocked.shape
    idx = lambda x, y, z: (z * ny + y) * nx + x  # noqa: E731
    rows, cols, w = [], [], []
    for z, y, x in itertools.product(range(nz), range(ny), range(nx)):
        if blocked[z, y, x]:
            continue
        for dx, dy, dz in itertools.product((-1, 0, 1), repeat=3):
            if (dx, dy, dz) == (0, 0, 0):
                continue
            cube = [(x + a, y + b, z + c) for a in {0, dx} for b in {0, dy} for c in {0, dz}]
            if all(0 <= cx < nx and 0 <= cy < ny and 0 <= cz < nz and not blocked[cz, cy, cx] for cx, cy, cz in cube):
                rows.append(idx(x, y, z))
                cols.append(idx(x + dx, y + dy, z + dz))
                w.append(np.sqrt(abs(dx) + abs(dy) + abs(dz)) + climb * abs(dz))
    graph = coo_matrix((w, (rows, cols)), shape=(nx * ny * nz,) * 2).tocsr()
    return dijkstra(graph, indices=idx(*start))[idx(*goal)]


@pytest.mark.parametrize("seed", range(6))
def test_the_path_is_optimal_and_every_step_is_an_allowed_move(seed):
    rng = np.random.default_rng(seed)
    blocked = rng.random((5, 7, 8)) < 0.3
    start, goal = (0, 0, 0), (7, 6, 4)
    blocked[0, 0, 0] = blocked[4, 6, 7] = False
    climb = [0.0, 0.5, 2.0][seed % 3]
    best = _dijkstra_cost(blocked, start, goal, climb)
    if not np.isfinite(best):
        with pytest.raises(NoPath):
            astar3d(blocked, start, goal, climb)
        return
    cells, cost, _ = astar3d(blocked, start, goal, climb)
    assert cost == pytest.approx(best)
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    steps = np.diff(cells, axis=0)
    assert np.abs(steps).max() == 1 and np.all(np.abs(steps).sum(axis=1) > 0)
    walked = sum(np.sqrt(np.abs(s).sum()) + climb * abs(s[2]) for s in steps)
    assert walked == pytest.approx(cost)
    for (x, y, z), (dx, dy, dz) in zip(cells[:-1], steps):  # no blocked voxel of any step's cube
        assert not any(blocked[z + c, y + b, x + a] for a in {0, dx} for b in {0, dy} for c in {0, dz})


def test_a_wall_is_flown_over_and_climbing_is_priced():
    blocked = np.zeros((10, 20, 30), bool)
    blocked[:9, :, 15] = True  # a wall across the grid, open above its top layer
    cells, level_cost, _ = astar3d(blocked, (2, 10, 2), (28, 10, 2))
    assert cells[:, 2].max() == 9  # over the top
    _, priced, _ = astar3d(blocked, (2, 10, 2), (28, 10, 2), climb_cost=1.0)
    assert priced == pytest.approx(level_cost + 14.0)  # 7 voxels up and 7 down, 1 each
    blocked[9, :, 15] = True
    with pytest.raises(NoPath):
        astar3d(blocked, (2, 10, 2), (28, 10, 2))
    with pytest.raises(NoPath, match="blocked"):
        astar3d(blocked, (15, 10, 2), (28, 10, 2))


def test_the_bench_city_is_a_valid_world_whose_route_and_rooftop_the_search_reaches():
    from agpf.bench.volume import city_doc
    from shared.planning.grid3d import voxelize
    from shared.world.model import parse_world

    world = parse_world(city_doc(3))
    kinds = {o.id.rstrip("0123456789") for o in world.obstacles}
    assert kinds == {"bldg", "t", "c", "beam"}
    grid = voxelize(world.obstacles, [0, 0, 0], [100, 100, 30], 1.0, 0.5)  # coarse: a quick look
    cells, _, _ = astar3d(grid.inflated, grid.voxel_of(world.start), grid.voxel_of(world.goal), 0.5)
    pts = grid.centres(cells)
    assert np.linalg.norm(pts[-1] - world.goal) < 1.0
    assert not grid.occupied[cells[:, 2], cells[:, 1], cells[:, 0]].any()


@pytest.mark.parametrize("seed", range(6))
def test_the_guided_search_finds_a_free_path_near_the_optimum_or_falls_back_to_the_full_search(seed):
    from shared.planning.astar3d import corridor_astar3d

    rng = np.random.default_rng(seed)
    blocked = rng.random((12, 30, 30)) < 0.25
    blocked[:, :, 15] = True  # a wall with one hole a single voxel wide: the coarse grid closes it
    blocked[:, :, 15][6, 20] = False
    start, goal = (1, 1, 1), (28, 28, 10)
    blocked[1, 1, 1] = blocked[10, 28, 28] = False
    try:
        _, best, _ = astar3d(blocked, start, goal, 0.5)
    except NoPath:
        with pytest.raises(NoPath):
            corridor_astar3d(blocked, start, goal, 0.5)
        return
    cells, cost, _ = corridor_astar3d(blocked, start, goal, 0.5)
    assert not blocked[cells[:, 2], cells[:, 1], cells[:, 0]].any()
    assert best - 1e-9 <= cost <= 1.1 * best
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal


@pytest.mark.parametrize("shape", [(5, 7, 9), (4, 6, 8), (1, 3, 2)])
def test_the_coarse_grid_blocks_a_voxel_when_any_of_its_eight_is_blocked(shape):
    from shared.planning.astar3d import coarse_blocked

    blocked = np.random.default_rng(len(shape) + shape[0]).random(shape) < 0.1
    coarse = coarse_blocked(blocked)
    assert coarse.shape == tuple((v + 1) // 2 for v in shape)
    for k, j, i in np.ndindex(*coarse.shape):
        assert coarse[k, j, i] == blocked[2 * k:2 * k + 2, 2 * j:2 * j + 2, 2 * i:2 * i + 2].any()


@pytest.mark.parametrize("seed", range(4))
def test_a_search_within_a_coarse_corridor_is_the_search_of_the_grid_with_the_rest_blocked(seed):
    rng = np.random.default_rng(seed)
    blocked = rng.random((9, 21, 23)) < 0.2  # odd sides: the corridor's last coarse voxels are cut off
    allowed = rng.random((5, 11, 12)) < 0.7
    start, goal = (1, 1, 1), (21, 19, 7)
    blocked[1, 1, 1] = blocked[7, 19, 21] = False
    allowed[0, 0, 0] = allowed[3, 9, 10] = True
    fine = np.repeat(np.repeat(np.repeat(allowed, 2, axis=0), 2, axis=1), 2, axis=2)[:9, :21, :23]
    try:
        want = astar3d(blocked | ~fine, start, goal, 0.5)
    except NoPath:
        with pytest.raises(NoPath):
            astar3d(blocked, start, goal, 0.5, allowed=allowed)
        return
    cells, cost, expanded = astar3d(blocked, start, goal, 0.5, allowed=allowed)
    assert np.array_equal(cells, want[0]) and cost == want[1] and expanded == want[2]
    assert fine[cells[:, 2], cells[:, 1], cells[:, 0]].all()
