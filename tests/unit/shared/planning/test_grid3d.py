"""The voxel grid of the 3-D search (shared/planning/grid3d.py): it holds every voxel an obstacle reaches, and
every voxel within the inflation of one (3-D distance, FCL), whatever the shape, height or yaw."""

import fcl
import numpy as np

from shared.planning.grid3d import voxelize
from shared.world.geometry import fcl_object
from shared.world.model import parse_world


def _world(seed):
    rng = np.random.default_rng(seed)
    obstacles = [
        {"id": "box", "shape": "box", "center": [2.0, 2.5, 1.2], "size": [1.2, 0.4, 0.7],
         "yaw_deg": float(rng.uniform(0, 180))},
        {"id": "post", "shape": "cylinder", "center": [4.2, 1.5, 0.9], "radius": 0.3, "height": 1.8},
        {"id": "ball", "shape": "sphere", "center": [4.0, 4.2, 2.1], "radius": float(rng.uniform(0.4, 0.7))}]
    return parse_world({"name": "v", "bounds": {"min": [0, 0], "max": [6, 6]}, "altitude": 1.5, "start": [0.5, 0.5, 1.5],
                        "goal": [5.5, 5.5, 1.5], "obstacles": obstacles})


def test_every_voxel_an_obstacle_reaches_or_comes_within_the_inflation_of_is_marked():
    for seed in range(3):
        world = _world(seed)
        grid = voxelize(world.obstacles, [0, 0, 0], [6, 6, 3.5], cell_m=0.25, inflate_m=0.4)
        assert grid.shape == (14, 24, 24)
        probe = fcl.CollisionObject(fcl.Sphere(1e-4), fcl.Transform())
        objects = [fcl_object(o) for o in world.obstacles]
        iz, iy, ix = np.meshgrid(*(np.arange(n) for n in grid.shape), indexing="ij")
        voxels = np.column_stack([ix.ravel(), iy.ravel(), iz.ravel()])
        centres = grid.centres(voxels)
        inside = np.zeros(len(voxels), bool)
        near = np.zeros(len(voxels), bool)
        for i, p in enumerate(centres):
            probe.setTranslation(p)
            d = min(fcl.distance(probe, o, fcl.DistanceRequest(), fcl.DistanceResult()) for o in objects)
            inside[i], near[i] = d <= 0.0, d <= 0.4
        marked = grid.occupied[voxels[:, 2], voxels[:, 1], voxels[:, 0]]
        inflated = grid.inflated[voxels[:, 2], voxels[:, 1], voxels[:, 0]]
        assert inside.sum() > 30 and marked[inside].all() and inflated[near].all() and inflated[marked].all()
        # and not everything: the inflation is at most sqrt 2 x inflate_m + a voxel's diagonal
        assert not inflated[~near].all() and inflated.mean() < 0.35
