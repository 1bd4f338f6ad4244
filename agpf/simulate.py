"""`agpf sim`: the closed loop in one process, cores composed directly at simulated time.

Physics at the quadrotor's fixed step (250 Hz), setpoints streamed at 50 Hz
from the latest local plan, LiDAR and tracks at the sensor's rate (10 Hz), the
planner at `plan_rate_hz` (10 Hz by default; the paper's 2 Hz works too). A
collision is the vehicle's sphere (`vehicle_radius_m`) meeting any obstacle
at that time (FCL). Runs as fast as the CPU allows.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from services.planner_local.core import LocalParams, LocalPlan, LocalPlanner, PlannerInputs, Scan
from services.sensor_sim.lidar import LidarParams, LidarSim
from services.vehicle_sim.quad import QuadParams, Quadrotor
from shared.errors import ParameterError
from shared.world.geometry import WorldClearance
from shared.planning.params import PlannerParams, parse_settings, replace_from_strings
from shared.planning.planners import KnownMap, path_length, plan
from shared.planning.metrics import latency_summary
from shared.world.model import World


@dataclass(frozen=True)
class SimParams:
    """The simulator's own settings (`--set sim.NAME=VALUE`)."""

    plan_rate_hz: float = 10.0  # local planner cycles per second (paper: 2 Hz)
    setpoint_rate_hz: float = 50.0  # setpoints streamed to the vehicle per second
    vehicle_radius_m: float = 0.3  # the vehicle's collision sphere
    time_limit_s: float = 0.0  # 0 = 3 x the global path at cruise speed + 30 s
    record_hz: float = 10.0  # trajectory samples per second in the result
    rejoin_tol_m: float = 0.3  # back on the global path within this distance
    seed: int = 0  # sensor noise seed (noise is off by default)

    def validate(self) -> "SimParams":
        for name in ("plan_rate_hz", "setpoint_rate_hz", "vehicle_radius_m", "record_hz", "rejoin_tol_m"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ParameterError(f"sim.{name}", f"must be > 0, got {getattr(self, name)}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s >= 0):
            raise ParameterError("sim.time_limit_s", f"must be >= 0, got {self.time_limit_s}")
        if self.plan_rate_hz > self.setpoint_rate_hz:
            raise ParameterError("sim.plan_rate_hz", "must not exceed sim.setpoint_rate_hz")
        return self


@dataclass
class Settings:
    """Every component's parameters; `--set NAME=VALUE` goes to the local planner, prefixed names elsewhere."""

    local: LocalParams = field(default_factory=LocalParams)
    sim: SimParams = field(default_factory=SimParams)
    quad: QuadParams = field(default_factory=QuadParams)
    lidar: LidarParams = field(default_factory=LidarParams)
    global_: PlannerParams = field(default_factory=PlannerParams)

    @classmethod
    def from_list(cls, items: list[str] | None) -> "Settings":
        groups: dict[str, dict[str, str]] = {"local": {}, "sim": {}, "quad": {}, "lidar": {}, "global": {}}
        for name, value in parse_settings(items).items():
            prefix, _, rest = name.partition(".")
            if rest and prefix in groups:
                groups[prefix][rest] = value
            else:
                groups["local"][name] = value
        out = cls()
        out.local = out.local.with_settings(groups["local"])
        out.global_ = out.global_.with_settings(groups["global"])
        for key in ("sim", "quad", "lidar"):
            current = getattr(out, key)
            setattr(out, key, replace_from_strings(current, groups[key], f"{key}."))
        return out


@dataclass
class SimRun:
    """Everything a run produced: the result summary plus the series the plots need."""

    result: dict
    trajectory: np.ndarray  # (K, 4) t, x, y, z
    global_path: np.ndarray
    astar_path: np.ndarray
    mode_changes: list
    snapshots: list  # plans worth drawing: (t, mode, case, target, local A*, local path)
    distance_series: np.ndarray  # (K, 3) t, clearance to static, to moving obstacles
    u_series: np.ndarray  # (K, 2) t, U_DO at the vehicle (nan when no track)
    cycles: list = field(default_factory=list)  # (mode, wall seconds) of every planner cycle



def distance_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each point to a polyline."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.maximum(np.sum(ab**2, axis=1), 1e-18)
    out = np.empty(len(points))
    for k, p in enumerate(points):
        t = np.clip(np.sum((p - a) * ab, axis=1) / L2, 0.0, 1.0)
        proj = a + t[:, None] * ab
        out[k] = np.min(np.hypot(*(proj - p).T))
    return out


def avoidance_episodes(trajectory: np.ndarray, mode_changes: list, global_path: np.ndarray, tol_m: float) -> list:
    """Each stretch away from FOLLOW_GLOBAL: its modes, the largest offset from the global path, when it rejoined."""
    if len(trajectory) == 0:
        return []
    t = trajectory[:, 0]
    offset = distance_to_polyline(trajectory[:, 1:3], global_path)
    spans, current = [], None
    for k, (tc, mode) in enumerate(mode_changes):
        if mode in ("AVOID_STATIC", "AVOID_DYNAMIC", "RETURN"):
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


def run_sim(world: World, planner: str = "agpf", settings: Settings | None = None) -> SimRun:
    """Fly the world's mission closed-loop; returns the result of DESIGN.md section 2 and the series behind it."""
    S = settings or Settings()
    sim = S.sim.validate()
    wall0 = time.perf_counter()
    known = KnownMap.build(world, S.global_)
    gplan = plan("agpf", known, params=S.global_)
    alt = world.altitude_m
    start = np.array([world.start[0], world.start[1], alt])
    quad = Quadrotor(S.quad, position=start)
    lidar = LidarSim(world, S.lidar)
    clearance = WorldClearance(world.obstacles)
    rng = np.random.default_rng(sim.seed)
    local = LocalPlanner(known.grid, world.bounds_min, world.bounds_max, alt, S.local, planner)
    empty = {"reached_goal": False, "collided": False, "min_clearance_m": None, "min_dynamic_distance_m": None,
             "sim_time_s": 0.0, "path_length_m": 0.0, "wall_s": 0.0,
             "planner_cycle_ms": latency_summary([]), "modes": {}}
    if not gplan.success:
        empty.update(reason=f"global plan failed: {gplan.reason}", planner=planner, world=world.name,
                     wall_s=time.perf_counter() - wall0)
        return SimRun(empty, np.zeros((0, 4)), gplan.path, np.zeros((0, 2)), [], [], np.zeros((0, 3)),
                      np.zeros((0, 2)))
    local.set_global_path(gplan.path)
    glen = path_length(gplan.path)
    limit = sim.time_limit_s or 3.0 * glen / S.local.cruise_mps + 30.0

    dt_sp = 1.0 / sim.setpoint_rate_hz
    plan_every = max(int(round(sim.setpoint_rate_hz / sim.plan_rate_hz)), 1)
    scan_every = max(int(round(sim.setpoint_rate_hz / S.lidar.rate_hz)), 1)
    record_every = max(int(round(sim.setpoint_rate_hz / sim.record_hz)), 1)
    scan: Scan | None = None
    tracks = ()
    current: LocalPlan | None = None
    cycle_s: list[float] = []
    cycles: list = []
    cross_track: list[float] = []
    modes: dict[str, float] = {}
    mode_changes: list = []
    snapshots: list = []
    traj, dists, us = [], [], []
    min_static = min_dynamic = math.inf
    collided_at = None
    reached = False
    last_snapshot_t = -math.inf
    cases: set[int] = set()
    k = 0
    while True:
        t = k * dt_sp
        st = quad.state
        pos = st.position
        if k % scan_every == 0:
            ranges = lidar.scan(t, pos, st.yaw_rad, rng)
            scan = Scan(t, ranges, lidar.params.beam_angles_rad(), pos.copy(), st.yaw_rad)
            tracks = tuple(lidar.tracks(t, pos, rng))
        if k % plan_every == 0:
            c0 = time.perf_counter()
            current = local.step(PlannerInputs(t, pos.copy(), st.velocity.copy(), t, scan, tracks))
            cycle_s.append(time.perf_counter() - c0)
            cycles.append((current.mode, cycle_s[-1]))
            if not mode_changes or mode_changes[-1][1] != current.mode:
                mode_changes.append([t, current.mode])
            if current.local_target is not None and (t - last_snapshot_t >= 1.0 or
                                                     mode_changes[-1][0] == t):
                snapshots.append((t, current.mode, current.case, current.local_target.copy(),
                                  current.local_astar.copy(), current.local_path.copy()))
                last_snapshot_t = t
            if current.case:
                cases.add(int(current.case))
            us.append((t, np.nan if current.u_do is None else current.u_do))
            if current.mode == "GOAL_REACHED":
                reached = True
        d_static = clearance.static.point(pos)
        d_moving = clearance.moving(pos, t) if clearance.has_moving else math.inf
        min_static, min_dynamic = min(min_static, d_static), min(min_dynamic, d_moving)
        if collided_at is None and min(d_static, d_moving) < sim.vehicle_radius_m:
            collided_at = t
        if k % record_every == 0:
            traj.append((t, *pos))
            dists.append((t, d_static, d_moving))
        modes[current.mode] = modes.get(current.mode, 0.0) + dt_sp
        if reached or t >= limit:
            break
        if len(current.local_path) >= 2 and current.mode not in ("HOLD", "GOAL_REACHED"):
            cross_track.append(float(distance_to_polyline(pos[None, :2], current.local_path)[0]))
        quad.advance(current.setpoint_at(t), dt_sp)
        k += 1
    traj_a = np.array(traj)
    flown = float(np.hypot(*np.diff(traj_a[:, 1:3], axis=0).T).sum()) if len(traj_a) > 1 else 0.0
    episodes = avoidance_episodes(traj_a, mode_changes, local.global_wps, sim.rejoin_tol_m)
    result = {
        "reached_goal": reached, "collided": collided_at is not None,
        "min_clearance_m": min(min_static, min_dynamic) if math.isfinite(min(min_static, min_dynamic)) else None,
        "min_dynamic_distance_m": min_dynamic if math.isfinite(min_dynamic) else None,
        "sim_time_s": float(k * dt_sp), "path_length_m": flown, "wall_s": time.perf_counter() - wall0,
        "planner_cycle_ms": latency_summary(cycle_s, 1e3),
        "modes": {m: round(s, 3) for m, s in modes.items()},
        "planner": planner, "world": world.name, "global_length_m": glen,
        "collision_threshold_m": sim.vehicle_radius_m, "collision_t_s": collided_at,
        "cases": sorted(cases),
        "avoidances": episodes,
        "plan_rate_hz": sim.plan_rate_hz,
        "cross_track_m": {key: (float(np.percentile(cross_track, q)) if cross_track else None)
                          for key, q in (("p50", 50), ("p95", 95), ("max", 100))},
    }
    if not reached:
        result["reason"] = f"time limit {limit:.0f} s" if t >= limit else "stopped"
    return SimRun(result, traj_a, gplan.path, gplan.astar_path, mode_changes, snapshots, np.array(dists),
                  np.array(us), cycles)


def warm_up() -> None:
    """Load every compiled kernel of the closed loop (numba's on-disk cache) so that timings measure work only."""
    from shared.planning.planners import warm_up as warm_up_global
    from shared.world.model import parse_world

    warm_up_global()
    world = parse_world({"name": "warm-up", "bounds": {"min": [0, 0], "max": [8, 4]}, "altitude": 1.0,
                         "start": [0.5, 2, 1], "goal": [7.5, 2, 1], "obstacles": [
                             {"id": "u", "shape": "cylinder", "center": [3, 2, 1], "radius": 0.2, "height": 2,
                              "known": False},
                             {"id": "m", "shape": "sphere", "center": [7, 2, 1], "radius": 0.2, "known": False,
                              "motion": {"waypoints": [[7, 2], [0, 2]], "speed": 1.0}}]})
    settings = Settings()
    settings.sim = SimParams(time_limit_s=3.0)
    run_sim(world, "agpf", settings)
