"""sensor_sim's node without the bus: its schedule, its clock rules and the world's time."""

import pytest

from services.sensor_sim.node import SCAN, TRUTH, SensorNode
from shared.world.model import load_world


def state(t, start=None, position=(0.0, 0.0, 3.0)):
    return {"stamp": t, "seq": 0, "position": list(position), "velocity": [0, 0, 0], "yaw_rad": 0.0, "armed": True,
            "mode": "OFFBOARD", "mission_start_s": start}


def run(node, t0, t1, dt=0.02, start=None):
    """Ticks from t0 to t1 with a state before each, as vehicle_sim sends them; the stamps of the scans."""
    scans = []
    k = 0
    while t0 + k * dt <= t1 + 1e-9:
        t = round(t0 + k * dt, 6)
        node.on_state(state(t, start))
        assert node.on_clock({"stamp": t, "seq": k, "rate": 1.0}) is None
        scans += [p["stamp"] for key, p in node.tick(t) if key == SCAN]
        k += 1
    return scans


def test_scans_at_the_lidar_rate_of_sim_time_and_nothing_before_a_state():
    node = SensorNode(load_world("map3"))
    assert node.on_clock({"stamp": 0.0, "seq": 0, "rate": 1.0}) is None and node.tick(0.0) == []  # no state yet
    scans = run(node, 0.02, 2.0)
    assert scans[0] == 0.02  # the first tick with a state scans, then on the 10 Hz grid: 0.1, 0.2, ... 2.0
    assert len(scans) == 21 and all(b - a == pytest.approx(0.1) for a, b in zip(scans[1:], scans[2:]))


def test_a_clock_off_its_timeline_is_refused_and_a_restarted_clock_restarts_the_schedule():
    node = SensorNode(load_world("map3"))
    run(node, 0.0, 1.0)
    assert "timeline" in node.on_clock({"stamp": 1e6, "seq": 1, "rate": 1.0})  # 10^6 s ahead: refused
    assert node.tick(1e6) == []
    scans = []
    for k in range(40):  # vehicle_sim restarted: its clock begins at 0 again; the timeline follows it
        t = round(0.02 * k, 6)
        node.on_state(state(t))
        if node.on_clock({"stamp": t, "seq": k, "rate": 1.0}) is None:
            scans += [p["stamp"] for key, p in node.tick(t) if key == SCAN]
    assert scans and scans[-1] < 1.0  # scanning again on the new clock


def test_the_worlds_time_counts_from_the_mission_start_the_state_names():
    world = load_world("dyn1")
    moving = next(o for o in world.obstacles if o.is_moving)
    node = SensorNode(world)
    node.on_state(state(30.0, start=25.0))
    node.on_clock({"stamp": 30.0, "seq": 0, "rate": 1.0})
    truth = dict(node.tick(30.0))[TRUTH]
    where = next(o["position"] for o in truth["obstacles"] if o["id"] == moving.id)
    assert where == pytest.approx(moving.center_at(5.0).tolist())  # world time 5 s, not 30 s
