"""Occupancy grid and A*: inflation as specified, optimal 8-connected paths without corner cutting."""

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from shared.planning.astar import astar
from shared.errors import NoPath
from shared.planning.grid import rasterize
from shared.world.model import parse_world


def test_rasterize_box_and_inflation():
    """A 2 m box at 0.1 m cells covers 20 x 20 cells; inflation adds inflate_m around it."""
    w = parse_world({"name": "g", "bounds": {"min": [0, 0], "max": [10, 10]}, "altitude": 3, "start": [0, 0, 3],
                     "goal": [9, 9, 3], "obstacles": [
                         {"id": "b", "shape": "box", "center": [5, 5, 3], "size": [2, 2, 6]},
                         {"id": "low", "shape": "box", "center": [8, 2, 1], "size": [1, 1, 2]}]})
    grid = rasterize(w.obstacles, w.bounds_min, w.bounds_max, w.altitude_m, 0.1, 0.5)
    assert grid.shape == (100, 100)
    rows, cols = np.nonzero(grid.occupied)
    assert (cols.min(), cols.max(), rows.min(), rows.max()) == (40, 59, 40, 59)
    assert grid.inflated[50, 35] and not grid.inflated[50, 34]  # 0.45 m from the face: inside; 0.55 m: outside
    assert not grid.occupied[20, 80]  # the low box ends below the flight altitude


def _dijkstra_cost(blocked):
    ny, nx = blocked.shape
    idx = lambda x, y: y * nx + x  # noqa: E731
    rows, cols, costs = [], [], []
    for y in range(ny):
        for x in range(nx):
            if blocked[y, x]:
                continue
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
                jx, jy = x + dx, y + dy
                if not (0 <= jx < nx and 0 <= jy < ny) or blocked[jy, jx]:
                    continue
                if dx and dy and (blocked[y, jx] or blocked[jy, x]):
                    continue
                rows.append(idx(x, y))
                cols.append(idx(jx, jy))
                costs.append(math.sqrt(2) if dx and dy else 1.0)
    graph = coo_matrix((costs, (rows, cols)), shape=(nx * ny, nx * ny)).tocsr()
    return dijkstra(graph, indices=0)[idx(nx - 1, ny - 1)]


@pytest.mark.parametrize("heuristic", ["euclidean", "octile"])
def test_astar_is_optimal_against_dijkstra(heuristic):
    """On random grids A*'s cost equals Dijkstra's, and its path is connected, free and corner-safe."""
    rng = np.random.default_rng(3)
    solved = 0
    for _ in range(60):
        n = int(rng.integers(4, 25))
        blocked = rng.random((n, n)) < rng.uniform(0.0, 0.45)
        blocked[0, 0] = blocked[-1, -1] = False
        expected = _dijkstra_cost(blocked)
        if not np.isfinite(expected):
            with pytest.raises(NoPath):
                astar(blocked, (0, 0), (n - 1, n - 1), heuristic)
            continue
        cells, cost, _ = astar(blocked, (0, 0), (n - 1, n - 1), heuristic)
        solved += 1
        assert cost == pytest.approx(expected, abs=1e-9)
        steps = np.diff(cells, axis=0)
        assert np.all(np.abs(steps) <= 1) and np.all(np.abs(steps).sum(axis=1) > 0)
        assert not blocked[cells[:, 1], cells[:, 0]].any()
        for (x, y), (dx, dy) in zip(cells[:-1], steps):
            if dx and dy:
                assert not blocked[y, x + dx] and not blocked[y + dy, x]
        assert np.hypot(*steps.T).sum() == pytest.approx(cost)
    assert solved > 20


def test_astar_no_corner_cutting():
    """Two blocked cells touching at a corner close the diagonal between them."""
    blocked = np.array([[0, 1], [1, 0]], dtype=bool)
    with pytest.raises(NoPath):
        astar(blocked, (0, 0), (1, 1))


def test_band_raster_is_rasterize_at_every_height():
    """The layers by key (planner_local's) are rasterize's: boxes and cylinders (yawed) in the band, spheres in its
    band on the lattice."""
    from shared.planning.grid import BandRaster
    from shared.world.model import load_world

    rng = np.random.default_rng(7)
    obstacles = []
    for i in range(40):
        shape = ("box", "cylinder", "sphere")[i % 3]
        o = {"id": f"o{i}", "shape": shape, "center": [*rng.uniform(0, 12, 2), rng.uniform(0.5, 4)]}
        if shape == "box":
            o.update(size=list(rng.uniform(0.3, 3, 3)), yaw_deg=float(rng.uniform(0, 90)))
        else:
            o.update(radius=float(rng.uniform(0.2, 1.2)))
            if shape == "cylinder":
                o["height"] = float(rng.uniform(0.5, 4))
        obstacles.append(o)
    world = parse_world({"name": "r", "bounds": {"min": [0, 0], "max": [12, 12]}, "altitude": 2.0,
                         "start": [0, 0, 2], "goal": [12, 12, 2], "obstacles": obstacles})
    for w in (world, load_world("valley")):
        raster = BandRaster(w.known_static, w.bounds_min, w.bounds_max, 0.1, 0.5)
        prisms = [o for o in w.known_static if o.shape != "sphere"]
        spheres = [o for o in w.known_static if o.shape == "sphere"]
        for z in np.linspace(0.0, 5.0, 21) + 0.1:  # off valley's 0.25 m lattice of heights: no face on an edge
            for band in (0.2, 0.45, 1.3):
                b = raster.grid_of(raster.key(z - band, z + band, 0.25))
                a = rasterize(prisms, w.bounds_min, w.bounds_max, z, 0.1, 0.5, band_m=band)
                occupied, inflated = a.occupied.copy(), a.inflated.copy()
                if spheres:  # the spheres of the band widened out to the lattice
                    k0, k1 = np.floor((z - band) / 0.25), np.ceil((z + band) / 0.25)
                    sph = rasterize(spheres, w.bounds_min, w.bounds_max, 0.125 * (k0 + k1), 0.1, 0.5,
                                    band_m=0.125 * (k1 - k0))
                    occupied |= sph.occupied
                    inflated |= sph.inflated
                assert np.array_equal(occupied, b.occupied) and np.array_equal(inflated, b.inflated)
