"""The vehicle link over real UDP: the internal autopilot behaves as PX4 does towards an offboard client."""

import json
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from services.vehicle_sim.autopilot import InternalAutopilot
from services.vehicle_sim.mavlink_link import enu_to_ned, ned_to_enu, px4_custom_mode
from services.vehicle_sim.offboard import MissionSequencer, OffboardClient
from shared.types import Setpoint
from tests.harness import free_udp_port


def run(ap, client, seconds, setpoint=None):
    """Advance the autopilot in 4 ms steps; the client polls and streams every 20 ms."""
    for _ in range(int(round(seconds / 0.02))):
        for _ in range(5):
            ap.advance(0.004)
        client.poll(ap.time_s)
        sp = setpoint(ap.time_s) if callable(setpoint) else setpoint
        if sp is not None:
            client.send_setpoint(sp, int(ap.time_s * 1000))


def test_ned_enu_conversion_is_an_involution():
    v = np.array([1.0, 2.0, 3.0])
    assert np.array_equal(ned_to_enu(enu_to_ned(v)), v) and np.array_equal(enu_to_ned(v), [2, 1, -3])


def test_heartbeat_is_a_px4_quadrotor_in_hold(link):
    ap, client = link
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    ap.link.remote = raw.getsockname()
    ap.advance(0.004)
    assert raw.recv(512)[0] == 0xFD  # MAVLink 2 on the wire
    raw.close()
    ap.link.remote = ("127.0.0.1", client.link.local_port)
    run(ap, client, 1.1)
    hb = client.heartbeat
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == px4_custom_mode("AUTO", "LOITER") and (hb.custom_mode >> 16) & 0xFF == 4
    assert not client.armed and client.mode == "AUTO.LOITER"
    assert np.allclose(client.position, [1, 2, 0])  # ENU in the world frame, from LOCAL_POSITION_NED
    assert client.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


def test_offboard_is_accepted_while_the_last_setpoint_is_younger_than_com_of_loss_t(link):
    """PX4's offboardCheck.cpp: one recent setpoint makes offboard available (MAVSDK starts offboard so)."""
    ap, client = link
    run(ap, client, 0.2)
    client.set_offboard()
    run(ap, client, 0.1)
    assert client.acks[mavlink.MAV_CMD_DO_SET_MODE] == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # none yet
    ground = Setpoint(np.array([1.0, 2.0, 0.0]))
    client.send_setpoint(ground)  # a single setpoint, then the request at once
    client.set_offboard()
    run(ap, client, 0.1)
    assert client.acks[mavlink.MAV_CMD_DO_SET_MODE] == mavlink.MAV_RESULT_ACCEPTED and ap.mode_name == "OFFBOARD"
    run(ap, client, 1.1, ground)
    assert client.mode == "OFFBOARD"
    run(ap, client, 1.2)  # the stream stops for longer than COM_OF_LOSS_T (1 s): offboard is lost ...
    assert ap.mode_name == "AUTO.LOITER"
    client.set_offboard()
    run(ap, client, 0.1)
    assert client.acks[mavlink.MAV_CMD_DO_SET_MODE] == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # ... and stale


def _param_values(client) -> dict:
    return {m.param_id: m for m in client.link.receive() if m.get_type() == "PARAM_VALUE"}


def _param_set(client, name, value, ptype=mavlink.MAV_PARAM_TYPE_REAL32):
    client.link.send(client.link.mav.param_set_encode(1, 1, name.encode(), value, ptype))


def test_parameter_protocol_answers_as_px4(link):
    """PARAM_REQUEST_LIST / READ / SET -> PARAM_VALUE with PX4's names, types and bytewise INT32."""
    import struct

    from services.vehicle_sim.px4_params import TABLE

    ap, client = link
    run(ap, client, 0.1)
    client.link.receive()
    client.link.send(client.link.mav.param_request_list_encode(1, 1))
    for _ in range(10):
        ap.advance(0.004)
    got = _param_values(client)
    assert got["_HASH_CHECK"].param_index == 0xFFFF and got["_HASH_CHECK"].param_type == mavlink.MAV_PARAM_TYPE_UINT32
    assert set(got) - {"_HASH_CHECK"} == set(TABLE) and len(TABLE) >= 25
    assert {got[n].param_count for n in TABLE} == {len(TABLE)}
    assert sorted(got[n].param_index for n in TABLE) == list(range(len(TABLE)))
    assert got["MPC_ACC_HOR"].param_type == mavlink.MAV_PARAM_TYPE_REAL32 and got["MPC_ACC_HOR"].param_value == 3.0
    sys_id = got["MAV_SYS_ID"]
    assert sys_id.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", sys_id.param_value))[0] == 1  # the int's bytes, as PX4 sends
    # read by name and by index
    client.link.send(client.link.mav.param_request_read_encode(1, 1, b"MPC_LAND_SPEED", -1))
    client.link.send(client.link.mav.param_request_read_encode(1, 1, b"", got["COM_OF_LOSS_T"].param_index))
    ap.advance(0.004)
    got = _param_values(client)
    assert got["MPC_LAND_SPEED"].param_value == pytest.approx(0.7) and got["COM_OF_LOSS_T"].param_value == 1.0
    # set: answered with the new value, and the model uses it at once
    _param_set(client, "MIS_TAKEOFF_ALT", 3.0)
    _param_set(client, "MPC_ACC_HOR", 2.0)
    ap.advance(0.004)
    got = _param_values(client)
    assert got["MIS_TAKEOFF_ALT"].param_value == 3.0 and got["MPC_ACC_HOR"].param_value == 2.0
    assert ap.quad.params.MPC_ACC_HOR == 2.0 and ap.px4.get("MIS_TAKEOFF_ALT") == 3.0
    # unknown name, wrong type: no answer at all (PX4 logs and stays silent); out of range: the value held
    client.link.send(client.link.mav.param_request_read_encode(1, 1, b"NOT_A_PARAM", -1))
    _param_set(client, "NOT_A_PARAM", 1.0)
    _param_set(client, "MPC_XY_P", 1.0, mavlink.MAV_PARAM_TYPE_INT32)
    _param_set(client, "MPC_TILTMAX_AIR", 95.0)
    ap.advance(0.004)
    got = _param_values(client)
    assert set(got) == {"MPC_TILTMAX_AIR"} and got["MPC_TILTMAX_AIR"].param_value == 45.0
    assert ap.quad.params.MPC_XY_P == 0.95
    # the take-off altitude parameter is what NAV_TAKEOFF without an altitude climbs to
    client.arm()
    run(ap, client, 0.1)
    client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan"))
    run(ap, client, 5.0)
    assert abs(client.position[2] - 3.0) < 0.15


def test_auto_land_descends_at_mpc_land_speed_then_detects_landing_then_disarms(link):
    ap, client = link
    run(ap, client, 0.1)
    client.arm()
    run(ap, client, 0.1)
    client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    run(ap, client, 5.0)
    assert abs(client.position[2] - 3.0) < 0.15
    client.land()
    heights, events = [], []
    for _ in range(500):  # 10 s
        run(ap, client, 0.02)
        heights.append((ap.time_s, ap.quad.state.position[2]))
    t, z = np.array(heights).T
    mid = (z < 2.5) & (z > 0.5)
    rate = -np.polyfit(t[mid], z[mid], 1)[0]
    assert rate == pytest.approx(0.7, abs=0.05)  # MPC_LAND_SPEED below MPC_LAND_ALT2
    events = {e: t for t, e in ap.events}
    touchdown = t[np.argmax(z <= 0.0)]
    assert events["land detected"] - touchdown == pytest.approx(1.0, abs=0.05)  # LNDMC_TRIG_TIME
    assert events["landed: disarmed"] - events["land detected"] == pytest.approx(2.0, abs=0.05)  # COM_DISARM_LAND
    assert not client.armed and client.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert events["landed: disarmed"] - events["mode AUTO.LAND"] > 3.0 / 0.7  # not the 1.9 s descent of before


def test_offboard_mission_takes_off_flies_setpoints_and_lands(link):
    ap, client = link
    seq = MissionSequencer(altitude_m=3.0)
    goal = np.array([4.0, 6.0, 3.0])

    def planner(t):
        return Setpoint(goal) if seq.phase == "FLY" else None

    t = 0.0
    for _ in range(2000):  # 40 s of sim time at most
        for _ in range(5):
            ap.advance(0.004)
        client.poll(ap.time_s)
        if seq.phase == "FLY" and np.linalg.norm(client.position - goal) < 0.05:
            seq.land_requested = True
        sp = seq.step(ap.time_s, client, planner(ap.time_s))
        if sp is not None:
            client.send_setpoint(sp, int(ap.time_s * 1000))
        if seq.phase == "DONE":
            break
        t = ap.time_s
    events = [e for _, e in ap.events]
    assert seq.phase == "DONE", events
    assert events[:2] == ["mode OFFBOARD", "armed"] and "mode AUTO.LAND" in events and events[-2] == "landed: disarmed"
    # AUTO.LAND holds x, y where it began; the vehicle passed the goal at ~0.9 m/s (a raw position step)
    assert np.allclose(ap.quad.state.position[:2], goal[:2], atol=0.25) and ap.quad.state.position[2] == 0.0
    assert t < 40


def test_arming_check_and_disarm_rules(link):
    ap, client = link
    run(ap, client, 0.1)
    client.arm()
    run(ap, client, 0.1)
    assert client.acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] == mavlink.MAV_RESULT_ACCEPTED and ap.armed
    client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    run(ap, client, 4.0)
    assert client.mode == "AUTO.LOITER" and abs(client.position[2] - 2.0) < 0.15  # took off and holds
    client.disarm()
    run(ap, client, 0.1)
    assert client.acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] == mavlink.MAV_RESULT_DENIED and ap.armed
    client.arm()  # already armed: accepted, nothing changes
    run(ap, client, 0.1)
    assert client.acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] == mavlink.MAV_RESULT_ACCEPTED


def test_setpoint_loss_holds_then_lands(link):
    ap, client = link
    hover = Setpoint(np.array([1.0, 2.0, 2.0]))
    run(ap, client, 1.2, hover)
    client.set_offboard()
    run(ap, client, 0.1, hover)
    client.arm()
    run(ap, client, 5.0, hover)
    assert client.mode == "OFFBOARD" and abs(client.position[2] - 2.0) < 0.1
    held_at = client.position.copy()
    run(ap, client, 0.9)  # setpoints stop: still offboard within COM_OF_LOSS_T
    assert ap.mode_name == "OFFBOARD"
    run(ap, client, 0.3)
    assert ap.mode_name == "AUTO.LOITER"
    run(ap, client, 1.0)
    assert client.mode == "AUTO.LOITER"  # the next heartbeat says so
    run(ap, client, 3.0)
    assert np.linalg.norm(client.position - held_at) < 0.3  # it holds where the stream stopped
    run(ap, client, 6.0)
    assert client.mode in ("AUTO.LAND", "AUTO.LOITER") and "failsafe: land" in [e for _, e in ap.events]
    run(ap, client, 5.0)  # 2 m at MPC_LAND_SPEED, LNDMC_TRIG_TIME, COM_DISARM_LAND
    assert not client.armed and client.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


def test_telemetry_streams_at_px4_rates(link):
    ap, client = link
    counts = {}
    for _ in range(100):  # 2 s
        for _ in range(5):
            ap.advance(0.004)
        for msg in client.link.receive():
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    assert 2 <= counts["HEARTBEAT"] <= 3 and 58 <= counts["LOCAL_POSITION_NED"] <= 62
    assert 195 <= counts["ATTITUDE"] <= 251  # 100 Hz requested; the 4 ms physics step bounds it at 250 Hz
    assert 10 <= counts["SYS_STATUS"] <= 11 and 10 <= counts["EXTENDED_SYS_STATE"] <= 11


def test_one_long_advance_sends_what_many_short_ones_do():
    """The autopilot's logic runs at each telemetry instant: advancing 2 s at once streams as 4 ms steps do."""
    from services.vehicle_sim.mavlink_link import MemoryMavlink

    counts = []
    for chunks in (500, 1):
        ap_end, client_end = MemoryMavlink.pair((1, 1), (255, 190))
        ap = InternalAutopilot(link=ap_end)
        for _ in range(chunks):
            ap.advance(2.0 / chunks)
        kinds = [msg.get_type() for msg in client_end.receive()]
        counts.append({k: kinds.count(k) for k in set(kinds)})
        assert ap.time_s == pytest.approx(2.0)
    assert counts[0] == counts[1] and counts[0]["ATTITUDE"] == 201  # due at 0, 10 ms, ..., 2 s


def test_the_companion_knows_an_accepted_mode_change_and_arming_from_the_ack(link):
    """MAVSDK-like: OFFBOARD and armed are known when acked, not at the next 1 Hz heartbeat."""
    ap, client = link
    run(ap, client, 1.05, Setpoint(np.array([1.0, 2.0, 0.0]), np.zeros(3)))  # a heartbeat at 0 and 1 s
    client.set_offboard()
    run(ap, client, 0.04, Setpoint(np.array([1.0, 2.0, 0.0]), np.zeros(3)))
    assert client.mode == "OFFBOARD" and ap.mode_name == "OFFBOARD"
    client.arm()
    run(ap, client, 0.04, Setpoint(np.array([1.0, 2.0, 0.0]), np.zeros(3)))
    assert client.armed and ap.armed
    client.land()
    client.arm()  # an arm already armed is accepted: the flag stays
    run(ap, client, 0.04)
    assert client.mode == "AUTO.LAND" and client.armed
    ap.landed = False  # a refused command changes nothing: disarm in the air is denied
    client.disarm()
    run(ap, client, 0.04)
    assert client.acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] == mavlink.MAV_RESULT_DENIED and client.armed


def test_message_interval_version_request_and_unsupported_commands(link):
    ap, client = link
    run(ap, client, 0.1)
    client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)
    client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    client.command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    run(ap, client, 0.1)
    assert client.acks[mavlink.MAV_CMD_SET_MESSAGE_INTERVAL] == mavlink.MAV_RESULT_ACCEPTED
    assert client.acks[mavlink.MAV_CMD_REQUEST_MESSAGE] == mavlink.MAV_RESULT_ACCEPTED
    assert client.autopilot_version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert client.acks[mavlink.MAV_CMD_DO_FLIGHTTERMINATION] == mavlink.MAV_RESULT_UNSUPPORTED
    assert ap.intervals[mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == pytest.approx(0.1)


def test_garbage_and_truncated_packets_are_skipped(link):
    ap, client = link
    run(ap, client, 0.1)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = ("127.0.0.1", ap.link.local_port)
    good = client.link.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    packet = good.pack(client.link.mav)
    for junk in (b"\x00" * 50, b"\xfd\x09garbage", packet[:7], bytes(range(256)), b""):
        raw.sendto(junk, target)
    raw.close()
    run(ap, client, 0.1)
    assert ap.link.bad_packets >= 1
    client.arm()
    run(ap, client, 0.1)
    assert ap.armed  # the link still works after the junk


def test_agpf_autopilot_answers_an_offboard_client_over_udp():
    """`agpf autopilot` with custom ports: a client hears a PX4 heartbeat; SIGTERM stops it cleanly."""
    import signal
    import subprocess
    import sys
    import time

    from services.vehicle_sim.mavlink_link import UdpMavlink

    listen, send, gcs_listen, gcs_port = (free_udp_port() for _ in range(4))
    client = OffboardClient(local_port=send)
    gcs = UdpMavlink(gcs_port, None, 255, 190)  # a ground station on PX4 SITL's other link
    proc = subprocess.Popen([sys.executable, "-m", "agpf.cli", "autopilot", "--rate", "5", "--listen-port",
                             str(listen), "--send-port", str(send), "--gcs-port", str(gcs_port),
                             "--gcs-listen-port", str(gcs_listen)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    gcs_heard = []
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end and not (client.connected and gcs_heard):
            client.poll()
            gcs_heard += [m.get_type() for m in gcs.receive()]
            time.sleep(0.01)
        assert client.connected and client.heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert "HEARTBEAT" in gcs_heard  # the ground station hears the autopilot too
        client.arm()
        end = time.monotonic() + 5
        while time.monotonic() < end and mavlink.MAV_CMD_COMPONENT_ARM_DISARM not in client.acks:
            client.poll()
            gcs_heard += [m.get_type() for m in gcs.receive()]
            time.sleep(0.01)
        assert client.acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] == mavlink.MAV_RESULT_ACCEPTED
        time.sleep(0.2)
        assert "COMMAND_ACK" not in gcs_heard + [m.get_type() for m in gcs.receive()]  # the answer is the client's
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
        client.close()
        gcs.close()
    assert proc.returncode == 0
    result = json.loads(out.decode().strip().splitlines()[-1])
    assert "armed" in [e for _, e in result["events"]] and result["armed"] and len(result["position_enu"]) == 3


def test_the_companion_takes_over_again_after_an_offboard_loss(link):
    """A stalled companion (no setpoints for 1.5 s mid-flight): the autopilot holds; when the stream resumes the
    sequencer requests OFFBOARD again and the flight goes on, with no failsafe landing later."""
    ap, client = link
    seq = MissionSequencer(altitude_m=2.0)
    target = np.array([3.0, 2.0, 2.0])

    def fly(seconds, stream=True):
        for _ in range(int(round(seconds / 0.02))):
            for _ in range(5):
                ap.advance(0.004)
            client.poll(ap.time_s)
            sp = seq.step(ap.time_s, client, Setpoint(target) if seq.phase == "FLY" else None)
            if stream and sp is not None:
                client.send_setpoint(sp, int(ap.time_s * 1000))

    fly(10.0)
    assert seq.phase == "FLY" and ap.mode_name == "OFFBOARD"
    fly(1.5, stream=False)
    assert ap.mode_name == "AUTO.LOITER"
    fly(8.0)
    assert ap.mode_name == "OFFBOARD" and ap.armed
    assert np.linalg.norm(ap.quad.state.position - target) < 0.1
    assert "failsafe: land" not in [e for _, e in ap.events]
