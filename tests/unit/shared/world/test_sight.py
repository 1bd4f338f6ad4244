"""The pre-flight check of a 3-D LiDAR's vertical field of view (shared/world/sight.py): an eave that a route
climbs into from below is out of a VLP-16's +-15 deg until the vehicle is there, not out of a Mid-360's."""

import numpy as np

from shared.lidar import SPINNING
from shared.world.geometry import Clearance
from shared.world.model import parse_world
from shared.world.sight import surface_points, unseen_on_route


def _world(eave_z: float):
    return parse_world({"name": "eave", "bounds": {"min": [0, 0], "max": [16, 10]}, "altitude": 2.0, "ceiling": 8.0,
                        "start": [2, 5, 2], "goal": [11, 5, 6], "obstacles": [
                            {"id": "building", "shape": "box", "center": [11, 5, 2.5], "size": [4, 6, 5]},
                            {"id": "eave", "shape": "box", "center": [7.75, 5, eave_z], "size": [2.5, 6, 0.2],
                             "known": False}]})


CLIMB = np.array([[2, 5, 2], [4, 5, 2.4], [7, 5, 5.6], [11, 5, 6.0]])  # steeply up through x 6.5-9 at 4.5-5.9 m
LEVEL = np.array([[2, 5, 2], [15, 5, 2.0]])


def _unseen(world, model, route=CLIMB):
    return unseen_on_route(world, route, SPINNING[model].elevations_deg, 8.0)


def test_an_eave_climbed_into_is_out_of_a_vlp16s_view_and_in_a_mid360s():
    world = _world(5.0)
    assert _unseen(world, "vlp16") == ["eave"]
    assert _unseen(world, "mid360") == []  # -7..+52 deg: it looks up
    assert _unseen(world, "os1-64") == []  # +-22.5 deg: from 2 m back it is within view


def test_what_the_route_does_not_run_into_or_meets_level_is_not_reported():
    assert _unseen(_world(5.0), "vlp16", LEVEL) == []  # 2.9 m under the eave: never within the body's reach
    assert _unseen(_world(2.1), "vlp16", LEVEL) == []  # an eave at the flight's height: seen from far back


def test_surface_points_lie_on_each_shape():
    world = parse_world({"name": "s", "bounds": {"min": [0, 0], "max": [10, 10]}, "altitude": 2.0,
                         "start": [1, 1, 2], "goal": [9, 9, 2], "obstacles": [
                             {"id": "b", "shape": "box", "center": [5, 5, 2], "size": [2, 1, 0.5], "yaw_deg": 30},
                             {"id": "c", "shape": "cylinder", "center": [2, 7, 1], "radius": 0.4, "height": 2},
                             {"id": "s", "shape": "sphere", "center": [7, 2, 3], "radius": 0.7}]})
    for o in world.obstacles:
        pts = surface_points(o)
        assert len(pts) >= 16
        c = Clearance([o])
        assert max(c.point(p) for p in pts) < 1e-3  # on (or in) the surface
        assert np.ptp(pts, axis=0).max() > 0.4  # spread over it
