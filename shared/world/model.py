"""World model: the world file of docs/design.md §3, validated, with obstacle poses over time.

Frame ENU (x east, y north, z up), metres, seconds. Shapes: `box` (size, yaw about
z), `cylinder` (vertical axis), `sphere`. An obstacle with `motion` moves along its
waypoints ((x, y) at its own height, or (x, y, z)) at constant speed from `start_s`; with `loop` the
waypoints form a closed polygon driven round forever, without it the obstacle
stops at the last waypoint.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from functools import cache, cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np

from shared.errors import WorldError
from shared.fence import Fence
from shared.geo import GeoFrame, geo_frame

SHAPES = ("box", "cylinder", "sphere")


@dataclass(frozen=True)
class Motion:
    """Constant-speed motion along a polyline of (x, y, z) waypoints (a world file's (x, y) ones at the obstacle's
    own height)."""

    waypoints: np.ndarray  # (K, 3)
    speed_mps: float
    start_s: float = 0.0
    loop: bool = False

    @property
    def waypoints_xy(self) -> np.ndarray:
        return self.waypoints[:, :2]

    def _legs(self) -> tuple[np.ndarray, np.ndarray]:
        pts = self.waypoints
        if self.loop:
            pts = np.vstack([pts, pts[:1]])
        return pts, np.linalg.norm(np.diff(pts, axis=0), axis=1)

    def offset_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(x, y, z) position and velocity at time `t_s`."""
        pts, lengths = self._legs()
        total = float(lengths.sum())
        s = max(0.0, t_s - self.start_s) * self.speed_mps
        if total <= 0.0:
            return pts[0].copy(), np.zeros(3)
        moving = True
        if self.loop:
            s = s % total
        elif s >= total:
            s, moving = total, False
        cum = np.concatenate([[0.0], np.cumsum(lengths)])
        leg = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(lengths) - 1))
        while lengths[leg] <= 0.0 and leg + 1 < len(lengths):
            leg += 1
        direction = (pts[leg + 1] - pts[leg]) / max(lengths[leg], 1e-12)
        position = pts[leg] + direction * (s - cum[leg])
        started = t_s >= self.start_s
        velocity = direction * self.speed_mps if (moving and started) else np.zeros(3)
        return position, velocity


@dataclass(frozen=True)
class Obstacle:
    """One obstacle of the world; `center` is its pose at t = 0 (or its motion's start)."""

    id: str
    shape: str
    center: np.ndarray  # (3,) m, ENU
    size: np.ndarray | None = None  # box (sx, sy, sz) m
    yaw_deg: float = 0.0  # box yaw about z
    radius: float = 0.0  # cylinder, sphere
    height: float = 0.0  # cylinder
    known: bool = True
    motion: Motion | None = None

    @property
    def is_moving(self) -> bool:
        return self.motion is not None

    def center_at(self, t_s: float) -> np.ndarray:
        """Centre at time `t_s` (the motion's; (x, y) waypoints keep the centre's height)."""
        if self.motion is None:
            return self.center.copy()
        return self.motion.offset_at(t_s)[0]

    def velocity_at(self, t_s: float) -> np.ndarray:
        """Velocity (m/s, ENU) at time `t_s`."""
        if self.motion is None:
            return np.zeros(3)
        return self.motion.offset_at(t_s)[1]

    @property
    def half_height(self) -> float:
        if self.shape == "box":
            return float(self.size[2] / 2)
        return float(self.height / 2 if self.shape == "cylinder" else self.radius)

    @property
    def z_range(self) -> tuple[float, float]:
        """Bottom and top z (m) at t = 0 (`z_range_at`: of a mover that climbs or descends)."""
        return float(self.center[2] - self.half_height), float(self.center[2] + self.half_height)

    def z_range_at(self, t_s: float) -> tuple[float, float]:
        z = float(self.center_at(t_s)[2])
        return z - self.half_height, z + self.half_height

    def section_sdf(self, x: np.ndarray, y: np.ndarray, z: float, t_s: float = 0.0) -> np.ndarray:
        """Signed 2-D distance (m) from points (x, y) to the obstacle's cross-section at height z.

        Negative inside. `inf` everywhere when the plane z does not cut the obstacle.
        """
        bottom, top = self.z_range_at(t_s)
        if not bottom <= z <= top:
            return np.full(np.broadcast(x, y).shape, np.inf)
        c = self.center_at(t_s)
        dx, dy = x - c[0], y - c[1]
        if self.shape == "box":
            yaw = math.radians(self.yaw_deg)
            u = math.cos(yaw) * dx + math.sin(yaw) * dy
            v = -math.sin(yaw) * dx + math.cos(yaw) * dy
            qu = np.abs(u) - self.size[0] / 2
            qv = np.abs(v) - self.size[1] / 2
            outside = np.hypot(np.maximum(qu, 0), np.maximum(qv, 0))
            inside = np.minimum(np.maximum(qu, qv), 0)
            return outside + inside
        r = self.radius if self.shape == "cylinder" else math.sqrt(max(self.radius**2 - (z - c[2]) ** 2, 0.0))
        return np.hypot(dx, dy) - r

    def band_height(self, z: float, band_m: float, t_s: float = 0.0) -> float | None:
        """The height within [z - band_m, z + band_m] where the obstacle's cross-section is widest at t_s (any of
        its own heights for a box or cylinder, the same at every height), None when it does not reach the band."""
        bottom, top = self.z_range_at(t_s)
        if bottom > z + band_m or top < z - band_m:
            return None
        if self.shape == "sphere":
            return float(np.clip((bottom + top) / 2, z - band_m, z + band_m))
        return float(np.clip(z, bottom, top))

    def band_sdf(self, x: np.ndarray, y: np.ndarray, z: float, band_m: float, t_s: float = 0.0) -> np.ndarray:
        """Signed 2-D distance (m) from points (x, y) to the obstacle's footprint within the flight band round z:
        the widest cross-section it has within band_m of z (docs/algorithm.md §3.1). `inf` when it stays out."""
        h = self.band_height(z, band_m, t_s)
        if h is None:
            return np.full(np.broadcast(x, y).shape, np.inf)
        return self.section_sdf(x, y, h, t_s)

    def hidden_from_plane_m(self, z: float, band_m: float) -> float:
        """How much wider (m) the obstacle is within the flight band than in the plane z: what a planar LiDAR at
        height z cannot see of it (0: nothing; a beam just above the plane: all of it). A mover that climbs or
        descends: the most at any height of its motion."""
        heights = [float(self.center[2])]
        if self.motion is not None:
            heights += [float(v) for v in self.motion.waypoints[:, 2]]
        return max(self._hidden_at(h, z, band_m) for h in heights)

    def _hidden_at(self, centre_z: float, z: float, band_m: float) -> float:
        bottom, top = centre_z - self.half_height, centre_z + self.half_height
        if bottom > z + band_m or top < z - band_m:
            return 0.0
        if self.shape != "sphere":
            return 0.0 if bottom <= z <= top else self.section_radius_bound()
        nearest = float(np.clip(centre_z, z - band_m, z + band_m))
        widest = math.sqrt(max(self.radius**2 - (nearest - centre_z) ** 2, 0.0))
        return float(widest - math.sqrt(max(self.radius**2 - (z - centre_z) ** 2, 0.0)))

    def section_radius_bound(self) -> float:
        """Radius (m) of a vertical cylinder about the centre that contains the obstacle."""
        if self.shape == "box":
            return float(math.hypot(self.size[0], self.size[1]) / 2)
        return float(self.radius)


VEHICLE_RADIUS_M = 0.3  # each vehicle's body: the sphere the others' LiDAR sees (docs/design.md §3)
# the flight band: what reaches within this of the vehicle's height is an obstacle of its planners (the body and
# 0.15 m for height error; docs/algorithm.md §3.1)
FLIGHT_BAND_M = VEHICLE_RADIUS_M + 0.15
# the vehicle's vertical speed limits, PX4's defaults (MPC_Z_VEL_MAX_UP / _DN): the internal quadrotor's
# (quad.MPC_Z_VEL_MAX_*), and the most planner_local asks of a vehicle that does not name its own
Z_VEL_MAX_UP_MPS, Z_VEL_MAX_DN_MPS = 3.0, 1.5
DEFAULT_FLOOR_M = 0.5  # 3-D flight's lowest height of the body's centre (a world's `floor`; `min_agl`'s default)
# [decision] the lowest `floor` and `min_agl` flown: the flight band's (the body and its 0.15 m), so that the
# ground under the vehicle stays out of its planners' band. Lower, the body touched the ground (a goal 0.2 m above
# the terrain "lies in an obstacle"), or the local planner took the ground under it for an obstacle; a world that
# asks for less is flown at this, and says so (World.limits)
MIN_FLOOR_M = FLIGHT_BAND_M
# a LiDAR return below this height is the ground's (z = 0), not an obstacle's: the lowest the body's underside
# goes (MIN_FLOOR_M - VEHICLE_RADIUS_M), so that nothing taken for ground can reach the body
GROUND_M = MIN_FLOOR_M - VEHICLE_RADIUS_M
DEFAULT_HEADROOM_M = 4.0  # 3-D flight's ceiling above the altitude when a world names none
GROUND_STEP_M = 0.3  # a surface this far above the vehicle's centre still carries it (it sinks onto a roof)


TERRAIN_ID = "terrain."  # the ids of a terrain's boxes begin so (an obstacle of the file may not)


def is_terrain(o: "Obstacle") -> bool:
    """Whether an obstacle is one of the terrain's boxes."""
    return o.id.startswith(TERRAIN_ID)


@dataclass(frozen=True)
class Terrain:
    """Known ground as a height field (a world's `terrain`): cell [j, i] covers x in origin_x + [i, i + 1] cell_m
    and y in origin_y + [j, j + 1] cell_m, and rises from 0 to heights[j, i]."""

    origin: np.ndarray  # (2,) m
    cell_m: float
    heights: np.ndarray  # (ny, nx) m

    def height_at(self, x, y) -> np.ndarray:
        """The ground's height (m) at points (x, y) (arrays); 0 off the field. A point on a cell's edge takes the
        higher side."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        ny, nx = self.heights.shape
        out = np.zeros(np.broadcast(x, y).shape)
        for dx in (0.0, -1e-9):  # both sides of an edge
            for dy in (0.0, -1e-9):
                i = np.floor((x - self.origin[0]) / self.cell_m + dx).astype(np.int64)
                j = np.floor((y - self.origin[1]) / self.cell_m + dy).astype(np.int64)
                inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
                h = np.where(inside, self.heights[np.clip(j, 0, ny - 1), np.clip(i, 0, nx - 1)], 0.0)
                out = np.maximum(out, h)
        return out

    def boxes(self) -> list["Obstacle"]:
        """The field as box obstacles (ids terrain.N): each row's runs of equal heights, a run joined with the
        same run of the rows after it (so that FCL's distance stays exact and a flat stretch is one box)."""
        c, (ox, oy) = self.cell_m, self.origin
        open_runs: dict[tuple[int, int, float], int] = {}  # (i0, i1, h) -> the row it began
        rects = []
        for j, row in enumerate(list(self.heights) + [np.full(self.heights.shape[1], -1.0)]):
            runs, i0 = set(), 0
            for i in range(1, len(row) + 1):
                if i == len(row) or row[i] != row[i0]:
                    if row[i0] > 0:
                        runs.add((i0, i, float(row[i0])))
                    i0 = i
            for run in [r for r in open_runs if r not in runs]:
                rects.append((*run, open_runs.pop(run), j))
            for run in runs:
                open_runs.setdefault(run, j)
        rects.sort(key=lambda r: (r[3], r[0]))
        return [Obstacle(id=f"{TERRAIN_ID}{n}", shape="box",
                         center=np.array([ox + 0.5 * (i0 + i1) * c, oy + 0.5 * (j0 + j1) * c, 0.5 * h]),
                         size=np.array([(i1 - i0) * c, (j1 - j0) * c, h]))
                for n, (i0, i1, h, j0, j1) in enumerate(rects)]


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle of a fleet world: its id (the `<vid>` of its keys), start and goal."""

    id: str
    start: np.ndarray  # (3,) m
    goal: np.ndarray  # (3,) m


@dataclass(frozen=True)
class World:
    """A validated world: bounds, flight altitude, start, goal and obstacles.

    `vehicles` holds every vehicle (one, `uav0`, unless the file has `vehicles`); `start` and `goal` are the
    first one's, and `for_vehicle(vid)` is the world as that vehicle's services see it (its start and goal)."""

    name: str
    bounds_min: np.ndarray  # (2,) m
    bounds_max: np.ndarray  # (2,) m
    altitude_m: float
    start: np.ndarray  # (3,) m
    goal: np.ndarray  # (3,) m
    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)
    description: str = ""
    document: dict | None = field(default=None, compare=False, repr=False)  # the world file it was parsed from
    vehicles: tuple[VehicleSpec, ...] = ()
    floor_m: float = DEFAULT_FLOOR_M  # 3-D flight: the body's centre at least this high, but to take off and land
    ceiling_m: float | None = None  # 3-D flight: the body's top at most this high (None: altitude + 4 m)
    geo: GeoFrame = GeoFrame()  # WGS-84 of the ENU origin (the world's `origin`; PX4 SITL's home without one)
    geofence: Fence = Fence()  # the fence plan the internal autopilot boots with (the world's `geofence`)
    terrain: Terrain | None = None  # known ground as a height field (its boxes are among `obstacles`)
    min_agl_m: float = DEFAULT_FLOOR_M  # 3-D flight: the body's centre at least this high above the terrain
    limits: tuple[str, ...] = ()  # what of the file is flown otherwise than it asks, and why (MIN_FLOOR_M)

    def floor_at(self, x, y) -> np.ndarray:
        """The lowest height (m) of the body's centre at points (x, y) in 3-D flight, but to take off and land:
        the world's floor, or min_agl above the terrain where that is higher."""
        floor = np.full(np.broadcast(np.asarray(x), np.asarray(y)).shape, self.floor_m)
        if self.terrain is None:
            return floor
        return np.maximum(floor, self.terrain.height_at(x, y) + self.min_agl_m)

    def goal_height(self, p) -> float:
        """The height a 3-D flight flies to goal p (x, y[, z]) at, before it lands: its z, or, for a goal without
        one or on the ground (below the floor there), the altitude, raised to the floor there over terrain."""
        floor = float(self.floor_at(p[0], p[1]))
        if len(p) == 3 and p[2] >= floor:
            return float(p[2])
        return max(self.altitude_m, floor)

    @property
    def top_m(self) -> float:
        """The ceiling: the world's, else DEFAULT_HEADROOM_M above the altitude."""
        return self.altitude_m + DEFAULT_HEADROOM_M if self.ceiling_m is None else self.ceiling_m

    @property
    def goal_off_altitude(self) -> bool:
        """Whether some vehicle's goal lies at another height than the altitude (a rooftop): 3-D flight. A goal
        below the floor is one on the ground (flown to at the altitude, landed there)."""
        return any(abs(float(v.goal[2]) - self.altitude_m) > 0.05 and float(v.goal[2]) >= self.floor_m
                   for v in (self.vehicles or (self,)))

    @property
    def boot_position(self) -> np.ndarray:
        """Where the vehicle stands before it takes off, the autopilot's local origin: under its start, on what
        is there below the start's height (the ground, the terrain, a known block)."""
        x, y = float(self.start[0]), float(self.start[1])
        return np.array([x, y, self.ground_at(x, y, float(self.start[2]))])

    def ground_at(self, x: float, y: float, z: float) -> float:
        """The height of the surface the vehicle would rest on at (x, y), from height z: the highest top of a
        static obstacle under (x, y) that is at most GROUND_STEP_M above z (a roof), else 0 (the ground)."""
        return self._tops.at(x, y, z)

    @cached_property
    def _tops(self) -> "_Tops":
        return _Tops(self)

    @property
    def vids(self) -> list[str]:
        return [v.id for v in self.vehicles] if self.vehicles else ["uav0"]

    @property
    def is_fleet(self) -> bool:
        return len(self.vehicles) > 1

    def vehicle(self, vid: str) -> VehicleSpec:
        for v in self.vehicles:
            if v.id == vid:
                return v
        if not self.vehicles:  # a world of one vehicle: whatever its id
            return VehicleSpec(vid, self.start, self.goal)
        raise WorldError("--vid", f"{vid!r} is not a vehicle of world {self.name!r} ({', '.join(self.vids)})")

    def for_vehicle(self, vid: str) -> "World":
        """The world of one vehicle: its own start and goal (the obstacles and the fleet are the same)."""
        spec = self.vehicle(vid)
        if spec.start is self.start and spec.goal is self.goal:
            return self
        return dataclasses.replace(self, start=spec.start, goal=spec.goal)

    def off_plane(self, band_m: float | None = None, tolerance_m: float = 0.05, known: bool = False) -> list[str]:
        """Ids of the unknown obstacles (`known`: and the known ones) that reach into the flight band more than
        `tolerance_m` beyond what the scan plane (the altitude) cuts of them: a planar LiDAR cannot see them
        (`agpf sim` warns; a plot draws them hatched, with a side view)."""
        band_m = FLIGHT_BAND_M if band_m is None else band_m
        return [o.id for o in self.obstacles
                if (known or not o.known) and o.hidden_from_plane_m(self.altitude_m, band_m) > tolerance_m]

    def thinner_than(self, thickness_m: float, band_m: float | None = None) -> list[str]:
        """Ids of the unknown obstacles that reach into the flight band and are thinner, top to bottom, than
        thickness_m (a mover: at any height of its motion): a 3-D LiDAR's envelope counts on seeing nothing
        thinner (lidar.min_obstacle_m), so `agpf sim` warns of them."""
        band_m = FLIGHT_BAND_M if band_m is None else band_m
        out = []
        for o in self.obstacles:
            heights = [float(o.center[2])] + ([] if o.motion is None else [float(v) for v in o.motion.waypoints[:, 2]])
            lo, hi = min(heights) - o.half_height, max(heights) + o.half_height  # what its motion sweeps
            if not o.known and 2 * o.half_height < thickness_m and lo <= self.altitude_m + band_m \
                    and hi >= self.altitude_m - band_m:
                out.append(o.id)
        return out

    @property
    def known_static(self) -> tuple[Obstacle, ...]:
        """The global map: known obstacles that do not move."""
        return tuple(o for o in self.obstacles if o.known and not o.is_moving)

    def contains_xy(self, xy) -> bool:
        xy = np.asarray(xy, dtype=float)[:2]
        return bool(np.all(xy >= self.bounds_min) and np.all(xy <= self.bounds_max))


class _Tops:
    """The static obstacles' tops, for `World.ground_at` at every step of the vehicle: candidates by their
    bounding circles at once, the exact section for those only."""

    def __init__(self, world: World):
        self.obstacles = [o for o in world.obstacles if not o.is_moving]
        self.centres = np.array([o.center[:2] for o in self.obstacles]).reshape(-1, 2)
        self.reach = np.array([o.section_radius_bound() for o in self.obstacles])
        self.tops = np.array([o.z_range[1] for o in self.obstacles])

    def at(self, x: float, y: float, z: float) -> float:
        if not len(self.obstacles):
            return 0.0  # an open world (a fleet's circle): the ground
        near = np.nonzero((np.hypot(self.centres[:, 0] - x, self.centres[:, 1] - y) <= self.reach)
                          & (self.tops <= z + GROUND_STEP_M) & (self.tops > 0.0))[0]
        ground = 0.0
        for i in near:
            top = float(self.tops[i])
            if top > ground and self.obstacles[i].section_sdf(np.array(x), np.array(y), top - 1e-6) <= 0.0:
                ground = top
        return ground


# ---------------------------------------------------------------- loading


@cache
def world_schema() -> dict:
    """The JSON Schema of world files, shipped in the package."""
    text = resources.files("shared").joinpath("schemas/world.schema.json").read_text()
    return json.loads(text)


def builtin_world_names() -> list[str]:
    """Names of the built-in worlds (`agpf scenarios`)."""
    folder = resources.files("shared").joinpath("worlds")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


def _field_path(path) -> str:
    out = "world"
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else f".{part}"
    return out


def _schema_error_message(err: jsonschema.ValidationError) -> tuple[str, str]:
    where = _field_path(err.absolute_path)
    if "propertyNames" in err.schema_path:
        shape = err.parent.instance.get("shape") if err.parent is not None else None
        return where, f"unexpected field {err.instance!r}" + (f" for shape {shape!r}" if shape else "")
    if err.validator == "required":
        missing = err.message.split("'")[1] if "'" in err.message else err.message
        return where, f"missing required field {missing!r}"
    return where, err.message


def parse_world(doc: Any, source: str = "world") -> World:
    """Validate a decoded world document and build the World. Raises WorldError."""
    validator = jsonschema.Draft202012Validator(world_schema())
    error = jsonschema.exceptions.best_match(validator.iter_errors(doc))
    if error is not None:
        where, problem = _schema_error_message(error)
        raise WorldError(where, problem)

    bmin = np.array(doc["bounds"]["min"], dtype=float)
    bmax = np.array(doc["bounds"]["max"], dtype=float)
    for axis, name in enumerate("xy"):
        if not bmin[axis] < bmax[axis]:
            raise WorldError("world.bounds", f"min {name} ({bmin[axis]}) must be below max {name} ({bmax[axis]})")
    specs = _vehicles(doc)
    numbers = [*bmin, *bmax, doc["altitude"], *[c for v in specs for c in (*v.start, *v.goal)]]
    if not all(math.isfinite(v) for v in numbers):
        raise WorldError("world", "bounds, altitude, start and goal must be finite numbers")

    obstacles = []
    seen: set[str] = set()
    for i, o in enumerate(doc["obstacles"]):
        where = f"world.obstacles[{i}]"
        if o["id"] in seen:
            raise WorldError(f"{where}.id", f"duplicate id {o['id']!r}")
        seen.add(o["id"])
        values = [*o["center"], *o.get("size", []), o.get("yaw_deg", 0.0), o.get("radius", 0.0), o.get("height", 0.0)]
        if not all(math.isfinite(v) for v in values):
            raise WorldError(where, "numbers must be finite")
        motion = None
        if "motion" in o:
            m = o["motion"]
            wps = [list(w) + ([o["center"][2]] if len(w) == 2 else []) for w in m["waypoints"]]  # xy: its own z
            wps = np.array(wps, dtype=float)
            if not np.all(np.isfinite(wps)) or not math.isfinite(m["speed"]):
                raise WorldError(f"{where}.motion", "numbers must be finite")
            motion = Motion(wps, float(m["speed"]), float(m.get("start_s", 0.0)), bool(m.get("loop", False)))
        obstacles.append(Obstacle(
            id=o["id"], shape=o["shape"], center=np.array(o["center"], dtype=float),
            size=np.array(o["size"], dtype=float) if "size" in o else None,
            yaw_deg=float(o.get("yaw_deg", 0.0)), radius=float(o.get("radius", 0.0)),
            height=float(o.get("height", 0.0)), known=bool(o.get("known", True)), motion=motion))

    terrain = _terrain(doc, seen)
    if terrain is not None:
        obstacles += terrain.boxes()
    floors, limits = {}, []
    for name in ("floor", "min_agl"):
        asked = float(doc.get(name, DEFAULT_FLOOR_M))
        floors[name] = max(asked, MIN_FLOOR_M)
        if asked < MIN_FLOOR_M:
            limits.append(f"world.{name} {asked:g} m is flown at {MIN_FLOOR_M:g} m: lower, the "
                          f"{VEHICLE_RADIUS_M:g} m body comes within 0.15 m of the ground")
    world = World(name=doc["name"], bounds_min=bmin, bounds_max=bmax, altitude_m=float(doc["altitude"]),
                  start=specs[0].start, goal=specs[0].goal, obstacles=tuple(obstacles),
                  description=doc.get("description", ""), document=doc,
                  vehicles=tuple(specs) if "vehicles" in doc else (),
                  floor_m=floors["floor"],
                  ceiling_m=None if "ceiling" not in doc else float(doc["ceiling"]), geo=geo_frame(doc),
                  geofence=Fence.from_payload(_geofence(doc)), terrain=terrain,
                  min_agl_m=floors["min_agl"], limits=tuple(limits))
    if world.ceiling_m is not None and world.top_m <= world.floor_m + 2 * VEHICLE_RADIUS_M:
        raise WorldError("world.ceiling", f"{world.top_m:g} m leaves no room above the floor ({world.floor_m:g} m) "
                                          f"for the vehicle's {2 * VEHICLE_RADIUS_M:g} m body")
    for i, spec in enumerate(specs):
        for name in ("start", "goal"):
            where = f"world.vehicles[{i}].{name}" if "vehicles" in doc else f"world.{name}"
            if not world.contains_xy(getattr(spec, name)):
                raise WorldError(where, f"{getattr(spec, name).tolist()} lies outside the bounds "
                                        f"{list(doc['bounds']['min'])}..{list(doc['bounds']['max'])}")
            if not world.geofence.allows(*getattr(spec, name)[:2]):
                raise WorldError(where, f"{getattr(spec, name).tolist()} lies outside the world's geofence")
            if terrain is not None and name == "start":
                _check_above_terrain(world, where, spec.start)
    for name in ("start", "goal"):  # two bodies cannot start (or end) in one place
        for i, a in enumerate(specs):
            for b in specs[i + 1:]:
                gap = float(np.hypot(*(getattr(a, name)[:2] - getattr(b, name)[:2])))
                if gap < 2 * VEHICLE_RADIUS_M + MIN_VEHICLE_GAP_M:
                    raise WorldError("world.vehicles", f"the {name}s of {a.id!r} and {b.id!r} are {gap:.2f} m "
                                     f"apart: at least {2 * VEHICLE_RADIUS_M + MIN_VEHICLE_GAP_M:.1f} m are needed")
    return world


def _terrain(doc: dict, ids: set[str]) -> Terrain | None:
    """A world's `terrain`, checked: finite numbers, no obstacle id it would take."""
    if "terrain" not in doc:
        return None
    t = doc["terrain"]
    rows = t["heights"]
    if len({len(r) for r in rows}) != 1:
        raise WorldError("world.terrain.heights", "every row must have the same number of heights")
    heights = np.array(rows, dtype=float)
    if not (np.all(np.isfinite(heights)) and all(math.isfinite(v) for v in [*t["origin"], t["cell_m"]])):
        raise WorldError("world.terrain", "numbers must be finite")
    taken = sorted(i for i in ids if i.startswith(TERRAIN_ID))
    if taken:
        raise WorldError("world.obstacles", f"id {taken[0]!r}: ids terrain.N are the terrain's boxes")
    return Terrain(np.array(t["origin"], dtype=float), float(t["cell_m"]), heights)


def _check_above_terrain(world: World, where: str, p: np.ndarray) -> None:
    """A vehicle stands on the terrain at its start and takes off to the altitude: that must be above the floor
    there."""
    floor = float(world.floor_at(p[0], p[1]))
    if world.altitude_m < floor:
        raise WorldError(where, f"{p.tolist()}: the altitude ({world.altitude_m:g} m) is below the lowest the "
                                f"vehicle may fly there ({floor:g} m: min_agl {world.min_agl_m:g} m above the "
                                f"terrain), so it cannot take off to it")


def _geofence(doc: dict) -> dict:
    """A world's `geofence` as an agpf.Fence payload, within what the planners take."""
    fence = {"areas": doc.get("geofence", [])}
    why = Fence.problem(fence)
    if why:
        raise WorldError("world.geofence", why)
    for i, a in enumerate(fence["areas"]):
        if not all(math.isfinite(v) for v in [*np.ravel(a.get("polygon", [])), *a.get("center", []),
                                               a.get("radius_m", 0.0)]):
            raise WorldError(f"world.geofence[{i}]", "numbers must be finite")
    return fence


MIN_VEHICLE_GAP_M = 0.4  # between two bodies at their starts and goals (landing tolerance and take-off drift)


def _vehicles(doc: dict) -> list[VehicleSpec]:
    """The vehicles of a document: `vehicles`, or one `uav0` from `start` and `goal` (either, not both)."""
    if "vehicles" in doc:
        for name in ("start", "goal"):
            if name in doc:
                raise WorldError(f"world.{name}", "a world with `vehicles` gives each vehicle's start and goal "
                                                  "there: no top-level start or goal")
        ids = [v["id"] for v in doc["vehicles"]]
        for i, vid in enumerate(ids):
            if vid in ids[:i]:
                raise WorldError(f"world.vehicles[{i}].id", f"duplicate id {vid!r}")
            if vid == "sim":
                raise WorldError(f"world.vehicles[{i}].id", "'sim' is taken by agpf/sim/... keys")
        return [VehicleSpec(v["id"], np.array(v["start"], dtype=float), np.array(v["goal"], dtype=float))
                for v in doc["vehicles"]]
    for name in ("start", "goal"):
        if name not in doc:
            raise WorldError("world", f"missing required field {name!r} (or `vehicles`)")
    return [VehicleSpec("uav0", np.array(doc["start"], dtype=float), np.array(doc["goal"], dtype=float))]


def load_world(path_or_name: str | Path) -> World:
    """Load a world from a file path or a built-in world's name. Raises WorldError."""
    return parse_world(world_document(path_or_name), str(path_or_name))


def world_document(path_or_name: str | Path) -> dict:
    """The decoded JSON of a world file or built-in world (not yet validated). Raises WorldError."""
    text_name = str(path_or_name)
    if text_name in builtin_world_names():
        text = resources.files("shared").joinpath(f"worlds/{text_name}.json").read_text()
        source = text_name
    else:
        path = Path(path_or_name)
        if not path.is_file():
            raise WorldError("--world", f"{text_name!r} is neither a file nor a built-in world "
                                        f"({', '.join(builtin_world_names())})")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise WorldError("--world", f"cannot read {text_name!r}: {exc}") from None
        source = str(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise WorldError("world", f"{source}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None


def known_world_document(path_or_name: str | Path) -> dict:
    """The world file as the planners know it (world/known, docs/design.md §4): its known static obstacles only."""
    return known_document(world_document(path_or_name))


def known_document(doc: dict) -> dict:
    """A world document with its known static obstacles only."""
    obstacles = doc.get("obstacles") if isinstance(doc, dict) else None
    if isinstance(obstacles, list):
        doc = {**doc, "obstacles": [o for o in obstacles if isinstance(o, dict) and o.get("known", True)
                                    and not o.get("motion")]}
    return doc
