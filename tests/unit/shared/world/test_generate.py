"""Seeded random worlds (shared/world/generate.py)."""

def test_scenario_generator_is_seeded_and_keeps_a_way_round():
    from shared.world.generate import _surface_gap, random_scenario_doc
    a, b = random_scenario_doc(3), random_scenario_doc(3)
    assert a == b
    obstacles = a["obstacles"]
    assert any(not o["known"] for o in obstacles)
    static = [o for o in obstacles if "motion" not in o]
    for i, o in enumerate(static):
        for q in static[i + 1:]:
            assert _surface_gap(o, q) >= 1.6 - 1e-9
    assert any("motion" in o for o in random_scenario_doc(1, moving=True)["obstacles"])


def test_the_heights_suite_puts_the_goal_on_a_pad_under_a_ceiling_with_a_way_there():
    from shared.planning.params import PlannerParams
    from shared.planning.volume import VolumeMap, VolumeParams
    from shared.world.generate import _all_known, heights_scenario_doc
    from shared.world.model import parse_world

    assert heights_scenario_doc(4) == heights_scenario_doc(4)
    for seed in range(4):
        doc = heights_scenario_doc(seed)
        world = parse_world(doc)
        pad = next(o for o in world.obstacles if o.id == "pad")
        assert world.ceiling_m > world.altitude_m and world.goal_off_altitude
        assert abs(world.goal[2] - (pad.z_range[1] + 1.0)) < 0.01 and world.ground_at(*world.goal) == pad.z_range[1]
        truth = _all_known(doc, [o for o in doc["obstacles"] if "motion" not in o])
        assert VolumeMap(truth, PlannerParams(), VolumeParams()).plan([*world.start[:2], world.altitude_m],
                                                                       world.goal).success


def test_the_terrain_suite_stands_its_obstacles_on_the_ground_with_a_way_over():
    import numpy as np

    from shared.planning.params import PlannerParams
    from shared.planning.volume import VolumeMap, VolumeParams
    from shared.world.generate import _all_known, terrain_scenario_doc
    from shared.world.model import is_terrain, parse_world

    assert terrain_scenario_doc(2) == terrain_scenario_doc(2)
    for seed in range(3):
        doc = terrain_scenario_doc(seed)
        world = parse_world(doc)
        assert world.terrain is not None and world.terrain.heights.max() > 0 and VolumeParams().flies_volume(world)
        assert float(world.terrain.height_at(*world.start[:2])) == 0.0  # it takes off from flat ground
        unknown = [o for o in world.obstacles if not o.known]
        assert unknown and not any(is_terrain(o) for o in unknown)
        for o in unknown:  # standing on the ground (or a canopy on its trunk), not floating
            ground = float(world.terrain.height_at(*o.center[:2]))
            assert o.z_range[0] <= ground + 1e-6 or any(t.id == f"{o.id}-trunk" for t in unknown)
        truth = _all_known(doc, doc["obstacles"])
        goal = [*world.goal[:2], world.goal_height(world.goal)]
        assert VolumeMap(truth, PlannerParams(), VolumeParams()).plan([*world.start[:2], world.altitude_m],
                                                                       goal).success
        assert np.isclose(goal[2], world.terrain.height_at(*world.goal[:2]) + world.min_agl_m) \
            or goal[2] == world.altitude_m  # on the ground: flown to at the floor there (or the altitude)


def test_the_corridors_suite_leaves_no_way_past_a_mover_beside_but_one_over_or_under():
    import numpy as np

    from shared.world import generate as g
    from shared.world.model import parse_world

    assert g.corridor_scenario_doc(5) == g.corridor_scenario_doc(5)
    kinds = set()
    for seed in range(12):
        doc = g.corridor_scenario_doc(seed)
        world = parse_world(doc)
        movers = [o for o in world.obstacles if o.is_moving]
        assert movers and world.ceiling_m is not None
        walls = [o for o in world.obstacles if not o.is_moving]
        ys = sorted({round(float(o.center[1]), 2) for o in walls})
        width = ys[-1] - ys[0] - 0.2  # between the walls' inner faces
        for m in movers:
            kinds.add(m.id.split("-")[1])
            assert width / 2 - 0.3 < m.radius + 0.3  # beside it, the body cannot pass
            assert m.center_at(1e3)[2] == m.center[2]  # level: in the flight band
    assert kinds == set(g.CORRIDOR_KINDS)
    # the vertical escape check: a sphere head-on at the vehicle's height, a ceiling just over it, none
    t = np.arange(0.0, 10.0, 0.05)
    vehicle = np.column_stack([t, np.zeros_like(t)])
    mover = np.column_stack([12.0 - t, np.zeros_like(t), np.full_like(t, 2.0)])
    assert g._vertical_escape_exists(t, vehicle, mover, 0.4, 60, 2.0, 0.5, 4.0, 0.05)
    assert not g._vertical_escape_exists(t, vehicle, mover, 0.4, 60, 2.0, 1.9, 2.3, 0.05)
