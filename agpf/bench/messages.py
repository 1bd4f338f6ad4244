"""`agpf bench messages`: the encodings a bulk message could travel in, measured side by side on this machine.

For each message (a real 360-beam scan, a real local plan, and a 16 x 1 800-point cloud of the 3-D LiDAR to come),
each encoding is timed for what a publisher pays (encode, with today's validation where the encoding has it) and
what a receiver pays (decode and validate: shape, sizes, finite numbers), and its size is given:
- `json`: today's (msgspec's JSON + fastjsonschema; shared/messages.py encodes, validates what a receiver parses,
  decodes; before 2026-12-25 the json module wrote and parsed it);
- `msgspec-msgpack`, `msgspec-json`: msgspec's typed Structs (the decoder checks every field's type);
- `cdr`: OMG CDR little-endian (XCDR1 layout, as ROS 2 sends it), the arrays as raw float32 blocks: for the scan
  the bus's own codec (shared/messages.py, what the services send since the runtime issue), for the cloud a
  CdrType of shared/cdr.py;
- `protobuf`: Foxglove's own types (foxglove-sdk encodes; google.protobuf decodes from the schema the SDK gives).
An encoding whose package is missing is left out and said so.
"""

from __future__ import annotations

import json
import math
import struct
import sys
import time

import numpy as np

from shared import messages as m
from shared.cdr import CdrType, Field

RUNS = {"scan": 400, "plan": 400, "cloud": 20}


def _timed(fn, runs: int) -> float:
    """The median of `runs` calls of fn, in microseconds."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6


def sample_messages() -> dict:
    """A scan and a local plan as the services make them (agpf sim on map3, a few seconds into the mission), and a
    point cloud of 16 x 1 800 points (x, y, z, intensity: float32)."""
    from agpf.mission.simulate import run_sim
    from services.settings import parse_tree
    from shared.world.model import load_world

    seen: dict[str, dict] = {}

    class Keep:
        def subscribe(self, bus):
            for key in ("agpf/uav0/sensor/scan", "agpf/uav0/plan/local"):
                bus.subscribe(key, lambda k, msg: seen.__setitem__(k.rsplit("/", 1)[1], msg)
                              if msg["stamp"] < 12.0 else None)

    run_sim(load_world("map3"), "agpf", parse_tree(["sim.time_limit_s=4"]), observers=[Keep()])
    rng = np.random.default_rng(0)
    n = 16 * 1800
    points = np.column_stack([rng.uniform(-50, 50, (n, 3)), rng.uniform(0, 1, n)]).astype(np.float32)
    return {"scan": m.jsonable(seen["scan"]), "plan": seen["local"], "cloud": {"stamp": 10.0, "seq": 7, "points": points}}


# -- JSON (today) -----------------------------------------------------------------------------------------------
def json_codec(kind: str):
    if kind == "cloud":  # no schema yet: a list of [x, y, z, i] and a finite check
        def enc(msg):
            return json.dumps({"stamp": msg["stamp"], "seq": msg["seq"], "points": msg["points"].tolist()},
                              allow_nan=False, separators=(",", ":")).encode()

        def dec(data):
            msg = json.loads(data)
            pts = np.asarray(msg["points"], dtype=np.float32)
            if pts.ndim != 2 or pts.shape[1] != 4 or not np.isfinite(pts).all():
                raise ValueError("bad cloud")
            return pts
        return enc, dec
    name = {"scan": "agpf.Scan", "plan": "agpf.LocalPlan"}[kind]
    return (lambda msg: m.encode_json_parsed(name, msg)[0]), (lambda data: m.decode(name, data))


# -- msgspec --------------------------------------------------------------------------------------------------
def msgspec_codecs(kind: str):
    import msgspec

    class Scan(msgspec.Struct):
        stamp: float
        seq: int
        position: list[float]
        yaw_rad: float
        angle_min_rad: float
        angle_increment_rad: float
        range_max_m: float
        ranges: list[float | None]

    class Cloud(msgspec.Struct):
        stamp: float
        seq: int
        points: bytes  # float32 x 4 per point

    def check_scan(s):
        if len(s.position) != 3 or not all(math.isfinite(v) for v in s.position) or len(s.ranges) > 10000:
            raise ValueError("bad scan")
        return s

    out = {}
    for fmt, mod in (("msgspec-msgpack", msgspec.msgpack), ("msgspec-json", msgspec.json)):
        if kind == "scan":
            def enc(msg, mod=mod):
                return mod.encode(Scan(**msg))

            def dec(data, mod=mod):
                return check_scan(mod.decode(data, type=Scan))
        elif kind == "cloud":
            def enc(msg, mod=mod):
                return mod.encode(Cloud(msg["stamp"], msg["seq"], msg["points"].tobytes()))

            def dec(data, mod=mod):
                c = mod.decode(data, type=Cloud)
                pts = np.frombuffer(c.points, dtype=np.float32).reshape(-1, 4)
                if not np.isfinite(pts).all():
                    raise ValueError("bad cloud")
                return pts
        else:  # the local plan: untyped (its schema is wide), decoded to builtins
            def enc(msg, mod=mod):
                return mod.encode(msg)

            def dec(data, mod=mod):
                return mod.decode(data)
        out[fmt] = (enc, dec)
    return out


# -- CDR (XCDR1, little-endian): what the bus carries ------------------------------------------------------------
# the 3-D LiDAR's cloud as a CdrType of shared/cdr.py (x, y, z, intensity per point), the shape the scan has
CLOUD = CdrType("agpf.PointCloud", [Field("stamp", "float64", minimum=0), Field("seq", "uint32"),
                                    Field("points", "float32[]", "x, y, z, intensity", max_len=4 * 200_000, width=4,
                                          native=True)])


def cdr_codec(kind: str):
    if kind == "plan":
        return None  # nested variable records: JSON on the bus (docs/design.md §4)
    if kind == "scan":  # the bus's own codec (shared/messages.py), from the ranges as the sensor holds them
        def enc(msg):
            return m.encode("agpf.Scan", msg)
        return enc, (lambda data: m.decode("agpf.Scan", data))
    return (lambda msg: CLOUD.encode(msg)), (lambda data: CLOUD.decode(data)["points"])


# -- protobuf (Foxglove's types) ---------------------------------------------------------------------------------
def protobuf_codec(kind: str):
    if kind == "plan":
        return None  # Foxglove has no local-plan type; a project .proto would be needed
    import foxglove.messages as fm
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    cls = fm.LaserScan if kind == "scan" else fm.PointCloud
    schema = cls.get_schema()
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    reader = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    if kind == "scan":
        def enc(msg):
            ranges = [math.inf if v is None else v for v in msg["ranges"]]
            return cls(frame_id="world", start_angle=msg["angle_min_rad"],
                       end_angle=msg["angle_min_rad"] + msg["angle_increment_rad"] * (len(ranges) - 1),
                       ranges=ranges).encode()

        def dec(data):
            s = reader.FromString(data)
            r = np.asarray(s.ranges, dtype=float)
            if len(r) > 10000 or np.isnan(r).any() or (r < 0).any():
                raise ValueError("bad scan")
            return s, r
        return enc, dec
    fields = [fm.PackedElementField(name=n, offset=4 * i, type=fm.PackedElementFieldNumericType.Float32)
              for i, n in enumerate(("x", "y", "z", "intensity"))]

    def enc(msg):
        return cls(frame_id="world", point_stride=16, fields=fields, data=msg["points"].tobytes()).encode()

    def dec(data):
        c = reader.FromString(data)
        pts = np.frombuffer(c.data, dtype="<f4").reshape(-1, 4)
        if not np.isfinite(pts).all():
            raise ValueError("bad cloud")
        return pts
    return enc, dec


def bench_messages() -> dict:
    samples = sample_messages()
    rows, missing = [], set()
    for kind, msg in samples.items():
        codecs = {"json": json_codec(kind)}
        try:
            codecs.update(msgspec_codecs(kind))
        except ImportError:
            missing.add("msgspec")
        codecs["cdr"] = cdr_codec(kind)
        if kind == "scan":  # the CDR codec takes the ranges as the sensor holds them (numpy, +inf = no return)
            scan_array = {**msg, "ranges": m.scan_from_payload(msg).ranges}
            codecs["cdr"] = (lambda _msg, enc=codecs["cdr"][0]: enc(scan_array)), codecs["cdr"][1]
        try:
            codecs["protobuf"] = protobuf_codec(kind)
        except ImportError:
            missing.add("protobuf")
        for fmt, codec in codecs.items():
            if codec is None:
                continue
            enc, dec = codec
            data = enc(msg)
            dec(data)
            runs = RUNS[kind]
            rows.append({"message": kind, "encoding": fmt, "bytes": len(data),
                         "encode_us": _timed(lambda: enc(msg), runs), "decode_us": _timed(lambda: dec(data), runs)})
    print(f"{'message':8s} {'encoding':16s} {'bytes':>9s} {'encode us':>10s} {'decode+check us':>16s}",
          file=sys.stderr)
    for r in rows:
        print(f"{r['message']:8s} {r['encoding']:16s} {r['bytes']:9d} {r['encode_us']:10.1f} {r['decode_us']:16.1f}",
              file=sys.stderr)
    if missing:
        print(f"left out (not installed): {', '.join(sorted(missing))}", file=sys.stderr)
    return {"bench": "messages", "rows": rows, "missing": sorted(missing)}
