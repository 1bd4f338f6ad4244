"""Bad input, in process and fast (property-based, bounded): decoding refuses by name and never crashes, the
planner nodes refuse what would stop them and never emit a non-finite or off-map setpoint, vehicle_sim's
guard keeps unsafe setpoints from the autopilot, stamps move forward only in plausible steps.

The same inputs against running processes are in tests/test_faults.py (marked slow)."""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.planner_global.node import GlobalNode
from services.planner_local.node import PLAN, SETPOINT, LocalNode
from services.vehicle_sim.guard import is_fresh, setpoint_problem
from shared import messages as m
from runtime.bus import MemoryBus
from shared.planning.planners import plan
from shared.timeline import Timeline
from shared.world.model import load_world
from tests.samples import SAMPLES, as_bytes, json_values, mutations

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

def cdr_mutations(name: str):
    """A valid CDR message of the type with bytes overwritten, cut or appended (a length word among them)."""
    good = m.encode(name, SAMPLES[name])

    def mutate(edits):
        data = bytearray(good)
        for at, value, cut in edits:
            if not data:
                break
            at %= len(data)
            data[at] = value
            if cut:
                del data[at:]
                data.extend(bytes([value]) * (cut - 1))
        return bytes(data)
    edit = st.tuples(st.integers(0, 10**6), st.integers(0, 255), st.integers(0, 12))
    return st.lists(edit, min_size=1, max_size=4).map(mutate)


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_decode_refuses_bad_payloads_by_name_and_never_crashes(name):
    kinds = [st.binary(max_size=300), json_values.map(as_bytes), mutations(SAMPLES[name]).map(as_bytes)]
    if name in m.CDR_TYPES:  # its own encoding, broken
        kinds += [cdr_mutations(name), st.binary(max_size=300).map(lambda b: b"\x00\x01\x00\x00" + b)]

    @FAST
    @given(st.one_of(*kinds))
    def check(data):
        try:
            msg = m.decode(name, data)
        except m.MessageError as exc:
            assert str(exc).startswith(name)
            return
        msg = m.jsonable(msg)  # a CDR type's arrays in JSON types (+inf: no LiDAR return, as null)
        m.validate(name, msg)  # what gets through is valid, and finite
        json.dumps(msg, allow_nan=False)  # raises on a NaN or infinite number (a key named "NaN" is fine)

    check()


def test_a_bus_counts_bad_messages_and_the_handler_never_sees_them():
    bus = MemoryBus()
    seen = []
    bus.subscribe("agpf/uav0/sensor/scan", lambda key, msg: seen.append(msg))
    bus.put_raw("agpf/uav0/sensor/scan", b'{"stamp": NaN}')
    bus.put_raw("agpf/uav0/sensor/scan", b"\xff\xfe")
    bus.put_raw("agpf/uav0/sensor/scan", m.encode("agpf.Scan", SAMPLES["agpf.Scan"]))
    assert len(seen) == 1 and bus.rejected.counts["agpf/uav0/sensor/scan"] == 2
    counts, why = bus.rejected.snapshot()
    assert counts == {"agpf/uav0/sensor/scan": 2} and "agpf.Scan" in why["agpf/uav0/sensor/scan"]


def test_a_ring_keeps_only_the_newest_and_validates_on_drain():
    bus = MemoryBus()
    ring = bus.subscribe_latest("agpf/uav0/mission/goal", capacity=2)
    for x in range(1000):
        bus.put_raw("agpf/uav0/mission/goal", m.encode("agpf.Goal", {"stamp": 0.0, "seq": x, "position": [x, 1]}))
    bus.put_raw("agpf/uav0/mission/goal", b"garbage")
    drained = ring.drain()
    assert [msg["seq"] for _, msg in drained] == [999]  # 998 was pushed out by the garbage, which is refused
    assert bus.rejected.counts["agpf/uav0/mission/goal"] == 1 and ring.drain() == []


def test_timeline_moves_forward_in_plausible_steps_and_follows_a_restart():
    tl = Timeline(max_jump_s=5.0, resync_after=5)
    assert tl.accept(1.0) and tl.accept(1.02) and tl.accept(1.02)
    assert not tl.accept(1e9)  # the far future
    assert not tl.accept(0.5)  # the past
    assert tl.accept(1.04) and tl.latest == 1.04
    restarted = [0.02 * k for k in range(5)]  # a rebooted clock, consistent with itself
    assert [tl.accept(t) for t in restarted] == [False] * 4 + [True]
    assert tl.latest == restarted[-1]
    assert [tl.accept(t) for t in (1e9, 50.0, 1e9, 60.0, 1e9)] == [False] * 5  # scattered junk never resyncs


# ------------------------------------------------------------------ planner_local's node

WORLD = load_world("map3")


def _state(t, xy=(0.0, 0.0)):
    return {"stamp": t, "seq": int(t * 50), "position": [xy[0], xy[1], 3.0], "velocity": [0.5, 0.5, 0.0],
            "roll_rad": 0.0, "pitch_rad": 0.0, "yaw_rad": 0.0, "armed": True, "mode": "OFFBOARD", "landed": False}


def _scan(t, xy=(0.0, 0.0), r=None):
    return {"stamp": t, "seq": int(t * 10), "position": [xy[0], xy[1], 3.0], "yaw_rad": 0.0,
            "angle_min_rad": -math.pi, "angle_increment_rad": math.pi / 180, "range_max_m": 5.0,
            "ranges": [r] * 360}


@pytest.fixture(scope="module")
def global_path():
    from shared.planning.planners import KnownMap

    result = plan("agpf", KnownMap.build(WORLD))
    return {"stamp": 0.0, "seq": 0, "goal": result.path[-1].tolist(), "path": result.path.tolist(), "astar": [],
            "success": True, "reason": "reached", "length_m": result.length_m}


@pytest.fixture(scope="module")
def node_factory(global_path):
    known = LocalNode(WORLD).known

    def make():
        node = LocalNode(WORLD, known=known)
        node.on_global(global_path)
        return node
    return make


def test_a_scan_from_the_future_is_refused_and_cannot_push_real_ones_out(node_factory):
    node = node_factory()
    assert node.on_state(_state(1.0)) is None
    assert node.on_scan(_scan(0.9)) is None
    for k in range(20):  # a flood from the future
        assert "ahead" in node.on_scan({**_scan(1e6 + k), "seq": k})
    for k in range(20):  # and from the past: older than all kept, of no use, no harm
        node.on_scan({**_scan(0.1 + 0.001 * k), "seq": 100 + k})
    out = node.tick(1.0)
    plan_msg = next(p for s, p in out if s == PLAN)
    assert plan_msg["inputs"]["scan"] == {"stamp": 0.9, "seq": 9}


def test_same_stamp_twice_keeps_the_first(node_factory):
    node = node_factory()
    node.on_state(_state(1.0))
    assert node.on_scan(_scan(0.9, r=4.0)) is None
    assert node.on_scan(_scan(0.9, r=4.0)) is None  # an exact repeat is no fault
    assert "same stamp" in node.on_scan({**_scan(0.9, r=1.0), "seq": 77})
    out = dict(node.tick(1.0))
    assert out[PLAN]["inputs"]["scan"]["seq"] == 9


def test_a_state_off_the_timeline_is_refused(node_factory):
    node = node_factory()
    assert node.on_state(_state(1.0)) is None
    assert "timeline" in node.on_state(_state(1e7))
    assert "timeline" in node.on_state(_state(0.5))
    assert node.on_state(_state(1.02)) is None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(junk=st.lists(st.tuples(st.sampled_from(["state", "scan", "scatter"]),
                               st.sampled_from(["stale", "future", "nan_free_weird", "ok_shifted"]),
                               st.floats(0.0, 1.0)), max_size=40))
def test_the_planner_keeps_planning_and_never_emits_an_unsafe_setpoint(node_factory, junk):
    """A flight of 3 s at 50 Hz with junk mixed in: a plan every 0.1 s, every setpoint finite and on the map."""
    node = node_factory()
    rng = np.random.default_rng(len(junk))
    plans, setpoints = [], []
    j = 0
    for k in range(150):
        t = round(0.02 * (k + 1), 3)
        xy = (0.02 * k, 0.02 * k)
        while j < len(junk) and junk[j][2] * 3.0 <= t:
            key, kind, u = junk[j]
            stamp = {"stale": t - 50.0 * u - 1.0, "future": t + 1e3 * (u + 0.01),
                     "nan_free_weird": t - 0.01, "ok_shifted": t - 0.005}[kind]
            stamp = max(stamp, 0.0)
            if key == "state":
                node.on_state({**_state(stamp, (rng.uniform(-50, 50), rng.uniform(-50, 50))), "seq": 10**6 + j})
            elif key == "scan":
                node.on_scan({**_scan(stamp, xy, r=float(rng.uniform(0.0, 5.0))), "seq": 10**6 + j})
            else:  # a scan of returns scattered anywhere: perception's clusters and tracks from junk
                junk_scan = _scan(stamp, xy)
                junk_scan["ranges"] = [float(rng.uniform(0.0, 5.0)) if rng.random() < 0.5 else None
                                       for _ in junk_scan["ranges"]]
                node.on_scan({**junk_scan, "seq": 10**6 + j})
            j += 1
        node.on_state(_state(t, xy))
        if k % 5 == 0:
            node.on_scan(_scan(t, xy))
        for suffix, payload in node.tick(t):
            (plans if suffix == PLAN else setpoints if suffix == SETPOINT else []).append(payload)
    # 10 Hz over 3 s, whatever the junk; a bad *first* state (nothing yet to judge it by) costs at most the
    # 20 ticks (0.4 s) the timeline takes to follow the real clock again
    assert len(plans) >= 30 - 4 - 1
    lo, hi = WORLD.bounds_min, WORLD.bounds_max
    for sp in setpoints:
        m.validate("agpf.Setpoint", {**sp, "seq": 0})  # finite, well-formed
        assert lo[0] <= sp["position"][0] <= hi[0] and lo[1] <= sp["position"][1] <= hi[1]


# ------------------------------------------------------------------ planner_global's node and vehicle_sim's guard

def test_a_goal_off_the_map_is_rejected_and_a_repeated_goal_is_not_replanned():
    node = GlobalNode(WORLD)
    [(key, event)] = node.on_goal({"stamp": 0.0, "seq": 0, "position": [1e6, 3.0]})
    assert key == "agpf/{vid}/event" and event["kind"] == "GOAL_REJECTED"
    goal = {"stamp": 0.0, "seq": 1, "position": WORLD.goal[:2].tolist()}
    [(key, path)] = node.on_goal(goal)
    assert key == "agpf/{vid}/plan/global" and path["success"]
    assert node.is_current({**goal, "seq": 2})
    node.on_state(_state(2.0, (3.0, 3.0)))  # the vehicle has moved on: the same goal is planned again
    assert not node.is_current({**goal, "seq": 3})


@pytest.mark.parametrize("change, words", [
    ({"position": [1e4, 0.0, 3.0]}, "bounds"), ({"position": [1.0, 1.0, 100.0]}, "altitude"),
    ({"velocity": [30.0, 0.0, 0.0]}, "speed"), ({"acceleration": [0.0, 50.0, 0.0]}, "acceleration"),
    ({"stamp": 1e6}, "ahead")])
def test_the_guard_keeps_unsafe_setpoints_from_the_autopilot(change, words):
    ok = {"stamp": 5.0, "seq": 0, "position": [1.0, 1.0, 3.0], "velocity": [1.0, 0.0, 0.0], "acceleration": None,
          "yaw_rad": None, "mode": "FOLLOW_GLOBAL"}
    assert setpoint_problem(ok, 5.0, WORLD) is None
    assert words in setpoint_problem({**ok, **change}, 5.0, WORLD)


def test_a_setpoint_is_flown_only_while_fresh():
    assert is_fresh(5.0, 5.2, 0.5) and not is_fresh(5.0, 5.6, 0.5)
    assert not is_fresh(1e6, 5.0, 0.5)  # from the future: never fresh (it used to be fresh forever)


# ------------------------------------------------------------------ bad files for the tools

@pytest.fixture(scope="module")
def bad_recordings(tmp_path_factory):
    """Broken copies of a recorder-written file (256 kB chunks, so a cut keeps some): name -> (path, usable)."""
    from runtime.mcap_io import Recording
    from tests.samples import GOLDEN
    from agpf.mission.replay import load_recording

    d = tmp_path_factory.mktemp("bad")
    whole = d / "whole.mcap"
    rec = Recording(whole, chunk_size=64 * 1024)
    for msg in load_recording(GOLDEN["map3"]):
        rec.add(msg.key, msg.data, log_time_ns=msg.log_ns)
    rec.finish()
    data = whole.read_bytes()
    flipped = bytearray(data)
    middle = _middle_of_largest_chunk(data)  # damage messages, not an index the reader can do without
    for i in range(middle, middle + 64):
        flipped[i] ^= 0xFF
    files = {"empty": (b"", False), "text": (b"hello, not a recording\n", False), "header_only": (data[:40], False),
             "cut_in_half": (data[: len(data) // 2], True), "bit_flipped": (bytes(flipped), True)}
    out = {}
    for name, (content, usable) in files.items():
        (d / f"{name}.mcap").write_bytes(content)
        out[name] = (d / f"{name}.mcap", usable)
    out["missing"] = (d / "missing.mcap", False)
    out["whole"] = rec.count
    return out


def _middle_of_largest_chunk(data: bytes) -> int:
    """The byte offset of the middle of an MCAP file's largest Chunk record (opcode 0x06)."""
    offset, best = 8, (0, len(data) // 2)  # after the magic; records: opcode, u64 length, body
    while offset + 9 <= len(data):
        opcode, length = data[offset], int.from_bytes(data[offset + 1:offset + 9], "little")
        if opcode == 0x06 and length > best[0]:
            best = (length, offset + 9 + length // 2)
        if opcode == 0x0F:  # the footer
            break
        offset += 9 + length
    return best[1]


@pytest.mark.parametrize("command", [["inspect"], ["recover"], ["replay", "--check"],  # plot, export: make test-heavy
                                     pytest.param(["plot", "--out", "x.png"], marks=pytest.mark.slow),
                                     pytest.param(["export", "--out", "x.mcap"], marks=pytest.mark.slow)])
def test_broken_recordings_give_one_line_or_what_is_readable(bad_recordings, command, tmp_path):
    from tests.harness import run_cli

    for name, (path, usable) in ((k, v) for k, v in bad_recordings.items() if k != "whole"):
        args = [command[0], path, *[str(tmp_path / a) if a.startswith("x.") else a for a in command[1:]]]
        code, result, err = run_cli(*args)
        assert "Traceback" not in err, (command, name, err[-1500:])
        assert result is not None, (command, name)
        if not usable:
            assert code == 2 and "recording" in result["error"], (command, name, result)
        else:  # what precedes the damage is read, and only that
            assert code == 0, (command, name, result)
            if "messages" in result:
                assert 0 < result["messages"] < bad_recordings["whole"], (command, name, result["messages"])


def test_a_deduplicating_ring_keeps_a_new_message_through_a_flood_of_an_old_one():
    bus = MemoryBus()
    ring = bus.subscribe_latest("agpf/uav0/sensor/scan", capacity=2, dedupe=True)
    old = m.encode("agpf.Scan", {**SAMPLES["agpf.Scan"], "stamp": 1.0})
    new = m.encode("agpf.Scan", {**SAMPLES["agpf.Scan"], "stamp": 1.1})
    bus.put_raw("agpf/uav0/sensor/scan", old)
    bus.put_raw("agpf/uav0/sensor/scan", new)
    for _ in range(1000):  # a stuck driver repeating the old scan
        bus.put_raw("agpf/uav0/sensor/scan", old)
    assert [msg["stamp"] for _, msg in ring.drain()] == [1.0, 1.1]


def test_a_braking_hold_brakes_then_latches_where_it_stopped():
    from services.vehicle_sim.hold import braking_hold

    sp, latched = braking_hold([1.0, 2.0, 3.0], [1.0, 0.0, 0.0], None, acc_mps2=3.0)
    assert latched is None and np.allclose(sp.acceleration, [-3.0, 0.0, 0.0]) and np.allclose(sp.velocity, 0.0)
    sp, latched = braking_hold([1.3, 2.0, 3.0], [0.1, 0.0, 0.0], None)
    assert np.allclose(latched, [1.3, 2.0, 3.0]) and sp.acceleration is None
    sp, again = braking_hold([1.35, 2.0, 3.0], [0.5, 0.0, 0.0], latched)  # once latched, it stays
    assert np.allclose(again, latched) and np.allclose(sp.position, latched)
