"""The AGPF local planner (AGPF.md section 3, paper section 3.2) and the APF local baseline.

A pure, clock-free state machine: `LocalPlanner.step(inputs) -> LocalPlan`.
Time arrives in the inputs (`t_s`, sim seconds); the same inputs in the same
order give the same plans, in a process, in the simulator and in replay.

Each cycle: local grid from the latest scan (Eq. 16-17) -> classify what is
sensed (Fig. 9) -> choose how to make the local path:
- FOLLOW_GLOBAL (no unknown obstacle on the path; Scenario 1 when one is near):
  AGPF rollout attracted to the global waypoints within d_G, repelled
  (perpendicular part, Eq. 13) by the unknown returns.
- AVOID_STATIC (Scenario 2): local target behind the blocking obstacle(s)
  (Fig. 12 Cases 1-3), local A*, AGPF rollout along the A* waypoints.
- AVOID_DYNAMIC (Scenario 3): dynamic repulsive field (Eq. 18), target of
  minimum U_DO on the arc |rho_V| = d_m ahead (Eq. 19), heading constraint c
  (Eq. 20), local A*, AGPF rollout.
- RETURN (Fig. 18): no global waypoint within d_G: target on the global path
  return_gain x d_N ahead of its nearest point, local A*, AGPF rollout.
- HOLD: stale inputs or no way found; GOAL_REACHED at the goal.
Every rollout adds the velocity-aligned force K_V v/|v| (Eq. 21) and is
local_path_length long at step delta. The local path becomes a moving
position setpoint with velocity and acceleration feed-forward (`setpoint_at`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import binary_dilation, label

from services.planner_local.local_grid import KnownLayers, LocalGrid, build_local_grid
from shared.planning.astar import astar
from shared.errors import NoPath, ParameterError
from shared.planning.fields import cloud_from_points
from shared.world.geometry import resample_polyline
from shared.planning.grid import Grid
from shared.planning.params import PlannerParams, replace_from_strings
from shared.planning.rollout import AGPF, APF, rollout
from shared.types import Scan, Setpoint, Track, scan_points

_EIGHT = np.ones((3, 3), dtype=bool)
MODES = ("FOLLOW_GLOBAL", "AVOID_STATIC", "AVOID_DYNAMIC", "RETURN", "HOLD", "GOAL_REACHED")
PLANNERS = ("agpf", "apf")


@dataclass(frozen=True)
class LocalParams:
    """Coefficients of the local planners: Table 4 (AGPF) and Table 1 (APF baseline) as defaults."""

    cell_m: float = 0.1  # local grid size (Table 4)
    map_size_m: float = 11.0  # l_m, side of the local grid (> 2 R_L, Eq. 16)
    lidar_range_m: float = 5.0  # R_L: observed disc radius (Table 3)
    inflate_m: float = 0.5  # protective zone for A* (vehicle radius 0.3 m + 0.2 m)
    danger_m: float = 0.4  # a rollout point closer than this to an obstacle is a collision (radius 0.3 + 0.1)
    local_path_length_m: float = 0.8  # length of each local path (Table 4)
    K_O: float = 1.0  # repulsion coefficient (Table 4)
    l_O: float = 1.5  # repulsion shape (Table 4)
    d_O: float = 1.5  # m, repulsion range (Table 4)
    K_A: float = 2.0  # attraction to waypoints (Table 4)
    d_A: float = 1.0  # m, range of the A*-waypoint attraction (Table 4)
    d_G: float = 1.0  # m, range of the global-waypoint attraction ([decision] = d_A)
    delta_m: float = 0.01  # rollout step (Table 4)
    K_DO: float = 10.0  # weight of the dynamic field (Table 4; scales U_DO, does not move its minimum)
    d_m: float = 0.8  # m, radius of the arc searched for the dynamic-avoidance target (Table 4)
    d_DO: float = 1.0  # m, inside this distance of a dynamic obstacle U_DO = 1 (Table 4)
    c_deg: float = 30.0  # heading constraint on the dynamic-avoidance target (Table 4)
    K_V: float = 0.5  # velocity-aligned force (Eq. 21, Table 4)
    K_G: float = 10.0  # APF baseline: attraction to the goal (Table 1)
    cruise_mps: float = 1.0  # speed along the local path ([decision], the paper gives none)
    brake_mps2: float = 0.8  # deceleration towards the goal
    stale_brake_mps2: float = 2.0  # deceleration of a HOLD on stale input (the planner is blind)
    return_gain: float = 1.0  # return target return_gain x d_N ahead of the nearest path point (Fig. 18)
    global_spacing_m: float = 0.1  # the global path is resampled to waypoints at this spacing
    known_margin_m: float = 0.25  # a return within this of a known obstacle belongs to it
    behind_margin_m: float = 0.5  # the Scenario 2 target lies at least this far past the blocked waypoints
    edge_margin_m: float = 0.3  # a return this close to R_L means the obstacle reaches the disc's edge (Case 2)
    dyn_margin_m: float = 0.5  # a heading is safe when its predicted miss exceeds track radius + danger_m + this
    dyn_horizon_s: float = 3.0  # how far ahead the constant-velocity prediction of a track looks
    dyn_min_speed_mps: float = 0.1  # a track slower than this is treated as a static obstacle
    dyn_react_m: float = 1.5  # react to a dynamic obstacle whose closest approach comes within radius + this
    goal_tol_m: float = 0.2  # GOAL_REACHED within this distance of the goal
    stale_s: float = 0.3  # HOLD when the scan or the state is older than this (3 scan periods at 10 Hz)
    arc_samples: int = 181  # points on the half circle of Eq. 19
    repel_known: bool = True  # [decision] repel from every return, known obstacles too (the paper: unknown ones)
    memory_s: float = 10.0  # unknown static returns are remembered this long (0 = the latest scan only)
    track_exclusion_m: float = 0.3  # returns within a track's radius + this are the moving obstacle, not remembered

    def validate(self) -> "LocalParams":
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f.name, f"must be a finite number >= 0, got {v}")
        for name in ("cell_m", "map_size_m", "lidar_range_m", "local_path_length_m", "l_O", "d_O", "delta_m",
                     "d_m", "cruise_mps", "brake_mps2", "stale_brake_mps2", "global_spacing_m", "goal_tol_m", "stale_s"):
            if not getattr(self, name) > 0:
                raise ParameterError(name, f"must be > 0, got {getattr(self, name)}")
        if not self.map_size_m > 2 * self.lidar_range_m:
            raise ParameterError("map_size_m", f"must exceed 2 R_L = {2 * self.lidar_range_m} m (Eq. 16)")
        if not self.d_m <= self.lidar_range_m:
            raise ParameterError("d_m", "must not exceed R_L (Eq. 19)")
        if not 0 < self.c_deg <= 90:
            raise ParameterError("c_deg", f"must be in (0, 90], got {self.c_deg}")
        if self.arc_samples < 3:
            raise ParameterError("arc_samples", "must be >= 3")
        return self

    def with_settings(self, settings: dict[str, str]) -> "LocalParams":
        return replace_from_strings(self, settings)

    def rollout_params(self, apf: bool = False) -> PlannerParams:
        """The rollout's coefficients (stall detection off: a local path is short)."""
        return PlannerParams(K_G=self.K_G, K_O=self.K_O, l_O=self.l_O, d_O=self.d_O, K_A=self.K_A,
                             d_A=self.d_A, delta_m=self.delta_m, goal_tol_m=self.delta_m,
                             stall_window=10**6, progress_window=max(int(3.0 / self.global_spacing_m), 1))


@dataclass(frozen=True)
class PlannerInputs:
    t_s: float  # time of this cycle (sim seconds)
    position: np.ndarray  # (3,) vehicle, ENU
    velocity: np.ndarray  # (3,) vehicle, ENU
    state_stamp_s: float
    scan: Scan | None
    tracks: tuple[Track, ...] = ()


@dataclass(frozen=True)
class LocalPlan:
    """One cycle's output: what the planner decided and the path the vehicle is to fly."""

    t_s: float
    mode: str
    scenario: int  # 0 nothing unknown near, 1 off the path, 2 on the path, 3 dynamic
    case: int  # Fig. 12 case of the Scenario 2 target (0 otherwise)
    local_target: np.ndarray | None  # (2,)
    local_astar: np.ndarray  # (K, 2) local A* waypoints (empty when none)
    local_path: np.ndarray  # (N, 2) from the vehicle
    altitude_m: float
    u_do: float | None  # U_DO at the vehicle of the most threatening track (Eq. 18)
    reason: str = ""  # why (e.g. the rollout's end, or why HOLD)
    stop_at_end: bool = False  # HOLD: brake to a stop at the end of the path
    _profile: tuple = field(default=(), repr=False, compare=False)

    def setpoint_at(self, t_s: float) -> Setpoint:
        """The setpoint at time t: the point reached along the local path at cruise speed since t_plan,
        slowing at brake_mps2 into the goal (and, for a HOLD, to a stop at the path's end), with velocity and
        acceleration feed-forward."""
        z = self.altitude_m
        path = self.local_path
        if self.mode == "GOAL_REACHED" or len(path) < 2:
            return Setpoint(np.array([path[-1, 0], path[-1, 1], z]), np.zeros(3), np.zeros(3))
        s, pts, tangents, curvature, v_limit = self._profile
        travelled = self._travelled(max(t_s - self.t_s, 0.0))
        i = min(int(np.searchsorted(s, travelled)), len(s) - 1)
        speed = float(np.interp(travelled, s, v_limit))
        vel = np.array([speed * tangents[i, 0], speed * tangents[i, 1], 0.0])
        if self.mode == "HOLD" and self.reason.startswith("stale"):  # braking blind: the along-track
            # deceleration v dv/ds as feed-forward, and no turn
            # feed-forward, which would take the acceleration the brake needs (MPC_ACC_HOR)
            dv_ds = float(np.interp(travelled, s, np.gradient(v_limit, s))) if len(s) >= 2 else 0.0
            along = speed * dv_ds * tangents[i]
            return Setpoint(np.array([pts[i, 0], pts[i, 1], z]), vel, np.array([along[0], along[1], 0.0]))
        normal = np.array([-tangents[i, 1], tangents[i, 0]])
        acc = speed * speed * curvature[i] * normal
        return Setpoint(np.array([pts[i, 0], pts[i, 1], z]), vel, np.array([acc[0], acc[1], 0.0]))

    def _travelled(self, tau_s: float, dt_s: float = 0.02) -> float:
        """Arc length covered tau_s after the plan, following the speed limit along the path."""
        s, v_limit = self._profile[0], self._profile[4]
        length = float(s[-1])
        x = t = 0.0
        while t < tau_s and x < length:
            h = min(dt_s, tau_s - t)
            x = min(x + max(float(np.interp(x, s, v_limit)), 0.05) * h, length)
            t += h
        return x


def _path_profile(path: np.ndarray, cruise_mps: float, brake_mps2: float, goal_xy, stop_at_end: bool,
                  spacing_m: float = 0.05) -> tuple:
    """Arc length, points, unit tangents, signed curvature and speed limit along a resampled path."""
    pts = resample_polyline(path, spacing_m)
    if len(pts) < 2:
        return np.zeros(1), pts, np.array([[1.0, 0.0]]), np.zeros(1), np.zeros(1)
    d = np.gradient(pts, axis=0)
    norm = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    tangents = d / norm[:, None]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    if len(pts) >= 5:
        heading = np.unwrap(np.arctan2(tangents[:, 1], tangents[:, 0]))
        curvature = np.gradient(heading, s, edge_order=1)
        curvature = np.convolve(np.pad(curvature, 2, mode="edge"), np.ones(5) / 5, mode="valid")
    else:
        curvature = np.zeros(len(pts))
    v_limit = np.full(len(pts), float(cruise_mps))
    if goal_xy is not None:  # slow down into the goal whatever the mode
        v_limit = np.minimum(v_limit, np.sqrt(2.0 * brake_mps2 * np.hypot(*(pts - goal_xy).T)))
    if stop_at_end:
        v_limit = np.minimum(v_limit, np.sqrt(2.0 * brake_mps2 * np.maximum(s[-1] - s, 0.0)))
    return s, pts, tangents, curvature, v_limit


def _cut_polyline(path: np.ndarray, length_m: float) -> np.ndarray:
    """The first length_m of a polyline (all of it when shorter)."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= length_m:
        return path
    k = int(np.searchsorted(s, length_m))
    f = (length_m - s[k - 1]) / max(seg[k - 1], 1e-12)
    return np.vstack([path[:k], path[k - 1] + f * (path[k] - path[k - 1])])


def _angle_between(a, b) -> float:
    return math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])


def _rotate(v, ang: float) -> np.ndarray:
    c, s = math.cos(ang), math.sin(ang)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def u_do(points: np.ndarray, track: Track, v_vehicle: np.ndarray, d_DO: float) -> np.ndarray:
    """The dynamic repulsive field (Eq. 18) at points: cos of the angle between rho_DO and v_VDO.

    [decision] U_DO = 1 (its maximum) within d_DO of the obstacle (AGPF.md 3.2).
    """
    rho = np.atleast_2d(points) - track.position
    v_rel = track.velocity - v_vehicle[:2]
    vn = math.hypot(*v_rel)
    dist = np.hypot(rho[:, 0], rho[:, 1])
    if vn < 1e-9:
        out = np.zeros(len(rho))
    else:
        out = (rho @ v_rel) / (np.maximum(dist, 1e-12) * vn)
    out[dist < d_DO] = 1.0
    return out


class LocalPlanner:
    """AGPF local planning over a known map and a global path; `planner="apf"` gives the APF baseline."""

    def __init__(self, known_grid: Grid, bounds_min, bounds_max, altitude_m: float,
                 params: LocalParams | None = None, planner: str = "agpf"):
        if planner not in PLANNERS:
            raise ParameterError("planner", f"must be one of {PLANNERS}, got {planner!r}")
        self.params = (params or LocalParams()).validate()
        self.planner = planner
        self.known = KnownLayers.build(known_grid, self.params.danger_m)
        self.bounds_min = np.asarray(bounds_min, dtype=float)
        self.bounds_max = np.asarray(bounds_max, dtype=float)
        self.altitude_m = float(altitude_m)
        self._rp = self.params.rollout_params()
        self.global_wps: np.ndarray | None = None
        self.global_s: np.ndarray | None = None
        self.goal: np.ndarray | None = None
        self.progress = 0
        self.mode = "HOLD"
        self._active_tracks: set[str] = set()
        self._memory = np.full(known_grid.shape, -np.inf, dtype=np.float64)  # expiry time of remembered returns
        self._latched_target = -1  # global-waypoint index of the Scenario 2 target, kept while avoiding
        self._hold_at: np.ndarray | None = None
        self._last_plan: LocalPlan | None = None
        self.last_grid: LocalGrid | None = None

    # ---------------------------------------------------------------- global path

    def set_global_path(self, path_xy: np.ndarray) -> None:
        """Adopt a global path (its last point is the goal); resampled to waypoints every global_spacing_m."""
        path = np.asarray(path_xy, dtype=float)[:, :2]
        self.global_wps = resample_polyline(path, self.params.global_spacing_m)
        self.global_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.global_wps, axis=0).T))])
        self.goal = self.global_wps[-1].copy()
        self.progress = 0
        self.mode = "FOLLOW_GLOBAL"

    def _advance_progress(self, xy: np.ndarray) -> None:
        """Monotone index of the nearest global waypoint, searched up to l_m of path ahead."""
        s0 = self.global_s[self.progress]
        hi = int(np.searchsorted(self.global_s, s0 + self.params.map_size_m, side="right"))
        window = self.global_wps[self.progress:hi]
        d = np.hypot(*(window - xy).T)
        self.progress += int(np.argmin(d))

    # ---------------------------------------------------------------- the cycle

    def step(self, inputs: PlannerInputs) -> LocalPlan:
        P = self.params
        xy = np.asarray(inputs.position, dtype=float)[:2]
        v = np.asarray(inputs.velocity, dtype=float)
        if self.global_wps is None:
            return self._hold(inputs, "no global path")
        scan = inputs.scan
        if scan is None or inputs.t_s - scan.stamp_s > P.stale_s or inputs.t_s - inputs.state_stamp_s > P.stale_s:
            return self._hold(inputs, "stale scan" if scan is None or inputs.t_s - scan.stamp_s > P.stale_s
                              else "stale vehicle state")
        self._hold_at = None
        self._advance_progress(xy)
        if self.mode == "GOAL_REACHED" or math.hypot(*(xy - self.goal)) <= P.goal_tol_m and \
                self.global_s[-1] - self.global_s[self.progress] <= P.d_G:
            self.mode = "GOAL_REACHED"
            return self._plan(inputs, "GOAL_REACHED", 0, 0, None, np.zeros((0, 2)), self.goal[None, :], None, "at the goal")

        hits = scan_points(scan.ranges, scan.angles_rad, scan.position, scan.yaw_rad)
        unknown = self._unknown_mask(hits)
        remembered = self._remember(inputs.t_s, xy, hits[unknown], inputs.tracks) if self.planner == "agpf" \
            else np.zeros((0, 2))
        grid = build_local_grid(self.known, xy, np.vstack([hits, remembered]), P.map_size_m, P.lidar_range_m,
                                P.inflate_m, P.danger_m, self.bounds_min, self.bounds_max)
        self.last_grid = grid
        if self.planner == "apf":
            return self._apf(inputs, grid, hits)
        unknown_pts = np.vstack([hits[unknown], remembered])
        cloud = cloud_from_points(np.vstack([hits, remembered]) if P.repel_known else unknown_pts, P.l_O, P.d_O)
        v_dir = v[:2] / math.hypot(*v[:2]) if math.hypot(*v[:2]) > 0.1 else np.zeros(2)

        # Scenario 3: a dynamic obstacle approaching (Eq. 18)
        threat, u_here = self._dynamic_threat(xy, v, inputs.tracks)
        if threat is not None:
            # [decision] a heading within c that the prediction shows safe; else a safe one beyond c
            # (first the forward half plane, then any); only then the least unsafe
            safe_c, unsafe_c = self._dynamic_targets(xy, v, threat, grid, P.c_deg)
            order = safe_c
            if not order:
                order = self._dynamic_targets(xy, v, threat, grid, 90.0)[0] or \
                    self._dynamic_targets(xy, v, threat, grid, None)[0]
            for target in order + unsafe_c:
                plan = self._via_astar(inputs, grid, cloud, v_dir, target, "AVOID_DYNAMIC", 3, 0, u_here)
                if plan is not None:
                    return plan
            plan = self._evade(inputs, grid, threat, u_here)
            if plan is not None:
                return plan

        # Scenario 2: unknown obstacle(s) on the global path ahead
        blocking = self._blocking_obstacles(xy, grid, unknown_pts)
        if not blocking:
            self._latched_target = -1
        if blocking:
            target, case = self._static_target(xy, grid, blocking)
            if target is not None:
                plan = self._via_astar(inputs, grid, cloud, v_dir, target, "AVOID_STATIC", 2, case, u_here)
                if plan is not None:
                    return plan
            return self._hold(inputs, "no way past the obstacle on the path")

        scenario = 1 if len(unknown_pts) and np.min(np.hypot(*(unknown_pts - xy).T)) <= P.d_O + P.inflate_m else 0
        # Fig. 18: back to the global path when no global waypoint lies within d_G
        ahead = self.global_wps[self.progress:]
        if np.min(np.hypot(*(ahead - xy).T)) > P.d_G:
            target = self._return_target(xy, grid)
            plan = self._via_astar(inputs, grid, cloud, v_dir, target, "RETURN", scenario, 0, u_here) \
                if target is not None else None
            return plan if plan is not None else self._hold(inputs, "no way back to the global path")
        # Scenario 1 / plain following: attraction to the global waypoints within d_G
        hi = int(np.searchsorted(self.global_s, self.global_s[self.progress] + P.d_G + P.map_size_m / 2))
        wps = self.global_wps[self.progress:max(hi, self.progress + 2)]
        path, why = self._rollout(xy, wps, cloud, grid, v_dir, d_A=P.d_G)
        if why == "collision" or len(path) < 2:
            # the global path runs into something the rollout cannot pass: go round it with A*
            target = self._return_target(xy, grid, min_ahead_m=P.map_size_m / 4)
            plan = self._via_astar(inputs, grid, cloud, v_dir, target, "AVOID_STATIC", 2, 1, u_here) \
                if target is not None else None
            return plan if plan is not None else self._hold(inputs, "global path blocked")
        self.mode = "FOLLOW_GLOBAL"
        return self._plan(inputs, "FOLLOW_GLOBAL", scenario, 0, None, np.zeros((0, 2)), path, u_here, why)

    # ---------------------------------------------------------------- pieces

    def _unknown_mask(self, hits: np.ndarray) -> np.ndarray:
        """Returns not explained by a known obstacle (farther than known_margin_m from every known cell)."""
        if len(hits) == 0:
            return np.zeros(0, dtype=bool)
        g = self.known.grid
        cells = np.floor((hits - g.origin) / g.cell_m).astype(np.int64)
        ny, nx = g.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        dist = np.full(len(hits), np.inf)
        dist[inside] = self.known.distance_m[cells[inside, 1], cells[inside, 0]]
        return dist > self.params.known_margin_m

    def _remember(self, t_s: float, xy, unknown_hits: np.ndarray, tracks) -> np.ndarray:
        """Cell centres of unknown static returns seen within memory_s but not in this scan.

        [decision] The grid of one scan forgets what the next one cannot see (an
        obstacle hidden behind another, a side seen only from one angle); A*
        then flips between routes and the vehicle dithers. Static returns are
        kept for memory_s; returns on a tracked moving obstacle are not.
        """
        P = self.params
        g = self.known.grid
        if P.memory_s <= 0:
            return np.zeros((0, 2))
        ny, nx = g.shape
        half = int(math.ceil(0.5 * P.map_size_m / g.cell_m))
        cx, cy = g.cell_of(xy)
        x0, x1, y0, y1 = max(cx - half, 0), min(cx + half + 1, nx), max(cy - half, 0), min(cy + half + 1, ny)
        window = self._memory[y0:y1, x0:x1]
        iy, ix = np.nonzero(window >= t_s)
        old = np.column_stack([ix + x0, iy + y0])
        keep = np.ones(len(unknown_hits), dtype=bool)
        for tr in tracks:
            if math.hypot(*tr.velocity) >= P.dyn_min_speed_mps:
                keep &= np.hypot(*(unknown_hits - tr.position).T) > tr.radius_m + P.track_exclusion_m
        cells = np.floor((unknown_hits[keep] - g.origin) / g.cell_m).astype(np.int64)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        cells = cells[inside]
        if len(old) and len(cells):
            now = np.zeros(self._memory.shape, dtype=bool)
            now[cells[:, 1], cells[:, 0]] = True
            old = old[~now[old[:, 1], old[:, 0]]]
        self._memory[cells[:, 1], cells[:, 0]] = t_s + P.memory_s
        return g.centres(old) if len(old) else np.zeros((0, 2))

    def _ahead(self, grid: LocalGrid) -> tuple[np.ndarray, np.ndarray]:
        """Global waypoints ahead of the progress index, up to where the path leaves the local map."""
        idx = np.arange(self.progress, len(self.global_wps))
        wps = self.global_wps[idx]
        half = 0.5 * grid.size * grid.cell_m
        inside = np.all(np.abs(wps - grid.center) < half - grid.cell_m, axis=1)
        if not inside.all():
            first_out = int(np.argmin(inside))
            idx, wps = idx[:first_out], wps[:first_out]
        return idx, wps

    def _blocking_obstacles(self, xy, grid: LocalGrid, pts: np.ndarray) -> list[dict]:
        """Unknown obstacles (connected blobs of returns) whose protective zone covers global waypoints ahead."""
        if len(pts) == 0:
            return []
        idx, wps = self._ahead(grid)
        if len(idx) == 0:
            return []
        n = grid.size
        cells = np.floor((pts - grid.origin) / grid.cell_m).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < n), axis=1)
        pts, cells = pts[inside], cells[inside]
        mask = np.zeros((n, n), dtype=bool)
        mask[cells[:, 1], cells[:, 0]] = True
        blobs, count = label(binary_dilation(mask, _EIGHT), _EIGHT)
        labels = blobs[cells[:, 1], cells[:, 0]]
        reach = self.params.inflate_m + 0.5 * grid.cell_m
        edge = self.params.lidar_range_m - self.params.edge_margin_m
        out = []
        for lab in range(1, count + 1):
            blob = pts[labels == lab]
            if len(blob) == 0:
                continue
            d = np.min(np.hypot(wps[:, None, 0] - blob[None, :, 0], wps[:, None, 1] - blob[None, :, 1]), axis=1)
            on = d <= reach
            if on.any():
                r = np.hypot(*(blob - xy).T)
                out.append({"first": int(idx[on][0]), "last": int(idx[on][-1]), "edge": bool(r.max() >= edge),
                            "dist": float(r.min())})
        return out

    def _static_target(self, xy, grid: LocalGrid, blocking: list[dict]) -> tuple[np.ndarray | None, int]:
        """Fig. 12 with a latch: the target never moves back along the path while the avoidance lasts.

        [decision] An obstacle seen once may hide behind another in the next
        scan; without the latch the target would jump between the two and the
        vehicle dither between them.
        """
        target, case, index = self._fig12_target(xy, grid, blocking)
        latched = self._latched_target
        if latched > self.progress and (index is None or latched > index):
            w = self.global_wps[latched]
            if grid.inside(w) and not grid.is_blocked(w):
                return w.copy(), case
        self._latched_target = -1 if index is None else index
        return target, case

    def _fig12_target(self, xy, grid: LocalGrid, blocking: list[dict]) -> tuple[np.ndarray | None, int, int | None]:
        """Fig. 12: behind the (farthest) blocking obstacle; in the unobserved ring when it meets the edge."""
        P = self.params
        last = max(b["last"] for b in blocking)
        touches_edge = any(b["edge"] for b in blocking)
        idx, wps = self._ahead(grid)
        after = idx > last
        past = self.global_s[idx] - self.global_s[last] >= P.behind_margin_m
        dist = np.hypot(*(wps - xy).T)
        free = np.array([not grid.is_blocked(w) for w in wps], dtype=bool)
        several = len(blocking) > 1
        if not touches_edge:
            ok = after & past & free & (dist <= P.lidar_range_m)
            if ok.any():
                k = int(np.argmax(ok))
                return wps[k].copy(), (3 if several else 1), int(idx[k])
        ring = after & free & (dist > P.lidar_range_m)
        if ring.any():
            k = int(np.argmax(ring))
            return wps[k].copy(), (3 if several else 2), int(idx[k])
        ok = after & past & free
        if ok.any():
            k = int(np.argmax(ok))
            return wps[k].copy(), (3 if several else 1), int(idx[k])
        return None, 0, None

    def _return_target(self, xy, grid: LocalGrid, min_ahead_m: float = 0.0) -> np.ndarray | None:
        """Fig. 18: the global-path point return_gain x d_N ahead of the nearest one (first free from there)."""
        P = self.params
        d_n = float(np.hypot(*(self.global_wps[self.progress] - xy)))
        s_target = self.global_s[self.progress] + max(P.return_gain * d_n, min_ahead_m)
        idx, wps = self._ahead(grid)
        if len(idx) == 0:
            return None
        for i, w in zip(idx, wps):
            if self.global_s[i] >= s_target and not grid.is_blocked(w):
                return w.copy()
        free = [w for w in wps if not grid.is_blocked(w)]
        return free[-1].copy() if free else None

    def _dynamic_threat(self, xy, v, tracks) -> tuple[Track | None, float | None]:
        """The most threatening approaching track (U_DO(x_V) > 0, Eq. 18), with hysteresis.

        [decision] Avoidance starts when the predicted closest approach comes
        within the track's radius + dyn_react_m, and lasts until U_DO(x_V) <= 0
        (the obstacle recedes), as the paper ends it.
        """
        P = self.params
        best, best_u, best_key = None, None, math.inf
        still_active = set()
        for tr in tracks:
            if math.hypot(*tr.velocity) < P.dyn_min_speed_mps:
                continue  # a track standing still is a static obstacle (Scenario 1/2), remembered as such
            u = float(u_do(xy, tr, v, P.d_DO)[0])
            rho = xy - tr.position
            v_rel = tr.velocity - v[:2]
            vn2 = float(v_rel @ v_rel)
            t_cpa = max(float(rho @ v_rel) / vn2, 0.0) if vn2 > 1e-9 else 0.0
            d_cpa = float(np.hypot(*(rho - v_rel * t_cpa)))
            if u <= 0.0:
                continue
            if tr.id in self._active_tracks or d_cpa <= tr.radius_m + P.dyn_react_m:
                still_active.add(tr.id)
                key = float(np.hypot(*rho))
                if key < best_key:
                    best, best_u, best_key = tr, u, key
        self._active_tracks = still_active
        u_here = best_u
        if best is None and tracks:
            u_here = max(float(u_do(xy, tr, v, P.d_DO)[0]) for tr in tracks)
        return best, u_here

    def _forward(self, xy, v) -> np.ndarray:
        if math.hypot(*v[:2]) > 0.1:
            return v[:2] / math.hypot(*v[:2])
        ahead = self.global_wps[min(self.progress + 5, len(self.global_wps) - 1)] - xy
        n = math.hypot(*ahead)
        return ahead / n if n > 1e-9 else np.array([1.0, 0.0])

    def _dynamic_targets(self, xy, v, track: Track, grid: LocalGrid, limit_deg: float | None) -> tuple[list, list]:
        """Eq. 19-20: points of the forward half circle of radius d_m (the whole circle when `limit_deg` is
        None) by increasing U_DO, each turned to within `limit_deg` of the heading, blocked ones left out.

        Returns (safe, unsafe): safe ones in U_DO order, unsafe ones by decreasing predicted miss.
        """
        P = self.params
        fwd = self._forward(xy, v)
        base = math.atan2(fwd[1], fwd[0])
        half = math.pi / 2 if limit_deg is not None else math.pi
        angles = base + np.linspace(-half, half, P.arc_samples)
        pts = xy + P.d_m * np.column_stack([np.cos(angles), np.sin(angles)])
        u = P.K_DO * u_do(pts, track, v, P.d_DO)
        limit = math.radians(limit_deg) if limit_deg is not None else math.inf
        safe_m = track.radius_m + P.danger_m + P.dyn_margin_m
        candidates, seen = [], set()
        for k in np.argsort(u, kind="stable"):
            target = pts[k]
            alpha = _angle_between(fwd, target - xy)
            if abs(alpha) > limit:
                target = xy + _rotate(target - xy, math.copysign(limit, alpha) - alpha)
            key = round(math.degrees(_angle_between(fwd, target - xy)))
            if key in seen or grid.is_blocked(target):
                continue
            seen.add(key)
            candidates.append((target, self._predicted_miss(xy, target, track)))
        # [decision] the paper's order (least U_DO first) among the headings whose straight flight keeps
        # safe_m from the obstacle's constant-velocity prediction; then the others by predicted miss
        safe = [c for c, miss in candidates if miss >= safe_m]
        unsafe = [c for c, miss in sorted(candidates, key=lambda cm: -cm[1]) if miss < safe_m]
        return safe[:6], unsafe[:6]

    def _predicted_miss(self, xy, target, track: Track) -> float:
        """Closest distance (m) to the track's centre within dyn_horizon_s when flying straight at cruise
        towards `target` while the obstacle keeps its velocity."""
        P = self.params
        d = np.asarray(target, dtype=float) - xy
        u = d / max(math.hypot(*d), 1e-12)
        r0 = xy - track.position
        w = P.cruise_mps * u - track.velocity
        ww = float(w @ w)
        t = min(max(-float(r0 @ w) / ww, 0.0), P.dyn_horizon_s) if ww > 1e-12 else 0.0
        return float(math.hypot(*(r0 + w * t)))

    def _evade(self, inputs, grid: LocalGrid, track: Track, u_here) -> LocalPlan | None:
        """Last resort while a dynamic obstacle approaches: straight towards the free point of least U_DO
        on the whole circle, stopping short of any danger cell (never HOLD in its way)."""
        P = self.params
        xy = np.asarray(inputs.position, dtype=float)[:2]
        safe, unsafe = self._dynamic_targets(xy, np.asarray(inputs.velocity, dtype=float), track, grid, None)
        for target in safe + unsafe:
            n = max(int(P.local_path_length_m / P.delta_m), 2)
            path = xy + np.linspace(0.0, 1.0, n)[:, None] * (target - xy) * (P.local_path_length_m / P.d_m)
            cells = np.floor((path - grid.origin) / grid.cell_m).astype(np.int64)
            ok = np.all((cells >= 0) & (cells < grid.size), axis=1)
            ok[ok] = ~grid.danger[cells[ok, 1], cells[ok, 0]]
            lead = int(np.argmax(ok)) if ok.any() else len(ok)
            if lead * P.local_path_length_m / n > 2 * grid.cell_m:
                continue  # it may leave a danger zone it starts in, not run along inside it
            ok[:lead] = True
            stop = int(np.argmin(ok)) if not ok.all() else len(path)
            if stop >= 2:
                self.mode = "AVOID_DYNAMIC"
                return self._plan(inputs, "AVOID_DYNAMIC", 3, 0, target, np.zeros((0, 2)), path[:stop], u_here,
                                  "evade")
        return None

    def _rollout(self, xy, wps, cloud, grid: LocalGrid, v_dir, d_A: float) -> tuple[np.ndarray, str]:
        P = self.params
        rp = self._rp if d_A == self._rp.d_A else dataclasses.replace(self._rp, d_A=d_A)
        steps = int(round(P.local_path_length_m / P.delta_m))
        if math.hypot(*(xy - self.goal)) < P.local_path_length_m + P.d_G:
            # [decision] no velocity-aligned force on the final approach: near a single attracting
            # waypoint it would outweigh K_A * rho and circle the goal instead of stopping there
            v_dir = np.zeros(2)
        path, why = rollout(AGPF, xy, wps[-1], wps, cloud, grid.danger, grid.origin, grid.cell_m, rp, steps,
                            K_V=P.K_V, v_dir=v_dir)
        if why == "collision":
            path = path[:-1]
        return path, why

    def _via_astar(self, inputs, grid: LocalGrid, cloud, v_dir, target, mode: str, scenario: int, case: int,
                   u_here) -> LocalPlan | None:
        """Local A* to the target, then the AGPF rollout along its waypoints (A* itself if the rollout fails)."""
        P = self.params
        xy = np.asarray(inputs.position, dtype=float)[:2]
        start = grid.cell_of(xy)
        goal = grid.cell_of(target)
        n = grid.size
        if not (0 <= goal[0] < n and 0 <= goal[1] < n):
            return None
        blocked = grid.blocked.copy()
        # the vehicle may stand inside a protective zone: clear it around the start, never the obstacles
        r = int(math.ceil(P.inflate_m / grid.cell_m)) + 1
        x0, x1, y0, y1 = max(start[0] - r, 0), min(start[0] + r + 1, n), max(start[1] - r, 0), min(start[1] + r + 1, n)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        disc = (xx - start[0]) ** 2 + (yy - start[1]) ** 2 <= r * r
        window = blocked[y0:y1, x0:x1]
        window[disc & ~grid.danger[y0:y1, x0:x1]] = False
        if not grid.occupied[start[1], start[0]]:
            blocked[start[1], start[0]] = False  # inside a danger zone, A* must still find the way out
        if blocked[goal[1], goal[0]]:
            return None
        try:
            cells, _, _ = astar(blocked, start, goal, "euclidean")
        except NoPath:
            return None
        wps = grid.centres(cells)
        wps[0] = xy
        wps[-1] = target
        if len(wps) < 2:
            wps = np.vstack([xy, target])
        path, why = self._rollout(xy, wps, cloud, grid, v_dir, d_A=P.d_A)
        if why == "collision" or len(path) < 2:
            path = resample_polyline(wps, P.delta_m)
            s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
            path = path[s <= P.local_path_length_m]
            why = "astar"
        self.mode = mode
        return self._plan(inputs, mode, scenario, case, np.asarray(target, dtype=float), wps, path, u_here, why)

    def _apf(self, inputs, grid: LocalGrid, hits: np.ndarray) -> LocalPlan:
        """The APF local baseline: goal attraction K_G plus the full repulsion of every return (Table 1)."""
        P = self.params
        xy = np.asarray(inputs.position, dtype=float)[:2]
        cloud = cloud_from_points(hits, P.l_O, P.d_O)
        steps = int(round(P.local_path_length_m / P.delta_m))
        path, why = rollout(APF, xy, self.goal, None, cloud, grid.danger, grid.origin, grid.cell_m, self._rp, steps)
        if why == "collision":
            path = path[:-1]
        if len(path) < 2:
            return self._hold(inputs, f"apf: {why}")
        self.mode = "FOLLOW_GLOBAL"
        return self._plan(inputs, "FOLLOW_GLOBAL", 0, 0, None, np.zeros((0, 2)), path, None, why)

    def _hold(self, inputs: PlannerInputs, why: str) -> LocalPlan:
        """HOLD: brake to a stop along what is left of the last local path (it was free when planned), or
        hold the position where the vehicle is.

        [decision] A position setpoint where the vehicle stands makes it brake at
        the controller's limit and overshoot ~0.3 m straight ahead, into whatever
        made the planner stop.
        """
        self.mode = "HOLD"
        xy = np.asarray(inputs.position, dtype=float)[:2]
        last = self._last_plan
        if last is not None and len(last.local_path) >= 2 and last.mode != "GOAL_REACHED":
            k = int(np.argmin(np.hypot(*(last.local_path - xy).T)))
            ahead = last.local_path[k + 1:]
            brake = None
            if why.startswith("stale"):
                # blind: stop sooner than for a blocked way (no further than the braking distance from the
                # vehicle's speed), along the path last found free, without a kink where the vehicle is a
                # little off it
                brake = self.params.stale_brake_mps2
                ahead = ahead[np.hypot(*(ahead - xy).T) > 0.1]
                speed = float(np.hypot(*np.asarray(inputs.velocity, dtype=float)[:2]))
                rest = _cut_polyline(np.vstack([xy, ahead]), speed * speed / (2.0 * brake) + 0.05)
            else:
                rest = np.vstack([xy, ahead])
            if len(rest) >= 2 and float(np.hypot(*np.diff(rest, axis=0).T).sum()) > 0.02:
                self._hold_at = None
                return self._plan(inputs, "HOLD", 0, 0, None, np.zeros((0, 2)), rest, None, why,
                                  stop_at_end=True, brake_mps2=brake)
        if self._hold_at is None:
            self._hold_at = xy.copy()
        return self._plan(inputs, "HOLD", 0, 0, None, np.zeros((0, 2)), self._hold_at[None, :], None, why)

    def _plan(self, inputs, mode, scenario, case, target, astar_wps, path, u_here, why,
              stop_at_end: bool = False, brake_mps2: float | None = None) -> LocalPlan:
        P = self.params
        path = np.asarray(path, dtype=float)
        self._last_plan = LocalPlan(t_s=float(inputs.t_s), mode=mode, scenario=scenario, case=case, local_target=target,
                         local_astar=np.asarray(astar_wps, dtype=float), local_path=path, altitude_m=self.altitude_m,
                         u_do=u_here, reason=why,
                         stop_at_end=stop_at_end,
                         _profile=_path_profile(path, P.cruise_mps, brake_mps2 or P.brake_mps2, self.goal,
                                                stop_at_end)
                         if len(path) >= 2 else ())
        return self._last_plan
