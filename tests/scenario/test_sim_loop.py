"""`agpf sim` is the system's mission loop: the five services' nodes, the MAVLink autopilot, the outcome."""

import pytest

from agpf.replay import load_recording, replay_service
from agpf.simulate import Settings, run_sim
from tests.harness import recorded_sim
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
    assert {m.key(k, "uav0") for k in m.KEYS} <= keys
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
    """--set K_V (planner_local), sim.plan_rate_hz (planner_local's rate) and global.K_A (planner_global)."""
    from agpf.simulate import InProcessSystem

    settings = Settings.from_list(["sim.plan_rate_hz=2", "K_V=0.4", "global.K_A=15", "sim.time_limit_s=5",
                                   "quad.MPC_XY_P=0.8", "lidar.range_m=4"])
    system = InProcessSystem(load_world("map3"), "apf", settings)
    assert system.local.params.K_V == 0.4 and system.local.planner_kind == "apf" and system.local.rate_hz == 2
    assert system.global_.params.K_A == 15 and system.sensor.params.range_m == 4
    assert system.autopilot.px4.get("MPC_XY_P") == pytest.approx(0.8)
    run = run_sim(load_world("map3"), "agpf", settings)
    assert run.result["plan_rate_hz"] == 2.0 and run.result["reason"] == "time limit 5 s"
    stamps = [t for t, *_ in run.u_series]
    assert all(0.45 < b - a < 0.55 for a, b in zip(stamps, stamps[1:]))  # a plan every 0.5 s
