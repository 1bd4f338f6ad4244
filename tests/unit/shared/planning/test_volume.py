"""3-D global planning (shared/planning/volume.py): routes that keep the protective zone at every height, over
and under what is in the way, within the world's floor and ceiling, replanned on observed voxels."""

import numpy as np
import pytest

from shared.errors import WorldError
from shared.planning.params import PlannerParams
from shared.planning.volume import VolumeMap, VolumeParams
from shared.world.model import VEHICLE_RADIUS_M, load_world, parse_world


def _world(obstacles, **extra):
    return parse_world({"name": "v", "bounds": {"min": [0, 0], "max": [12, 8]}, "altitude": 2.0,
                        "start": [1, 4, 2], "goal": [11, 4, 2], "obstacles": obstacles, **extra})


def _clearance(world, path):
    """The least distance from the path's points to any obstacle (FCL geometry)."""
    from shared.world.geometry import WorldClearance

    c = WorldClearance(world.obstacles)
    return min(c.static.point(p) for p in path)


def test_the_rooftop_route_climbs_over_the_block_onto_the_roof_clear_of_everything():
    world = load_world("rooftop")
    vm = VolumeMap(world, PlannerParams(), VolumeParams())
    r = vm.plan([2, 8, 2], world.goal)
    assert r.success and r.path.shape[1] == 3
    assert np.linalg.norm(r.path[-1] - world.goal) <= 0.3
    assert _clearance(world, r.path) > VEHICLE_RADIUS_M + 0.1
    assert r.path[:, 2].max() <= world.top_m - VEHICLE_RADIUS_M + 1e-6


def test_a_wall_lower_than_the_ceiling_is_flown_over_and_a_full_height_one_is_not():
    low = _world([{"id": "w", "shape": "box", "center": [6, 4, 1.0], "size": [0.4, 8, 2.0]}], ceiling=5.0)
    r = VolumeMap(low, PlannerParams(), VolumeParams()).plan([1, 4, 2], [11, 4, 2])
    assert r.success and r.path[:, 2].max() > 2.0 + VEHICLE_RADIUS_M
    assert _clearance(low, r.path) > VEHICLE_RADIUS_M
    # a ceiling just above the wall's top leaves no room over it: no route (the wall spans the world)
    capped = _world([{"id": "w", "shape": "box", "center": [6, 4, 1.0], "size": [0.4, 8, 2.0]}], ceiling=2.6)
    r = VolumeMap(capped, PlannerParams(), VolumeParams()).plan([1, 4, 1.5], [11, 4, 1.5])
    assert not r.success and r.reason.startswith("no_path")


def test_the_floor_keeps_the_route_up_and_a_deck_is_flown_under_when_over_is_dearer():
    deck = _world([{"id": "deck", "shape": "box", "center": [6, 4, 3.4], "size": [2, 8, 2.4]}], ceiling=5.0, floor=1.0)
    r = VolumeMap(deck, PlannerParams(), VolumeParams()).plan([1, 4, 2], [11, 4, 2])
    assert r.success and _clearance(deck, r.path) > VEHICLE_RADIUS_M
    under = np.abs(r.path[:, 0] - 6) < 1.0
    assert r.path[under, 2].max() < 2.2 - VEHICLE_RADIUS_M and r.path[:, 2].min() >= 1.0 - 1e-6


def test_observed_voxels_join_the_map_and_the_route_goes_past_them():
    world = _world([], ceiling=5.0)
    vm = VolumeMap(world, PlannerParams(), VolumeParams())
    straight = vm.plan([1, 4, 2], [11, 4, 2])
    assert straight.success and np.ptp(straight.path[:, 2]) < 0.2
    # a wall seen by the LiDAR: voxels of 0.2 m from the ground to 1.8 m, across the world at x = 6
    i = int(6 / 0.2)
    wall = np.array([[i, j, k] for j in range(40) for k in range(9)])
    assert vm.apply([0, 0, 0], 0.2, [60, 40, 25], wall, [], full=True)
    assert vm.crosses(straight.path, [1, 4, 2])
    r = vm.plan([1, 4, 2], [11, 4, 2])
    assert r.success and not vm.crosses(r.path, [1, 4, 2]) and r.path[:, 2].max() > 1.8 + VEHICLE_RADIUS_M
    assert vm.apply([0, 0, 0], 0.2, [60, 40, 25], [], wall)  # the wall is gone again: the straight route is free
    assert not vm.crosses(straight.path, [1, 4, 2])


def test_a_ceiling_that_leaves_no_room_for_the_body_is_refused():
    with pytest.raises(WorldError, match="ceiling"):
        _world([], ceiling=1.0, floor=0.5)


def test_auto_flies_the_volume_only_when_the_world_asks():
    assert not VolumeParams().flies_volume(load_world("map3"))  # the paper's worlds stay in the plane
    assert VolumeParams().flies_volume(load_world("rooftop"))  # a goal above the altitude
    assert VolumeParams().flies_volume(load_world("lowwall"))  # a ceiling
    assert VolumeParams(dims="3").flies_volume(load_world("map3"))
    assert not VolumeParams(dims="2").flies_volume(load_world("rooftop"))


def test_a_goal_on_the_ground_is_flown_to_at_the_altitude_and_one_above_the_ceiling_is_refused():
    from services.planner_global.node import GlobalNode

    world = _world([], ceiling=5.0)
    node = GlobalNode(world, [])
    out = node.on_goal({"stamp": 0.0, "seq": 0, "position": [9.0, 4.0, 0.0]})
    assert out[0][1]["success"] and out[0][1]["goal"] == [9.0, 4.0, 2.0]
    out = node.on_goal({"stamp": 0.0, "seq": 1, "position": [9.0, 4.0, 4.9]})
    assert out[0][1]["kind"] == "GOAL_REJECTED" and "ceiling" in out[0][1]["detail"]["why"]
    assert not _world([], goal=[11, 4, 0]).goal_off_altitude  # on the ground: no reason to fly 3-D


def test_a_start_or_goal_at_the_edge_of_the_grid_plans_like_any_other():
    world = _world([{"id": "w", "shape": "box", "center": [6, 4, 1.0], "size": [0.4, 8, 2.0]}], ceiling=5.0)
    vm = VolumeMap(world, PlannerParams(), VolumeParams())
    r = vm.plan([11.95, 7.95, 2.0], [0.05, 0.05, 4.6])  # the corners of the bounds, near the ceiling
    assert r.success and r.path[:, 2].max() <= 5.0 - VEHICLE_RADIUS_M + 1e-6


def test_dstar_replans_cost_what_astar_from_scratch_costs_as_walls_are_seen_and_the_vehicle_moves():
    """engine dstar (planner_global's replans): the same route cost as A* from scratch after every observed wall,
    the zone kept by windowed updates equal to one distance transform of the whole map."""
    from scipy.ndimage import distance_transform_edt

    world = _world([{"id": "b", "shape": "box", "center": [4, 2, 1.5], "size": [1, 1, 3]}], ceiling=5.0)
    fresh, repaired = (VolumeMap(world, PlannerParams(), VolumeParams(), engine=e) for e in ("astar", "dstar"))
    rng = np.random.default_rng(11)
    here = np.array([1.0, 4.0, 2.0])
    seen = []
    for step in range(5):
        x = 3.0 + 1.5 * step
        i = int(x / 0.2)
        wall = [[i, j, k] for j in range(int(rng.integers(5, 25)), 40) for k in range(int(rng.integers(6, 12)))]
        seen += wall
        for vm in (fresh, repaired):
            assert vm.apply([0, 0, 0], 0.2, [60, 40, 25], seen, [], full=True)
        want = distance_transform_edt(~fresh.observed) * fresh.known.cell_m <= fresh.reach_m
        assert np.array_equal(repaired._zone(), want)
        a, d = fresh.plan(here, [11, 4, 2]), repaired.plan(here, [11, 4, 2])
        assert a.success and d.success
        # both searches optimal: the same cost (the route may differ on ties)
        assert repaired.cost == pytest.approx(fresh.cost, rel=1e-4)
        assert not repaired.crosses(d.astar_path, here, skip_m=repaired.reach_m + 0.1)
        here = d.path[min(6, len(d.path) - 1)]
    assert repaired._dstar is not None  # one search, repaired: the goal did not change


def test_over_terrain_the_route_keeps_min_agl_above_the_ground_and_lands_the_goal_on_a_hill():
    world = load_world("valley")
    vm = VolumeMap(world, PlannerParams(), VolumeParams())
    goal = [*world.goal[:2], world.goal_height(world.goal)]
    r = vm.plan([*world.start[:2], world.altitude_m], goal)
    assert r.success and np.linalg.norm(r.path[-1] - goal) <= 0.3
    pts = r.astar_path[1:]  # the search's voxel centres (the first is the start itself)
    ground = world.terrain.height_at(pts[:, 0], pts[:, 1])
    # every voxel of the route at least min_agl above the terrain under its centre (less half a voxel's rounding
    # of the height the centre stands for)
    assert (pts[:, 2] - ground).min() >= world.min_agl_m - 0.5 * vm.known.cell_m
    crest = world.terrain.heights[:, 14:19].max(axis=1).min()  # the ridge's lowest crest (its saddle, 2.25 m)
    assert pts[:, 2].max() >= crest + world.min_agl_m - 0.5 * vm.known.cell_m  # over it, min_agl above
    assert _clearance(world, r.path) > VEHICLE_RADIUS_M


def test_the_cube_dilation_is_scipys():
    from scipy.ndimage import binary_dilation

    from shared.planning.grid3d import dilate_cube

    rng = np.random.default_rng(2)
    for shape in ((1, 1, 1), (3, 4, 5), (9, 17, 12)):
        occ = rng.random(shape) < 0.05
        assert np.array_equal(dilate_cube(occ), binary_dilation(occ, np.ones((3, 3, 3), dtype=bool)))


def test_each_voxels_message_leaves_the_map_a_rebuild_from_every_seen_voxel_would():
    """The plan's map is updated by the voxels a message names; after random messages (added, removed, both at
    once, full) it equals the map built from scratch from the voxels seen, and so does its protective zone."""
    from scipy.ndimage import distance_transform_edt

    world = _world([{"id": "k", "shape": "box", "center": [3, 4, 1.0], "size": [1, 1, 2], "known": True}],
                   ceiling=5.0)
    vm = VolumeMap(world, PlannerParams(), VolumeParams())
    shape, cell = (60, 40, 25), 0.2
    rng = np.random.default_rng(3)
    seen = np.zeros(shape, dtype=bool)
    g = vm.known
    for n in range(40):
        full = n % 9 == 0
        lo = rng.integers(0, [50, 30, 15])
        cells = lo + rng.integers(0, 10, (int(rng.integers(1, 300)), 3))
        added = cells[: len(cells) // 2]
        removed = cells[len(cells) // 3:]  # overlapping the added: those stay seen
        if full:
            seen[:] = False
            seen[tuple(added.T)] = True
            vm.apply([0, 0, 0], cell, shape, added, [], full=True)
        else:
            seen[tuple(removed.T)] = False
            seen[tuple(added.T)] = True
            vm.apply([0, 0, 0], cell, shape, added, removed)
        expected = np.zeros(g.shape, dtype=bool)
        idx = np.floor(((np.argwhere(seen) + 0.5) * cell - g.origin) / g.cell_m).astype(int)
        ok = np.all((idx >= 0) & (idx < np.array(g.shape[::-1])), axis=1)
        expected[idx[ok, 2], idx[ok, 1], idx[ok, 0]] = True
        expected &= ~vm._near_known
        assert np.array_equal(vm.observed, expected), n
        zone = distance_transform_edt(~expected) * g.cell_m <= vm.reach_m if expected.any() else expected
        assert np.array_equal(vm._observed_zone, zone), n
