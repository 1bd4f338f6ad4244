"""Foxglove-ready channels derived from the bus messages (Foxglove's well-known schemas, JSON encoding).

`derive(key, msg, time_ns)` returns the Foxglove messages one bus message
gives, as (topic, schema name, payload):

| bus key | Foxglove topic | schema |
|---|---|---|
| vehicle/state | foxglove/tf (world -> <vid>) | foxglove.FrameTransform |
| sensor/scan | foxglove/<vid>/scan | foxglove.LaserScan |
| world/known, sim/truth | foxglove/obstacles | foxglove.SceneUpdate |
| plan/global | foxglove/<vid>/global_path, foxglove/<vid>/astar | foxglove.PosesInFrame |
| plan/local | foxglove/<vid>/local_path | foxglove.PosesInFrame |

Timestamps are `time_ns` (the recording's log time, so that Foxglove's
timeline and the messages agree) as {sec, nsec}; the sim stamp stays in the
agpf channels. A LiDAR beam without a return is range 0 (JSON has no inf).
Paths are thinned to at most MAX_POSES poses for display. The schema each channel is registered with is a minimal JSON Schema of that
name; Foxglove renders by the name.
"""

from __future__ import annotations

import math

WORLD_FRAME = "world"
IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
KNOWN_RGBA = {"r": 0.45, "g": 0.45, "b": 0.5, "a": 0.9}
UNKNOWN_RGBA = {"r": 0.95, "g": 0.55, "b": 0.1, "a": 0.9}
MOVING_RGBA = {"r": 0.85, "g": 0.15, "b": 0.15, "a": 0.9}
SCHEMA_NAMES = ("foxglove.FrameTransform", "foxglove.LaserScan", "foxglove.SceneUpdate", "foxglove.PosesInFrame")


def time_of(ns: int) -> dict:
    ns = max(int(ns), 0)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def quaternion(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> dict:
    """ZYX Euler angles (rad) as a unit quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return {"x": sr * cp * cy - cr * sp * sy, "y": cr * sp * cy + sr * cp * sy,
            "z": cr * cp * sy - sr * sp * cy, "w": cr * cp * cy + sr * sp * sy}


def _vec(x, y, z) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _pose(x, y, z, orientation=None) -> dict:
    return {"position": _vec(x, y, z), "orientation": orientation or dict(IDENTITY)}


MAX_POSES = 300  # a path is drawn with at most this many poses (the agpf channel keeps every point)


def _poses(msg_time: dict, points, z: float) -> dict:
    step = max(-(-len(points) // MAX_POSES), 1)
    thinned = list(points[::step])
    if points and thinned[-1] is not points[-1]:
        thinned.append(points[-1])
    return {"timestamp": msg_time, "frame_id": WORLD_FRAME, "poses": [_pose(p[0], p[1], z) for p in thinned]}


def _entity(msg_time: dict, entity_id: str, cubes=(), cylinders=(), spheres=()) -> dict:
    return {"timestamp": msg_time, "frame_id": WORLD_FRAME, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False, "metadata": [], "arrows": [], "cubes": list(cubes),
            "spheres": list(spheres), "cylinders": list(cylinders), "lines": [], "triangles": [], "texts": [],
            "models": []}


def _primitive(obstacle: dict, centre, color: dict) -> tuple[str, dict]:
    """('cubes'|'cylinders'|'spheres', primitive) of a world-file obstacle (DESIGN.md 3) centred at `centre`."""
    shape = obstacle["shape"]
    if shape == "box":
        yaw = math.radians(obstacle.get("yaw_deg", 0.0))
        return "cubes", {"pose": _pose(*centre, quaternion(yaw=yaw)), "size": _vec(*obstacle["size"]),
                         "color": color}
    d = 2.0 * obstacle["radius"]
    if shape == "cylinder":
        return "cylinders", {"pose": _pose(*centre), "size": _vec(d, d, obstacle["height"]), "bottom_scale": 1.0,
                             "top_scale": 1.0, "color": color}
    return "spheres", {"pose": _pose(*centre), "size": _vec(d, d, d), "color": color}


class FoxgloveDeriver:
    """Turns bus messages into Foxglove messages; remembers the world so truth updates know sizes.

    `world`: the simulated world file (every obstacle, as the recorder knows it); the scene shows it whenever
    world/known (known obstacles only) arrives. Without it the scene is what world/known holds.
    """

    def __init__(self, world: dict | None = None):
        self.obstacles: dict[str, dict] = {}
        self.altitude_m = 0.0
        self.world = world

    def derive(self, key: str, msg: dict, time_ns: int) -> list[tuple[str, str, dict]]:
        parts = key.split("/")
        if len(parts) < 3 or not isinstance(msg, dict):
            return []
        vid, what = parts[1], "/".join(parts[2:])
        t = time_of(time_ns)
        try:
            if what == "vehicle/state":
                x, y, z = msg["position"]
                q = quaternion(msg.get("roll_rad", 0.0), msg.get("pitch_rad", 0.0), msg.get("yaw_rad", 0.0))
                return [("foxglove/tf", "foxglove.FrameTransform",
                         {"timestamp": t, "parent_frame_id": WORLD_FRAME, "child_frame_id": vid,
                          "translation": _vec(x, y, z), "rotation": q})]
            if what == "sensor/scan":
                n = len(msg["ranges"])
                a0, inc = msg["angle_min_rad"], msg["angle_increment_rad"]
                return [(f"foxglove/{vid}/scan", "foxglove.LaserScan",
                         {"timestamp": t, "frame_id": WORLD_FRAME,
                          "pose": _pose(*msg["position"], quaternion(yaw=msg["yaw_rad"])),
                          "start_angle": a0, "end_angle": a0 + inc * max(n - 1, 0),
                          "ranges": [0.0 if r is None else float(r) for r in msg["ranges"]],
                          "intensities": []})]
            if what == "world/known":
                return self._world(self.world or msg["world"], t)
            if key == "agpf/sim/truth":
                return self._truth(msg, t)
            if what == "plan/global":
                return [(f"foxglove/{vid}/global_path", "foxglove.PosesInFrame",
                         _poses(t, msg["path"], self.altitude_m)),
                        (f"foxglove/{vid}/astar", "foxglove.PosesInFrame", _poses(t, msg["astar"], self.altitude_m))]
            if what == "plan/local":
                return [(f"foxglove/{vid}/local_path", "foxglove.PosesInFrame",
                         _poses(t, msg["local_path"], self.altitude_m))]
        except (KeyError, TypeError, ValueError, IndexError):
            return []  # not the message it claims to be: it has no Foxglove view
        return []

    def _world(self, world: dict, t: dict) -> list[tuple[str, str, dict]]:
        self.altitude_m = float(world.get("altitude", self.altitude_m))
        self.obstacles = {o["id"]: o for o in world.get("obstacles", [])}
        prims: dict[str, list] = {"cubes": [], "cylinders": [], "spheres": []}
        for o in self.obstacles.values():
            if o.get("motion"):
                continue  # drawn from sim/truth where it is now
            kind, prim = _primitive(o, o["center"], KNOWN_RGBA if o.get("known", True) else UNKNOWN_RGBA)
            prims[kind].append(prim)
        return [("foxglove/obstacles", "foxglove.SceneUpdate",
                 {"deletions": [], "entities": [_entity(t, "static", **prims)]})]

    def _truth(self, msg: dict, t: dict) -> list[tuple[str, str, dict]]:
        entities = []
        for o in msg["obstacles"]:
            spec = self.obstacles.get(o["id"])
            if spec is None or not spec.get("motion"):
                continue
            kind, prim = _primitive(spec, o["position"], MOVING_RGBA)
            entities.append(_entity(t, f"moving/{o['id']}", **{kind: [prim]}))
        if not entities:
            return []
        return [("foxglove/obstacles", "foxglove.SceneUpdate", {"deletions": [], "entities": entities})]


def channel_schema(name: str) -> dict:
    """What the recording registers for a Foxglove channel: Foxglove renders by the schema's name."""
    return {"title": name, "type": "object"}
