"""Foxglove-ready channels derived from the bus messages (Foxglove's well-known schemas, JSON encoding).

`derive(key, msg, time_ns)` returns the Foxglove messages one bus message
gives, as (topic, schema name, payload):

| bus key | Foxglove topic | schema |
|---|---|---|
| vehicle/state | foxglove/tf (world -> <vid>) | foxglove.FrameTransform |
| sensor/scan | foxglove/<vid>/scan | foxglove.LaserScan |
| sensor/cloud | foxglove/<vid>/cloud | foxglove.PointCloud (at most CLOUD_POINTS points, every CLOUD_EVERY_S) |
| world/voxels | foxglove/<vid>/voxels | foxglove.PointCloud: the occupied voxels' centres (drawn as cubes), every VOXELS_EVERY_S |
| world/known, sim/truth | foxglove/obstacles | foxglove.SceneUpdate |
| mission/fence | foxglove/<vid>/fence | foxglove.SceneUpdate: each area's outline at the ground and the altitude |
| plan/global | foxglove/<vid>/global_path, foxglove/<vid>/astar | foxglove.PosesInFrame |
| plan/local | foxglove/<vid>/local_path | foxglove.PosesInFrame |
| vehicle/state, plan/local (with perception/tracks) | foxglove/<vid>/markers | foxglove.SceneUpdate |
| sim/truth/<vid> | foxglove/<vid>/flight | agpf.FlightStatus (speed, clearance: for plots) |

The markers make the scene readable: the vehicle as an arrow along its heading with a sphere of its body
(`vehicle`, in the vehicle's frame: the transforms move it), its velocity as an arrow 1 s long (`heading`: the
direction the heading constraint of Eq. 20 acts on), the current local target (`target`), the mode and the Fig. 12 case as text (`status`), the
dynamic repulsive field U_DO (Eq. 18) as a coloured grid around the vehicle while AVOID_DYNAMIC is on (`u_do`,
deleted when it ends) and perception's tracks with their velocity arrows (`tracks`).

`flight` is the vehicle's true speed and its clearance (distance from its centre to the nearest obstacle surface,
static or moving at that world time) against the simulated world when the deriver has it, else against the
known obstacles of world/known: what the Foxglove layout plots.

Timestamps are `time_ns` (the recording's log time, so that Foxglove's
timeline and the messages agree) as {sec, nsec}; the sim stamp stays in the
agpf channels. A LiDAR beam without a return is range 0 (JSON has no inf).
Paths are thinned to at most MAX_POSES poses for display (the local path to MAX_LOCAL_POSES); a route
planner_global republishes unchanged is drawn again only every SAME_ROUTE_EVERY_NS. The schema each channel is registered with is a minimal JSON Schema of that
name; Foxglove renders by the name.
"""

from __future__ import annotations

import base64
import math

import numpy as np

from shared.planning.dynamic_field import D_DO_M, u_do
from shared.messages import ranges_array
from shared.timeline import world_time
from shared.types import Track

WORLD_FRAME = "world"
IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
KNOWN_RGBA = {"r": 0.45, "g": 0.45, "b": 0.5, "a": 0.9}
UNKNOWN_RGBA = {"r": 0.95, "g": 0.55, "b": 0.1, "a": 0.9}
MOVING_RGBA = {"r": 0.85, "g": 0.15, "b": 0.15, "a": 0.9}
VEHICLE_RGBA = {"r": 0.1, "g": 0.45, "b": 0.95, "a": 1.0}
TARGET_RGBA = {"r": 0.1, "g": 0.8, "b": 0.3, "a": 0.9}
TRACK_RGBA = {"r": 0.9, "g": 0.1, "b": 0.7, "a": 0.6}
TEXT_RGBA = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}
HEADING_RGBA = {"r": 0.0, "g": 0.85, "b": 0.95, "a": 1.0}
FENCE_RGBA = {"r": 0.9, "g": 0.1, "b": 0.1, "a": 0.9}
TERRAIN_RGBA = {"r": 0.62, "g": 0.45, "b": 0.27, "a": 1.0}
CIRCLE_POINTS = 48  # a fence circle's outline
VEHICLE_RADIUS_M = 0.3  # the body drawn (planner_local's vehicle_radius_m)
VEHICLE_EVERY_NS = 1_000_000_000  # the vehicle marker, locked to its frame, is sent again every second
FLIGHT_EVERY_S = 0.2  # flight status (speed, clearance) at most every 0.2 s of sim time: 5 Hz plots
U_DO_HALF_M, U_DO_CELL_M = 4.0, 0.4  # the U_DO grid: 8 m x 8 m around the vehicle, 0.4 m cells
SCENARIOS = {1: "scenario 1 (Fig. 9)", 2: "scenario 2 (Fig. 9)", 3: "scenario 3 (Fig. 9)"}
CASES = {1: "case 1 (Fig. 12)", 2: "case 2 (Fig. 12)", 3: "case 3 (Fig. 12)"}
SCHEMA_NAMES = ("foxglove.FrameTransform", "foxglove.LaserScan", "foxglove.SceneUpdate", "foxglove.PosesInFrame",
                "foxglove.PointCloud")
CLOUD_POINTS = 6000  # a 3-D LiDAR's cloud is thinned (evenly) to this for display: 72 kB, not 350
CLOUD_EVERY_S = 0.2  # and drawn at most every 0.2 s of sim time (5 Hz)
VOXELS_EVERY_S = 1.0  # the voxel map's occupied voxels, at most once a second of sim time
CLOUD_FIELDS = [{"name": axis, "offset": 4 * i, "type": 7} for i, axis in enumerate("xyz")]  # FLOAT32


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
MAX_LOCAL_POSES = 40  # the local path (0.8 m): 2 cm between poses is finer than any display shows
SAME_ROUTE_EVERY_NS = 5_000_000_000  # planner_global republishes its route each second: drawn again every 5 s


def _poses(msg_time: dict, points, z: float, max_poses: int = MAX_POSES) -> dict:
    step = max(-(-len(points) // max_poses), 1)
    thinned = list(points[::step])
    if points and thinned[-1] is not points[-1]:
        thinned.append(points[-1])
    # a 3-D flight's global path carries its heights; a planar one flies at z
    return {"timestamp": msg_time, "frame_id": WORLD_FRAME,
            "poses": [_pose(p[0], p[1], p[2] if len(p) > 2 else z) for p in thinned]}


def _entity(msg_time: dict, entity_id: str, cubes=(), cylinders=(), spheres=(), arrows=(), texts=(),
            lines=()) -> dict:
    return {"timestamp": msg_time, "frame_id": WORLD_FRAME, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False, "metadata": [], "arrows": list(arrows), "cubes": list(cubes),
            "spheres": list(spheres), "cylinders": list(cylinders), "lines": list(lines), "triangles": [],
            "texts": list(texts), "models": []}


def _loop(xy, z: float, color: dict, thickness: float = 0.08) -> dict:
    """A closed outline (LinePrimitive LINE_LOOP) through the (x, y) points at height z."""
    return {"type": 1, "pose": _pose(0.0, 0.0, 0.0), "thickness": thickness, "scale_invariant": False,
            "points": [_vec(float(x), float(y), z) for x, y in xy], "color": color, "colors": [], "indices": []}


def _arrow(x, y, z, yaw: float, length: float, color: dict, diameter: float = 0.08) -> dict:
    head = min(0.35 * length, 0.4)
    return {"pose": _pose(x, y, z, quaternion(yaw=yaw)), "shaft_length": max(length - head, 0.0),
            "shaft_diameter": diameter, "head_length": head, "head_diameter": 2.5 * diameter, "color": color}


def _sphere(x, y, z, d: float, color: dict) -> dict:
    return {"pose": _pose(x, y, z), "size": _vec(d, d, d), "color": color}


def _terrain_boxes(terrain: dict) -> list:
    """A world file's terrain as its boxes (shared.world.model.Terrain); none when it is malformed."""
    from shared.world.model import Terrain

    try:
        return Terrain(np.asarray(terrain["origin"], float), float(terrain["cell_m"]),
                       np.asarray(terrain["heights"], float)).boxes()
    except (KeyError, TypeError, ValueError):
        return []


def _heat(u: float) -> dict:
    """U_DO in [-1, 1] as a colour: blue (the obstacle moves away) to red (it comes at this point)."""
    a = (max(min(u, 1.0), -1.0) + 1.0) / 2.0
    return {"r": a, "g": 0.2 * (1.0 - abs(2.0 * a - 1.0)), "b": 1.0 - a, "a": 0.35}


def _primitive(obstacle: dict, centre, color: dict) -> tuple[str, dict]:
    """('cubes'|'cylinders'|'spheres', primitive) of a world-file obstacle (docs/design.md §3) centred at `centre`."""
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
        self.states: dict[str, dict] = {}  # vid -> its latest vehicle/state
        self.tracks: dict[str, list[Track]] = {}  # vid -> its latest tracks (of its scan and of its cloud)
        self._tracks_by: dict[tuple[str, str], list[Track]] = {}  # (vid, "scan" or "cloud") -> that message's
        self.u_do_shown: set[str] = set()  # vids whose U_DO grid is drawn
        self._clearance = None  # (WorldClearance, against) once there is a world
        self._known: dict | None = None  # the latest world/known's world file (without the simulated world)
        self._vehicle_sent: dict[str, int] = {}  # vid -> log time (ns) its vehicle marker was last sent
        self._drawn: dict[tuple[str, str], float] = {}  # (what, vid) -> sim stamp it was last drawn at (throttled)
        self._route_sent: dict[str, tuple] = {}  # vid -> (log time, (path, astar)) of the route last drawn
        self._voxels: dict[str, tuple[dict, set]] = {}  # vid -> (the map's header, its occupied voxels)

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
                out = [("foxglove/tf", "foxglove.FrameTransform",
                        {"timestamp": t, "parent_frame_id": WORLD_FRAME, "child_frame_id": vid,
                         "translation": _vec(x, y, z), "rotation": q})]
                if time_ns - self._vehicle_sent.get(vid, -VEHICLE_EVERY_NS) >= VEHICLE_EVERY_NS:
                    self._vehicle_sent[vid] = time_ns
                    out.append(self._vehicle(vid, t))
                self.states[vid] = msg
                return out
            if what == "sensor/scan":
                n = len(msg["ranges"])
                a0, inc = msg["angle_min_rad"], msg["angle_increment_rad"]
                return [(f"foxglove/{vid}/scan", "foxglove.LaserScan",
                         {"timestamp": t, "frame_id": WORLD_FRAME,
                          "pose": _pose(*msg["position"], quaternion(yaw=msg["yaw_rad"])),
                          "start_angle": a0, "end_angle": a0 + inc * max(n - 1, 0),
                          "ranges": _ranges(msg["ranges"]),
                          "intensities": []})]
            if what == "sensor/cloud":
                return self._cloud(vid, msg, t)
            if what == "world/voxels":
                return self._voxel_map(vid, msg, t)
            if what == "world/known":
                return self._world(self.world or msg["world"], t)
            if what == "mission/fence":
                return [self._fence(vid, msg, t)]
            if key == "agpf/sim/truth":
                return self._truth(msg, t)
            if key.startswith("agpf/sim/truth/"):
                vid = parts[3]
                stamp = float(msg["stamp"])
                if not self._due("flight", vid, stamp, FLIGHT_EVERY_S):
                    return []
                return self._flight(vid, msg, t)
            if what == "plan/global":
                route = (msg["path"], msg["astar"])
                sent_ns, sent_route = self._route_sent.get(vid, (None, None))
                if route == sent_route and time_ns - sent_ns < SAME_ROUTE_EVERY_NS:
                    return []  # the same route again: the viewer still shows it
                self._route_sent[vid] = (time_ns, route)
                return [(f"foxglove/{vid}/global_path", "foxglove.PosesInFrame",
                         _poses(t, msg["path"], self.altitude_m)),
                        (f"foxglove/{vid}/astar", "foxglove.PosesInFrame", _poses(t, msg["astar"], self.altitude_m))]
            if what == "plan/local":
                return [(f"foxglove/{vid}/local_path", "foxglove.PosesInFrame",
                         _poses(t, msg["local_path"], msg.get("height_m", [self.altitude_m])[0], MAX_LOCAL_POSES)),
                        *self._local(vid, msg, t)]
            if what == "perception/tracks":  # the band's tracks of a scan, or the movers off the band of a cloud
                source = "cloud" if "cloud" in msg.get("inputs", {}) else "scan"
                self._tracks_by[(vid, source)] = [
                    Track(tr["id"], np.array(tr["position"], float), np.array(tr["velocity"], float),
                          float(tr["radius_m"]), moving=tr.get("moving", True),
                          z_range_m=tuple(map(float, tr["z_range_m"])) if "z_range_m" in tr else None)
                    for tr in msg["tracks"]]
                self.tracks[vid] = self._tracks_by.get((vid, "scan"), []) + self._tracks_by.get((vid, "cloud"), [])
                return []  # drawn with the next plan/local (the cycle these tracks are planned with)
        except (KeyError, TypeError, ValueError, IndexError):
            return []  # not the message it claims to be: it has no Foxglove view
        return []

    @staticmethod
    def topics(key: str) -> list[tuple[str, str]]:
        """(topic, schema name) of every channel `derive` may give for a bus key (a viewer declares them early)."""
        parts = key.split("/")
        if key == "agpf/sim/truth":
            return [("foxglove/obstacles", "foxglove.SceneUpdate")]
        if len(parts) == 4 and parts[:3] == ["agpf", "sim", "truth"]:
            return [(f"foxglove/{parts[3]}/flight", "agpf.FlightStatus")]
        if len(parts) < 3 or parts[1] == "sim":
            return []
        vid, what = parts[1], "/".join(parts[2:])
        markers = (f"foxglove/{vid}/markers", "foxglove.SceneUpdate")
        return {"vehicle/state": [("foxglove/tf", "foxglove.FrameTransform"), markers],
                "sensor/scan": [(f"foxglove/{vid}/scan", "foxglove.LaserScan")],
                "sensor/cloud": [(f"foxglove/{vid}/cloud", "foxglove.PointCloud")],
                "world/voxels": [(f"foxglove/{vid}/voxels", "foxglove.PointCloud")],
                "world/known": [("foxglove/obstacles", "foxglove.SceneUpdate")],
                "mission/fence": [(f"foxglove/{vid}/fence", "foxglove.SceneUpdate")],
                "plan/global": [(f"foxglove/{vid}/global_path", "foxglove.PosesInFrame"),
                                (f"foxglove/{vid}/astar", "foxglove.PosesInFrame")],
                "plan/local": [(f"foxglove/{vid}/local_path", "foxglove.PosesInFrame"), markers],
                }.get(what, [])

    def _cloud(self, vid: str, msg: dict, t: dict) -> list[tuple[str, str, dict]]:
        """A 3-D LiDAR's points in the world frame at the sensor's pose (level, turned by its heading), thinned."""
        if not self._due("cloud", vid, float(msg["stamp"]), CLOUD_EVERY_S):
            return []
        points = np.asarray(msg["points"], dtype="<f4").reshape(-1, 3)
        if len(points) > CLOUD_POINTS:
            points = points[np.linspace(0, len(points) - 1, CLOUD_POINTS).astype(int)]
        return [(f"foxglove/{vid}/cloud", "foxglove.PointCloud",
                 _point_cloud(t, _pose(*msg["position"], quaternion(yaw=msg["yaw_rad"])), points))]

    def _voxel_map(self, vid: str, msg: dict, t: dict) -> list[tuple[str, str, dict]]:
        """The occupied voxels of world/voxels (a full map replaces them, a change adds and removes), their centres
        as a point cloud in the world frame."""
        cells = {tuple(c) for c in np.asarray(msg["added"]).reshape(-1, 3).tolist()}
        if msg["full"] or vid not in self._voxels:
            self._voxels[vid] = (msg, cells)
        else:
            occupied = self._voxels[vid][1]
            occupied |= cells
            occupied -= {tuple(c) for c in np.asarray(msg["removed"]).reshape(-1, 3).tolist()}
        if not self._due("voxels", vid, float(msg["stamp"]), VOXELS_EVERY_S):
            return []
        head, occupied = self._voxels[vid]
        ijk = np.array(sorted(occupied), dtype=float).reshape(-1, 3)
        centres = np.asarray(head["origin"], dtype=float) + (ijk + 0.5) * float(head["cell_m"])
        return [(f"foxglove/{vid}/voxels", "foxglove.PointCloud", _point_cloud(t, _pose(0.0, 0.0, 0.0), centres))]

    def _due(self, what: str, vid: str, stamp: float, every_s: float) -> bool:
        """Whether `what` of vid is drawn again at sim stamp (at most every every_s; a clock that went back is a
        new start); if so, it counts as drawn now."""
        key = (what, vid)
        if abs(stamp - self._drawn.get(key, -math.inf)) < every_s:
            return False
        self._drawn[key] = stamp
        return True

    def _flight(self, vid: str, msg: dict, t: dict) -> list[tuple[str, str, dict]]:
        """The vehicle's true speed and clearance (a plot's series)."""
        p = np.array(msg["position"], dtype=float)
        speed = math.hypot(*msg["velocity"][:2])
        out = {"timestamp": t, "stamp": float(msg["stamp"]), "speed_mps": speed, "altitude_m": float(p[2]),
               "clearance_m": None}
        if self._clearance is None and (self.world is not None or self._known is not None):
            from shared.world.geometry import WorldClearance  # python-fcl: only once there is a world
            from shared.world.model import parse_world

            doc = self.world if self.world is not None else self._known
            self._clearance = (WorldClearance(parse_world(doc).obstacles), "world" if self.world else "known")
        if self._clearance is not None:
            clearance, against = self._clearance
            start = msg.get("mission_start_s")
            d_s = clearance.static.point(p)
            d_m = clearance.moving(p, world_time(float(msg["stamp"]), start)) if clearance.has_moving else math.inf
            finite = lambda d: d if math.isfinite(d) else None  # noqa: E731
            out.update(clearance_m=finite(min(d_s, d_m)), clearance_static_m=finite(d_s),
                       clearance_moving_m=finite(d_m), against=against)
        return [(f"foxglove/{vid}/flight", "agpf.FlightStatus", out)]

    def _markers(self, vid: str, t: dict, entities: list[dict], deletions=()) -> tuple[str, str, dict]:
        return (f"foxglove/{vid}/markers", "foxglove.SceneUpdate",
                {"deletions": [{"timestamp": t, "type": 0, "id": i} for i in deletions], "entities": entities})

    def _vehicle(self, vid: str, t: dict) -> tuple[str, str, dict]:
        """The vehicle: an arrow along its heading (+x of its frame) on a sphere of its body, locked to its frame,
        so the transforms move it; sent again every VEHICLE_EVERY_NS for a viewer that joins or seeks later."""
        arrow = _arrow(0.0, 0.0, 0.0, 0.0, 0.8, VEHICLE_RGBA)
        body = _sphere(0.0, 0.0, 0.0, 2 * VEHICLE_RADIUS_M, {**VEHICLE_RGBA, "a": 0.35})
        entity = {**_entity(t, "vehicle", arrows=[arrow], spheres=[body]), "frame_id": vid, "frame_locked": True}
        return self._markers(vid, t, [entity])

    def _local(self, vid: str, msg: dict, t: dict) -> list[tuple[str, str, dict]]:
        """The local target, the mode and case as text above the vehicle, and U_DO while AVOID_DYNAMIC."""
        z = self.altitude_m
        entities, deletions = [], []
        target = msg.get("local_target")
        entities.append(_entity(t, "target", spheres=[_sphere(target[0], target[1], z, 0.35, TARGET_RGBA)])
                        if target else _entity(t, "target"))
        state = self.states.get(vid)
        xy = state["position"][:2] if state else (target or [0.0, 0.0])
        words = [msg["mode"], SCENARIOS.get(msg.get("scenario", 0), ""), CASES.get(msg.get("case", 0), "")]
        if msg.get("speed_limit_mps") is not None:
            why = msg.get("limited_by")
            words.append(f"limit {msg['speed_limit_mps']:.1f} m/s" + (f" ({why})" if why else ""))
        if state is not None:  # the heading the planner constrains (Eq. 20): where the vehicle is going, 1 s of it
            vx, vy = state["velocity"][:2]
            speed = math.hypot(vx, vy)
            arrows = [_arrow(xy[0], xy[1], z, math.atan2(vy, vx), speed, HEADING_RGBA, 0.06)] if speed > 0.05 else []
            entities.append(_entity(t, "heading", arrows=arrows))
        text = {"pose": _pose(xy[0], xy[1], z + 1.0), "billboard": True, "font_size": 14.0,
                "scale_invariant": True, "color": TEXT_RGBA, "text": " | ".join(w for w in words if w)}
        entities.append(_entity(t, "status", texts=[text]))
        if msg["mode"] == "AVOID_DYNAMIC" and state is not None and self.tracks.get(vid):
            entities.append(self._u_do(vid, np.array(state["position"][:2], float),
                                       np.array(state["velocity"][:2], float), t))
            self.u_do_shown.add(vid)
        elif vid in self.u_do_shown:
            deletions.append("u_do")
            self.u_do_shown.discard(vid)
        if vid in self.tracks:
            entities.append(self._tracks(vid, t))
        return [self._markers(vid, t, entities, deletions)]

    def _u_do(self, vid: str, xy: np.ndarray, v: np.ndarray, t: dict) -> dict:
        """U_DO (Eq. 18) of the moving track nearest the vehicle on an 8 m x 8 m grid, as flat coloured cells."""
        moving = [tr for tr in self.tracks[vid] if tr.moving and float(np.hypot(*tr.velocity)) > 0.1] \
            or self.tracks[vid]
        track = min(moving, key=lambda tr: float(np.hypot(*(tr.position - xy))))
        ticks = np.arange(-U_DO_HALF_M + U_DO_CELL_M / 2, U_DO_HALF_M, U_DO_CELL_M)
        gx, gy = np.meshgrid(xy[0] + ticks, xy[1] + ticks)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        values = u_do(pts, track, v, D_DO_M)
        z = self.altitude_m - 0.25
        size = _vec(U_DO_CELL_M * 0.95, U_DO_CELL_M * 0.95, 0.02)
        cubes = [{"pose": _pose(px, py, z), "size": size, "color": _heat(float(u))}
                 for (px, py), u in zip(pts, values)]
        return _entity(t, "u_do", cubes=cubes)

    def _tracks(self, vid: str, t: dict) -> dict:
        """Perception's tracks: a cylinder of each one's radius, an arrow of its velocity (1 s long); a mover off
        the flight band where its points are."""
        cylinders, arrows = [], []
        for tr in self.tracks[vid]:
            d = 2 * tr.radius_m
            z, h = self.altitude_m, 0.6
            if tr.z_range_m is not None:
                z, h = 0.5 * (tr.z_range_m[0] + tr.z_range_m[1]), max(tr.z_range_m[1] - tr.z_range_m[0], 0.1)
            cylinders.append({"pose": _pose(tr.position[0], tr.position[1], z), "size": _vec(d, d, h),
                              "bottom_scale": 1.0, "top_scale": 1.0, "color": TRACK_RGBA})
            speed = float(np.hypot(*tr.velocity))
            if speed > 0.05:
                yaw = math.atan2(tr.velocity[1], tr.velocity[0])
                arrows.append(_arrow(tr.position[0], tr.position[1], z + 0.35, yaw, speed, TRACK_RGBA, 0.05))
        return _entity(t, "tracks", cylinders=cylinders, arrows=arrows)

    def _world(self, world: dict, t: dict) -> list[tuple[str, str, dict]]:
        if self.world is None and world != self._known:
            self._known, self._clearance = world, None  # the known obstacles changed: clearance against them
        self.altitude_m = float(world.get("altitude", self.altitude_m))
        self.obstacles = {o["id"]: o for o in world.get("obstacles", [])}
        prims: dict[str, list] = {"cubes": [], "cylinders": [], "spheres": []}
        for o in self.obstacles.values():
            if o.get("motion"):
                continue  # drawn from sim/truth where it is now
            kind, prim = _primitive(o, o["center"], KNOWN_RGBA if o.get("known", True) else UNKNOWN_RGBA)
            prims[kind].append(prim)
        entities = [_entity(t, "static", **prims)]
        if isinstance(world.get("terrain"), dict):  # its boxes, as the world file's parser makes them
            cubes = [_primitive({"shape": "box", "size": [float(v) for v in o.size]}, [float(v) for v in o.center],
                                TERRAIN_RGBA)[1] for o in _terrain_boxes(world["terrain"])]
            entities.append(_entity(t, "terrain", cubes=cubes))
        return [("foxglove/obstacles", "foxglove.SceneUpdate", {"deletions": [], "entities": entities})]

    def _fence(self, vid: str, msg: dict, t: dict) -> tuple[str, str, dict]:
        """The geofence's areas as outlines at the ground and at the flight altitude (exclusions thicker)."""
        lines = []
        for a in msg["areas"]:
            if "center" in a:
                angles = np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS, endpoint=False)
                xy = np.column_stack([a["center"][0] + a["radius_m"] * np.cos(angles),
                                      a["center"][1] + a["radius_m"] * np.sin(angles)])
            else:
                xy = a["polygon"]
            width = 0.08 if a["kind"] == "inclusion" else 0.16
            lines += [_loop(xy, 0.0, FENCE_RGBA, width), _loop(xy, self.altitude_m, FENCE_RGBA, width)]
        return (f"foxglove/{vid}/fence", "foxglove.SceneUpdate",
                {"deletions": [], "entities": [_entity(t, "geofence", lines=lines)]})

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


FLIGHT_SCHEMA = {
    "$schema": "http://json-schema.org/draft-07/schema#", "title": "agpf.FlightStatus", "type": "object",
    "description": "The vehicle's true speed and clearance to the nearest obstacle surface (m; null: none)",
    "required": ["timestamp", "stamp", "speed_mps", "clearance_m"], "additionalProperties": False,
    "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                                   "nsec": {"type": "integer"}}},
                   "stamp": {"type": "number"}, "speed_mps": {"type": "number", "minimum": 0},
                   "altitude_m": {"type": "number"},
                   "clearance_m": {"type": ["number", "null"]}, "clearance_static_m": {"type": ["number", "null"]},
                   "clearance_moving_m": {"type": ["number", "null"]}, "against": {"enum": ["world", "known"]}}}


def _point_cloud(t: dict, pose: dict, points) -> dict:
    """A foxglove.PointCloud of (x, y, z) points at `pose` in the world frame (float32, base64 in JSON)."""
    data = np.ascontiguousarray(np.asarray(points, dtype="<f4").reshape(-1, 3)).tobytes()
    return {"timestamp": t, "frame_id": WORLD_FRAME, "pose": pose, "point_stride": 12, "fields": CLOUD_FIELDS,
            "data": base64.b64encode(data).decode()}


def _ranges(ranges) -> list[float]:
    """A scan's ranges for Foxglove: a beam without a return (+inf in CDR, null in JSON) as 0."""
    r = ranges_array(ranges)
    return np.where(np.isfinite(r), r, 0.0).tolist()


def channel_schema(name: str) -> dict:
    """What the recording registers for a Foxglove channel: Foxglove renders by the schema's name."""
    if name == "agpf.FlightStatus":
        return FLIGHT_SCHEMA
    return {"title": name, "type": "object"}
