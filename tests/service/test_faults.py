"""Faults, bad input and load injected into running `agpf up` missions (marked slow: `make test-heavy`, in CI).

Each test writes the figures it measured to out/figures/<name>.json (and prints them); README's
"Faults, bad input, load" table is made from those files.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from agpf.mission import replay as rp
from runtime.mcap_io import is_complete, read_messages
from services.planner_local.envelope import delay_s, stopping_distance
from services.planner_local.params import LocalParams
from runtime.bus import ZenohBus, zenoh_config
from shared.world.model import load_world
from tests.harness import ROOT, Mission, free_udp_port, payload, run_cli

pytestmark = pytest.mark.slow
FIGURES = ROOT / "out" / "figures"


def figure(name: str, **values) -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    (FIGURES / f"{name}.json").write_text(json.dumps(values, indent=1))
    print(f"\nFIGURE {name}: {json.dumps(values)}")


def _states_of(path) -> list[dict]:
    return [json.loads(d) for t, _, _, d, _ in read_messages(path) if t == "agpf/uav0/vehicle/state"]


def _position_at(states, t) -> np.ndarray:
    s = min(states, key=lambda s: abs(s["stamp"] - t))
    return np.array(s["position"])


def _velocity_at(states, t) -> np.ndarray:
    s = min(states, key=lambda s: abs(s["stamp"] - t))
    return np.array(s["velocity"])


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False


def _all_gone(pids, within_s=5.0) -> bool:
    end = time.monotonic() + within_s
    while time.monotonic() < end:
        alive = []
        for pid in pids:
            try:
                os.kill(pid, 0)
                alive.append(pid)
            except ProcessLookupError:
                pass
        if not alive:
            return True
        time.sleep(0.1)
    return False


# ------------------------------------------------------------------ faults

def test_planner_local_killed_the_vehicle_holds_and_the_mission_completes(tmp_path):
    mission = Mission(tmp_path)
    mission.wait_flying(2.0)
    mission.kill("planner_local")
    code, result = mission.result()
    assert code == 0 and result["reached_goal"] and not result["collided"] and result["landed"]
    assert result["services"]["planner_local"]["restarts"] == 1
    msgs = rp.load_recording(mission.record)
    plans = [m.msg for m in msgs if m.key.endswith("/plan/local")]
    first, second = rp._segments([m for m in msgs if m.key.endswith("/plan/local")])[:2]
    t_kill, t_back = first[-1].msg["stamp"], second[0].msg["stamp"]
    states = [m.msg for m in msgs if m.key.endswith("/vehicle/state")]
    p_kill = _position_at(states, t_kill)
    gap = [s for s in states if t_kill <= s["stamp"] <= t_back]
    travel = max(float(np.hypot(*(np.array(s["position"][:2]) - p_kill[:2]))) for s in gap)
    held = [s for s in gap if s["stamp"] >= t_kill + 1.5]  # the vehicle's own hold has settled
    hold_error = max((float(np.hypot(*(np.array(s["position"][:2]) - held[0]["position"][:2]))) for s in held),
                     default=0.0)
    speed_before_back = float(np.hypot(*gap[-1]["velocity"][:2]))
    figure("planner_local_sigkill", sim_time_to_recovery_s=round(t_back - t_kill, 2),
           travel_after_kill_m=round(travel, 3), hold_error_m=round(hold_error, 3),
           speed_when_replanning_mps=round(speed_before_back, 3), min_clearance_m=result["min_clearance_m"],
           plans=len(plans))
    assert travel < 1.0  # it was flying at 1 m/s: it stops within the 0.5 s stale limit plus braking
    assert hold_error < 0.2
    code, summary, err = run_cli("replay", mission.record, "--check")
    assert code == 0 and summary["instances"] == 2, err[-2000:]


def test_sensor_sim_killed_the_planner_holds_on_stale_scans_and_resumes(tmp_path):
    mission = Mission(tmp_path)
    t_kill = mission.wait_flying(2.0)["stamp"]
    mission.kill("sensor_sim")
    code, result = mission.result()
    assert code == 0 and result["reached_goal"] and not result["collided"]
    assert result["services"]["sensor_sim"]["restarts"] == 1
    msgs = rp.load_recording(mission.record)
    scans = [m.msg["stamp"] for m in msgs if m.key.endswith("/sensor/scan") and m.msg["stamp"] >= t_kill - 0.5]
    gaps = np.diff(scans)
    i = int(np.argmax(gaps))
    t_lost, t_back = scans[i], scans[i + 1]
    plans = [m.msg for m in msgs if m.key.endswith("/plan/local")]
    during = [p for p in plans if t_lost + 0.6 <= p["stamp"] < t_back]
    assert during and all(p["mode"] == "HOLD" and "stale" in p["reason"] for p in during)
    after = [p["mode"] for p in plans if p["stamp"] > t_back + 0.5]
    assert after and after[-1] == "GOAL_REACHED" and any(mo != "HOLD" for mo in after)
    states = [m.msg for m in msgs if m.key.endswith("/vehicle/state")]
    p0 = _position_at(states, t_lost)
    travel = max(float(np.hypot(*(np.array(s["position"][:2]) - p0[:2])))
                 for s in states if t_lost <= s["stamp"] <= t_back)
    speed = float(np.hypot(*_velocity_at(states, t_lost)[:2]))
    P = LocalParams()
    budget = stopping_distance(speed, P.envelope_brake_mps2, delay_s(P))  # what the safety envelope counts on
    figure("sensor_sim_sigkill", scan_gap_s=round(t_back - t_lost, 2), hold_cycles=len(during),
           speed_at_last_scan_mps=round(speed, 3), travel_while_blind_m=round(travel, 3),
           envelope_stopping_distance_m=round(budget, 3), min_clearance_m=result["min_clearance_m"])
    # the in-process loop stops within the budget itself (tests/scenario/test_sim_loop.py); here the services at
    # rate 3 add their latency: up to ~0.2 s of sim time on a loaded machine before the HOLD's setpoints arrive
    assert travel < budget + 0.2 * speed


def test_planner_global_killed_its_restart_asks_for_the_current_goal_and_plans_from_the_vehicle(tmp_path):
    """The goal is state: a restarted planner_global gets it from the supervisor's registry (nobody re-sends
    it) and plans from where the vehicle is, so planner_local's path does not jump back to the start."""
    mission = Mission(tmp_path)
    mission.wait_flying(3.0)
    t_kill = mission.states[-1]["stamp"]
    mission.kill("planner_global")
    code, result = mission.result()
    assert code == 0 and result["reached_goal"] and not result["collided"]
    assert result["services"]["planner_global"]["restarts"] == 1
    msgs = rp.load_recording(mission.record)
    paths = [m.msg for m in msgs if m.key.endswith("/plan/global")]
    restarted = next(i for i in range(1, len(paths)) if paths[i]["seq"] < paths[i - 1]["seq"]
                     and paths[i]["stamp"] >= t_kill)
    fresh = paths[restarted]
    states = _states_of(mission.record)
    assert fresh["inputs"]["state"] is not None  # it waited for a vehicle state before asking for the goal
    t_plan = fresh["inputs"]["state"]["stamp"]
    here = _position_at(states, t_plan)
    figure("planner_global_sigkill", replanned_after_s=round(t_plan - t_kill, 2),
           path_start_to_vehicle_m=round(float(np.hypot(*(np.array(fresh["path"][0]) - here[:2]))), 3),
           goal=fresh["goal"])
    assert fresh["goal"] == mission.world.goal[:2].tolist() and fresh["success"]
    assert np.hypot(*(np.array(fresh["path"][0]) - here[:2])) < 1.0  # from the vehicle, not from the start
    assert np.hypot(*(np.array(fresh["path"][0]) - mission.world.start[:2])) > 1.0


def test_vehicle_sim_killed_the_supervisor_reports_the_vehicle_lost(tmp_path):
    mission = Mission(tmp_path)
    mission.wait_flying(1.0)
    mission.kill("vehicle_sim")
    t0 = time.monotonic()
    code, result = mission.result()
    stopped_s = time.monotonic() - t0
    assert code == 1 and result["reason"].startswith("vehicle lost: vehicle_sim exited")
    assert result["services"]["vehicle_sim"]["restarts"] == 0
    assert _all_gone([s["pid"] for s in result["services"].values()], within_s=1.0)
    assert is_complete(mission.record)  # the recording was finished, not cut
    figure("vehicle_sim_sigkill", supervisor_stopped_after_s=round(stopped_s, 2), reason=result["reason"])


class UdpCut:
    """A MAVLink UDP relay between an autopilot and vehicle_sim whose uplink (companion -> autopilot) can be cut."""

    def __init__(self, autopilot_port: int, vehicle_port: int):
        self.from_ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.from_ap.bind(("127.0.0.1", 0))  # the autopilot sends here
        self.to_vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_vehicle.bind(("127.0.0.1", 0))  # vehicle_sim sees this as the autopilot
        self.port = self.from_ap.getsockname()[1]
        self.ap, self.vehicle = ("127.0.0.1", autopilot_port), ("127.0.0.1", vehicle_port)
        self.uplink = True
        self.dropped = 0
        self.stop = threading.Event()
        for args in ((self.from_ap, self.to_vehicle, self.vehicle, False), (self.to_vehicle, self.from_ap, self.ap,
                                                                            True)):
            threading.Thread(target=self._relay, args=args, daemon=True).start()

    def _relay(self, src, dst, to, is_uplink):
        src.settimeout(0.2)
        while not self.stop.is_set():
            try:
                data, _ = src.recvfrom(65535)
            except (socket.timeout, OSError):
                continue
            if is_uplink and not self.uplink:
                self.dropped += 1
                continue
            try:
                dst.sendto(data, to)
            except OSError:
                pass

    def close(self):
        self.stop.set()
        self.from_ap.close()
        self.to_vehicle.close()


def test_mavlink_uplink_lost_the_autopilot_holds_then_lands_and_the_mission_resumes(tmp_path):
    """PX4's offboard-loss failsafe, through the same MAVLink code as PX4 SITL: the internal autopilot runs as
    its own process (`agpf autopilot`), behind a relay that cuts the companion's uplink for 10 s."""
    ap_port, vehicle_port = free_udp_port(), free_udp_port()
    relay = None
    autopilot = None
    try:
        relay = UdpCut(ap_port, vehicle_port)
        autopilot = subprocess.Popen([sys.executable, "-m", "agpf.cli", "autopilot", "--world", "map3", "--rate",
                                      "3", "--listen-port", str(ap_port), "--send-port", str(relay.port)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        mission = Mission(tmp_path, rate=3, extra=["--autopilot", f"udp:127.0.0.1:{vehicle_port}"])
        cut = mission.wait_flying(2.0)
        relay.uplink = False
        t_cut = cut["stamp"]
        end = time.monotonic() + 60
        while time.monotonic() < end and not any(e["kind"] == "FAILSAFE" and e["detail"]["mode"] == "AUTO.LAND"
                                                 for e in mission.events):
            time.sleep(0.1)
        time.sleep(1.0)
        relay.uplink = True
        code, result = mission.result()
    finally:
        if autopilot is not None:
            autopilot.terminate()
            autopilot.wait(timeout=10)
        if relay is not None:
            relay.close()
    modes = [mode for _, mode in result["failsafes"]]
    assert modes[:2] == ["AUTO.LOITER", "AUTO.LAND"], result["failsafes"]
    t_loiter, t_land = result["failsafes"][0][0], result["failsafes"][1][0]
    states = _states_of(mission.record)
    p_cut = _position_at(states, t_cut)
    loiter = [s for s in states if t_loiter + 1.0 <= s["stamp"] <= t_land]
    hold_error = max(float(np.hypot(*(np.array(s["position"][:2]) - loiter[0]["position"][:2]))) for s in loiter)
    lowest = min(s["position"][2] for s in states if s["stamp"] > t_land)
    figure("mavlink_uplink_cut", offboard_loss_after_s=round(t_loiter - t_cut, 2),
           land_after_hold_s=round(t_land - t_loiter, 2), hold_error_m=round(hold_error, 3),
           travel_before_hold_m=round(float(np.hypot(*(np.array(loiter[0]["position"][:2]) - p_cut[:2]))), 3),
           lowest_altitude_m=round(lowest, 2), dropped_uplink_packets=relay.dropped,
           reached_goal=result["reached_goal"])
    assert 0.8 <= t_loiter - t_cut <= 2.0  # COM_OF_LOSS_T = 1 s
    assert hold_error < 0.3 and lowest < 0.5 * load_world("map3").altitude_m
    assert code == 0 and result["reached_goal"] and not result["collided"]  # re-armed, climbed, went on


def test_recorder_killed_its_file_is_recovered_and_the_next_one_continues(tmp_path):
    mission = Mission(tmp_path)
    mission.wait_flying(2.0)
    mission.kill("recorder")
    t_kill_ns = time.time_ns()
    code, result = mission.result()
    assert code == 0 and result["reached_goal"]
    first, second = map(Path, result["record_parts"])
    assert not is_complete(first) and is_complete(second)
    code, rec, err = run_cli("recover", first)
    assert code == 0, err
    recovered = Path(rec["out"])
    assert is_complete(recovered) and not rec["was_complete"]
    kept, holes, last_ns = 0, 0, 0
    by_topic: dict[str, list[int]] = {}
    for topic, log_ns, _, data, _ in read_messages(recovered):
        if topic.startswith("agpf/"):
            by_topic.setdefault(topic, []).append(payload(topic, data)["seq"])
            last_ns = max(last_ns, log_ns)
    for topic, seqs in by_topic.items():
        kept += len(seqs)
        holes += seqs[-1] - seqs[0] + 1 - len(set(seqs))  # a message missing between two that were kept
    share = kept / (kept + holes)
    tail_s = (t_kill_ns - last_ns) / 1e9
    first_ns = min(log_ns for _, log_ns, _, _, _ in read_messages(second))
    gap_s = (first_ns - last_ns) / 1e9
    figure("recorder_sigkill", recovered_messages=kept, share_kept_up_to_last_chunk=round(share, 5),
           unflushed_tail_s=round(tail_s, 2), gap_between_files_s=round(gap_s, 2))
    assert share >= 0.99
    assert tail_s <= 1.6  # the recorder closes a chunk at least every second
    assert gap_s <= 5.0  # the tail, the restart and the new process's start-up


def test_supervisor_killed_leaves_no_orphans(tmp_path):
    mission = Mission(tmp_path, record=False)
    mission.wait_flying(1.0)
    pids = [mission.pid(s) for s in ("planner_global", "planner_local", "sensor_sim", "vehicle_sim")]
    t0 = time.monotonic()
    os.kill(mission.proc.pid, signal.SIGKILL)
    mission.proc.wait(timeout=10)
    mission.proc.stdout.close()
    names = dict(zip(pids, ("planner_global", "planner_local", "sensor_sim", "vehicle_sim")))
    try:
        assert _all_gone(pids, within_s=5.0), [names[p] for p in pids if _alive(p)]
        figure("supervisor_sigkill", children_gone_within_s=round(time.monotonic() - t0, 2))
    finally:  # a session left open to a dead router kept pytest itself from exiting
        mission.bus.close()
        mission.stderr.close()
        for pid in pids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


# ------------------------------------------------------------------ bad input and load on a running mission

def _bad_payloads(rng, key: str, t: float):
    """What a broken or hostile publisher sends on `key`: malformed, wrong types, NaN, huge, off the clock."""
    stamp_bad = [t - 100.0, t + 1e6, -1.0]
    yield b"{not json"
    yield b'{"stamp": NaN, "seq": 0}'
    yield json.dumps({"stamp": float(rng.choice(stamp_bad)), "seq": 10**9}).encode()  # fields missing
    yield json.dumps({"stamp": t, "seq": 10**9, "position": "here"}).encode()
    yield json.dumps({"stamp": t, "seq": 10**9, "ranges": [1.0] * 20000}).encode()
    if key.endswith("mission/goal"):
        yield json.dumps({"stamp": t, "seq": 10**9, "position": [1e6, -1e6]}).encode()  # off the map
    if key.endswith("cmd/setpoint"):
        for change in ({"position": [1e4, 0.0, 3.0]}, {"velocity": [50.0, 0.0, 0.0]}, {"stamp": t + 1e6}):
            yield json.dumps({"stamp": t, "seq": 10**9, "position": [5.0, 5.0, 3.0], "velocity": None,
                              "acceleration": None, "yaw_rad": None, "mode": "HOLD", **change}).encode()
    if key.endswith(("vehicle/state", "sim/clock", "sim/truth/uav0")):
        yield json.dumps({"stamp": t + 1e6, "seq": 10**9, "rate": 1.0, "position": [0, 0, 3],
                          "velocity": [0, 0, 0], "armed": True, "mode": "OFFBOARD"}).encode()


SUBSCRIBED = ["agpf/sim/clock", "agpf/uav0/vehicle/state", "agpf/uav0/sensor/scan", "agpf/sim/truth/uav0",
              "agpf/uav0/plan/global", "agpf/uav0/mission/goal", "agpf/uav0/cmd/setpoint", "agpf/uav0/event"]


def test_bad_input_on_every_subscribed_key_during_a_mission(tmp_path):
    """400 property-based (hypothesis) and ~2700 hand-made bad messages on every key a service subscribes to:
    nothing dies, rates hold, refusals are counted in REJECTED events, the flight is safe and no setpoint the
    planner sends is off the map."""
    mission = Mission(tmp_path, rate=2.0)
    mission.wait_flying(1.0)
    sent = _hypothesis_junk(mission)
    rng = np.random.default_rng(3)
    end = time.monotonic() + 4.0
    while time.monotonic() < end:
        t = mission.states[-1]["stamp"]
        for key in SUBSCRIBED:
            for data in _bad_payloads(rng, key, t):
                mission.bus.put_raw(key, data)
                sent += 1
        time.sleep(0.02)
    code, result = mission.result()
    assert code == 0 and result["reached_goal"] and not result["collided"], result["reason"]
    assert all(s["restarts"] == 0 for s in result["services"].values())
    refused = {svc: sum(counts.values()) for svc, counts in result["rejected"].items()}
    for svc in ("planner_local", "planner_global", "sensor_sim", "vehicle_sim"):
        assert refused.get(svc, 0) > 0, refused
    msgs = rp.load_recording(mission.record)
    world = mission.world
    planner_sp = [m.msg for m in msgs if m.key.endswith("/cmd/setpoint") and m.msg["seq"] < 10**9]
    assert all(world.bounds_min[0] <= s["position"][0] <= world.bounds_max[0]
               and world.bounds_min[1] <= s["position"][1] <= world.bounds_max[1] for s in planner_sp)
    plans = [m.msg["stamp"] for m in msgs if m.key.endswith("/plan/local")]
    rate = len(plans) / (plans[-1] - plans[0])
    scans = [m.msg["stamp"] for m in msgs if m.key.endswith("/sensor/scan") and m.msg["seq"] < 10**9]
    scan_rate = len(scans) / (scans[-1] - scans[0])
    figure("bad_input", sent=sent, refused=refused, plan_rate_hz=round(rate, 2), scan_rate_hz=round(scan_rate, 2),
           min_clearance_m=result["min_clearance_m"])
    # the flood neither stops the scans nor leaves the planner behind them (plans per scan, not a wall-clock rate:
    # a quiet run gives 9.7 and 9.9 Hz, a noisy one 8.94 Hz of plans against the 9 Hz this asked for)
    assert scan_rate > 8.0 and rate > 0.9 * scan_rate


def _hypothesis_junk(mission: Mission, examples: int = 400) -> int:
    """Property-based junk (tests/test_robustness.py's strategies) on every subscribed key, the services
    checked alive as it goes; bounded in count (and so in time: a few seconds)."""
    from hypothesis import HealthCheck, Phase, assume, given, settings
    from hypothesis import strategies as st

    from shared import messages as m
    from tests.samples import SAMPLES, as_bytes, json_values, mutations

    pids = [mission.pid(s) for s in ("planner_global", "planner_local", "sensor_sim", "vehicle_sim")]
    payloads = {key: st.one_of(st.binary(max_size=300), json_values.map(as_bytes),
                               mutations(SAMPLES[m.type_of_key(key)]).map(as_bytes)) for key in SUBSCRIBED}
    count = {"n": 0}

    @settings(max_examples=examples, deadline=None, phases=[Phase.generate], database=None,
              suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
    @given(st.sampled_from(SUBSCRIBED).flatmap(lambda k: st.tuples(st.just(k), payloads[k])))
    def publish(key_payload):
        key, payload = key_payload
        try:  # a mutation can land on a valid message: that is a different test (spoofing, see --secure)
            m.decode(m.type_of_key(key), payload)
            assume(False)
        except m.MessageError:
            pass
        mission.bus.put_raw(key, payload)
        count["n"] += 1
        if count["n"] % 50 == 0:
            for pid in pids:
                os.kill(pid, 0)  # raises if a service died

    publish()
    return count["n"]


def _rss_kb(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return -1


def test_a_flood_on_scans_and_goals_keeps_the_planner_on_time(tmp_path):
    """10 000 msg/s for 5 s on sensor/scan (the latest real scan again and again: a driver stuck in a loop)
    and on mission/goal (the mission's goal, and goals off the map): plans keep their rate, memory stays
    bounded, the flight is safe."""
    mission = Mission(tmp_path, rate=1.0)
    latest_scan: dict = {}
    mission.bus.subscribe_raw("agpf/uav0/sensor/scan", lambda k, data, enc: latest_scan.update(data=data))
    mission.wait_flying(1.0)
    pids = {s: mission.pid(s) for s in ("planner_local", "planner_global", "recorder")}
    rss0 = {s: _rss_kb(p, "VmRSS") for s, p in pids.items()}
    goal = json.dumps({"stamp": 0.0, "seq": 10**9, "position": mission.world.goal[:2].tolist()}).encode()
    off = json.dumps({"stamp": 0.0, "seq": 10**9, "position": [1e6, 1e6]}).encode()
    sent, t0 = 0, time.monotonic()
    sim0 = mission.states[-1]["stamp"]
    while time.monotonic() - t0 < 5.0:
        for _ in range(100):
            mission.bus.put_raw("agpf/uav0/sensor/scan", latest_scan["data"])
            mission.bus.put_raw("agpf/uav0/mission/goal", goal if sent % 2 else off)
            sent += 2
        time.sleep(max(0.0, t0 + sent / 20000.0 - time.monotonic()))  # 2 x 10 000 msg/s
    flood_s = time.monotonic() - t0
    sim1 = mission.states[-1]["stamp"]
    peak = {s: _rss_kb(p, "VmHWM") for s, p in pids.items()}
    code, result = mission.result()
    assert code == 0 and result["reached_goal"] and not result["collided"]
    msgs = rp.load_recording(mission.record)
    plans = [m.msg for m in msgs if m.key.endswith("/plan/local") and sim0 <= m.msg["stamp"] <= sim1]
    cycles = plans[-1]["seq"] - plans[0]["seq"] + 1  # what the planner did, whatever the recorder kept
    rate = cycles / (plans[-1]["stamp"] - plans[0]["stamp"] + 0.1)
    cycle = [p["cycle_ms"] for p in plans]
    modes = sorted({p["mode"] for p in plans})
    figure("flood", msgs_per_s=round(sent / flood_s), seconds=round(flood_s, 2), sim_s=round(sim1 - sim0, 2),
           plan_rate_hz_during_flood=round(rate, 2), plans_recorded=len(plans), cycles=cycles,
           modes_during_flood=modes,
           cycle_ms_p99=round(float(np.percentile(cycle, 99)), 2), rss_before_kb=rss0, peak_rss_kb=peak,
           min_clearance_m=result["min_clearance_m"], restarts={s: v["restarts"]
                                                                for s, v in result["services"].items()})
    assert sent / flood_s >= 15000
    # the planner keeps cycling through the flood: at least 8 of its 10 plans a second. The flood shares the
    # 2 cores with every service, and an executor behind its clock skips to the newest state (9.8 Hz here alone,
    # 8.94 Hz in CI on 2026-12-24, where this asked for more than 9)
    assert rate >= 8.0
    assert "HOLD" not in modes  # the real scans kept coming through the flood
    # and the recorder, flooded too, kept most of them: Zenoh drops a message that waits longer than
    # wait_before_drop (50 ms, runtime/bus.py) for a stalled link. On a quiet machine it keeps all (51 of 51); on a
    # slow day the 2 cores stall the recorder's link once or twice (47 of 48; 49 of 51 with ceb1d89's code), and
    # with a benchmark busy on the other core, 30 of 43 (2026-12-23): the load decides, so the bound is loose
    assert len(plans) >= 0.6 * cycles
    assert all(peak[s] < rss0[s] + 100_000 for s in ("planner_local", "planner_global"))  # < 100 MB more
    assert all(v["restarts"] == 0 for v in result["services"].values())


# ------------------------------------------------------------------ security on a running mission

def _listening(pids: set[int]) -> list[str]:
    """Local addresses of the TCP sockets these processes listen on (ss)."""
    out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True).stdout.splitlines()
    return [line.split()[3] for line in out if any(f"pid={pid}," in line for pid in pids)]


def test_secure_mission_ignores_a_logged_in_tool_that_sends_setpoints_and_refuses_strangers(tmp_path):
    mission = Mission(tmp_path, rate=3.0, extra=["--secure"], watch=False)
    port, endpoint, record, proc = mission.port, mission.endpoint, mission.record, mission.proc
    end = time.monotonic() + 30
    tool_conf = None
    while tool_conf is None:
        assert time.monotonic() < end and proc.poll() is None
        for line in mission.err_path.read_text(errors="replace").splitlines():
            if "--zenoh-config" in line:
                tool_conf = line.rsplit(" ", 1)[1]
        time.sleep(0.1)
    tool = ZenohBus(zenoh_config(config_file=tool_conf))
    states = []
    tool.subscribe("agpf/uav0/vehicle/state", lambda k, msg: states.append(msg))
    end = time.monotonic() + 60
    while not (states and states[-1].get("mission_start_s") is not None):
        assert time.monotonic() < end
        time.sleep(0.05)
    anonymous = tmp_path / "anonymous.json5"
    anonymous.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [endpoint], "timeout_ms": 2000},
                                     "scouting": {"multicast": {"enabled": False}}}))
    with pytest.raises(Exception):
        ZenohBus(zenoh_config(config_file=anonymous))
    pids = {proc.pid} | {int(p) for p in subprocess.run(["pgrep", "-f", f"services\\..* .*{port}"],
                                                       capture_output=True, text=True).stdout.split()}
    listening = _listening(pids)
    hijack = 0
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end:  # a logged-in tool tries to steer the vehicle 3 m off its path
        s = states[-1]
        tool.put_raw("agpf/uav0/cmd/setpoint", json.dumps({
            "stamp": s["stamp"], "seq": 10**9 + hijack, "position": [s["position"][0] + 3.0, s["position"][1],
                                                                     3.0],
            "velocity": None, "acceleration": None, "yaw_rad": None, "mode": "FOLLOW_GLOBAL"}).encode())
        tool.put_raw("agpf/uav0/vehicle/state", json.dumps({**s, "seq": 10**9 + hijack,
                                                            "position": [9.0, 9.0, 3.0]}).encode())
        hijack += 1
        time.sleep(0.01)
    tool.close()
    code, result = mission.result()
    assert code == 0 and result["secure"] and result["reached_goal"] and not result["collided"]
    intruding = [d for t, _, _, d, _ in read_messages(record)
                 if t in ("agpf/uav0/cmd/setpoint", "agpf/uav0/vehicle/state") and json.loads(d)["seq"] >= 10**9]
    figure("secure_mission", hijack_messages_sent=2 * hijack, hijack_messages_delivered=len(intruding),
           listening=listening, min_clearance_m=result["min_clearance_m"])
    assert not intruding  # the router dropped them: no service (nor the recorder) ever saw one
    assert listening and all(addr.startswith("127.0.0.1:") for addr in listening)
