"""The messages on the bus (docs/design.md §4): one definition per type; bulk data in CDR, the rest in JSON.

Each type has a JSON Schema (`SCHEMAS[name]`), every payload carries `stamp`
(sim seconds) and a per-publisher `seq`. The bulk types (`CDR_TYPES`: the LiDAR
scan, the observed map's cells) travel as ROS 2 CDR with a `ros2msg` definition
(shared/cdr.py), so that a 360-beam scan costs microseconds, not the ~275 us of
JSON and schema checks (`agpf bench messages`); the others as JSON. `encode`
validates and serialises (no NaN or infinity: a missing LiDAR return is `null`
in JSON, +inf in CDR); `decode` parses and validates, raising `MessageError`
(the receiver drops, counts and logs it). A receiver takes either encoding of
any type: CDR starts with its encapsulation header, JSON with `{`, so that a
tool or an old recording that sends a scan as JSON still works. A decoded bulk
message holds numpy arrays (`ranges`, `added`, `removed`); `jsonable` turns any
payload back into JSON types (agpf echo). `KEYS` maps each key expression of
docs/design.md §4 to its type; the converters at the bottom turn core objects
into payloads and back.
"""

from __future__ import annotations

import functools
import json
import math
import re
from typing import Any

import fastjsonschema
import msgspec
import numpy as np

from shared.cdr import HEADER as CDR_HEADER, CdrError, CdrType, Field
from shared.errors import AgpfError
from shared.types import Scan, Setpoint, Track

VEC2 = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
VEC23 = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 3}
POLYLINE = {"type": "array", "items": VEC2, "maxItems": 100000}
ROUTE = {"type": "array", "items": VEC23, "maxItems": 100000}  # a global path: (x, y), or (x, y, z) in 3-D flight
MODES = ["FOLLOW_GLOBAL", "AVOID_STATIC", "AVOID_DYNAMIC", "RETURN", "HOLD", "GOAL_REACHED"]
HEADER = {"stamp": {"type": "number", "minimum": 0}, "seq": {"type": "integer", "minimum": 0}}


def nullable(schema: dict) -> dict:
    """The schema, or null. [decision] Written as a type union, not as oneOf [schema, null]: the same messages
    are valid (an array's or an object's keywords do not apply to null), and fastjsonschema no longer raises and
    catches an exception in the branch that fails (a fleet's local plan checked in 38 us instead of 107 us, a
    setpoint in 3.9 us instead of 8.0 us)."""
    return {**schema, "type": [schema["type"], "null"]}


# the input a computed output used (stamp and seq of the message): lets a recording replay the computation
REF = nullable({"type": "object", "additionalProperties": False, "required": ["stamp", "seq"], "properties": HEADER})
# another vehicle's vehicle/state a fleet's plan used (its id, stamp and seq)
PEER_REF = {"type": "object", "additionalProperties": False, "required": ["vid", "stamp", "seq"],
            "properties": {"vid": {"type": "string", "pattern": "^[A-Za-z0-9_-]{1,32}$"}, **HEADER}}
MAX_POINTS = 200_000  # a point cloud's points (an OS1-64 at 1024 columns casts 65 536)
CELLS = {"type": "array", "maxItems": 1000000, "items": {"type": "array", "items": {"type": "integer", "minimum": 0},
                                                         "minItems": 2, "maxItems": 2}}  # (ix, iy) of a grid
VOXELS = {"type": "array", "maxItems": 2000000, "items": {"type": "array", "items": {"type": "integer", "minimum": 0},
                                                           "minItems": 3, "maxItems": 3}}  # (i, j, k) of a voxel map
SETTINGS = {"type": "array", "items": {"type": "string"}, "maxItems": 1000}


def _schema(name: str, title: str, props: dict, required: list[str]) -> dict:
    return {"$schema": "http://json-schema.org/draft-07/schema#", "$id": f"urn:agpf:{name}", "title": title,
            "type": "object", "properties": {**HEADER, **props}, "required": ["stamp", "seq", *required],
            "additionalProperties": False}



def _map_schema(name: str, what: str, dims: int, cells: dict) -> dict:
    """A map's changes in JSON (world/observed: 2-D cells, world/voxels: voxels)."""
    return _schema(name, f"{what}: added and removed since the last message, or all (full)", {
        "origin": VEC2 if dims == 2 else VEC3, "cell_m": {"type": "number", "exclusiveMinimum": 0},
        "shape": {"type": "array", "items": {"type": "integer", "minimum": 1}, "minItems": dims, "maxItems": dims},
        "version": {"type": "integer", "minimum": 0}, "full": {"type": "boolean"},
        "added": cells, "removed": cells}, ["origin", "cell_m", "shape", "version", "full", "added", "removed"])

SCHEMAS: dict[str, dict] = {
    "agpf.Clock": _schema("agpf.Clock", "Simulated time (stamp) from vehicle_sim", {
        "rate": {"type": "number", "exclusiveMinimum": 0}}, []),
    "agpf.Truth": _schema("agpf.Truth", "Every obstacle's true pose and velocity", {
        "obstacles": {"type": "array", "maxItems": 10000, "items": {
            "type": "object", "additionalProperties": False, "required": ["id", "position", "velocity"],
            "properties": {"id": {"type": "string"}, "position": VEC3, "velocity": VEC3}}}}, ["obstacles"]),
    "agpf.Goal": _schema("agpf.Goal", "A mission goal (ENU, m)", {"position": VEC23}, ["position"]),
    "agpf.Fence": _schema("agpf.Fence", "The autopilot's geofence in the world's ENU (m): fly inside an inclusion "
                          "area (if any) and outside every exclusion area, at any height", {
        "source": {"type": "string"}, "version": {"type": "integer", "minimum": 0},
        "areas": {"type": "array", "maxItems": 64, "items": {"oneOf": [
            {"type": "object", "additionalProperties": False, "required": ["kind", "polygon"], "properties": {
                "kind": {"enum": ["inclusion", "exclusion"]},
                "polygon": {"type": "array", "items": VEC2, "minItems": 3, "maxItems": 1024}}},
            {"type": "object", "additionalProperties": False, "required": ["kind", "center", "radius_m"],
             "properties": {"kind": {"enum": ["inclusion", "exclusion"]}, "center": VEC2,
                            "radius_m": {"type": "number", "exclusiveMinimum": 0}}}]}},
        # PX4's GF_MAX_HOR_DIST and GF_MAX_VER_DIST (0: none), measured from home (world ENU)
        "home": VEC3, "max_hor_dist_m": {"type": "number", "minimum": 0},
        "max_ver_dist_m": {"type": "number", "minimum": 0}},
        ["source", "version", "areas"]),
    "agpf.KnownWorld": _schema("agpf.KnownWorld", "The world the planners use (a world file, docs/design.md §3)", {
        "world": {"type": "object"}}, ["world"]),
    "agpf.GlobalPath": _schema("agpf.GlobalPath", "The AGPF global path and the A* waypoints it follows", {
        "goal": VEC23, "path": ROUTE, "astar": ROUTE, "success": {"type": "boolean"},
        "reason": {"type": "string"}, "length_m": {"type": "number", "minimum": 0},
        "inputs": {"type": "object", "additionalProperties": False,
                   "properties": {"goal": REF, "state": REF, "observed": REF, "voxels": REF, "fence": REF}},
        "settings": SETTINGS, "trigger": {"type": "string"},  # a replan's: why (absent for a goal's first plan)
        "observed_cells": {"type": "integer", "minimum": 0}, "expanded": {"type": "integer", "minimum": 0}},
        ["goal", "path", "success", "reason"]),
    "agpf.ObservedMap": _map_schema("agpf.ObservedMap", "Static obstacles the LiDAR found: cells of the known map's "
                                    "grid", 2, CELLS),
    "agpf.LocalPlan": _schema("agpf.LocalPlan", "One local-planner cycle: mode, target, local A*, local path", {
        "mode": {"enum": MODES}, "scenario": {"type": "integer", "minimum": 0, "maximum": 3},
        "case": {"type": "integer", "minimum": 0, "maximum": 3},
        "local_target": nullable(VEC2), "local_astar": POLYLINE, "local_path": POLYLINE,
        "u_do": {"type": ["number", "null"]}, "reason": {"type": "string"},
        "speed_limit_mps": {"type": ["number", "null"], "minimum": 0}, "limited_by": {"type": "string"},
        "height_m": VEC2,  # a 3-D flight: the setpoint's height at the plan, and the height it climbs or sinks to
        "cycle_ms": {"type": "number", "minimum": 0},
        "inputs": {"type": "object", "additionalProperties": False,
                   "properties": {**{k: REF for k in ("scan", "tracks", "state", "global", "fence")},
                                  "perceived": {"type": "array", "maxItems": 100, "items": REF},
                                  "clouds": {"type": "array", "maxItems": 100, "items": REF},
                                  "peers": {"type": "array", "maxItems": 64, "items": PEER_REF}}},
        "settings": SETTINGS},
        ["mode", "local_path"]),
    "agpf.Setpoint": _schema("agpf.Setpoint", "Position setpoint (ENU) with optional feed-forward", {
        "position": VEC3, "velocity": nullable(VEC3),
        "acceleration": nullable(VEC3), "yaw_rad": {"type": ["number", "null"]},
        "mode": {"enum": MODES}}, ["position"]),
    "agpf.VehicleState": _schema("agpf.VehicleState", "The vehicle as its autopilot reports it (ENU)", {
        "position": VEC3, "velocity": VEC3, "roll_rad": {"type": "number"}, "pitch_rad": {"type": "number"},
        "yaw_rad": {"type": "number"}, "armed": {"type": "boolean"}, "mode": {"type": "string"},
        "landed": {"type": "boolean"},
        "mission_start_s": {"type": ["number", "null"], "minimum": 0}},  # world time 0 (docs/design.md §8): at altitude
        ["position", "velocity", "armed", "mode"]),
    "agpf.Scan": _schema("agpf.Scan", "A 2-D LiDAR scan; null = no return within range", {
        "position": VEC3, "yaw_rad": {"type": "number"}, "angle_min_rad": {"type": "number"},
        "angle_increment_rad": {"type": "number", "exclusiveMinimum": 0},
        "range_max_m": {"type": "number", "exclusiveMinimum": 0},
        "ranges": {"type": "array", "maxItems": 10000, "items": {"type": ["number", "null"], "minimum": 0}}},
        ["position", "yaw_rad", "angle_min_rad", "angle_increment_rad", "range_max_m", "ranges"]),
    "agpf.PointCloud": _schema("agpf.PointCloud", "A 3-D LiDAR scan: the points with a return, in the sensor frame "
                                                  "(level, x along the heading, z up)", {
        "position": VEC3, "yaw_rad": {"type": "number"}, "range_max_m": {"type": "number", "exclusiveMinimum": 0},
        "points": {"type": "array", "maxItems": MAX_POINTS, "items": VEC3}},
        ["position", "yaw_rad", "range_max_m", "points"]),
    "agpf.VoxelMap": _map_schema("agpf.VoxelMap", "Occupied voxels of a 3-D LiDAR's map", 3, VOXELS),
    "agpf.Tracks": _schema("agpf.Tracks", "Obstacles perception estimates from one scan (the stamp is the scan's)", {
        "tracks": {"type": "array", "maxItems": 1000, "items": {
            "type": "object", "additionalProperties": False, "required": ["id", "position", "velocity", "radius_m"],
            "properties": {"id": {"type": "string"}, "position": VEC2, "velocity": VEC2,
                           "radius_m": {"type": "number", "minimum": 0}, "moving": {"type": "boolean"},
                           "covariance": {"type": "array", "items": {"type": "number"}, "minItems": 16,
                                          "maxItems": 16},  # 4 x 4 of (x, y, vx, vy), row by row
                           # a 3-D LiDAR's mover off the flight band: its points' lowest and highest z (m, ENU),
                           # its vertical velocity when known, and whether it threatens the band (planner_local)
                           "z_range_m": {"type": "array", "items": {"type": "number"}, "minItems": 2,
                                         "maxItems": 2},
                           "vz_mps": {"type": "number"}, "threat": {"type": "boolean"}}}},
        # the scan the tracks are of, or the cloud (the movers off the band)
        "inputs": {"type": "object", "additionalProperties": False, "properties": {"scan": REF, "cloud": REF}}},
        ["tracks"]),
    "agpf.Event": _schema("agpf.Event", "Something happened: mode change, goal reached, collision, failsafe", {
        "source": {"type": "string"}, "kind": {"type": "string"}, "detail": {"type": "object"}},
        ["source", "kind"]),
}

def _map_fields(dims: int, unit: str, what: str, max_len: int) -> list[Field]:
    """The fields of a map's changes (world/observed: 2-D cells, world/voxels: voxels), the same but for the axes."""
    axes, index = ("x and y", "(ix, iy) pairs") if dims == 2 else ("x, y and z", "(i, j, k) triples")
    zero = ", ".join(["0"] * dims)
    return [Field("stamp", "float64", "sim time, s", minimum=0),
            Field("seq", "uint32", "per publisher"),
            Field("origin", f"float64[{dims}]", f"corner of {unit} ({zero}) in the world (ENU, m)"),
            Field("cell_m", "float64", f"{unit} size, m", minimum=0, exclusive=True),
            Field("shape", f"uint32[{dims}]", f"{unit}s along {axes}", minimum=1),
            Field("version", "uint32", "counts the map's changes"),
            Field("full", "bool", f"added holds every {what} (else the changes since the last message)"),
            Field("added", "int32[]", f"{index}, flattened", minimum=0, max_len=max_len, width=dims),
            Field("removed", "int32[]", f"{index}, flattened", minimum=0, max_len=max_len, width=dims)]


# the bulk types, in CDR on the wire (the field order is the byte layout: a change is a new version of the type)
CDR_TYPES: dict[str, CdrType] = {
    "agpf.Scan": CdrType("agpf.Scan", [
        Field("stamp", "float64", "sim time of the scan, s", minimum=0),
        Field("seq", "uint32", "per publisher"),
        Field("position", "float64[3]", "the sensor in the world (ENU, m)"),
        Field("yaw_rad", "float64", "heading of the beam at angle 0"),
        Field("angle_min_rad", "float64", "first beam, from the heading"),
        Field("angle_increment_rad", "float64", "between beams", minimum=0, exclusive=True),
        Field("range_max_m", "float64", "the sensor's range", minimum=0, exclusive=True),
        Field("ranges", "float32[]", "m; +inf = no return within range", minimum=0, max_len=10000, inf_ok=True)],
        "A LiDAR scan (agpf/<vid>/sensor/scan), one beam per range"),
    "agpf.PointCloud": CdrType("agpf.PointCloud", [
        Field("stamp", "float64", "sim time of the scan, s", minimum=0),
        Field("seq", "uint32", "per publisher"),
        Field("position", "float64[3]", "the sensor in the world (ENU, m)"),
        Field("yaw_rad", "float64", "the heading: the frame's x axis"),
        Field("range_max_m", "float64", "the sensor's range", minimum=0, exclusive=True),
        Field("points", "float32[]", "(x, y, z) per point, m, sensor frame (level, x along the heading, z up)",
              max_len=3 * MAX_POINTS, width=3, native=True)],
        "A 3-D LiDAR scan (agpf/<vid>/sensor/cloud): the points with a return"),
    "agpf.ObservedMap": CdrType("agpf.ObservedMap", _map_fields(2, "cell", "observed cell", 2_000_000),
                                "Static obstacles the LiDAR found (agpf/<vid>/world/observed): cells of the known "
                                "map's grid"),
    "agpf.VoxelMap": CdrType("agpf.VoxelMap", _map_fields(3, "voxel", "occupied voxel", 6_000_000),
                             "Occupied voxels of the map planner_local builds from a 3-D LiDAR's clouds "
                             "(agpf/<vid>/world/voxels)"),
}

# key expression (with {vid}) -> message type
KEYS: dict[str, str] = {
    "agpf/sim/clock": "agpf.Clock",
    "agpf/sim/truth": "agpf.Truth",
    "agpf/sim/truth/{vid}": "agpf.VehicleState",
    "agpf/{vid}/mission/goal": "agpf.Goal",
    "agpf/{vid}/mission/fence": "agpf.Fence",
    "agpf/{vid}/world/known": "agpf.KnownWorld",
    "agpf/{vid}/plan/global": "agpf.GlobalPath",
    "agpf/{vid}/plan/local": "agpf.LocalPlan",
    "agpf/{vid}/cmd/setpoint": "agpf.Setpoint",
    "agpf/{vid}/vehicle/state": "agpf.VehicleState",
    "agpf/{vid}/sensor/scan": "agpf.Scan",
    "agpf/{vid}/sensor/cloud": "agpf.PointCloud",
    "agpf/{vid}/perception/tracks": "agpf.Tracks",
    "agpf/{vid}/world/observed": "agpf.ObservedMap",
    "agpf/{vid}/world/voxels": "agpf.VoxelMap",
    "agpf/{vid}/event": "agpf.Event",
}

@functools.lru_cache(maxsize=None)
def _validator(name: str):
    """A type's compiled validator (~25x faster than interpreting the schema, which matters at 50 Hz of scans
    and setpoints), compiled when the type is first checked: all of them at import cost every process and
    command 0.1 s."""
    return fastjsonschema.compile(SCHEMAS[name])


class MessageError(AgpfError):
    """A payload that is not valid JSON or does not match its schema."""


def key(template: str, vid: str) -> str:
    return template.format(vid=vid)


@functools.lru_cache(maxsize=1024)
def type_of_key(key_expr: str) -> str | None:
    """The message type of a concrete key (`agpf/uav0/sensor/scan` -> `agpf.Scan`), None if unknown."""
    parts = key_expr.split("/")
    for template, name in KEYS.items():
        t = template.split("/")
        if len(t) == len(parts) and all(a == b or a == "{vid}" for a, b in zip(t, parts)):
            return name
    return None


# The most bytes a message of a small fixed-shape type can take (a few numbers and short strings: a real one is
# 100-500 bytes). A bigger payload is refused before it is parsed, so that junk such as a 100 kB array on the
# 30 Hz state key costs a receiver a length check, not a JSON parse (the bad-input test floods every key with it).
MAX_BYTES = {"agpf.Clock": 1024, "agpf.Goal": 1024, "agpf.Setpoint": 4096, "agpf.VehicleState": 4096}


def too_big(name: str | None, data: bytes | str) -> bool:
    """Whether a payload is larger than any valid message of its type can be (MAX_BYTES)."""
    return name in MAX_BYTES and len(data) > MAX_BYTES[name]


def _check_schema(name: str, payload: Any) -> None:
    if name not in SCHEMAS:
        raise MessageError(f"unknown message type {name!r}")
    try:
        _validator(name)(payload)
    except fastjsonschema.JsonSchemaException as exc:
        raise MessageError(f"{name}: {str(exc.message)[:200]}") from None


def validate(name: str, payload: Any) -> None:
    """Check a payload (plain JSON types) against its schema; every number must be finite."""
    _check_schema(name, payload)
    if not _all_finite(payload):
        raise MessageError(f"{name}: numbers must be finite")


def _all_finite(value) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_all_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_all_finite(v) for v in value)
    return True


def encode(name: str, payload: dict) -> bytes:
    """Validate and serialise a payload (MessageError if it does not match its schema)."""
    return encode_parsed(name, payload)[0]


def encoding_of(name: str | None) -> str:
    """The encoding a type travels in: "cdr" for the bulk types, else "json"."""
    return "cdr" if name in CDR_TYPES else "json"


def is_cdr(data: bytes) -> bool:
    return data[:4] == CDR_HEADER


def encode_parsed(name: str, payload: dict) -> tuple[bytes, dict]:
    """The bytes of a payload and what a receiver parses from them, validated (MessageError if invalid).

    What is validated is what a receiver parses: the bytes read back (for JSON, numpy values serialised as
    numbers and lists; NaN and infinity refused by the serialiser)."""
    cdr = CDR_TYPES.get(name)
    if cdr is not None:
        try:
            data = cdr.encode(_to_cdr(name, payload))
            return data, cdr.decode(data)
        except CdrError as exc:
            raise MessageError(str(exc)) from None
    return encode_json_parsed(name, payload)


def encode_json_parsed(name: str, payload: dict) -> tuple[bytes, dict]:
    """A payload as JSON, whatever its type's wire encoding (a bulk type's JSON form: `jsonable`)."""
    if name in CDR_TYPES and any(isinstance(v, np.ndarray) for v in payload.values()):
        payload = jsonable(payload)  # +inf (no return) as null
    try:
        data = json_bytes(payload)
    except ValueError:
        raise MessageError(f"{name}: numbers must be finite") from None
    except TypeError as exc:
        raise MessageError(f"{name}: not JSON: {str(exc)[:120]}") from None
    if too_big(name, data):
        raise MessageError(f"{name}: {len(data)} bytes, more than a valid one can be ({MAX_BYTES[name]})")
    parsed = _JSON_DECODER.decode(data)
    _check_schema(name, parsed)
    return data, parsed


def json_bytes(payload) -> bytes:
    """A payload as compact JSON (numpy values as numbers and lists); ValueError for NaN or infinity.

    msgspec writes it (an encode and a parse cost a tenth of the json module's: 14 us instead of 120 us for a
    local plan) but writes NaN and infinity as null. So a body holding null is packed as MessagePack too, where
    every float is 0xcb and 8 bytes, and one whose exponent is all ones (NaN, infinity) sends the payload to the
    json module, which refuses it (a match in other bytes is only a false alarm: that encode succeeds)."""
    data = _JSON_ENCODER.encode(payload)
    if b"null" in data and _NON_FINITE_FLOAT64.search(_MSGPACK_ENCODER.encode(payload)):
        json.dumps(payload, allow_nan=False, default=json_default)
    return data


def decode(name: str, data: bytes | str) -> dict:
    """Parse and validate a payload, CDR or JSON (MessageError on bad bytes, NaN/Infinity, a schema mismatch, or
    more bytes than its type can hold). A bulk type decoded from JSON takes its CDR form (numpy arrays)."""
    cdr = CDR_TYPES.get(name)
    if cdr is not None and isinstance(data, (bytes, bytearray)) and data[:1] != b"{" and data.lstrip()[:1] != b"{":
        try:
            return cdr.decode(data)
        except CdrError as exc:
            raise MessageError(str(exc)) from None
    payload = _decode_json(name, data)
    return payload if cdr is None else _from_json(name, payload)


def read(name: str | None, data: bytes):
    """A message as it came, for the tools that show or draw it: a bulk type decoded and checked (either
    encoding), any other parsed as JSON without its schema check (MessageError or ValueError when it is not)."""
    return decode(name, data) if name in CDR_TYPES else _JSON_DECODER.decode(data)


def _decode_json(name: str, data: bytes | str) -> dict:
    if too_big(name, data):
        raise MessageError(f"{name}: {len(data)} bytes, more than a valid one can be ({MAX_BYTES[name]})")
    try:
        payload = _JSON_DECODER.decode(data)  # refuses NaN, Infinity and numbers out of range (1e999)
    except msgspec.DecodeError as exc:
        if "out of range" in str(exc):
            raise MessageError(f"{name}: numbers must be finite") from None
        raise MessageError(f"{name}: not JSON: {str(exc)[:120]}") from None
    _check_schema(name, payload)
    return payload


def ranges_array(ranges) -> np.ndarray:
    """A scan's ranges as floats, a missing return (null in JSON) as +inf; an array as it is."""
    if isinstance(ranges, np.ndarray):
        return ranges
    return np.array([math.inf if v is None else v for v in ranges], dtype=float)


def _to_cdr(name: str, payload: dict) -> dict:
    """A payload as the CDR encoder takes it: a scan's missing returns (None) as +inf."""
    if name == "agpf.Scan":
        r = payload.get("ranges")
        if isinstance(r, list) and None in r:
            payload = {**payload, "ranges": ranges_array(r)}
    return payload


def _from_json(name: str, payload: dict) -> dict:
    """A bulk type parsed from JSON in the form its CDR decodes to (numpy arrays; no return = +inf)."""
    if name == "agpf.Scan":
        payload["ranges"] = ranges_array(payload["ranges"])
    elif name == "agpf.PointCloud":
        payload["points"] = np.array(payload["points"], dtype=np.float32).reshape(-1, 3)
    elif name in ("agpf.ObservedMap", "agpf.VoxelMap"):
        width = 2 if name == "agpf.ObservedMap" else 3
        for k in ("added", "removed"):
            payload[k] = np.array(payload[k], dtype=np.int64).reshape(-1, width)
    return payload


def jsonable(value):
    """A payload in JSON types: numpy arrays as lists, a non-finite number (a missing LiDAR return) as None."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            return [None if not math.isfinite(v) else v for v in value.tolist()] if value.ndim == 1 \
                else [jsonable(row) for row in value]
        return value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def same_payload(a, b) -> bool:
    """Whether two decoded payloads are equal (a bulk type's arrays compared element by element)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_payload(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same_payload(x, y) for x, y in zip(a, b))
    return a == b


def json_default(value):
    """numpy arrays and scalars as JSON types (json.dumps' `default`: called only for what it cannot write)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON")


_JSON_ENCODER = msgspec.json.Encoder(enc_hook=json_default)
_JSON_DECODER = msgspec.json.Decoder()
_MSGPACK_ENCODER = msgspec.msgpack.Encoder(enc_hook=json_default)
_NON_FINITE_FLOAT64 = re.compile(rb"\xcb[\x7f\xff][\xf0-\xff]", re.DOTALL)


# ---------------------------------------------------------------- core objects <-> payloads


def scan_payload(stamp: float, seq: int, ranges: np.ndarray, angle_min_rad: float, angle_increment_rad: float,
                 position, yaw_rad: float, range_max_m: float) -> dict:
    return {"stamp": stamp, "seq": seq, "position": list(map(float, position)), "yaw_rad": float(yaw_rad),
            "angle_min_rad": float(angle_min_rad), "angle_increment_rad": float(angle_increment_rad),
            "range_max_m": float(range_max_m), "ranges": np.asarray(ranges, dtype=float)}


def cloud_payload(stamp: float, seq: int, points: np.ndarray, position, yaw_rad: float, range_max_m: float) -> dict:
    return {"stamp": stamp, "seq": seq, "position": list(map(float, position)), "yaw_rad": float(yaw_rad),
            "range_max_m": float(range_max_m), "points": np.asarray(points, dtype=np.float32).reshape(-1, 3)}


def scan_from_payload(msg: dict):
    ranges = ranges_array(msg["ranges"])
    angles = msg["angle_min_rad"] + msg["angle_increment_rad"] * np.arange(len(ranges))
    return Scan(float(msg["stamp"]), ranges, angles, np.array(msg["position"], dtype=float), float(msg["yaw_rad"]),
                float(msg.get("range_max_m", 5.0)))


def tracks_payload(stamp: float, seq: int, tracks, scan_ref: dict | None = None, cloud_ref: dict | None = None,
                   threats: set | None = None) -> dict:
    """perception/tracks: every confirmed track of the scan stamped `stamp` (`scan_ref`: that scan), or the moving
    tracks off the flight band of a 3-D LiDAR's cloud (`cloud_ref`; `threats`: the ids that threaten the band)."""
    out = {"stamp": stamp, "seq": seq, "tracks": [
        {"id": t.id, "position": list(map(float, t.position)), "velocity": list(map(float, t.velocity)),
         "radius_m": float(t.radius_m), "moving": bool(t.moving),
         **({} if t.covariance is None else {"covariance": [float(v) for v in np.ravel(t.covariance)]}),
         **({} if t.z_range_m is None else {"z_range_m": [float(v) for v in t.z_range_m]}),
         **({} if t.vz_mps is None else {"vz_mps": float(t.vz_mps)}),
         **({} if threats is None else {"threat": t.id in threats})}
        for t in tracks]}
    if scan_ref is not None:
        out["inputs"] = {"scan": scan_ref}
    if cloud_ref is not None:
        out["inputs"] = {"cloud": cloud_ref}
    return out


def tracks_from_payload(msg: dict) -> tuple:
    return tuple(Track(t["id"], np.array(t["position"], dtype=float), np.array(t["velocity"], dtype=float),
                       float(t["radius_m"]),
                       None if "covariance" not in t else np.array(t["covariance"], dtype=float).reshape(4, 4),
                       bool(t.get("moving", True)),
                       None if "z_range_m" not in t else (float(t["z_range_m"][0]), float(t["z_range_m"][1])),
                       None if "vz_mps" not in t else float(t["vz_mps"])) for t in msg["tracks"])


def goal_position(goal, altitude_m: float) -> list[float]:
    """A mission/goal's position: (x, y) at the flight altitude, (x, y, z) when the goal lies at another height
    (3-D flight: a rooftop)."""
    g = [float(v) for v in goal]
    return g[:2] if len(g) == 2 or abs(g[2] - altitude_m) <= 0.05 else g[:3]  # planner_global reads the rest


def setpoint_payload(stamp: float, seq: int, sp, mode: str | None = None) -> dict:
    out = {"stamp": stamp, "seq": seq, "position": list(map(float, sp.position)),
           "velocity": None if sp.velocity is None else list(map(float, sp.velocity)),
           "acceleration": None if sp.acceleration is None else list(map(float, sp.acceleration)),
           "yaw_rad": None if sp.yaw_rad is None else float(sp.yaw_rad)}
    if mode is not None:
        out["mode"] = mode
    return out


def setpoint_from_payload(msg: dict):
    def arr(v):
        return None if v is None else np.array(v, dtype=float)
    return Setpoint(np.array(msg["position"], dtype=float), arr(msg.get("velocity")), arr(msg.get("acceleration")),
                    msg.get("yaw_rad"))


def local_plan_payload(stamp: float, seq: int, plan) -> dict:
    return {"stamp": stamp, "seq": seq, "mode": plan.mode, "scenario": int(plan.scenario), "case": int(plan.case),
            "local_target": None if plan.local_target is None else list(map(float, plan.local_target)),
            "local_astar": np.asarray(plan.local_astar, dtype=float).reshape(-1, 2).tolist(),
            "local_path": np.asarray(plan.local_path, dtype=float).reshape(-1, 2).tolist(),
            "u_do": None if plan.u_do is None else float(plan.u_do), "reason": plan.reason,
            "speed_limit_mps": plan.speed_limit_mps, "limited_by": plan.limited_by,
            **({} if getattr(plan, "z_target_m", None) is None  # a 3-D flight: the height now, and the one sought
               else {"height_m": [float(plan.altitude_m), float(plan.z_target_m)]})}


def vehicle_state_payload(stamp: float, seq: int, state, armed: bool, mode: str,
                          mission_start_s: float | None = None) -> dict:
    return {"stamp": stamp, "seq": seq, "position": list(map(float, state.position)),
            "velocity": list(map(float, state.velocity)), "roll_rad": float(state.roll_rad),
            "pitch_rad": float(state.pitch_rad), "yaw_rad": float(state.yaw_rad), "armed": bool(armed),
            "mode": mode, "landed": bool(state.landed), "mission_start_s": mission_start_s}
