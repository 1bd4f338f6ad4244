"""`agpf sim` is the system's mission loop: the five services' nodes, the MAVLink autopilot, the outcome."""

import numpy as np
import pytest

from agpf.mission.replay import load_recording, replay_service
from agpf.mission.simulate import InProcessSystem, run_sim
from services.settings import parse_tree
from services.planner_local.envelope import delay_s, stopping_distance
from tests.harness import recorded_sim
from tests.samples import PLANAR_KEYS
from shared import messages as m
from shared.world.model import load_world


@pytest.fixture(scope="module")
def recorded_map3(tmp_path_factory):
    return recorded_sim("map3", tmp_path_factory.mktemp("sim") / "map3.mcap")


def test_the_sim_lands_at_the_goal_through_the_autopilot(recorded_map3):
    run, _ = recorded_map3
    res = run.result
    assert res["reached_goal"] and res["landed"] and not res["collided"] and res["reason"] == "landed at the goal"
    assert res["sim_clock_s"] > res["sim_time_s"] + 5  # pre-flight, take-off and landing are simulated too
    assert res["mode_changes"][0][1] == "FOLLOW_GLOBAL" and "AVOID_STATIC" in res["modes"]


def test_the_sim_records_every_key_valid_and_the_phases_in_order(recorded_map3):
    _, path = recorded_map3
    messages = load_recording(path)  # each decoded against its schema: one that fails is left out and logged
    keys = {r.key for r in messages}
    assert {m.key(k, "uav0") for k in PLANAR_KEYS} <= keys
    assert "agpf/uav0/sensor/cloud" not in keys
    phases = [r.msg["detail"]["phase"] for r in messages if r.key == "agpf/uav0/event" and r.msg["kind"] == "PHASE"]
    assert phases == ["PREFLIGHT", "TAKEOFF", "FLY", "LAND", "DONE"]
    first_setpoint = next(r.msg["stamp"] for r in messages if r.key == "agpf/uav0/cmd/setpoint")
    takeoff = next(r.msg["stamp"] for r in messages if r.key == "agpf/uav0/event"
                   and r.msg["detail"].get("phase") == "TAKEOFF")
    assert first_setpoint < takeoff  # no take-off before planner_local flies a path
    log_times = [r.log_ns for r in messages]
    assert log_times == sorted(log_times) and len(set(log_times)) == len(log_times)


@pytest.mark.parametrize("service", ["planner_local", "planner_global"])
def test_a_sim_recording_replays_exactly(recorded_map3, service):
    _, path = recorded_map3
    result = replay_service(load_recording(path), service)
    summary = result.summary()
    assert summary["identical"] and summary["outputs_compared"] > (300 if service == "planner_local" else 10)


def test_settings_reach_the_nodes_they_name():
    """local.K_V, local.plan_rate_hz and local.planner (planner_local), global.K_A (planner_global), quad.*
    (the autopilot) and lidar.range_m: the sensor's range and the planner's R_L, one setting."""
    from agpf.mission.simulate import InProcessSystem

    items = ["local.plan_rate_hz=2", "local.K_V=0.4", "global.K_A=15", "sim.time_limit_s=5", "quad.MPC_XY_P=0.8",
             "lidar.range_m=4"]
    system = InProcessSystem(load_world("map3"), parse_tree(items + ["local.planner=apf"]))
    assert system.local.params.K_V == 0.4 and system.local.planner_kind == "apf" and system.local.rate_hz == 2
    assert system.global_.params.K_A == 15 and system.sensor.params.range_m == 4
    assert system.local.params.lidar_range_m == 4
    assert system.autopilot.px4.get("MPC_XY_P") == pytest.approx(0.8)
    run = run_sim(load_world("map3"), "agpf", parse_tree(items))
    assert run.result["plan_rate_hz"] == 2.0 and run.result["reason"] == "time limit 5 s"
    stamps = [t for t, *_ in run.u_series]
    assert all(0.45 < b - a < 0.55 for a, b in zip(stamps, stamps[1:]))  # a plan every 0.5 s


def _blind_flight(world_name: str, cruise_mps: float, after_s: float, blind_s: float = 2.0):
    """Fly a mission whose scans stop for blind_s once the vehicle flies faster than 0.5 m/s after after_s (a
    dead sensor_sim); the result, the vehicle's speed when the last scan was taken, how far it got from there
    while blind, and the planner's parameters."""
    settings = parse_tree([f"local.cruise_mps={cruise_mps}"])
    system = InProcessSystem(load_world(world_name), settings)
    states, blind_from = [], []
    system.bus.subscribe("agpf/uav0/vehicle/state", lambda key, msg: states.append(msg))
    scan = system.sensor.tick

    def tick(t):
        if not blind_from and t > after_s and states and np.hypot(*states[-1]["velocity"][:2]) > 0.5:
            blind_from.append(t)
        return [] if blind_from and blind_from[0] < t < blind_from[0] + blind_s else scan(t)

    system.sensor.tick = tick
    system.run(lambda length_m: 3.0 * length_m / cruise_mps + 30.0)
    t0 = blind_from[0]
    s0 = min(states, key=lambda s: abs(s["stamp"] - t0))
    p0 = np.array(s0["position"][:2])
    travel = max(float(np.hypot(*(np.array(s["position"][:2]) - p0)))
                 for s in states if t0 <= s["stamp"] <= t0 + blind_s)
    return system.fleet.result(), float(np.hypot(*s0["velocity"][:2])), travel, system.local.params


@pytest.mark.parametrize("world,cruise,after", [("map3", 1.0, 10.4), ("map1", 1.0, 6.0), ("map1", 2.0, 6.0)])
def test_a_blind_vehicle_stops_within_the_distance_the_envelope_counts_on(world, cruise, after):
    """The scans stop mid-flight: the planner HOLDs on the stale scans, and the vehicle stops within the
    stopping distance the safety envelope allows for (delay_s, then envelope_brake_mps2) from where its last
    scan was taken; it flies on to the goal when they come back."""
    result, v0, travel, P = _blind_flight(world, cruise, after)
    assert result["reached_goal"] and not result["collided"]
    budget = stopping_distance(v0, P.envelope_brake_mps2, delay_s(P))
    print(f"FIGURE blind_hold_{world}_{cruise:g}: v0 {v0:.2f} m/s, travel {travel:.3f} m, budget {budget:.3f} m")
    assert v0 > 0.8 * min(cruise, 1.5) and travel <= budget
