"""The local planner's height in a 3-D flight (services/planner_local/vertical.py and plan.py)."""

from types import SimpleNamespace

import numpy as np

from services.planner_local.plan import LocalPlan
from services.planner_local.tracking import GlobalPathTracker
from services.planner_local.params import LocalParams
from services.planner_local.vertical import Column, HeightProfile, KnownSlices, Vertical, passed_by
from shared.voxels import VoxelMap
from shared.world.model import parse_world


def _world(obstacles):
    return parse_world({"name": "v", "bounds": {"min": [0, 0], "max": [10, 6]}, "altitude": 2.0, "ceiling": 6.0,
                        "start": [1, 3, 2], "goal": [9, 3, 2], "obstacles": obstacles})


def test_the_profile_leads_the_climb_and_flies_a_vertical_stretch_at_its_top():
    path = np.array([[0, 0, 2.0], [4, 0, 2.0], [4, 0, 5.0], [8, 0, 5.0]])  # straight up at x = 4
    tracker = GlobalPathTracker(LocalParams())
    tracker.set_path(path)
    profile = HeightProfile(tracker.s, path, 0.1)
    k = int(np.searchsorted(tracker.s, 3.5))
    assert profile.ahead(k, 0.0) < 2.1  # at x = 3.5 the path is still level
    assert profile.ahead(k, 1.0) > 4.9  # ... and 1 m ahead it is at its top
    assert profile.goal_z == 5.0


def test_the_column_keeps_the_vehicle_under_a_deck_and_above_a_block():
    world = _world([{"id": "deck", "shape": "box", "center": [5, 3, 3.5], "size": [2, 6, 0.4]},
                    {"id": "block", "shape": "box", "center": [8, 3, 0.5], "size": [2, 6, 1.0]}])
    column = Column(world, 0.4)
    z = column.clamp([5, 3], 2.0, 5.0)  # under the deck (underside 3.3 m): no higher than 3.3 - 0.4
    assert 2.0 <= z <= 3.3 - 0.4 + 1e-6
    assert column.clamp([8, 3], 2.0, 0.2) >= 1.0 + 0.4 - 1e-6  # over the block (top 1 m)
    assert column.clamp([1, 1], 2.0, 9.0) <= 6.0 - 0.3 + 1e-6  # the ceiling less the body
    assert column.clamp([1, 1], 2.0, 0.0) >= world.floor_m


def test_the_known_layers_hold_what_the_body_meets_and_not_the_terrace_it_flies_over():
    """A body at min_agl 0.62 m over a terrace (top 3.5 m) beside a higher one (4.5 m): the higher terrace is an
    obstacle of its layers, its own terrace is not (the layers were cut on a 0.25 m lattice, which began at 3.5 m
    and took the terrace under the goal of terrain seed 83 for an obstacle)."""
    world = parse_world({"name": "t", "bounds": {"min": [0, 0], "max": [6, 6]}, "altitude": 5.5, "ceiling": 8.0,
                         "min_agl": 0.62, "start": [1, 1, 5.5], "goal": [3, 2.4, 0], "obstacles": [],
                         "terrain": {"origin": [0, 0], "cell_m": 1.0,
                                     "heights": [[3.5] * 6] * 3 + [[4.5] * 6] * 3}})
    slices = KnownSlices(world, 0.1, 0.5, 0.4)
    z = 3.5 + 0.62 + 0.076  # where the vehicle of seed 83 held
    _, layers = slices.layers(z, z)
    occupied = layers.grid.occupied
    x = 30
    assert not occupied[:30, x].any()  # y < 3 m: the terrace under the body
    assert occupied[30:, x].all()  # y > 3 m: the higher one, 0.88 m above the body's centre
    _, low = slices.layers(3.5 + 0.3, 3.5 + 0.3)  # a body whose band reaches into the terrace under it
    assert low.grid.occupied[:30, x].all()


def test_the_height_sinks_only_through_voxels_a_ray_has_reached():
    world = _world([])
    vm = VoxelMap([-12, -7, 0], [30, 20, 6], 0.2, 12.0)  # wide: a ray that leaves the map is dropped whole
    el, az = np.meshgrid(np.radians(np.arange(-15, 0, 2)), np.radians(np.arange(-40, 40.1, 0.5)))
    rays = np.column_stack([(np.cos(el) * np.cos(az)).ravel(), (np.cos(el) * np.sin(az)).ravel(), np.sin(el).ravel()])
    for x in np.arange(-10.0, 5.01, 0.1):  # a VLP-16's beams below the horizon, flying along y = 3 at 4 m
        origin = np.array([x, 3.0, 4.0])
        vm.integrate(origin, origin + rays * ((4.0 - 1.0) / -rays[:, 2:]))  # onto a deck at 1 m
    column = Column(world, 0.4, lambda: vm)
    z = column.seen_down_to([5, 3], 4.0, 0.5)
    assert 1.0 + 0.45 - 1e-6 <= z <= 1.2 + 0.45 + 1e-6  # down to the deck (seen), no further (under it: unseen)
    assert column.seen_down_to([0, 12], 4.0, 0.5) == 4.0  # 9 m aside: out of the beams' 40 deg each way
    near = column.seen_down_to([-7, 3], 4.0, 0.5)  # 3 m into the flight: 3 m x tan 15 deg = 0.8 m down seen
    assert abs((near - 0.45) - (4.0 - 0.8)) <= 0.2  # its band's underside no lower than that
    assert column.seen_down_to([5, 3], 4.0, 4.5) == 4.5  # a climb is not its business
    assert Column(world, 0.4).seen_down_to([8, 3], 4.0, 0.5) == 0.5  # no voxel map (planar LiDAR): as asked


def test_a_return_the_path_passes_over_is_passed_and_one_at_its_height_is_not():
    vm = VoxelMap([0, 0, 0], [10, 6, 6], 0.2)
    wall = np.array([[5.0, y, z] for y in np.arange(0.1, 6, 0.2) for z in np.arange(0.1, 1.9, 0.2)])
    vm.integrate([1, 3, 2], wall)  # the LiDAR's returns from a wall 1.9 m high
    pts = np.array([[5.0, 3.0], [5.0, 2.0]])
    assert passed_by(vm, pts, np.array([3.0, 3.0]), 0.55).all()  # the path crosses it at 3 m: over it
    assert not passed_by(vm, pts, np.array([2.0, 2.0]), 0.55).any()  # at 2 m: the body would touch it


def test_a_beam_the_path_passes_under_is_no_longer_passed_while_the_vehicle_is_kept_above_the_path():
    """3d suite seed 59: kept from sinking back after a low wall, the vehicle flew above its path into the beam the
    path passes under. The returns are judged at the height it is kept at too."""
    world = _world([])
    vm = VoxelMap([0, 0, 0], [10, 6, 6], 0.2)
    beam = np.array([[5.0, y, z] for y in np.arange(0.1, 6, 0.2) for z in (1.7, 1.9)])  # underside 1.6 m
    vm.integrate([1, 3, 1.8], beam)
    path = np.array([[1.0, 3.0, 0.8], [9.0, 3.0, 0.8]])
    tracker = GlobalPathTracker(LocalParams())
    tracker.set_path(path)
    vertical = Vertical.build(world, SimpleNamespace(cell_m=0.1, inflate_m=0.5), 0.5, lambda: vm)
    profile, pts = HeightProfile(tracker.s, path, 0.1), np.array([[5.0, 3.0]])
    assert vertical.passed(tracker, profile, pts, 0.65, 5.0).all()  # at the path's 0.8 m: under it
    assert not vertical.passed(tracker, profile, pts, 0.65, 5.0, at_least_m=1.4).any()  # kept at 1.4 m: into it


def test_the_setpoint_climbs_at_the_climb_rate_and_eases_into_its_height():
    plan = LocalPlan(t_s=0.0, mode="FOLLOW_GLOBAL", scenario=0, case=0, local_target=None,
                     local_astar=np.zeros((0, 2)), local_path=np.array([[0.0, 0.0]]), altitude_m=2.0, u_do=None,
                     z_target_m=3.0, climb_mps=1.0, sink_mps=0.5)
    assert plan.height_at(0.5) == (2.5, 0.5)  # 0.5 m to go: the feed-forward eases off
    assert plan.height_at(2.0) == (3.0, 0.0)
    down = LocalPlan(t_s=0.0, mode="FOLLOW_GLOBAL", scenario=0, case=0, local_target=None,
                     local_astar=np.zeros((0, 2)), local_path=np.array([[0.0, 0.0]]), altitude_m=3.0, u_do=None,
                     z_target_m=1.0, climb_mps=1.0, sink_mps=0.5)
    z, vz = down.height_at(1.0)
    assert z == 2.5 and vz == -0.5
    flat = LocalPlan(t_s=0.0, mode="FOLLOW_GLOBAL", scenario=0, case=0, local_target=None,
                     local_astar=np.zeros((0, 2)), local_path=np.array([[0.0, 0.0]]), altitude_m=2.0, u_do=None)
    assert flat.height_at(5.0) == (2.0, 0.0)  # a 2-D flight: the altitude
