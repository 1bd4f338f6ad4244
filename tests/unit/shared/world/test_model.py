"""World files: validation names the bad field; poses over time; FCL clearance."""

import json
import math

import numpy as np
import pytest

from shared.errors import WorldError
from shared.world.geometry import Clearance
from shared.world.model import builtin_world_names, load_world, parse_world


def doc(**changes):
    base = {"name": "t", "bounds": {"min": [0, 0], "max": [10, 10]}, "altitude": 3.0,
            "start": [1, 1, 3], "goal": [9, 9, 3],
            "obstacles": [{"id": "b", "shape": "box", "center": [5, 5, 2.5], "size": [2, 2, 5]}]}
    base.update(changes)
    return base


def test_builtin_worlds_load():
    """Every built-in world is valid; map1 and map2 are among them."""
    names = builtin_world_names()
    assert {"map1", "map2"} <= set(names)
    for name in names:
        assert load_world(name).name == name


@pytest.mark.parametrize("obstacle, field, words", [
    ({"id": "c", "shape": "cylinder", "center": [1, 1, 1], "height": 2}, "world.obstacles[0]", "radius"),
    ({"id": "c", "shape": "cylinder", "center": [1, 1, 1], "radius": -1, "height": 2},
     "world.obstacles[0].radius", "minimum of 0"),
    ({"id": "c", "shape": "cylinder", "center": [1, 1, 1], "radius": 1, "height": 2, "size": [1, 1, 1]},
     "world.obstacles[0]", "unexpected field 'size'"),
    ({"id": "c", "shape": "cone", "center": [1, 1, 1]}, "world.obstacles[0].shape", "cone"),
    ({"id": "c", "shape": "sphere", "center": [1, 1], "radius": 1}, "world.obstacles[0].center", "short"),
])
def test_bad_obstacle_names_its_field(obstacle, field, words):
    """A bad obstacle is rejected with the field's path and the problem."""
    with pytest.raises(WorldError) as err:
        parse_world(doc(obstacles=[obstacle]))
    assert err.value.field == field
    assert words in err.value.problem


def test_semantic_checks():
    """Duplicate ids, inverted bounds and a start outside the bounds are rejected by name."""
    two = [{"id": "a", "shape": "sphere", "center": [1, 1, 1], "radius": 1}] * 2
    with pytest.raises(WorldError, match=r"obstacles\[1\]\.id: duplicate id 'a'"):
        parse_world(doc(obstacles=two))
    with pytest.raises(WorldError, match="world.bounds: min x"):
        parse_world(doc(bounds={"min": [5, 0], "max": [1, 10]}))
    with pytest.raises(WorldError, match="world.start"):
        parse_world(doc(start=[-3, 1, 3]))
    with pytest.raises(WorldError, match="missing required field 'altitude'"):
        d = doc()
        del d["altitude"]
        parse_world(d)


def test_bad_files(tmp_path):
    """Unreadable, non-JSON and missing files give a WorldError, never a traceback."""
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(WorldError, match="invalid JSON at line 1"):
        load_world(bad)
    with pytest.raises(WorldError, match="neither a file nor a built-in"):
        load_world(tmp_path / "missing.json")
    good = tmp_path / "good.json"
    good.write_text(json.dumps(doc()))
    assert load_world(good).name == "t"


def test_motion_pose_and_velocity():
    """A moving obstacle waits until start_s, moves at its speed, stops at the end (or loops)."""
    moving = {"id": "d", "shape": "sphere", "center": [0, 0, 3], "radius": 0.3,
              "motion": {"waypoints": [[0, 0], [4, 0], [4, 3]], "speed": 2.0, "start_s": 1.0}}
    w = parse_world(doc(obstacles=[moving]))
    o = w.obstacles[0]
    assert np.allclose(o.center_at(0.5), [0, 0, 3]) and np.allclose(o.velocity_at(0.5), 0)
    assert np.allclose(o.center_at(2.0), [2, 0, 3]) and np.allclose(o.velocity_at(2.0), [2, 0, 0])
    assert np.allclose(o.center_at(4.0), [4, 2, 3]) and np.allclose(o.velocity_at(4.0), [0, 2, 0])
    assert np.allclose(o.center_at(100.0), [4, 3, 3]) and np.allclose(o.velocity_at(100.0), 0)
    looped = dict(moving, motion={**moving["motion"], "loop": True})
    o = parse_world(doc(obstacles=[looped])).obstacles[0]
    assert np.allclose(o.center_at(1.0 + 12.0 / 2.0), [0, 0, 3])  # perimeter 4 + 3 + 5 = 12 m at 2 m/s


def test_clearance_matches_geometry():
    """FCL distances agree with the analytic distance to a box, a cylinder and a sphere."""
    w = parse_world(doc(obstacles=[
        {"id": "b", "shape": "box", "center": [5, 5, 2.5], "size": [2, 2, 5], "yaw_deg": 45},
        {"id": "c", "shape": "cylinder", "center": [1, 8, 2], "radius": 0.5, "height": 4},
        {"id": "s", "shape": "sphere", "center": [8, 1, 3], "radius": 1.0}]))
    clear = Clearance(w.obstacles)
    assert clear.point([5 + math.sqrt(2) + 0.5, 5, 3]) == pytest.approx(0.5, abs=1e-4)  # box corner at 45 deg
    assert clear.point([1, 6.5, 3]) == pytest.approx(1.0, abs=1e-4)
    assert clear.point([8, 3, 3]) == pytest.approx(1.0, abs=1e-4)
    assert clear.point([5, 5, 3]) == 0.0  # inside
    assert clear.path([[1, 5], [3, 5]], 3.0) == pytest.approx(5 - math.sqrt(2) - 3, abs=1e-4)  # ends at (3, 5)
