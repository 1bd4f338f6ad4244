"""The voxel map: occupied voxels lie on surfaces (against FCL), free space clears a mover's trail, known voxels
stay, changes are net over a scan, and the memory it states."""

import math

import numpy as np
import pytest

from services.sensor_sim.lidar3d import CloudSim
from shared.lidar import LidarParams
from shared.voxels import BLOCK, KNOWN, VoxelMap, memory_bytes
from shared.world.geometry import Clearance
from shared.world.model import GROUND_M, load_world, parse_world


def world_points(lidar, at, t=0.0):
    return lidar.cloud(t, at).astype(float) + at  # heading 0: the sensor frame is the world's, shifted


def test_occupied_voxels_lie_on_the_surfaces_and_the_pipe_above_the_plane_is_in_the_map():
    world = load_world("beam")
    lidar = CloudSim(world, LidarParams(model="vlp16"))
    vm = VoxelMap([0, 0, 0], [14, 10, 5], 0.1)
    for x in (2.0, 3.0, 4.0, 5.0):
        vm.integrate((x, 5.0, 2.0), world_points(lidar, np.array([x, 5.0, 2.0])), GROUND_M)
    occupied = vm.occupied()
    assert len(occupied) > 50 and vm.skipped == 0
    clearance = Clearance(world.obstacles)
    far = [clearance.point(c) for c in vm.centres(occupied)]
    assert max(far) <= 0.1 * math.sqrt(3) / 2 + 0.05  # a voxel's half diagonal, and the range quantisation
    pipe = [c for c in vm.centres(occupied) if abs(c[0] - 7.0) < 0.3 and c[2] > 2.05]
    assert len(pipe) >= 5  # seen from below and ahead: the pipe's front face


def test_a_movers_voxels_are_cleared_once_rays_pass_where_it_was():
    doc = {"name": "m", "bounds": {"min": [0, 0], "max": [12, 8]}, "altitude": 2.0, "start": [1, 4, 2],
           "goal": [11, 4, 2], "obstacles": [
               {"id": "d", "shape": "sphere", "center": [5, 4, 2], "radius": 0.4, "known": False,
                "motion": {"waypoints": [[5, 4], [5, 7.5]], "speed": 1.0, "start_s": 1.0}},
               {"id": "wall", "shape": "box", "center": [9, 4, 2], "size": [0.3, 6, 4], "known": False}]}
    world = parse_world(doc)
    lidar = CloudSim(world, LidarParams(model="vlp16"))
    at = np.array([2.0, 4.0, 2.0])
    vm = VoxelMap([0, 0, 0], [12, 8, 4], 0.2)
    added, _ = vm.integrate(at, world_points(lidar, at, 0.0))
    assert vm.occupied_at([[4.65, 4.0, 2.0]])[0]  # the sphere's near side
    assert len(added) > 0
    removed_all = []
    for t in (4.0, 4.1, 4.2, 4.3):  # the sphere has moved off to y = 7: rays now reach the wall behind it
        _, removed = vm.integrate(at, world_points(lidar, at, t))
        removed_all.append(removed)
    removed = np.concatenate(removed_all)
    assert len(removed) > 0 and not vm.occupied_at([[4.65, 4.0, 2.0]])[0]
    assert vm.occupied_at([[8.8, 4.0, 2.0]])[0]  # and the wall stays


def test_known_voxels_stay_whatever_the_rays_say():
    world = load_world("map3")  # its known wall; a cloud of an empty world sees through it
    vm = VoxelMap([-1, -1, 0], [12, 12, 7], 0.2)
    n = vm.mark_known(world.known_static)
    assert n > 0
    wall = world.known_static[0]
    assert vm.occupied_at([wall.center])[0]
    empty = parse_world({**world.document, "obstacles": [{"id": "far", "shape": "box", "center": [10.5, 10.5, 3],
                                                        "size": [0.2, 0.2, 6], "known": False}]})
    lidar = CloudSim(empty, LidarParams(model="vlp16"))
    for _ in range(5):  # rays from beside the wall, straight through it
        vm.integrate((3.5, 3.0, 3.0), lidar.cloud(0.0, np.array([3.5, 3.0, 3.0])).astype(float) + [3.5, 3.0, 3.0])
    assert vm.occupied_at([wall.center])[0]
    cells = np.floor((np.asarray([wall.center]) - vm.lo) / vm.cell_m).astype(int)
    assert vm.log_odds(cells)[0] == KNOWN


def test_changes_are_net_over_a_scan_and_a_sensor_off_the_map_changes_nothing():
    vm = VoxelMap([0, 0, 0], [10, 10, 4], 0.5, max_range_m=20.0)
    origin = np.array([1.0, 5.0, 2.0])
    added, removed = vm.integrate(origin, [[6.0, 5.0, 2.0]])
    assert added.tolist() == [[12, 10, 4]] and len(removed) == 0
    # one ray ends in the voxel, a longer one passes through it: misses first, then the hit; no net change
    added, removed = vm.integrate(origin, [[6.1, 5.0, 2.0], [9.0, 5.0, 2.0]])
    assert [12, 10, 4] not in added.tolist() and [12, 10, 4] not in removed.tolist()
    assert vm.occupied_at([[6.1, 5.0, 2.0]])[0]
    assert vm.integrate((-5.0, 5.0, 2.0), [[1.0, 5.0, 2.0]])[0].shape == (0, 3)


def test_the_memory_it_states_for_a_100_m_world():
    fine, coarse = memory_bytes([100, 100, 20], 0.1), memory_bytes([100, 100, 20], 0.2)
    assert fine["dense_bytes"] == 200_000_000 and coarse["dense_bytes"] == 25_000_000
    assert fine["block_table_bytes"] == 4 * 63 * 63 * 13 and coarse["block_table_bytes"] == 4 * 32 * 32 * 7
    vm = VoxelMap([0, 0, 0], [100, 100, 20], 0.1)
    assert vm.memory_bytes == fine["block_table_bytes"]  # nothing seen: nothing allocated
    vm.integrate((50.0, 50.0, 3.0), [[53.0, 50.0, 3.0]])
    assert vm.memory_bytes == fine["block_table_bytes"] + vm.blocks * BLOCK**3 and 1 <= vm.blocks <= 4


def test_a_voxel_outside_the_map_is_unknown_not_another_blocks():
    from shared.voxels import VoxelMap

    vm = VoxelMap([0, 0, 0], [4, 4, 4], 0.2)
    vm.integrate([2, 2, 2], np.array([[0.1, 0.1, 0.1], [3.9, 3.9, 3.9]]))
    assert vm.occupied_at([[0.1, 0.1, 0.1], [3.9, 3.9, 3.9]]).all()
    outside = [[-0.1, 0.1, 0.1], [4.1, 3.9, 3.9], [0.1, -3.9, 0.1], [3.9, 3.9, 40.0]]
    assert (vm.log_odds(np.floor(np.array(outside) / 0.2).astype(int)) == 0).all()
    assert not vm.occupied_at(outside).any()


def test_the_grounds_returns_clear_the_space_above_it_and_mark_nothing():
    world = parse_world({"name": "open", "bounds": {"min": [0, 0], "max": [20, 20]}, "altitude": 1.0,
                         "start": [10, 10, 1], "goal": [15, 10, 1], "obstacles": []})
    lidar = CloudSim(world, LidarParams(model="vlp16"))
    at = np.array([10.0, 10.0, 1.0])
    points = world_points(lidar, at)
    assert len(points) > 5000 and np.abs(points[:, 2]).max() < 0.05  # every return is the ground's
    vm = VoxelMap([-10, -10, 0], [40, 40, 3], 0.2, max_range_m=12.0)  # (a ray leaving the map is dropped)
    added, _ = vm.integrate(at, points, GROUND_M)
    assert len(added) == 0 and len(vm.occupied()) == 0
    # the air the rays crossed is seen free, down to the ground 4 m ahead (the -15 deg channel meets it at 3.7 m)
    below = [[14.0, 10.0, z] for z in (0.1, 0.3, 0.5, 0.7, 0.9)]
    assert np.all(vm.log_odds_at(below) < 0)
    taken_for_obstacles = VoxelMap([0, 0, 0], [20, 20, 3], 0.2, max_range_m=12.0)
    assert len(taken_for_obstacles.integrate(at, points)[0]) > 500  # without the filter: a ring of obstacles


def test_a_ground_ray_off_the_map_does_not_take_the_place_of_one_on_it():
    """Ground rays are walked one per end voxel; a ray ending off the map (dropped) must not stand for one ending on
    it whose flat voxel index it aliases (off the +y side, (i, ny + 2) aliased (i + 1, 2))."""
    vm = VoxelMap([0, 0, 0], [4, 4, 2], 0.2)  # 20 x 20 x 10 voxels
    origin = [2.0, 2.0, 1.0]
    off = [0.2 * 10 + 0.1, 0.2 * (20 + 2) + 0.1, 0.05]  # voxel (10, 22, 0): off the map
    on = [0.2 * 11 + 0.1, 0.2 * 2 + 0.1, 0.05]  # voxel (11, 2, 0), the flat index of (10, 22, 0)
    vm.integrate(origin, [off, on], GROUND_M)
    assert vm.log_odds_at([on])[0] < 0  # its ray was walked: the ground's end voxel seen free
