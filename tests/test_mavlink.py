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


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def link():
    client_port = free_port()
    ap = InternalAutopilot(home_enu=(1.0, 2.0, 0.0), local_port=0, remote_port=client_port)
    client = OffboardClient(local_port=client_port, origin_enu=(1.0, 2.0, 0.0))
    yield ap, client
    ap.close()
    client.close()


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


def test_offboard_needs_a_second_of_setpoints(link):
    ap, client = link
    run(ap, client, 0.2)
    client.set_offboard()
    run(ap, client, 0.1)
    assert client.acks[mavlink.MAV_CMD_DO_SET_MODE] == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    ground = Setpoint(np.array([1.0, 2.0, 0.0]))
    run(ap, client, 0.5, ground)
    client.set_offboard()
    run(ap, client, 0.1, ground)
    assert client.acks[mavlink.MAV_CMD_DO_SET_MODE] == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    run(ap, client, 0.6, ground)
    client.set_offboard()
    run(ap, client, 0.1, ground)
    assert client.acks[mavlink.MAV_CMD_DO_SET_MODE] == mavlink.MAV_RESULT_ACCEPTED
    run(ap, client, 1.1, ground)
    assert client.heartbeat.custom_mode >> 16 & 0xFF == 6 and client.mode == "OFFBOARD"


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
    assert np.allclose(ap.quad.state.position[:2], goal[:2], atol=0.1) and ap.quad.state.position[2] == 0.0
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
    run(ap, client, 3.0)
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

    listen, send = free_port(), free_port()
    client = OffboardClient(local_port=send)
    proc = subprocess.Popen([sys.executable, "-m", "agpf.cli", "autopilot", "--rate", "5", "--listen-port",
                             str(listen), "--send-port", str(send)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end and not client.connected:
            client.poll()
            time.sleep(0.01)
        assert client.connected and client.heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4
        client.arm()
        end = time.monotonic() + 5
        while time.monotonic() < end and mavlink.MAV_CMD_COMPONENT_ARM_DISARM not in client.acks:
            client.poll()
            time.sleep(0.01)
        assert client.acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] == mavlink.MAV_RESULT_ACCEPTED
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
        client.close()
    assert proc.returncode == 0
    assert "armed" in [e for _, e in json.loads(out.decode().strip().splitlines()[-1])["events"]]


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
