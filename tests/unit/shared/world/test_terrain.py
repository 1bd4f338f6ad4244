"""Terrain as a height field (a world's `terrain`): its boxes are the field exactly, the floor follows it by
min_agl, and a bad field is refused with its field named."""

import numpy as np
import pytest

from shared.errors import WorldError
from shared.world.geometry import Clearance
from shared.world.model import is_terrain, load_world, parse_world


def _doc(heights, **extra):
    return {"name": "t", "bounds": {"min": [0, 0], "max": [10, 8]}, "altitude": 3.0, "start": [0.5, 0.5, 3],
            "goal": [9.5, 7.5, 3], "terrain": {"origin": [1, 1], "cell_m": 0.5, "heights": heights},
            "obstacles": [], **extra}


def _column_top(world, x, y):
    """The highest terrain box over (x, y), by the boxes' own sections (0 where none)."""
    tops = [o.z_range[1] for o in world.obstacles if is_terrain(o)
            and o.section_sdf(np.array(x), np.array(y), o.center[2]) <= 0.0]
    return max(tops, default=0.0)


def test_the_boxes_are_the_height_field_and_equal_runs_are_one_box():
    rng = np.random.default_rng(4)
    heights = np.round(rng.uniform(0, 3, (9, 12)) * 2) / 2  # 0.5 m steps: equal neighbours to join
    heights[:, :4] = 1.5  # a flat stretch: one box
    world = parse_world(_doc(heights.tolist()))
    boxes = [o for o in world.obstacles if is_terrain(o)]
    assert len(boxes) < np.count_nonzero(heights)  # joined
    flat = [o for o in boxes if o.z_range[1] == 1.5 and o.size[0] >= 2.0 - 1e-9 and o.size[1] >= 4.5 - 1e-9]
    assert flat  # the flat stretch, 4 cells x 9 rows of 0.5 m, is one box
    for _ in range(400):  # every point of the field: its height, from the boxes and from height_at
        x, y = rng.uniform(0.9, 7.1), rng.uniform(0.9, 5.6)
        i, j = int((x - 1) // 0.5), int((y - 1) // 0.5)
        if abs((x - 1) / 0.5 - round((x - 1) / 0.5)) < 1e-6 or abs((y - 1) / 0.5 - round((y - 1) / 0.5)) < 1e-6:
            continue  # on a cell's edge
        want = heights[j, i] if 0 <= i < 12 and 0 <= j < 9 else 0.0
        assert _column_top(world, x, y) == pytest.approx(want)
        assert float(world.terrain.height_at(x, y)) == pytest.approx(want)
    # no two boxes overlap: their volumes add up to the field's
    volume = sum(float(np.prod(o.size)) for o in boxes)
    assert volume == pytest.approx(heights.sum() * 0.25)


def test_exact_distance_to_the_terrain_from_its_boxes():
    world = parse_world(_doc([[0, 2.0, 2.0], [0, 0, 1.0]]))  # cells of 0.5 m from (1, 1)
    c = Clearance(world.obstacles)
    assert c.point([1.75, 1.25, 3.0]) == pytest.approx(1.0, abs=1e-5)  # above a 2 m cell
    assert c.point([1.75, 1.75, 1.0]) == pytest.approx(0.25, abs=1e-5)  # beside it, at 1 m: 0.25 m across


def test_the_floor_follows_the_terrain_by_min_agl_and_a_goal_on_it_is_landed_on():
    world = parse_world(_doc([[2.0] * 4] * 4, min_agl=1.5, floor=0.5))
    assert float(world.floor_at(1.5, 1.5)) == pytest.approx(3.5)  # 2 m of ground + 1.5 m
    assert float(world.floor_at(8.0, 6.0)) == pytest.approx(1.5)  # off the field: min_agl above the ground at 0
    assert float(parse_world(_doc([[2.0]], floor=2.5)).floor_at(8.0, 6.0)) == pytest.approx(2.5)  # the higher
    assert world.goal_height([1.5, 1.5, 0.0]) == pytest.approx(3.5)  # on the ground: flown to at the floor there
    assert world.goal_height([1.5, 1.5, 4.2]) == pytest.approx(4.2)  # above it: its own height
    assert world.goal_height([8.0, 6.0, 0.0]) == pytest.approx(3.0)  # on flat ground: at the altitude
    assert world.ground_at(1.5, 1.5, 2.2) == pytest.approx(2.0)  # the vehicle rests on the terrain


def test_a_floor_or_min_agl_the_body_cannot_fly_is_limited_and_said():
    world = parse_world(_doc([[2.0] * 4] * 4, min_agl=0.2, floor=0.1))
    assert world.min_agl_m == pytest.approx(0.45) and world.floor_m == pytest.approx(0.45)
    assert float(world.floor_at(1.5, 1.5)) == pytest.approx(2.45)  # not 2.2: the body within 0.1 m of the ground
    assert [w.split()[0] for w in world.limits] == ["world.floor", "world.min_agl"]
    assert "0.2 m is flown at 0.45 m" in world.limits[1]
    assert parse_world(_doc([[2.0]], min_agl=0.45)).limits == ()


@pytest.mark.parametrize("change, field, words", [
    (lambda d: d["terrain"]["heights"].append([1.0]), "world.terrain.heights", "same number"),
    (lambda d: d["terrain"].update(cell_m=0), "world.terrain.cell_m", "0"),
    (lambda d: d["terrain"]["heights"][0].__setitem__(0, -1), "world.terrain.heights[0][0]", "-1"),
    (lambda d: d["obstacles"].append({"id": "terrain.3", "shape": "sphere", "center": [5, 5, 5], "radius": 0.3}),
     "world.obstacles", "terrain.N"),
    (lambda d: d.update(start=[1.2, 1.2, 3]), "world.start", "cannot take off"),  # on a 3 m cell, min_agl 0.5
])
def test_a_bad_terrain_names_its_field(change, field, words):
    doc = _doc([[3.0, 1.0], [1.0, 1.0]])
    change(doc)
    with pytest.raises(WorldError) as err:
        parse_world(doc)
    assert err.value.field == field and words in err.value.problem


def test_the_builtin_valley_is_terrain_flown_in_3d():
    from shared.planning.volume import VolumeParams

    world = load_world("valley")
    assert world.terrain is not None and VolumeParams().flies_volume(world)
    assert world.goal_height(world.goal) == pytest.approx(world.terrain.height_at(*world.goal[:2]) + world.min_agl_m)
