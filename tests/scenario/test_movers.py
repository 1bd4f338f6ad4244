"""Moving obstacles the paper does not fly: one overtaking from behind, one that waits beside the route and then
starts across it (the built-in worlds `overtake` and `waitstart`), and the movers suite's generator."""

from pathlib import Path

import numpy as np
import pytest

from agpf.bench.encounters import encounters, sector
from agpf.mission.simulate import run_sim
from services.settings import parse_tree
from shared.world import generate as g
from shared.world.model import load_world, parse_world

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.mark.parametrize("name", ["overtake", "waitstart"])
def test_the_vehicle_gets_out_of_a_movers_way(name):
    world = load_world(name)
    run = run_sim(world, "agpf")
    res = run.result
    assert res["reached_goal"] and not res["collided"], res["reason"]
    assert res["min_dynamic_distance_m"] > res["collision_threshold_m"]
    (e,) = encounters(world, run.trajectory, 1.0)
    assert sector(e["bearing_deg"]) == {"overtake": "behind", "waitstart": "beside"}[name]
    assert not e["touched"]


@pytest.mark.parametrize("name", ["movers35_3mps", "movers7_3mps"])
def test_at_3_mps_the_vehicle_neither_brakes_nor_stays_in_a_movers_way(name):
    """Two worlds of the movers suite at cruise 3 m/s (tests/data): in seed 35 a sphere overtakes at 4.4 m/s from
    behind, and the envelope had braked the vehicle for its conflict ahead; in seed 7 a sphere comes head-on at
    0.55 x, and the last path had been kept into its way while the avoidance's turn was too tight. Both hit."""
    world = load_world(str(DATA / f"{name}.json"))
    res = run_sim(world, "agpf", parse_tree(["local.cruise_mps=3"])).result
    assert res["reached_goal"] and not res["collided"], res["reason"]
    assert res["min_dynamic_distance_m"] > res["collision_threshold_m"]


@pytest.mark.parametrize("name", ["wide7_3mps", "wide8_3mps"])
def test_at_3_mps_the_vehicle_flies_its_setpoints_closely_enough_to_clear_static_obstacles(name):
    """Two worlds of the widened suite at cruise 3 m/s (tests/data, no movers): the vehicle flew on at 0.4-0.9
    m/s faster than setpoints that slowed and turned for an obstacle, and grazed it (0.29 m, 0.28 m) until the
    setpoints closed its velocity error (local.closing_per_s)."""
    world = load_world(str(DATA / f"{name}.json"))
    res = run_sim(world, "agpf", parse_tree(["local.cruise_mps=3"])).result
    assert res["reached_goal"] and not res["collided"], res["reason"]
    assert res["min_clearance_m"] > res["collision_threshold_m"] + 0.05


def test_at_3_mps_the_route_avoids_a_gap_planner_local_cannot_fly():
    """Movers seed 20 at 3 m/s (tests/data): the route went between a cylinder and a box at global.inflate_m, a gap
    planner_local's margins at 3 m/s close; it went between AVOID_STATIC and RETURN in front of it for 45 s, to the
    time limit. The route now keeps the local planner's margin at its speed."""
    world = load_world(str(DATA / "movers20_3mps.json"))
    res = run_sim(world, "agpf", parse_tree(["local.cruise_mps=3"])).result
    assert res["reached_goal"] and not res["collided"], res["reason"]
    assert res["sim_time_s"] < 30.0  # the straight way is 19 m: no dithering in front of the gap


def test_the_movers_suite_has_every_kind_and_each_mover_a_way_out():
    kinds, counts = set(), []
    for seed in range(30):
        doc = g.movers_scenario_doc(seed)
        world = parse_world(doc)
        movers = [o for o in doc["obstacles"] if "motion" in o]
        statics = [o for o in doc["obstacles"] if "motion" not in o]
        counts.append(len(movers))
        for m in movers:
            kinds.add(m["id"].split("-", 1)[1])
            p0, p1 = (np.array(w, dtype=float) for w in m["motion"]["waypoints"])
            line = p0 + np.linspace(0.0, 1.0, 200)[:, None] * (p1 - p0)
            assert g._gap(line, statics).min() >= m["radius"] + 0.3 - 0.1  # it flies through nothing
            assert min(np.hypot(*(p - world.start[:2])) for p in (p0, p1)) >= 3.0
    assert kinds == set(g.MOVER_KINDS)
    assert max(counts) <= 3 and sum(c > 0 for c in counts) >= 27  # a crowded layout may leave room for none


def test_the_generators_escape_check_refuses_a_mover_there_is_no_escape_from():
    """Its check can say no: a fast mover in a corridor the vehicle cannot leave sideways, or one that starts
    right beside the route the moment the vehicle arrives."""
    route = np.column_stack([np.linspace(0.0, 20.0, 201), np.full(201, 2.0)])
    s = np.linspace(0.0, 20.0, 201)
    walls = [{"shape": "box", "center": [10.0, 0.9, 3.0], "size": [30.0, 0.6, 6.0]},
             {"shape": "box", "center": [10.0, 3.1, 3.0], "size": [30.0, 0.6, 6.0]}]
    assert not g._escape_exists(route, s, 1.0, [20.0, 2.0], [-5.0, 2.0], 2.0, 0.0, 0.4, walls)  # head-on, boxed in
    assert g._escape_exists(route, s, 1.0, [20.0, 2.0], [-5.0, 2.0], 2.0, 0.0, 0.4, [])  # in the open: it can
    assert not g._escape_exists(route, s, 1.0, [10.0, 3.2], [10.0, -4.0], 1.0, 9.6, 0.4, [])  # starts too late
    assert g._escape_exists(route, s, 1.0, [10.0, 3.5], [10.0, -4.0], 1.0, 8.3, 0.4, [])  # 2 s before: it can


def test_the_escape_check_allows_no_speed_the_envelope_forbids(monkeypatch):
    """At 3 m/s cruise the escape may speed up to the envelope's open-space speed, not to 1.5 x cruise: an
    overtaker at 4 m/s in a corridor is outrun at 4.5 m/s, which the vehicle cannot fly (the world is redrawn)."""
    from services.planner_local.envelope import max_open_speed
    from services.planner_local.params import LocalParams

    assert max_open_speed(LocalParams()) - 0.01 <= g.ESCAPE_MAX_MPS <= max_open_speed(LocalParams())
    route = np.column_stack([np.linspace(0.0, 120.0, 1201), np.full(1201, 2.0)])
    s = np.linspace(0.0, 120.0, 1201)
    walls = [{"shape": "box", "center": [60.0, 0.9, 3.0], "size": [300.0, 0.6, 6.0]},
             {"shape": "box", "center": [60.0, 3.1, 3.0], "size": [300.0, 0.6, 6.0]}]
    overtaker = ([-30.0, 2.0], [200.0, 2.0], 4.0, 0.0, 0.4, walls)
    assert not g._escape_exists(route, s, 3.0, *overtaker)
    monkeypatch.setattr(g, "ESCAPE_MAX_MPS", 10.0)
    assert g._escape_exists(route, s, 3.0, *overtaker)  # only a speed above the envelope's gets away


def test_an_encounter_that_ends_the_flight_in_a_collision_is_reported_touched():
    """The record is 10 Hz and a collided flight ends at the collision, between two samples: that last moment
    counts (movers seed 33 at 3 m/s: closest 0.023 m at the sample before, touched at the end)."""
    world = load_world("overtake")
    mover = next(o for o in world.obstacles if o.is_moving)
    t_hit = mover.motion.start_s + 2.036
    t = np.append(np.arange(0.0, t_hit - 0.05, 0.1), t_hit)
    far = np.array([world.start[0], world.start[1] + 6.0])  # out of its way until the last moment
    xy = np.tile(far, (len(t), 1))
    xy[-1] = mover.center_at(t_hit)[:2]
    (e,) = encounters(world, np.column_stack([t, xy, np.full(len(t), world.altitude_m)]), 1.0)
    assert e["touched"] and e["min_gap_m"] < 0


def test_an_encounter_is_measured_whatever_the_flights_last_time():
    """A flight whose last time falls on the 20 ms resampling grid (2.3 s here, as 23 samples of 0.1 s add up)
    had that moment twice, and the report's velocities divided by the zero time between them."""
    world = load_world("overtake")
    t = np.arange(24) * 0.1  # 0.1 s steps from the start, ending on the grid
    assert np.arange(t[0], t[-1], 0.02)[-1] == t[-1]  # the grid holds the last time itself
    xy = np.tile([world.start[0], world.start[1]], (len(t), 1)) + np.outer(t, [1.0, 0.0])
    rows = encounters(world, np.column_stack([t, xy, np.full(len(t), world.altitude_m)]), 1.0)
    assert rows and all(np.isfinite(r["min_gap_m"]) for r in rows)


def test_a_flight_that_collides_between_two_records_is_reported_touched_by_the_mover_that_hit_it():
    """The movers suite's seed 15 at 3 m/s (tests/data, a failure left): a sphere overtaking at 2 x touches the
    vehicle 64 ms after a 10 Hz record. The collision's moment is recorded, so the encounters report names the
    mover that touched it (it had said 0.11 m, untouched, from the record before)."""
    world = load_world(str(DATA / "movers15_3mps.json"))
    run = run_sim(world, "agpf", parse_tree(["local.cruise_mps=3"]))
    assert run.result["collided"], "seed 15 now lands: freeze another world whose collision falls between records"
    assert run.trajectory[-1, 0] == pytest.approx(run.result["collision_t_s"])
    touched = [e for e in encounters(world, run.trajectory, 3.0) if e["touched"]]
    assert [(e["kind"], sector(e["bearing_deg"])) for e in touched] == [("overtake", "behind")]
