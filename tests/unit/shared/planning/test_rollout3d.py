"""The AGPF rollout in 3-D (shared/planning/rollout3d.py): along the 3-D A* waypoints, over a wall and under a
beam, to the goal, clear of every solid (FCL), with the repulsion's part along the attraction removed."""

import fcl
import numpy as np

from shared.planning.astar3d import astar3d
from shared.planning.grid3d import voxelize
from shared.planning.params import PlannerParams
from shared.planning.rollout3d import rollout3d, surface_cloud
from shared.world.geometry import fcl_object
from shared.world.model import parse_world

WORLD = {"name": "hop", "bounds": {"min": [0, 0], "max": [20, 8]}, "altitude": 2.0, "start": [1, 4, 2],
         "goal": [19, 4, 2], "obstacles": [  # a wall across, 3 m high, a 0.3 m beam across at 1.4-1.7 m
             {"id": "wall", "shape": "box", "center": [7, 4, 1.5], "size": [0.4, 8, 3.0]},
             {"id": "beam", "shape": "box", "center": [13, 4, 1.55], "size": [0.3, 8, 0.3]},
             {"id": "ball", "shape": "sphere", "center": [16, 3, 2.2], "radius": 0.8}]}


def _clearance(world, path) -> float:
    probe = fcl.CollisionObject(fcl.Sphere(1e-3), fcl.Transform())
    objects = [fcl_object(o) for o in world.obstacles]
    best = np.inf
    for q in path[::5]:
        probe.setTranslation(np.asarray(q, float))
        best = min(best, *(fcl.distance(probe, o, fcl.DistanceRequest(), fcl.DistanceResult()) for o in objects))
    return best


def test_the_rollout_follows_the_3d_route_over_and_under_to_the_goal_clear_of_every_solid():
    world = parse_world(WORLD)
    P = PlannerParams()
    grid = voxelize(world.obstacles, [0, 0, 0], [20, 8, 6], 0.25, 0.5)
    cells, _, _ = astar3d(grid.inflated, grid.voxel_of(world.start), grid.voxel_of(world.goal), 0.5)
    wps = grid.centres(cells)
    path, reason = rollout3d(world.start, world.goal, wps, surface_cloud(grid, P.d_O), grid, P, 20000)
    assert reason == "reached" and np.allclose(path[-1], world.goal)
    over = path[np.abs(path[:, 0] - 7.0) < 0.2]
    assert over[:, 2].min() > 3.3  # over the wall (its top at 3 m)
    under = path[np.abs(path[:, 0] - 13.0) < 0.15]
    assert under[:, 2].max() < 1.4 - 0.3 or under[:, 2].min() > 1.7 + 0.3  # under or over the beam, body clear
    assert _clearance(world, path) > 0.3  # the body's radius
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() < 1.1 * np.linalg.norm(np.diff(wps, axis=0),
                                                                                      axis=1).sum()


def test_the_repulsion_along_the_attraction_is_removed():
    """A wall straight ahead across the waypoints: AGPF does not turn back from it (Eq. 11-13); the straight line
    of waypoints through a gap in it is flown through."""
    doc = {"name": "gap", "bounds": {"min": [0, 0], "max": [10, 6]}, "altitude": 2.0, "start": [1, 3, 2],
           "goal": [9, 3, 2], "obstacles": [
               {"id": "low", "shape": "box", "center": [5, 3, 0.65], "size": [0.3, 6, 1.3]},
               {"id": "high", "shape": "box", "center": [5, 3, 3.7], "size": [0.3, 6, 2.0]}]}  # a slot 1.3-2.7 m
    world = parse_world(doc)
    P = PlannerParams()
    grid = voxelize(world.obstacles, [0, 0, 0], [10, 6, 5], 0.1, 0.3)
    wps = np.linspace(world.start, world.goal, 81)
    path, reason = rollout3d(world.start, world.goal, wps, surface_cloud(grid, P.d_O), grid, P, 5000)
    assert reason == "reached"
    assert np.all(np.diff(path[:, 0]) > 0)  # never a step back: the repulsion head-on is removed
    assert np.abs(path[:, 2] - 2.0).max() < 0.05  # the slot's two faces push equally: the middle
