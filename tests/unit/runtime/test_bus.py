"""The bus: Zenoh on loopback (multicast off, free ports) and the in-memory bus share one behaviour."""

import socket
import time

import pytest

from runtime.bus import MemoryBus, ZenohBus, key_matches, zenoh_config

CLOCK = "agpf/sim/clock"
GOAL = "agpf/uav0/mission/goal"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def zenoh_pair():
    port = free_port()
    router = ZenohBus(zenoh_config("router", listen=[f"tcp/127.0.0.1:{port}"]))
    a = ZenohBus(zenoh_config("client", connect=[f"tcp/127.0.0.1:{port}"]))
    b = ZenohBus(zenoh_config("client", connect=[f"tcp/127.0.0.1:{port}"]))
    yield a, b
    for bus in (a, b, router):
        bus.close()


def wait_for(cond, timeout_s=3.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


@pytest.mark.parametrize("expr,key,ok", [
    ("agpf/**", "agpf/uav0/sensor/scan", True), ("agpf/*/sensor/scan", "agpf/uav0/sensor/scan", True),
    ("agpf/*/health/**", "agpf/uav0/health/planner_local", True), ("agpf/*", "agpf/uav0/sensor/scan", False),
    ("agpf/**/scan", "agpf/uav0/sensor/scan", True), ("agpf/sim/clock", "agpf/sim/truth", False)])
def test_key_expression_matching(expr, key, ok):
    assert key_matches(expr, key) is ok


def _exercise(pub_bus, sub_bus, settle):
    got = []
    sub_bus.subscribe("agpf/**", lambda key, msg: got.append((key, msg)))
    settle()
    pub = pub_bus.publisher(CLOCK)
    pub.put({"stamp": 1.0})
    pub_bus.put_raw(CLOCK, b"{broken")  # dropped, counted
    pub_bus.put_raw(GOAL, b'{"stamp": 0, "seq": 0, "position": [NaN, 1]}')  # NaN: dropped
    pub.put({"stamp": 2.0})
    assert wait_for(lambda: len(got) == 2)
    assert [m["seq"] for _, m in got] == [0, 1] and got[0][0] == CLOCK
    assert wait_for(lambda: sub_bus.rejected.counts[CLOCK] == 1 and sub_bus.rejected.counts[GOAL] == 1)


def test_memory_bus_delivers_valid_and_counts_bad_messages():
    bus = MemoryBus()
    _exercise(bus, bus, lambda: None)


def test_zenoh_bus_delivers_valid_and_counts_bad_messages(zenoh_pair):
    a, b = zenoh_pair
    _exercise(a, b, lambda: time.sleep(0.3))


def test_liveliness_shows_who_is_up(zenoh_pair):
    a, b = zenoh_pair
    tok = a.token("agpf/uav0/health/sensor_sim")
    assert wait_for(lambda: "agpf/uav0/health/sensor_sim" in b.alive("agpf/*/health/**"))
    tok.undeclare()
    assert wait_for(lambda: "agpf/uav0/health/sensor_sim" not in b.alive("agpf/*/health/**"))


def test_a_failing_handler_does_not_stop_delivery():
    bus = MemoryBus()
    got = []
    bus.subscribe(CLOCK, lambda k, m: 1 / 0)
    bus.subscribe(CLOCK, lambda k, m: got.append(m))
    bus.publisher(CLOCK).put({"stamp": 0.0})
    assert len(got) == 1


def test_configs_keep_multicast_off_and_loopback_only():
    import json
    conf = zenoh_config("client", connect=["tcp/127.0.0.1:7447"])
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(conf.get_json("transport/shared_memory/enabled")) is False


def test_a_queryable_answers_with_the_latest_value(zenoh_pair):
    a, b = zenoh_pair
    state = {"data": None}
    a.queryable("agpf/uav0/plan/global", lambda: state["data"])
    time.sleep(0.2)
    assert b.get("agpf/uav0/plan/global") == []
    state["data"] = b'{"x": 1}'
    assert b.get("agpf/uav0/plan/global") == [("agpf/uav0/plan/global", b'{"x": 1}')]


def test_a_publisher_shared_by_threads_sends_in_the_order_of_its_seq():
    """planner_global puts plan/global from two threads: a later seq must never overtake an earlier one."""
    import threading

    from runtime.bus import MemoryBus

    bus = MemoryBus()
    seen = []
    bus.subscribe("agpf/uav0/mission/goal", lambda key, msg: seen.append(msg["seq"]))
    pub = bus.publisher("agpf/uav0/mission/goal")
    threads = [threading.Thread(target=lambda: [pub.put({"stamp": 0.0, "position": [1.0, 1.0]}) for _ in range(300)])
               for _ in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert seen == list(range(1200))


def test_a_republished_payload_reads_as_a_full_encode_of_it():
    """planner_global republishes its plan every second with a new stamp: the shortcut gives the same message."""
    from shared import messages as m
    from tests.samples import SAMPLES

    bus = MemoryBus()
    got = []
    bus.subscribe("agpf/uav0/plan/global", lambda k, msg: got.append(msg))
    pub = bus.publisher("agpf/uav0/plan/global")
    first = dict(SAMPLES["agpf.GlobalPath"])
    pub.put(first)
    pub.put({**first, "stamp": 7.5})
    pub.put({**first, "stamp": 8.5, "reason": "changed"})  # a new value: encoded in full
    (_, d0), (_, d1), (_, d2) = bus.log
    assert m.decode("agpf.GlobalPath", d1) == got[1] == {**m.decode("agpf.GlobalPath", d0), "stamp": 7.5, "seq": 1}
    assert got[2]["reason"] == "changed" and got[2]["seq"] == 2
    with pytest.raises(m.MessageError):  # a bad stamp is still refused
        pub.put({**first, "stamp": float("nan")})


def test_a_large_republish_is_received_as_its_full_decode_and_a_changed_or_bad_one_is_checked_again(monkeypatch):
    """A receiver takes a route republished unchanged (the same body bytes, a new header) without parsing it
    again (runtime.bus._Republished): the message is what a full decode gives; a new header is still checked and
    a body that changed is decoded and checked in full."""
    import runtime.bus as bus_module
    from shared import messages as m
    from tests.samples import SAMPLES

    route = {k: v for k, v in SAMPLES["agpf.GlobalPath"].items() if k != "seq"}  # as planner_global puts it
    route["path"] = [[0.01 * k, 0.5] for k in range(1000)]  # 13 kB
    publisher_bus = MemoryBus()
    pub = publisher_bus.publisher("agpf/uav0/plan/global")
    for stamp in (1.0, 2.0, 3.0):
        pub.put({**route, "stamp": stamp})
    (_, first), (_, second), (_, third) = publisher_bus.log
    assert len(second) >= bus_module._Republished.MIN_BYTES and second[second.index(b'"seq"'):][:9] == b'"seq":1,"'

    full_decodes = []
    real_decode = bus_module.decode
    monkeypatch.setattr(bus_module, "decode", lambda name, data: full_decodes.append(len(data)) or real_decode(name, data))
    receiver = MemoryBus()
    got, also = [], []
    receiver.subscribe("agpf/uav0/plan/global", lambda k, msg: got.append(msg))
    receiver.subscribe("agpf/uav0/plan/global", lambda k, msg: also.append(msg))  # a second subscriber: no decode
    for data in (first, second, third):
        receiver.put_raw("agpf/uav0/plan/global", data)
    assert got == also == [m.decode("agpf.GlobalPath", d) for d in (first, second, third)]
    assert [g["stamp"] for g in got] == [1.0, 2.0, 3.0] and [g["seq"] for g in got] == [0, 1, 2]
    assert len(full_decodes) == 2  # the first message and the first republish; the second republish is known

    bad_head = third.replace(b'{"stamp":3.0,', b'{"stamp":-3.0,', 1)
    changed = third.replace(b'[0.01,0.5]', b'[0.01,"x"]', 1)
    grown = third.replace(b'"seq":2,', b'"seq":3,', 1).replace(b'[0.01,0.5]', b'[0.02,0.5]', 1)
    for data in (bad_head, changed, grown):
        receiver.put_raw("agpf/uav0/plan/global", data)
    # a small message: the same bytes to two subscribers, one decode
    receiver.subscribe("agpf/uav0/vehicle/state", lambda k, msg: got.append(msg))
    receiver.subscribe("agpf/uav0/vehicle/state", lambda k, msg: also.append(msg))
    decodes = len(full_decodes)
    receiver.put_raw("agpf/uav0/vehicle/state", m.encode("agpf.VehicleState", {**SAMPLES["agpf.VehicleState"]}))
    assert len(full_decodes) == decodes + 1 and got[-1] is also[-1] and got[-1]["position"]
    del got[-1]
    assert len(got) == 4 and got[3] == m.decode("agpf.GlobalPath", grown) and got[3]["path"][1] == [0.02, 0.5]
    assert sum(receiver.rejected.snapshot()[0].values()) == 2 * 2  # the negative stamp, the string: per subscriber
