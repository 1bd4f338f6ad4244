"""Readiness and an honest outcome, without processes: the vehicle waits for the system, the outcome is physical."""

import numpy as np
import pytest

from agpf.mission.outcome import MissionOutcome
from services.vehicle_sim.node import at_goal
from services.vehicle_sim.offboard import MissionSequencer
from shared.world.model import known_world_document, load_world, world_document


def test_the_vehicle_does_not_arm_before_the_system_can_fly_it(link):
    ap, client = link
    seq = MissionSequencer(altitude_m=3.0, ready=False)

    def fly(seconds):
        for _ in range(int(seconds / 0.02)):
            for _ in range(5):
                ap.advance(0.004)
            client.poll(ap.time_s)
            sp = seq.step(ap.time_s, client, None)
            if sp is not None:
                client.send_setpoint(sp, int(ap.time_s * 1000))

    fly(10.0)  # however long the planners take (a cold cache took 8-9 s): on the ground, disarmed
    assert seq.phase == "PREFLIGHT" and not ap.armed and ap.quad.state.position[2] == 0.0
    assert not ap.events  # not even OFFBOARD was asked for
    seq.ready = True
    fly(6.0)
    assert seq.phase == "FLY" and ap.armed and abs(ap.quad.state.position[2] - 3.0) < 0.2


def test_the_vehicle_lands_only_where_planner_locals_setpoints_hold_the_goal():
    """No event decides a landing: the 50 Hz setpoints (planner_local's own key) must say GOAL_REACHED and hold
    a point the vehicle is at."""
    goal = (10.0, 10.0, 3.0)
    assert at_goal("GOAL_REACHED", goal, np.array([10.1, 9.9, 3.0]))
    assert not at_goal("FOLLOW_GLOBAL", goal, np.array([10.0, 10.0, 3.0]))
    assert not at_goal("GOAL_REACHED", goal, np.array([4.0, 4.0, 3.0]))
    assert not at_goal(None, goal, np.array([10.0, 10.0, 3.0])) and not at_goal("GOAL_REACHED", goal, None)


def _state(t, p, armed=True, landed=False):
    return {"stamp": t, "seq": 0, "position": list(p), "velocity": [0, 0, 0], "armed": armed, "mode": "OFFBOARD",
            "landed": landed, "mission_start_s": 0.0}


@pytest.mark.parametrize("where, reached", [((10.1, 9.8), True), ((3.0, 4.0), False)])
def test_reached_goal_is_where_the_vehicle_lands_not_an_event(where, reached):
    mission = MissionOutcome(load_world("map3"), "uav0")
    mission.on_event("agpf/uav0/event", {"stamp": 1.0, "source": "tool", "kind": "GOAL_REACHED", "detail": {}})
    for k in range(20):  # a flight at altitude, then down and disarmed at `where`
        mission.on_state("k", _state(0.1 * k, (where[0], where[1], 3.0)))
    assert not mission.landed
    mission.on_state("k", _state(3.0, (where[0], where[1], 0.0), armed=False, landed=True))
    assert mission.landed and mission.landed_at_goal(np.array([10.0, 10.0])) == reached
    mission.on_state("k", _state(4.0, (where[0], where[1], 0.5)))  # re-armed and airborne: not landed any more
    assert not mission.landed


def test_known_world_document_has_the_known_static_obstacles_only():
    for name in ("map3", "map4", "dyn1"):
        full, known = world_document(name), known_world_document(name)
        kept = {o["id"] for o in known["obstacles"]}
        assert kept == {o["id"] for o in full["obstacles"] if o.get("known", True) and not o.get("motion")}
        assert {k: v for k, v in known.items() if k != "obstacles"} == \
            {k: v for k, v in full.items() if k != "obstacles"}
        assert len(kept) < len(full["obstacles"])


def test_the_goal_registry_answers_the_newest_goal_on_the_map():
    from agpf.mission.supervisor import GoalRegistry
    from shared import messages as m
    from runtime.bus import MemoryBus

    bus, world = MemoryBus(), load_world("map3")
    registry = GoalRegistry(bus, "uav0", world.goal, world)
    tool = bus.publisher("agpf/uav0/mission/goal")

    def answer():
        [(_, data)] = bus.get("agpf/uav0/mission/goal")
        return m.decode("agpf.Goal", data)["position"]

    assert answer() == [10.0, 10.0]
    tool.put({"stamp": 0.0, "position": [8.0, 2.0]})
    assert answer() == [8.0, 2.0] and registry.position.tolist() == [8.0, 2.0]
    tool.put({"stamp": 0.0, "position": [1e6, -1e6]})  # off the map: no mission goal, nothing changes
    assert answer() == [8.0, 2.0]


def test_a_flight_low_over_open_ground_is_judged_for_collisions():
    """A 3-D route may fly below half the altitude; only take-off, landing and the ground itself go unjudged."""
    mission = MissionOutcome(load_world("map3"), "uav0")
    for k in range(10):  # at altitude, then down to 1 m (below half of map3's 3 m) into the wall's side
        mission.on_state("k", _state(0.1 * k, (1.0, 1.0, 3.0)))
    assert not mission.collided
    mission.on_state("k", _state(1.0, (5.4, 4.6, 1.0)))  # the wall's centre, at 1 m
    assert mission.collided and mission.min_static < 0.3
    landing = MissionOutcome(load_world("map3"), "uav0")
    landing.on_state("k", _state(0.0, (1.0, 1.0, 3.0)))
    landing.on_state("k", {**_state(0.5, (5.4, 4.6, 1.0)), "mode": "AUTO.LAND"})  # touch-down: not judged
    assert not landing.collided
