"""Messages: one schema per type, encode/decode round trips, bad payloads rejected by name."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import messages as m
from shared.types import Setpoint, Track
from tests.samples import SAMPLES

def test_every_type_has_a_sample_and_every_key_a_type():
    assert set(SAMPLES) == set(m.SCHEMAS)
    assert set(m.KEYS.values()) == set(m.SCHEMAS)


def same(a, b, tol=1e-6) -> bool:
    """Equal payloads, numbers within tol (a CDR scan's ranges are float32)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k], tol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return abs(a - b) <= tol
    return a == b


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_round_trip(name):
    data = m.encode(name, SAMPLES[name])
    assert m.is_cdr(data) == (name in m.CDR_TYPES)
    assert same(m.jsonable(m.decode(name, data)), json.loads(json.dumps(SAMPLES[name])))


@pytest.mark.parametrize("name", sorted(m.CDR_TYPES))
def test_a_bulk_type_sent_as_json_decodes_as_its_cdr_does(name):
    from_cdr = m.decode(name, m.encode(name, SAMPLES[name]))
    from_json = m.decode(name, json.dumps(SAMPLES[name]).encode())
    assert from_cdr.keys() == from_json.keys()
    for k in from_cdr:
        assert np.allclose(from_cdr[k], from_json[k]) if isinstance(from_cdr[k], np.ndarray) \
            else same(from_cdr[k], from_json[k])


def _scan_bytes(**change) -> bytes:
    return m.CDR_TYPES["agpf.Scan"].encode({**m.decode("agpf.Scan", m.encode("agpf.Scan", SAMPLES["agpf.Scan"])),
                                            **change})


@pytest.mark.parametrize("bad, field", [
    (lambda: _scan_bytes()[:-3], "ranges"),                                  # cut short
    (lambda: _scan_bytes() + b"\0" * 8, "after the last field"),             # trailing bytes
    (lambda: b"\x00\x01\x00\x01" + _scan_bytes()[4:], "not CDR"),            # another encapsulation
    (lambda: _scan_bytes(ranges=[1.0, float("nan")]), "finite"),
    (lambda: _scan_bytes(ranges=[1.0, -0.5]), "minimum"),
    (lambda: _scan_bytes(ranges=[1.0, float("-inf")]), "finite"),
    (lambda: _scan_bytes(angle_increment_rad=0.0), "angle_increment_rad"),
    (lambda: _scan_bytes(stamp=float("inf")), "stamp"),
    (lambda: _scan_bytes(ranges=np.ones(10001)), "ranges"),                  # more beams than a scan can hold
])
def test_bad_cdr_is_refused_naming_what_is_wrong(bad, field):
    with pytest.raises((m.MessageError, ValueError), match=field):
        data = bad()
        m.decode("agpf.Scan", data)


def test_a_cdr_length_that_claims_more_than_the_bytes_is_refused():
    data = bytearray(m.encode("agpf.Scan", SAMPLES["agpf.Scan"]))
    n_at = len(data) - 3 * 4 - 4  # the ranges' length word, before 3 float32
    data[n_at:n_at + 4] = (9999).to_bytes(4, "little")
    with pytest.raises(m.MessageError, match="do not fit"):
        m.decode("agpf.Scan", bytes(data))


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_missing_stamp_and_unknown_field_are_rejected(name):
    bad = dict(SAMPLES[name])
    del bad["stamp"]
    with pytest.raises(m.MessageError, match="stamp"):
        m.decode(name, json.dumps(bad))
    with pytest.raises(m.MessageError):
        m.decode(name, json.dumps({**SAMPLES[name], "surprise": 1}))


@pytest.mark.parametrize("raw", [b"not json", b'{"stamp": NaN, "seq": 0}', b'{"stamp": Infinity, "seq": 0}',
                                 b"\xff\xfe", b"[]", b'{"stamp": -1, "seq": 0}', b'{"stamp": "1", "seq": 0}',
                                 b'{"stamp": 1e999, "seq": 0, "rate": 1}',  # parses as infinity
                                 b'{"stamp": 1, "seq": 0, "rate": ' + b"9" * 400 + b'.0}'])
def test_malformed_payloads_raise_message_error(raw):
    with pytest.raises(m.MessageError):
        m.decode("agpf.Clock", raw)


def test_encode_refuses_nan_and_wrong_shapes():
    with pytest.raises(m.MessageError, match="finite"):
        m.encode("agpf.Setpoint", {**SAMPLES["agpf.Setpoint"], "position": [float("nan"), 0, 3]})
    with pytest.raises(m.MessageError, match="position"):
        m.encode("agpf.Setpoint", {**SAMPLES["agpf.Setpoint"], "position": [0, 3]})


def test_encode_refuses_nan_where_null_is_allowed_and_keeps_a_real_null():
    """msgspec writes NaN as null: a NaN yaw (null means "keep the yaw") or one in an array must still be
    refused, and a null that the producer meant must still pass."""
    for bad in ({"yaw_rad": float("nan")}, {"yaw_rad": None, "velocity": np.array([0.0, np.inf, 0.0])},
                {"yaw_rad": None, "position": [0.0, 1.0, float("-nan")]}):
        with pytest.raises(m.MessageError, match="finite"):
            m.encode("agpf.Setpoint", {**SAMPLES["agpf.Setpoint"], **bad})
    data, parsed = m.encode_parsed("agpf.Setpoint", {**SAMPLES["agpf.Setpoint"], "yaw_rad": None})
    assert parsed["yaw_rad"] is None and b'"yaw_rad":null' in data


@pytest.mark.parametrize("name, field, good, bad", [
    ("agpf.Setpoint", "velocity", [[0.0, 1.0, 0.0], None], [[0.0, 1.0], [0.0, "1", 0.0], "fast", {}]),
    ("agpf.LocalPlan", "local_target", [[1.0, 2.0], None], [[1.0], [1.0, 2.0, 3.0], [True, 2.0], 0.0]),
    ("agpf.LocalPlan", "inputs", [{"scan": None}, {"scan": {"stamp": 1.0, "seq": 2}}],
     [{"scan": {"stamp": 1.0}}, {"scan": {"stamp": 1.0, "seq": 2, "x": 0}}, {"scan": {"stamp": -1.0, "seq": 2}},
      {"scan": [1.0, 2]}, {"scan": "none"}]),
])
def test_a_field_that_may_be_null_takes_null_or_its_type_and_nothing_else(name, field, good, bad):
    """The nullable fields (a type union in the schema, messages.nullable) accept what oneOf [type, null] did."""
    for value in good:
        m.validate(name, {**SAMPLES[name], field: value})
    for value in bad:
        with pytest.raises(m.MessageError):
            m.validate(name, {**SAMPLES[name], field: value})


def test_encode_writes_numpy_values_as_json_and_validates_what_a_receiver_parses():
    payload = {**SAMPLES["agpf.Setpoint"], "position": np.array([1.5, 2.0, 3.0]), "seq": np.int64(4),
               "yaw_rad": np.float32(0.5)}
    data, parsed = m.encode_parsed("agpf.Setpoint", payload)
    assert parsed == m.decode("agpf.Setpoint", data)
    assert parsed["position"] == [1.5, 2.0, 3.0] and parsed["seq"] == 4 and parsed["yaw_rad"] == 0.5
    with pytest.raises(m.MessageError, match="not JSON"):
        m.encode("agpf.Setpoint", {**SAMPLES["agpf.Setpoint"], "yaw_rad": object()})


def test_scan_keeps_missing_returns_as_null_and_back_to_inf():
    ranges = np.array([np.inf, 1.2, 3.4, np.inf])
    payload = m.scan_payload(1.0, 7, ranges, -math.pi, math.pi / 2, [0, 0, 3], 0.1, 5.0)
    assert m.jsonable(payload)["ranges"][0] is None
    scan = m.scan_from_payload(m.decode("agpf.Scan", m.encode("agpf.Scan", payload)))
    assert np.allclose(scan.ranges, ranges, rtol=1e-7, atol=0) and np.isinf(scan.ranges[[0, 3]]).all()  # float32
    assert scan.stamp_s == 1.0 and scan.yaw_rad == 0.1
    assert np.allclose(scan.angles_rad, [-math.pi, -math.pi / 2, 0, math.pi / 2])


def test_core_objects_convert_both_ways():
    sp = Setpoint(np.array([1.0, 2.0, 3.0]), np.array([1.0, 0, 0]), None, 0.5)
    back = m.setpoint_from_payload(m.decode("agpf.Setpoint", m.encode("agpf.Setpoint", m.setpoint_payload(1, 2, sp))))
    assert np.array_equal(back.position, sp.position) and back.acceleration is None and back.yaw_rad == 0.5
    tr = (Track("d", np.array([1.0, 2.0]), np.array([0.0, -1.0]), 0.4),)
    (got,) = m.tracks_from_payload(m.decode("agpf.Tracks", m.encode("agpf.Tracks", m.tracks_payload(1, 2, tr))))
    assert got.id == "d" and np.array_equal(got.velocity, [0, -1])
    # a mover off the flight band, of a 3-D LiDAR's cloud: its heights, vertical velocity and verdict
    off = (Track("o", np.array([1.0, 2.0]), np.array([0.5, 0.0]), 0.3, z_range_m=(3.6, 4.2), vz_mps=-0.4),)
    cloud = {"stamp": 0.9, "seq": 4}
    payload = m.decode("agpf.Tracks", m.encode("agpf.Tracks", m.tracks_payload(1, 2, off, cloud_ref=cloud,
                                                                               threats={"o"})))
    assert payload["inputs"] == {"cloud": cloud} and payload["tracks"][0]["threat"] is True
    (got,) = m.tracks_from_payload(payload)
    assert got.z_range_m == (3.6, 4.2) and got.vz_mps == -0.4
    import pytest

    with pytest.raises(m.MessageError):  # a height range of three numbers is no track
        m.encode("agpf.Tracks", {**payload, "tracks": [{**payload["tracks"][0], "z_range_m": [1, 2, 3]}]})


def test_type_of_key():
    assert m.type_of_key("agpf/uav0/sensor/scan") == "agpf.Scan"
    assert m.type_of_key("agpf/sim/clock") == "agpf.Clock"
    assert m.type_of_key("agpf/uav0/nope") is None


def test_a_payload_bigger_than_its_type_can_be_is_refused_unread():
    import json

    import pytest

    from shared import messages as m

    state = {"stamp": 1.0, "seq": 0, "position": [0.0, 0.0, 3.0], "velocity": [0.0, 0.0, 0.0], "armed": True,
             "mode": "OFFBOARD"}
    assert m.decode("agpf.VehicleState", m.encode("agpf.VehicleState", state))["mode"] == "OFFBOARD"
    junk = json.dumps({**state, "ranges": [1.0] * 20000}).encode()  # what the bad-input test floods every key with
    with pytest.raises(m.MessageError, match="bytes, more than a valid one can be"):
        m.decode("agpf.VehicleState", junk)
    with pytest.raises(m.MessageError, match="bytes"):
        m.encode("agpf.VehicleState", {**state, "mode": "X" * 5000})
    scan_like = json.dumps({"stamp": 1.0, "seq": 0, "ranges": [1.0] * 5000}).encode()
    with pytest.raises(m.MessageError, match="agpf.Scan"):  # big types are not bounded: refused by their schema
        m.decode("agpf.Scan", scan_like)


def test_the_design_doc_carries_each_cdr_definition_as_the_code_has_it():
    """Users of other tools write decoders from docs/design.md: it must say what the bytes are."""
    from tests.harness import ROOT

    doc = (ROOT / "docs" / "design.md").read_text()
    for t in m.CDR_TYPES.values():
        assert f"# {t.ros2_name}\n{t.ros2msg()}" in doc, f"docs/design.md §4 lacks the current {t.ros2_name}"


def test_a_scan_received_twice_is_the_same_message_and_one_with_other_ranges_is_not():
    """Decoded scans hold numpy arrays: comparing two with == raises; a planner asks same_payload."""
    a = m.decode("agpf.Scan", m.encode("agpf.Scan", SAMPLES["agpf.Scan"]))
    b = m.decode("agpf.Scan", m.encode("agpf.Scan", SAMPLES["agpf.Scan"]))
    c = m.decode("agpf.Scan", m.encode("agpf.Scan", {**SAMPLES["agpf.Scan"], "ranges": [None, 2.5, 4.8]}))
    assert m.same_payload(a, b) and not m.same_payload(a, c)


def test_the_planner_takes_a_repeated_scan_and_refuses_another_with_its_stamp():
    from services.planner_local.node import LocalNode
    from shared.world.model import load_world

    node = LocalNode(load_world("map3"))
    scan = m.decode("agpf.Scan", m.encode("agpf.Scan", SAMPLES["agpf.Scan"]))
    again = m.decode("agpf.Scan", m.encode("agpf.Scan", SAMPLES["agpf.Scan"]))
    other = m.decode("agpf.Scan", m.encode("agpf.Scan", {**SAMPLES["agpf.Scan"], "ranges": [1.0, 1.0, 1.0]}))
    assert node.on_scan(scan) is None and node.on_scan(again) is None
    assert node.on_scan(other) == "a second message with the same stamp"


def test_a_signalling_nan_in_a_cdr_array_is_refused_by_name_not_raised_as_a_warning():
    """The fuzz test's find (2026-12-23): float32 0x7f810001 warned when cast to float64 (an error under
    -W error) instead of being refused as a non-finite range."""
    data = bytearray(m.encode("agpf.Scan", SAMPLES["agpf.Scan"]))
    data[-4:] = bytes([0x01, 0x00, 0x81, 0x7F])  # the last range: a signalling NaN
    with pytest.raises(m.MessageError, match="ranges: numbers must be finite"):
        m.decode("agpf.Scan", bytes(data))


_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-2 ** 63, 2 ** 63 - 1) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4),
    max_leaves=20)


@settings(max_examples=400, deadline=None)
@given(_JSON_VALUES)
def test_json_bytes_parse_to_what_the_json_module_parses_and_refuse_exactly_the_non_finite(value):
    """msgspec writes the messages' JSON: what a receiver parses from it is what json.dumps gave (every float
    to the bit, -0.0 included), and it refuses a payload if and only if it holds NaN or infinity."""
    if not m._all_finite(value):
        with pytest.raises(ValueError):
            m.json_bytes(value)
        return
    ours = json.loads(m.json_bytes(value))
    theirs = json.loads(json.dumps(value, allow_nan=False))
    assert json.dumps(ours) == json.dumps(theirs)  # repr of every float: equal bits, -0.0 kept
