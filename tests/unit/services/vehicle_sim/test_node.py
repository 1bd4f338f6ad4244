"""vehicle_sim's node without a bus or a socket: a fake autopilot link stands in for MAVLink."""

import numpy as np

from services.vehicle_sim.node import CLOCK, EVENT, STATE, TRUTH, VehicleNode
from shared.world.model import load_world


class FakeLink:
    """An autopilot that flies every setpoint at once: enough to step the companion's logic."""

    def __init__(self):
        self.position, self.velocity = np.zeros(3), np.zeros(3)
        self.attitude = (0.0, 0.0, 0.0)
        self.armed, self.mode, self.landed_state, self.connected = False, "AUTO.LOITER", 1, True
        self.calls: list[str] = []
        self.intervals: dict[int, float] = {}
        self.sent = []

    def send_setpoint(self, sp, time_boot_ms=0):
        self.sent.append(sp)
        if self.armed and self.mode == "OFFBOARD":
            self.position = np.asarray(sp.position, dtype=float).copy()
            self.landed_state = 1 if self.position[2] <= 0 else 2

    def set_offboard(self):
        self.calls.append("offboard")
        self.mode = "OFFBOARD"

    def set_message_interval(self, message_id, interval_s):
        self.intervals[message_id] = interval_s  # a stream rate, not a flight command

    def arm(self):
        self.calls.append("arm")
        self.armed = True

    def land(self):
        self.calls.append("land")
        self.mode, self.position[2], self.armed, self.landed_state = "AUTO.LAND", 0.0, False, 1


def setpoint(t, xy, mode="FOLLOW_GLOBAL", z=3.0):
    return {"stamp": t, "seq": 0, "position": [xy[0], xy[1], z], "velocity": None, "acceleration": None,
            "yaw_rad": None, "mode": mode}


def test_a_whole_mission_waits_for_the_planner_flies_its_setpoints_and_lands_at_the_goal():
    world = load_world("map3")
    link = FakeLink()
    node = VehicleNode(world, link)
    t, kinds = 0.0, []

    def tick():
        nonlocal t
        out = node.tick(t)
        assert [k for k, _ in out[:3]] == [TRUTH, STATE, CLOCK]  # the state of t before the tick of t
        kinds.extend(p["detail"].get("phase") for k, p in out if k == EVENT and p["kind"] == "PHASE")
        t = round(t + 0.02, 6)
        return out

    for _ in range(250):  # 5 s without a planner: on the ground, disarmed, not even OFFBOARD asked for
        tick()
    assert not link.calls and not link.armed and node.seq.phase == "PREFLIGHT"
    for _ in range(600):  # planner_local streams: take-off, then fly its setpoints
        assert node.on_setpoint(setpoint(t, (2.0, 2.0))) is None
        tick()
    assert link.calls[:2] == ["offboard", "arm"] and node.seq.phase == "FLY" and node.mission_start is not None
    assert np.allclose(link.position, [2, 2, 3])
    states = [p for k, p in tick() if k == STATE]
    assert states[0]["mission_start_s"] == node.mission_start
    for _ in range(50):  # the planner holds the goal: the vehicle lands
        node.on_setpoint(setpoint(t, (10.0, 10.0), "GOAL_REACHED"))
        tick()
    assert "land" in link.calls and kinds[-1] == "DONE"


def test_bad_setpoints_never_reach_the_autopilot_and_stale_ones_become_a_braking_hold():
    world = load_world("map3")
    link = FakeLink()
    node = VehicleNode(world, link)
    t = 0.0
    for k in range(400):
        node.on_setpoint(setpoint(t, (1.0, 1.0)))
        node.tick(t)
        t = round(t + 0.02, 6)
    assert node.seq.phase == "FLY"
    assert "bounds" in node.on_setpoint(setpoint(t, (1e4, 0.0)))  # off the map: refused
    assert node.on_setpoint({**setpoint(t, (1.0, 1.0)), "stamp": t + 100.0})  # from the future: refused
    link.velocity = np.array([2.0, 0.0, 0.0])
    for _ in range(20):  # 0.4 s without a fresh setpoint
        node.tick(t)
        t = round(t + 0.02, 6)
    hold = link.sent[-1]
    assert hold.acceleration is not None and hold.acceleration[0] < 0  # braking against the velocity
    assert node.on_setpoint(setpoint(t, (1.0, 1.0))) is None
    node.tick(t)
    assert node._own_hold is None and np.allclose(link.sent[-1].position, [1, 1, 3])


def test_the_planners_setpoints_reach_the_autopilot_as_they_come_once_it_flies_them():
    """In FLY, a setpoint that clears the guard goes out at once (not a tick later), and is not sent twice."""
    world = load_world("map3")
    link = FakeLink()
    node = VehicleNode(world, link)
    t = 0.0
    while node.seq.phase != "FLY":  # the planner streams from the start: take-off, climb
        node.on_setpoint(setpoint(t, (0.0, 0.0), z=0.0))
        node.tick(t)
        t = round(t + 0.02, 6)
    sent = len(link.sent)
    assert node.on_setpoint(setpoint(t, (0.3, 0.1))) is None
    assert len(link.sent) == sent + 1 and list(link.sent[-1].position[:2]) == [0.3, 0.1]  # before any tick
    node.tick(t)
    assert len(link.sent) == sent + 1  # the tick does not repeat it
    node.tick(round(t + 0.02, 6))  # a tick without a new setpoint streams the latest again (PX4 wants a stream)
    assert len(link.sent) == sent + 2


def test_the_state_is_an_estimate_and_the_truth_goes_apart():
    """With the realistic profile's state noise vehicle/state is off the truth by about its sigma, seeded; the
    truth goes on its own key, first; ideal noise gives the truth itself."""
    from services.vehicle_sim.estimate import StateEstimate, StateNoise

    world = load_world("map3")

    def errors(noise):
        link = FakeLink()
        link.position = np.array([1.0, 2.0, 3.0])
        node = VehicleNode(world, link, estimator=StateEstimate(noise))
        out = []
        for k in range(500):
            msgs = dict(node.tick(0.02 * k))
            truth, state = msgs[TRUTH], msgs[STATE]
            assert truth["position"] == [1.0, 2.0, 3.0]
            out.append(np.subtract(state["position"][:2], truth["position"][:2]))
        return np.array(out)

    assert not errors(StateNoise()).any()
    noisy = errors(StateNoise(position_std_m=0.05, velocity_std_mps=0.05, bias_std_m=0.05, seed=3))
    assert np.array_equal(noisy, errors(StateNoise(position_std_m=0.05, velocity_std_mps=0.05, bias_std_m=0.05,
                                                   seed=3)))
    assert 0.04 < np.std(np.diff(noisy, axis=0)) / np.sqrt(2) < 0.06  # the white part, from one state to the next
    assert np.abs(noisy).max() < 0.5
