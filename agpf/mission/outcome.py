"""A mission's outcome from its messages: the same for `agpf sim`, `agpf up` and a recording.

`MissionOutcome` listens to vehicle/state, plan/global, plan/local and event
(over any bus, or fed a recording's messages in order) and computes the
result keys of docs/design.md §2 and the series the plots draw:

- **Time** is world time: 0 when the vehicle starts the mission at its
  altitude (`mission_start_s` of the vehicle state, docs/design.md §8), the time the
  world's moving obstacles follow. The flight counted runs from there to the
  landing (AUTO.LAND).
- **Clearance and collision** are the vehicle's sphere (`radius_m`) against the
  world's FCL geometry at each vehicle state's position and world time; near
  the ground (below half the altitude; above a roof, while landing on it) take-off and touch-down are
  not checked.
- **Reaching the goal** is physical: landed and disarmed after a flight within
  the landing tolerance of the goal. No event decides it; a GOAL_REACHED event is
  reported as heard.
- **Modes** are timed from the stamps of plan/local during the flight.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np

from services.vehicle_sim.offboard import AT_ALTITUDE_TOL_M
from shared.planning.metrics import latency_summary
from shared.planning.params import within_landing_tolerance
from shared.timeline import world_time
from shared.world.geometry import WorldClearance
from shared.world.model import World

AVOIDING = ("AVOID_STATIC", "AVOID_DYNAMIC", "RETURN")
SNAPSHOT_EVERY_S = 1.0  # plans worth drawing: one a second, and each at a change of mode


def distance_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each point to a polyline (2-D), exactly, without trying every segment on every point.

    The segments go in runs of CHUNK with their bounding boxes. A run whose box is farther from a point than the
    point's nearest vertex (a k-d tree query) cannot hold its nearest segment; only the other runs are measured
    (3,500 points along a 1,600-point route: 0.02 s, against 0.23 s with every segment for every point)."""
    points, poly = np.asarray(points, dtype=float).reshape(-1, 2), np.asarray(poly, dtype=float)
    if len(poly) == 1:
        return np.hypot(*(points - poly[0]).T)
    a, ab = poly[:-1], poly[1:] - poly[:-1]
    L2 = np.maximum(np.sum(ab**2, axis=1), 1e-18)
    out = np.full(len(points), np.inf)
    if len(points) <= 4:  # the cross-track error of each state: one point, on every segment
        for k, p in enumerate(points):
            t = np.clip(np.sum((p - a) * ab, axis=1) / L2, 0.0, 1.0)
            out[k] = np.min(np.hypot(*(a + t[:, None] * ab - p).T))
        return out
    from scipy.spatial import cKDTree

    chunks = np.arange(0, len(a), CHUNK)
    lo = np.minimum.reduceat(np.minimum(poly[:-1], poly[1:]), chunks)
    hi = np.maximum.reduceat(np.maximum(poly[:-1], poly[1:]), chunks)
    to_vertex, _ = cKDTree(poly).query(points)
    offsets = np.arange(CHUNK)
    for s in range(0, len(points), 256):
        p = points[s:s + 256]
        gap = np.maximum(np.maximum(lo[None] - p[:, None], p[:, None] - hi[None]), 0.0)
        reachable = np.hypot(gap[..., 0], gap[..., 1]) <= to_vertex[s:s + 256, None] + 1e-9
        pi, ci = np.nonzero(reachable)
        seg = np.minimum(chunks[ci][:, None] + offsets, len(a) - 1)  # (pairs, CHUNK); a short last run repeats
        q = p[pi][:, None, :]
        t = np.clip(np.sum((q - a[seg]) * ab[seg], axis=2) / L2[seg], 0.0, 1.0)
        d = a[seg] + t[..., None] * ab[seg] - q
        np.minimum.at(out, s + pi, np.min(np.hypot(d[..., 0], d[..., 1]), axis=1))
    return out


CHUNK = 16  # segments per bounding box in distance_to_polyline


def _p50_p95_max(values) -> dict:
    """{p50, p95, max} of a list of numbers (None each when it is empty), in one pass of numpy."""
    if not values:
        return {"p50": None, "p95": None, "max": None}
    return dict(zip(("p50", "p95", "max"), map(float, np.percentile(values, [50, 95, 100]))))


def avoidance_episodes(trajectory: np.ndarray, mode_changes: list, global_path: np.ndarray | None,
                       tol_m: float) -> list:
    """Each stretch away from FOLLOW_GLOBAL: its modes, the largest offset from the global path, when it rejoined.

    A stretch begins with an avoiding mode and ends at FOLLOW_GLOBAL (or GOAL_REACHED); a HOLD within it is
    part of it (the vehicle stopped on its way round), a HOLD outside one is none."""
    if len(trajectory) == 0 or global_path is None or len(global_path) < 2:
        return []
    t = trajectory[:, 0]
    offset = distance_to_polyline(trajectory[:, 1:3], global_path)
    spans, current = [], None
    for tc, mode in mode_changes:
        if mode in AVOIDING or (mode == "HOLD" and current is not None):
            if current is None:
                current = {"start_s": tc, "modes": []}
            if mode not in current["modes"]:
                current["modes"].append(mode)
        elif current is not None:
            current["end_s"] = tc
            spans.append(current)
            current = None
    if current is not None:
        current["end_s"] = float(t[-1])
        spans.append(current)
    for span in spans:
        during = (t >= span["start_s"]) & (t <= span["end_s"])
        span["max_offset_m"] = float(offset[during].max()) if during.any() else 0.0
        after = (t >= span["end_s"]) & (offset <= tol_m)
        span["rejoined_at_s"] = float(t[after][0]) if after.any() else None
    return spans


@dataclass
class SimRun:
    """A flight's result summary plus the series the plots draw (world time)."""

    result: dict
    trajectory: np.ndarray  # (K, 4) t, x, y, z
    global_path: np.ndarray
    astar_path: np.ndarray
    mode_changes: list
    snapshots: list  # plans worth drawing: (t, mode, case, target, local A*, local path)
    distance_series: np.ndarray  # (K, 4) t, clearance to static, to moving obstacles, horizontal speed
    u_series: np.ndarray  # (K, 2) t, U_DO at the vehicle (nan when no track)
    cycles: list = field(default_factory=list)  # (mode, wall seconds) of every planner cycle
    replaced_paths: list = field(default_factory=list)  # (world t replaced, path) of each global path replaced
    fleet_trajectories: dict = field(default_factory=dict)  # a fleet: vid -> (K, 4) t, x, y, z of each vehicle
    separation_series: np.ndarray | None = None  # a fleet: (K, 2) clock t, closest two bodies' gap (m)
    global_route: np.ndarray | None = None  # a 3-D flight: the first global path with its heights (N, 3)


class MissionOutcome:
    """What a mission did, from its messages. Thread-safe: a Zenoh session calls it from several threads."""

    # the keys it listens to (with {vid}) and the handler of each
    INPUTS = {"agpf/sim/truth/{vid}": "on_truth", "agpf/{vid}/vehicle/state": "on_state",
              "agpf/{vid}/plan/global": "on_global",
              "agpf/{vid}/plan/local": "on_plan", "agpf/{vid}/event": "on_event"}

    def __init__(self, world: World, vid: str = "uav0", radius_m: float = 0.3, record_hz: float = 10.0,
                 rejoin_tol_m: float = 0.3):
        self.world = world
        self.vid = vid
        self.radius_m = radius_m
        self.record_period = 1.0 / record_hz
        self.rejoin_tol_m = rejoin_tol_m
        self.clearance = WorldClearance(world.obstacles)
        self.lock = threading.Lock()
        self.mission_t0: float | None = None  # the clock's stamp of world time 0
        self.flown = False  # has been in the air
        self.landed = False  # landed and disarmed after a flight
        self.landed_at: np.ndarray | None = None
        self.landing = False  # the autopilot is in AUTO.LAND
        self.min_static = self.min_dynamic = math.inf
        self.collided = False
        self.collision_t: float | None = None
        self.last_t = 0.0  # the latest airborne state's clock stamp
        self.path_length = 0.0
        self._last_xy: np.ndarray | None = None
        self.trajectory: list[tuple] = []  # (world t, x, y, z) at record_hz, in the flight
        self.distances: list[tuple] = []  # (world t, to static, to moving, horizontal speed)
        self.max_speed = 0.0  # horizontal, in the flight
        self.limited: dict[str, float] = {}  # seconds of flight the safety envelope held the speed, by cause
        self._limited_by = ""
        self.flight_span: list[float] = []  # world time of the first and the latest state in the flight
        self.global_path: np.ndarray | None = None
        self._path_list: list | None = None  # the plan/global path list last judged (on_global)
        self.global_route: np.ndarray | None = None  # the first global path with its heights (a 3-D flight: (N, 3))
        self.astar_path: np.ndarray | None = None
        self.global_length: float | None = None
        self.first_global_length: float | None = None
        self.replaced_paths: list[tuple] = []  # (world t replaced, path) of each global path replaced, in order
        self.replans: list[list] = []  # [world t, trigger, length m] of each new route planner_global replanned
        self.no_route: list[list] = []  # [world t, reason] of each NO_ROUTE
        self.land_asked = False  # planner_global asked for a landing where the vehicle is (no route)
        self.mode_changes: list[list] = []  # [world t, mode]
        self.modes: dict[str, float] = {}
        self._last_mode_t: float | None = None
        self.cycles: list[tuple[str, float]] = []  # (mode, ms) of every planner cycle
        self.cases: set[int] = set()
        self.u_series: list[tuple] = []  # (world t, U_DO at the vehicle or nan)
        self.snapshots: list[tuple] = []  # (world t, mode, case, target, local A*, local path)
        self._last_snapshot = -math.inf
        self._local_path: np.ndarray | None = None
        self._local_mode: str | None = None
        self.cross_track: list[float] = []
        self.goal_reached_event = False
        self.cruise_limited: dict | None = None  # planner_local's SPEED_LIMITED: the wish and what it flies
        self.rates_limited: dict[str, dict] = {}  # ... of the climb and sink rates, by setting
        self.failsafes: list[list] = []  # [clock t, autopilot mode]
        self.rejected: dict[str, dict[str, int]] = {}  # service -> key -> messages it refused
        self._truth: dict | None = None  # the latest true state (agpf/sim/truth/<vid>)
        self.estimate_errors: list[float] = []  # horizontal |estimate - truth| of each airborne state (m)

    # ---------------------------------------------------------------- inputs

    def subscribe(self, bus) -> None:
        for template, handler in self.INPUTS.items():
            bus.subscribe(template.format(vid=self.vid), getattr(self, handler))

    def world_time(self, stamp: float) -> float:
        return world_time(stamp, self.mission_t0)

    def on_truth(self, key, msg) -> None:
        """The vehicle's true state (vehicle_sim's): what the mission is judged by."""
        with self.lock:
            self._truth = msg
        self._judge(msg)

    def on_state(self, key, msg) -> None:
        """The estimated state: judged by only when no truth comes (a recording from before there was one)."""
        with self.lock:
            truth = self._truth
            if truth is not None:
                if truth["stamp"] == msg["stamp"] and truth["position"][2] >= 0.5 * self.world.altitude_m:
                    self.estimate_errors.append(float(np.hypot(*np.subtract(msg["position"][:2],
                                                                            truth["position"][:2]))))
                return
        self._judge(msg)

    def _judge(self, msg) -> None:
        p = np.array(msg["position"], dtype=float)
        t = float(msg["stamp"])
        with self.lock:
            if msg.get("mission_start_s") is not None:
                self.mission_t0 = float(msg["mission_start_s"])
            elif "mission_start_s" not in msg and self.mission_t0 is None \
                    and p[2] >= self.world.altitude_m - AT_ALTITUDE_TOL_M:
                self.mission_t0 = t  # a recording from before states named it: the first state at altitude
            on_ground = bool(msg.get("landed")) and not msg["armed"]
            self.landing = msg["mode"] == "AUTO.LAND"
            if self.flown and on_ground and not self.landed:
                self.landed, self.landed_at = True, p
            elif not on_ground:
                self.landed, self.landed_at = False, None  # a failsafe landing is followed by a new take-off
            ground = self.world.ground_at(p[0], p[1], p[2])
            taking_off = self.mission_t0 is None or t < self.mission_t0  # (from the ground, or from terrain)
            # [decision] near the ground only while taking off, landing or landed: take-off and touch-down are
            # not checked. A flight low over open ground is (it was skipped below half the altitude, so a 3-D
            # route under a mover went unjudged)
            if p[2] - ground < 0.5 * self.world.altitude_m and (self.landing or msg.get("landed") or taking_off):
                return
            self.flown = True
            self.last_t = t
            wt = self.world_time(t)
            d_s = self.clearance.static.point(p)
            d_m = self.clearance.moving(p, wt) if self.clearance.has_moving else math.inf
            self.min_static, self.min_dynamic = min(self.min_static, d_s), min(self.min_dynamic, d_m)
            hit = min(d_s, d_m) < self.radius_m and not self.collided
            if hit:
                self.collided, self.collision_t = True, wt
            if self.mission_t0 is None or t < self.mission_t0 or self.landing:
                return  # the flight: from the mission's start at altitude to the landing
            flown = p if self.global_route is not None and self.global_route.shape[1] == 3 else p[:2]
            if self._last_xy is not None and len(self._last_xy) == len(flown):
                self.path_length += float(np.linalg.norm(flown - self._last_xy))  # a 3-D flight: in 3-D
            self._last_xy = flown.copy()
            self.flight_span = [self.flight_span[0] if self.flight_span else wt, wt]
            speed = float(np.hypot(*msg["velocity"][:2]))
            self.max_speed = max(self.max_speed, speed)
            # the moment of a collision is recorded whenever it falls: the flight ends there, and the encounters
            # report (agpf/bench/encounters.py) measured the contact from the sample before it (0.11 m away)
            if not self.trajectory or hit or wt - self.trajectory[-1][0] >= self.record_period - 1e-9:
                self.trajectory.append((wt, *p))
                self.distances.append((wt, d_s, d_m, speed))
            if self._local_path is not None and len(self._local_path) >= 2 \
                    and self._local_mode not in ("HOLD", "GOAL_REACHED"):
                self.cross_track.append(float(distance_to_polyline(p[None, :2], self._local_path)[0]))

    def on_global(self, key, msg) -> None:
        if not msg["success"] or len(msg["path"]) < 2:
            return
        with self.lock:
            if msg["path"] is self._path_list:
                return  # a republish of the same route (in one process it shares the payload's lists)
            self._path_list = msg["path"]
            route = np.array(msg["path"], dtype=float)
            path = route[:, :2]  # a 3-D flight's path is judged in the plane (its heights kept to draw them)
            if self.global_path is not None and not np.array_equal(path, self.global_path):
                # a new route (a republish repeats the same one)
                wt = self.world_time(float(msg["stamp"]))
                self.replaced_paths.append((wt, self.global_path))
                if msg.get("trigger"):
                    self.replans.append([wt, msg["trigger"], float(msg.get("length_m", 0.0))])
            if self.first_global_length is None:
                self.first_global_length = msg.get("length_m")
            self.global_path = path
            if self.global_route is None:
                self.global_route = route  # the first: what the side view of a 3-D flight draws
            astar = np.array(msg.get("astar") or np.zeros((0, 2)), dtype=float)
            self.astar_path = astar.reshape(len(astar), -1)[:, :2]
            self.global_length = msg.get("length_m")

    def on_plan(self, key, msg) -> None:
        t, mode = float(msg["stamp"]), msg["mode"]
        with self.lock:
            if "cycle_ms" in msg:
                self.cycles.append((mode, float(msg["cycle_ms"])))
            self._local_path = np.array(msg["local_path"], dtype=float).reshape(-1, 2)
            self._local_mode = mode
            if self.mission_t0 is None or t < self.mission_t0 or self.landing:
                self._last_mode_t = None  # before the take-off, during a landing: not the flight's modes
                return
            wt = self.world_time(t)
            if self._last_mode_t is not None and self.mode_changes:
                prev = self.mode_changes[-1][1]
                self.modes[prev] = self.modes.get(prev, 0.0) + max(wt - self._last_mode_t, 0.0)
                if self._limited_by:
                    self.limited[self._limited_by] = self.limited.get(self._limited_by, 0.0) \
                        + max(wt - self._last_mode_t, 0.0)
            self._last_mode_t = wt
            self._limited_by = msg.get("limited_by", "")
            changed = not self.mode_changes or self.mode_changes[-1][1] != mode
            if changed:
                self.mode_changes.append([wt, mode])
            if msg.get("case"):
                self.cases.add(int(msg["case"]))
            self.u_series.append((wt, np.nan if msg.get("u_do") is None else float(msg["u_do"])))
            target = msg.get("local_target")
            if target is not None and (changed or wt - self._last_snapshot >= SNAPSHOT_EVERY_S):
                self.snapshots.append((wt, mode, int(msg.get("case", 0)), np.array(target, dtype=float),
                                       np.array(msg.get("local_astar", []), dtype=float).reshape(-1, 2),
                                       self._local_path.copy()))
                self._last_snapshot = wt

    def on_event(self, key, msg) -> None:
        with self.lock:
            if msg["kind"] == "FAILSAFE":
                self.failsafes.append([float(msg["stamp"]), msg["detail"].get("mode")])
            elif msg["kind"] == "REJECTED":
                self.rejected[msg["source"]] = dict(msg["detail"].get("counts", {}))
            elif msg["kind"] == "GOAL_REACHED":
                self.goal_reached_event = True
            elif msg["kind"] == "SPEED_LIMITED":
                detail = dict(msg["detail"])
                if detail.get("setting", "local.cruise_mps") == "local.cruise_mps":
                    self.cruise_limited = detail
                else:  # a climb or sink rate above the vehicle's vertical limit
                    self.rates_limited[detail["setting"]] = detail
            elif msg["kind"] == "NO_ROUTE":
                self.no_route.append([self.world_time(float(msg["stamp"])), msg["detail"].get("reason")])
            elif msg["kind"] == "LAND" and msg["source"] == "planner_global":
                self.land_asked = True

    # ---------------------------------------------------------------- the outcome

    def gave_up(self) -> bool:
        """Landed where it was because planner_global found no route (a failsafe landing may resume)."""
        with self.lock:
            return self.landed and self.land_asked

    def landed_at_goal(self, goal_xy) -> bool:
        """Landed and disarmed after a flight, within the landing tolerance of the goal."""
        with self.lock:
            return self.landed and within_landing_tolerance(self.landed_at, goal_xy)

    def trajectory_array(self) -> np.ndarray:
        with self.lock:
            return np.array(self.trajectory, dtype=float).reshape(-1, 4)

    def result(self, goal_xy) -> dict:
        """The result keys shared by sim, up and a recording (docs/design.md §2)."""
        traj = self.trajectory_array()
        reached = self.landed_at_goal(goal_xy)
        with self.lock:
            m_all = min(self.min_static, self.min_dynamic)
            span = (self.flight_span[1] - self.flight_span[0]) if self.flight_span else 0.0
            return {
                "reached_goal": reached, "collided": self.collided,
                "min_clearance_m": m_all if math.isfinite(m_all) else None,
                "min_dynamic_distance_m": self.min_dynamic if math.isfinite(self.min_dynamic) else None,
                "sim_time_s": span,
                "path_length_m": self.path_length,
                "mean_speed_mps": self.path_length / span if span > 0 else None, "max_speed_mps": self.max_speed,
                "speed_limited_s": round(sum(self.limited.values()), 3),
                "speed_limited_by": {k: round(v, 3) for k, v in sorted(self.limited.items())},
                "cruise_limited": self.cruise_limited,
                "rates_limited": self.rates_limited,
                "estimate_error_m": _p50_p95_max(self.estimate_errors),
                "planner_cycle_ms": latency_summary([ms for _, ms in self.cycles]),
                "modes": {k: round(v, 3) for k, v in self.modes.items()},
                "mode_changes": [list(c) for c in self.mode_changes],
                "landed": self.landed, "landed_at": None if self.landed_at is None else self.landed_at.tolist(),
                "goal": [float(v) for v in goal_xy[:2]], "goal_reached_event": self.goal_reached_event,
                "mission_start_s": self.mission_t0,
                "global_length_m": self.global_length,
                "first_global_length_m": self.first_global_length,
                "replans": [list(r) for r in self.replans], "no_route": [list(r) for r in self.no_route],
                "collision_threshold_m": self.radius_m, "collision_t_s": self.collision_t,
                "cases": sorted(self.cases),
                "avoidances": avoidance_episodes(traj, self.mode_changes, self.global_path, self.rejoin_tol_m),
                "cross_track_m": _p50_p95_max(self.cross_track),
                "failsafes": [list(f) for f in self.failsafes], "rejected": dict(self.rejected),
            }

    def run(self, result: dict) -> SimRun:
        """The series behind a result, for the plots."""
        with self.lock:
            empty = np.zeros((0, 2))
            return SimRun(result, np.array(self.trajectory, dtype=float).reshape(-1, 4),
                          self.global_path if self.global_path is not None else empty,
                          self.astar_path if self.astar_path is not None else empty,
                          [list(c) for c in self.mode_changes], list(self.snapshots),
                          np.array(self.distances, dtype=float).reshape(-1, 4),
                          np.array(self.u_series, dtype=float).reshape(-1, 2),
                          [(mode, ms / 1e3) for mode, ms in self.cycles], list(self.replaced_paths),
                          global_route=self.global_route if self.global_route is not None
                          and self.global_route.shape[1] == 3 else None)


class FleetOutcome:
    """Every vehicle's MissionOutcome, and how close any two vehicles' bodies came (their truths, tick by tick).

    A world without `vehicles` has one MissionOutcome and the result of a single vehicle, unchanged. With
    `vehicles`, the result adds `vehicles: {vid: {...}}` and `min_separation_m` (the closest approach of two
    vehicle surfaces: centre distance - 2 radii); two bodies that touch are a collision of both."""

    def __init__(self, world: World, vids: list[str], radius_m: float = 0.3, record_hz: float = 10.0,
                 rejoin_tol_m: float = 0.3):
        self.world = world
        self.radius_m = radius_m
        self.missions = {vid: MissionOutcome(world.for_vehicle(vid), vid, radius_m,
                                             record_hz, rejoin_tol_m) for vid in vids}
        self.lock = threading.Lock()
        self._truth: dict[str, dict] = {}
        self.min_separation = math.inf
        self.closest: list | None = None  # [clock t, vid, vid] of the closest approach
        self.contacts: list[list] = []  # [clock t, vid, vid, separation] of each pair's first contact
        self.separation: dict[float, float] = {}  # clock t (ms) -> the closest two bodies' gap at that tick

    def subscribe(self, bus) -> None:
        for mission in self.missions.values():
            mission.subscribe(bus)
        if len(self.missions) > 1:
            bus.subscribe("agpf/sim/truth/*", self.on_truth)

    def on_truth(self, key, msg) -> None:
        vid = key.rsplit("/", 1)[1]
        if vid not in self.missions:
            return
        p, t = np.array(msg["position"], dtype=float), float(msg["stamp"])
        touched = []
        with self.lock:
            self._truth[vid] = msg
            for other, m in self._truth.items():
                if other == vid or abs(float(m["stamp"]) - t) > 0.05:  # the same tick (a live system: within 50 ms)
                    continue
                q = np.array(m["position"], dtype=float) + np.array(m["velocity"], dtype=float) * (t - m["stamp"])
                gap = float(np.linalg.norm(p - q)) - 2 * self.radius_m
                tick = round(t, 3)
                self.separation[tick] = min(self.separation.get(tick, math.inf), gap)
                if gap < self.min_separation:
                    self.min_separation, self.closest = gap, [t, *sorted((vid, other))]
                pair = sorted((vid, other))
                if gap < 0 and not any(c[1:3] == pair for c in self.contacts):
                    self.contacts.append([t, *pair, gap])
                    touched.append(pair)
        for pair in touched:
            for v in pair:
                mission = self.missions[v]
                with mission.lock:
                    if not mission.collided:
                        mission.collided, mission.collision_t = True, mission.world_time(t)

    @property
    def collided(self) -> bool:
        return any(m.collided for m in self.missions.values())

    def goal_of(self, vid: str):
        return self.world.vehicle(vid).goal

    def ended(self, goals: dict | None = None) -> str | None:
        """Why the mission is over, or None while it goes on: the one rule of agpf sim and agpf up (each adds its
        own limit: sim time, wall time, a lost vehicle). `goals`: each vehicle's current goal (default: its
        world's; agpf up's may have changed by `agpf goal`)."""
        at_goal = {vid: o.landed_at_goal(goals[vid] if goals else self.goal_of(vid))
                   for vid, o in self.missions.items()}
        if all(at_goal.values()):
            return "landed at the goal"
        if self.collided:
            return "collision"
        if all(at_goal[vid] or o.gave_up() for vid, o in self.missions.items()):
            return "landed away from the goal"  # planner_global found no route and asked for a landing (LAND)
        return None

    def result(self, goals: dict | None = None) -> dict:
        """A single vehicle's result; a fleet's: the whole (all reached, any collided, ...) and each vehicle's.
        `goals`: {vid: goal xy} as the mission has them (default: the world's)."""
        goals = goals or {}
        per = {vid: m.result(goals.get(vid, self.goal_of(vid))) for vid, m in self.missions.items()}
        if not self.world.vehicles:
            return next(iter(per.values()))
        first = next(iter(per.values()))
        clearances = [r["min_clearance_m"] for r in per.values() if r["min_clearance_m"] is not None]
        with self.lock:
            separation = self.min_separation if math.isfinite(self.min_separation) else None
            closest, contacts = self.closest, [list(c) for c in self.contacts]
        return {
            **first,
            "reached_goal": all(r["reached_goal"] for r in per.values()),
            "collided": any(r["collided"] for r in per.values()),
            "min_clearance_m": min(clearances) if clearances else None,
            "sim_time_s": max(r["sim_time_s"] for r in per.values()),
            "path_length_m": sum(r["path_length_m"] for r in per.values()),
            "min_separation_m": separation, "closest_approach": closest, "contacts": contacts,
            "vehicles": {vid: {k: r[k] for k in FLEET_KEYS} for vid, r in per.items()},
            "series_of": next(iter(per)),  # the keys not summed up above (modes, trajectory, ...) are its
        }

    def run(self, result: dict) -> SimRun:
        """The first vehicle's series (SimRun), with every vehicle's trajectory and the separation over time."""
        first = next(iter(self.missions.values())).run(result)
        if self.world.vehicles:
            first.fleet_trajectories = {vid: m.trajectory_array() for vid, m in self.missions.items()}
            with self.lock:
                first.separation_series = np.array(sorted(self.separation.items()), dtype=float).reshape(-1, 2)
        return first


FLEET_KEYS = ("reached_goal", "collided", "min_clearance_m", "path_length_m", "sim_time_s", "landed_at", "goal",
              "max_speed_mps", "collision_t_s", "replans", "modes", "planner_cycle_ms")


def outcome_of_recording(messages, world: World, radius_m: float = 0.3) -> MissionOutcome:
    """Feed a recording's messages (replay.load_recording, in log order) to a MissionOutcome (its first vehicle)."""
    vids = {r.key.split("/")[1] for r in messages if r.key.endswith("/vehicle/state")}
    vid = sorted(vids)[0] if vids else "uav0"
    return fleet_of_recording(messages, world, radius_m, [vid]).missions[vid]


def fleet_of_recording(messages, world: World, radius_m: float = 0.3, vids: list[str] | None = None) -> FleetOutcome:
    """Feed a recording's messages (in log order) to a FleetOutcome: each vehicle's outcome (`vids`, default the
    world's) and their separation."""
    out = FleetOutcome(world, vids or world.vids, radius_m)
    handlers = {template.format(vid=vid): getattr(mission, h) for vid, mission in out.missions.items()
                for template, h in MissionOutcome.INPUTS.items()}
    for r in messages:
        handler = handlers.get(r.key)
        if handler is not None:
            handler(r.key, r.msg)
        if r.key.startswith("agpf/sim/truth/"):
            out.on_truth(r.key, r.msg)
    return out
