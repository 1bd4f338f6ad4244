"""`agpf view` as the Foxglove app sees it: a client of Foxglove's WebSocket protocol (subprotocol, advertise,
subscribe, binary message frames) against `agpf up --view` during a mission, `agpf view` across a restart of the
system, and `agpf replay --view`."""

import json
import subprocess
import sys
import time

import jsonschema
import pytest

from agpf.view.client import connect_when_up
from runtime.bus import ZenohBus, zenoh_config
from runtime.mcap_io import statistics
from shared.messages import encode
from tests.harness import ROOT, RUNNING, Mission, free_port, run_cli
from tests.unit.runtime.test_foxglove import SCHEMA_DIR, official_validator

GOLDEN = ROOT / "tests" / "data" / "golden_dyn1.mcap"


def _validators(channels: dict[str, dict]) -> dict:
    """Per topic: Foxglove's official schema for a foxglove.* channel (when the reference folder is here), else
    the JSON Schema the channel was advertised with."""
    from mcap_ros2.decoder import generate_dynamic

    out = {}
    for topic, ch in channels.items():
        if ch["encoding"] == "cdr":  # the bulk types, as on the bus: decoded from the advertised definition alone
            assert ch["schemaEncoding"] == "ros2msg" and ch["schemaName"].startswith("agpf/msg/"), ch
            decode = generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]
            out[topic] = decode
            continue
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema", ch
        if ch["schemaName"].startswith("foxglove.") and SCHEMA_DIR is not None:
            out[topic] = official_validator(ch["schemaName"])
        else:
            schema = json.loads(ch["schema"])
            out[topic] = jsonschema.validators.validator_for(schema)(schema)
    return out


def _assert_valid(received) -> dict[str, int]:
    channels = received.topic_channels()
    validators = _validators(channels)
    counts = {}
    for topic, messages in received.messages.items():
        for _, _, payload in messages:
            if callable(validators[topic]):
                assert validators[topic](payload).stamp >= 0  # a CDR message: it decodes
                continue
            errors = list(validators[topic].iter_errors(json.loads(payload)))
            assert not errors, f"{topic}: {errors[0].message} at {list(errors[0].absolute_path)}"
        counts[topic] = len(messages)
    return counts


# agpf up --view flying dyn1 at rate 1 (half a minute of both cores): make test-heavy; make test serves a recording
# to the view (test_replay_view_serves_the_recording_at_its_timing) and checks its protocol without a mission
VIEWED_MISSION = pytest.mark.slow


@pytest.fixture(scope="module")
def dyn1_viewed(tmp_path_factory):
    """`agpf up --scenario dyn1 --view PORT --record` at rate 1, watched through the protocol to its end."""
    tmp = tmp_path_factory.mktemp("view")
    port = free_port()
    mission = Mission(tmp, world="dyn1", rate=1.0, extra=["--view", port], watch=False)
    client = connect_when_up(f"ws://127.0.0.1:{port}", timeout_s=60)
    code, result = mission.result(timeout_s=200)
    received = client.close()
    return code, result, received, mission


@VIEWED_MISSION
def test_up_view_serves_the_mission_and_it_flies_as_without(dyn1_viewed):
    code, result, received, _ = dyn1_viewed
    assert code == 0 and result["reached_goal"] and not result["collided"], result["reason"]
    assert result["services"]["view"]["restarts"] == 0
    assert received.subprotocol == "foxglove.sdk.v1" and "time" in received.server_info["capabilities"]
    topics = set(received.messages)
    for key in ("vehicle/state", "sensor/scan", "plan/global", "plan/local", "perception/tracks", "cmd/setpoint"):
        assert f"agpf/uav0/{key}" in topics, key
    for topic in ("foxglove/tf", "foxglove/uav0/scan", "foxglove/obstacles", "foxglove/uav0/global_path",
                  "foxglove/uav0/astar", "foxglove/uav0/local_path", "foxglove/uav0/markers"):
        assert topic in topics, topic


@VIEWED_MISSION
def test_every_served_json_message_validates_against_its_channel_schema(dyn1_viewed):
    _, _, received, _ = dyn1_viewed
    counts = _assert_valid(received)
    assert sum(counts.values()) > 3000


@VIEWED_MISSION
def test_scans_and_transforms_arrive_at_their_rates(dyn1_viewed):
    """The client's rate (wall clock, over the flight) within 20 % of the rate the system published at (the
    recording of the same run, sim time = wall time at rate 1)."""
    _, result, received, mission = dyn1_viewed
    recorded = statistics(mission.record)["topics"]
    steady = received.messages["foxglove/tf"][0][1] + 2.0  # from 2 s after the first frame
    for topic, source in (("foxglove/uav0/scan", "agpf/uav0/sensor/scan"), ("agpf/uav0/sensor/scan", None),
                          ("foxglove/tf", "agpf/uav0/vehicle/state"), ("agpf/uav0/vehicle/state", None)):
        nominal = recorded[source or topic]["rate_hz"]
        served = received.rate_hz(topic, since_s=steady)
        assert served == pytest.approx(nominal, rel=0.2), (topic, served, nominal)
    assert recorded["agpf/uav0/sensor/scan"]["rate_hz"] == pytest.approx(10.0, rel=0.05)  # LiDAR at 10 Hz
    times = [t for t, _ in received.times]
    assert len(times) > 100 and times == sorted(times)  # the server's time moves on: Foxglove's timeline


@VIEWED_MISSION
def test_markers_make_the_scene_readable(dyn1_viewed):
    _, _, received, _ = dyn1_viewed
    ids = set()
    for _, _, payload in received.messages["foxglove/uav0/markers"]:
        ids |= {e["id"] for e in json.loads(payload)["entities"]}
    assert {"vehicle", "heading", "target", "status", "tracks", "u_do"} <= ids  # dyn1's sphere: AVOID_DYNAMIC draws U_DO


@VIEWED_MISSION
def test_the_layout_in_the_repo_is_the_generated_one_and_names_served_topics(dyn1_viewed):
    from agpf.view.layout import layout, topics_of

    committed = json.loads((ROOT / "config" / "foxglove" / "agpf.json").read_text())
    assert committed == layout()  # regenerate: python -m agpf.view.layout > config/foxglove/agpf.json
    _, _, received, _ = dyn1_viewed
    named = topics_of(committed)
    assert {"foxglove/uav0/flight", "agpf/uav0/plan/local", "foxglove/obstacles"} <= named
    # a 3-D LiDAR's only (test_volume: a VLP-16 flight's), and a geofence's (test_foxglove: a fence's outlines)
    served = named - {"foxglove/uav0/cloud", "foxglove/uav0/voxels", "foxglove/uav0/fence"}
    assert served <= set(received.messages), served - set(received.messages)


def _put_states(endpoint: str, n: int, t0: float = 0.0) -> None:
    bus = ZenohBus(zenoh_config("client", connect=[endpoint]))
    time.sleep(0.3)
    for i in range(n):
        state = {"stamp": t0 + 0.05 * i, "seq": i, "position": [1.0, 2.0, 3.0], "velocity": [0.0, 0.0, 0.0],
                 "armed": True, "mode": "OFFBOARD"}
        bus.put_raw("agpf/uav0/vehicle/state", encode("agpf.VehicleState", state))
        time.sleep(0.05)
    bus.close()


@pytest.mark.slow  # a real multi-process mission (or one on wall-clock timing): make test-heavy
def test_view_started_before_the_system_keeps_serving_across_its_restart(tmp_path):
    zport, wport = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    view = subprocess.Popen([sys.executable, "-m", "agpf.cli", "view", "--connect", endpoint, "--port", str(wport),
                             "--timeout", "40"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    RUNNING.append(view)
    client = connect_when_up(f"ws://127.0.0.1:{wport}", timeout_s=30)
    time.sleep(1.5)  # no system yet: the view waits for its router
    for run in range(2):
        router = ZenohBus(zenoh_config("router", listen=[endpoint]))
        deadline = time.monotonic() + 20
        before = len(client.received.messages.get("agpf/uav0/vehicle/state", []))
        while len(client.received.messages.get("agpf/uav0/vehicle/state", [])) <= before:
            assert time.monotonic() < deadline, f"nothing served after start {run + 1} of the system"
            _put_states(endpoint, 20, t0=100.0 * run)
        bad = ZenohBus(zenoh_config("client", connect=[endpoint]))  # the view is connected: it hears these
        time.sleep(0.3)
        bad.put_raw("agpf/uav0/vehicle/state", b'{"stamp": -1, "position": "nowhere"}')  # not served
        bad.put_raw("agpf/uav0/sensor/scan", b"not json")
        time.sleep(0.5)
        bad.close()
        router.close()  # the system goes away; the next one comes up on the same endpoint
        time.sleep(1.0)
    received = client.close()
    view.terminate()
    out, err = view.communicate(timeout=20)
    assert view.returncode == 0, err.decode()[-2000:]
    assert b"waiting for the system" in err and b"joined the system" in err
    result = json.loads(out.decode().strip().splitlines()[-1])
    assert result["topics"]["agpf/uav0/vehicle/state"] >= 2
    assert result["rejected"] == {"agpf/uav0/vehicle/state": 2, "agpf/uav0/sensor/scan": 2}
    assert "agpf/uav0/sensor/scan" not in received.messages
    _assert_valid(received)  # the bad state was not served: every message matches its schema


@pytest.mark.slow  # make test-heavy: make test came to 300 s in CI
def test_replay_view_serves_the_recording_at_its_timing(tmp_path):
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "agpf.cli", "replay", GOLDEN, "--view", "--port", str(port),
                             "--rate", "1", "--wait-client", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    RUNNING.append(proc)
    client = connect_when_up(f"ws://127.0.0.1:{port}", timeout_s=30)
    out, err = proc.communicate(timeout=120)
    received = client.close()
    assert proc.returncode == 0, err.decode()[-2000:]
    result = json.loads(out.decode().strip().splitlines()[-1])
    stats = statistics(GOLDEN)["topics"]
    span_s = (result["end_ns"] - result["start_ns"]) / 1e9
    assert result["wall_s"] == pytest.approx(span_s, rel=0.2)  # at its recorded timing
    scans = received.messages["agpf/uav0/sensor/scan"]
    assert len(scans) >= stats["agpf/uav0/sensor/scan"]["count"] - 2  # all but what came before the subscribe
    log_ns = [t for t, _, _ in scans]
    assert log_ns == sorted(log_ns) and result["start_ns"] <= log_ns[0] and log_ns[-1] <= result["end_ns"]
    times = [t for t, _ in received.times]
    assert times and min(times) >= result["start_ns"] - 1 and max(times) >= result["end_ns"] - 1e9
    assert "foxglove/uav0/markers" in received.messages
    _assert_valid(received)


def test_view_refuses_a_port_in_use_with_one_line():
    port = free_port()
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        code, result, err = run_cli("view", "--port", port, "--timeout", "1")
    assert code == 2 and result["error"] and "--port" in result["error"], (result, err)
