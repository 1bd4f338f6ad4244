"""What a cycle takes (PlannerInputs) and gives (LocalPlan), and the speed profile along a local path.

The local path becomes a moving position setpoint (`LocalPlan.setpoint_at`): the point reached along the
path at cruise speed since the plan, slowing at brake_mps2 into the goal and, for a HOLD, to a stop at the
path's end, with velocity and curvature (acceleration) feed-forward, as PX4's SET_POSITION_TARGET_LOCAL_NED
carries them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from services.planner_local.params import Case, Mode, Scenario
from shared.types import Scan, Setpoint, Track
from shared.world.geometry import resample_polyline

EMPTY = np.zeros((0, 2))
Z_SETTLE_S = 1.0  # a height setpoint's feed-forward takes this long for what is left (1 / MPC_Z_P)
FRESH_STATE_S = 0.1  # a vehicle state older than this (a planning period) is no measure of its velocity now


@dataclass(frozen=True)
class PlannerInputs:
    t_s: float  # time of this cycle (sim seconds)
    position: np.ndarray  # (3,) vehicle, ENU
    velocity: np.ndarray  # (3,) vehicle, ENU
    state_stamp_s: float
    scan: Scan | None
    tracks: tuple[Track, ...] = ()  # moving obstacles (perception's)
    static_hits: np.ndarray | None = None  # per finite return of the scan: not where free space was seen (None: no
    #                                       perception; the moving tracks' returns are left out from `tracks`)
    free_space: object | None = None  # perception's FreeSpace: the memory forgets cells a beam has passed through


@dataclass(frozen=True)
class Decision:
    """What a cycle decided, before its speed profile: the mode, the path and why."""

    mode: Mode
    path: np.ndarray  # (N, 2) from the vehicle
    scenario: Scenario = Scenario.CLEAR
    case: Case = Case.NONE
    target: np.ndarray | None = None  # the local target (2,)
    astar: np.ndarray = field(default_factory=lambda: EMPTY)  # local A* waypoints
    reason: str = ""
    stop_at_end: bool = False  # HOLD: brake to a stop at the end of the path
    brake_mps2: float | None = None  # a HOLD's own deceleration (None: brake_mps2)
    start_speed_mps: float | None = None  # a HOLD's speed at the path's start (None: core._start_speed)
    z_target: float | None = None  # 3-D flight: a height to climb or sink to instead of the route's (a dodge)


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
    speed_limit_mps: float | None = None  # the safety envelope's speed at the vehicle (envelope.py)
    limited_by: str = ""  # what holds the vehicle below the wished speed ("" when nothing)
    z_target_m: float | None = None  # 3-D flight: the height the setpoint climbs or sinks to from altitude_m
    climb_mps: float = 1.0  # ... at most this fast up
    sink_mps: float = 1.0  # ... and down
    closing_per_s: float = 0.0  # the setpoint's acceleration closes the vehicle's velocity error at this rate
    closing_mps2: float = 0.0  # ... with at most this much (LocalParams.closing_*)
    _profile: tuple = field(default=(), repr=False, compare=False)

    def height_at(self, t_s: float) -> tuple[float, float]:
        """The setpoint's height and vertical speed at t: from altitude_m towards z_target_m within the climb
        and sink rates (the plane's altitude when the flight is 2-D)."""
        if self.z_target_m is None:
            return self.altitude_m, 0.0
        tau = max(t_s - self.t_s, 0.0)
        dz = self.z_target_m - self.altitude_m
        rate = self.climb_mps if dz > 0 else self.sink_mps
        if abs(dz) <= rate * tau:
            return self.z_target_m, 0.0
        # [decision] the feed-forward eases into the target (1 s to go, PX4's MPC_Z_P): a full climb rate for the
        # last centimetres pushed the vehicle 0.3 m past a height it was asked to hold
        left = abs(dz) - rate * tau
        return self.altitude_m + math.copysign(rate * tau, dz), math.copysign(min(rate, left / Z_SETTLE_S), dz)

    def setpoint_at(self, t_s: float, velocity=None) -> Setpoint:
        """The setpoint at time t: the point reached along the local path at cruise speed since t_plan,
        slowing at brake_mps2 into the goal (and, for a HOLD, to a stop at the path's end), with velocity and
        acceleration feed-forward; given the vehicle's measured `velocity`, the acceleration also closes the
        vehicle's velocity error (`closing`)."""
        sp = self._setpoint(t_s)
        return sp if velocity is None else closing(sp, velocity, self.closing_per_s, self.closing_mps2)

    def _setpoint(self, t_s: float) -> Setpoint:
        z, vz = self.height_at(t_s)
        path = self.local_path
        if self.mode == "GOAL_REACHED" or len(path) < 2:
            return Setpoint(np.array([path[-1, 0], path[-1, 1], z]), np.array([0.0, 0.0, vz]), np.zeros(3))
        s, pts, tangents, curvature, v_limit, along_acc = self._profile
        travelled = self._travelled(max(t_s - self.t_s, 0.0))
        i = min(int(np.searchsorted(s, travelled)), len(s) - 1)
        speed = float(np.interp(travelled, s, v_limit))
        vel = np.array([speed * tangents[i, 0], speed * tangents[i, 1], vz])
        # [decision] the along-track acceleration v dv/ds as feed-forward: without it the velocity loop
        # (MPC_XY_VEL_P_ACC 1.8: tau 0.55 s) lagged a braking setpoint by ~1 m/s at 3 m/s, into the obstacle
        along = float(np.interp(travelled, s, along_acc)) * tangents[i]
        if self.mode == "HOLD" and self.reason.startswith("stale"):  # braking blind: no turn feed-forward,
            # which would take the acceleration the brake needs (MPC_ACC_HOR)
            return Setpoint(np.array([pts[i, 0], pts[i, 1], z]), vel, np.array([along[0], along[1], 0.0]))
        normal = np.array([-tangents[i, 1], tangents[i, 0]])
        acc = speed * speed * curvature[i] * normal + along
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


def closing(sp: Setpoint, velocity, per_s: float, max_mps2: float) -> Setpoint:
    """The setpoint with per_s (v_sp - v) added to its horizontal acceleration feed-forward, at most max_mps2:
    the vehicle's velocity error closes at PX4's MPC_XY_VEL_P_ACC + per_s (1.8 + 1 /s), not 1.8 alone.

    [decision] PX4's velocity loop alone (tau 0.55 s) left the vehicle 0.4-0.9 m/s faster than a setpoint that
    slowed or turned for an obstacle, flying on at it: at 3 m/s, 13 of the widened suite's 18 collisions (seeds
    0-199) were such grazes, 0.28-0.30 m from an obstacle. The feed-forward is what PX4's offboard setpoints
    carry; the error it closes is measured at every vehicle tick."""
    if sp.velocity is None or per_s <= 0.0:
        return sp
    error = (np.asarray(sp.velocity, dtype=float) - np.asarray(velocity, dtype=float))[:2] * per_s
    norm = math.hypot(*error)
    if norm > max_mps2:
        error *= max_mps2 / norm
    acc = np.zeros(3) if sp.acceleration is None else np.array(sp.acceleration, dtype=float)
    acc[:2] += error
    return Setpoint(sp.position, sp.velocity, acc, sp.yaw_rad)


def path_profile(path: np.ndarray, cruise_mps: float, brake_mps2: float, goal_xy, stop_at_end: bool,
                 lateral_acc_mps2: float, spacing_m: float = 0.05, turn_brake_mps2: float | None = None,
                 v0_mps: float | None = None, accel_mps2: float = 1.5, envelope=None) -> tuple:
    """Arc length, points, unit tangents, signed curvature, speed limit and along-track acceleration along a
    resampled path.

    The speed limit is the cruise speed, at most sqrt(lateral_acc / |curvature|) in turns (the feed-forward
    v^2 kappa stays within what the vehicle can fly), slowing at brake_mps2 into the goal and into a HOLD's stop,
    at turn_brake_mps2 ahead of every turn; within `envelope(pts, s)` (envelope.py: the profile ends at its
    free distance); from the vehicle's speed v0_mps on, speeding up at most at accel_mps2."""
    pts = resample_polyline(path, spacing_m)
    if len(pts) < 2:
        return np.zeros(1), pts, np.array([[1.0, 0.0]]), np.zeros(1), np.zeros(1), np.zeros(1)
    # [decision] the path flown is the local path averaged over the way the vehicle covers in 0.3 s (at least 5
    # points), from the vehicle on: at 3 m/s the rollout's wiggles, which the vehicle never flies, held the
    # speed to ~1 m/s through the lateral limit. The envelope judges these points, the ones flown.
    half = max(2, int(round(0.15 * cruise_mps / spacing_m)))
    if len(pts) > 2 * half + 1 and half > 2:
        kernel = np.ones(2 * half + 1) / (2 * half + 1)
        # np.pad's odd reflection, written out (np.pad costs 26 us here, this 6 us: the same values)
        padded = np.concatenate([2.0 * pts[0] - pts[half:0:-1], pts, 2.0 * pts[-1] - pts[-2:-half - 2:-1]])
        smooth = np.column_stack([np.convolve(padded[:, k], kernel, mode="valid") for k in (0, 1)])
        smooth[0] = pts[0]
        step = np.hypot(*np.diff(smooth, axis=0).T)
        pts = smooth[np.concatenate([[True], step > 1e-6])]  # a path folding back can average points together
        if len(pts) < 2:
            pts = resample_polyline(path, spacing_m)
    d = np.gradient(pts, axis=0)
    norm = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    tangents = d / norm[:, None]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    if len(pts) >= 5:
        heading = np.unwrap(np.arctan2(tangents[:, 1], tangents[:, 0]))
        curvature = np.gradient(heading, s, edge_order=1)
        edged = np.concatenate([np.full(half, curvature[0]), curvature, np.full(half, curvature[-1])])
        curvature = np.convolve(edged, np.ones(2 * half + 1) / (2 * half + 1), mode="valid")
    else:
        curvature = np.zeros(len(pts))
    v_limit = np.full(len(pts), float(cruise_mps))
    if envelope is not None:
        limit = envelope(pts, s)
        keep = max(int(np.searchsorted(s, limit.free_m + 1e-9, side="right")), 2)
        s, pts, tangents, curvature = s[:keep], pts[:keep], tangents[:keep], curvature[:keep]
        v_limit = np.minimum(v_limit[:keep], limit.v[:keep])
    if goal_xy is not None:  # slow down into the goal whatever the mode
        v_limit = np.minimum(v_limit, np.sqrt(2.0 * brake_mps2 * np.hypot(*(pts - goal_xy).T)))
    if stop_at_end:
        v_limit = np.minimum(v_limit, np.sqrt(2.0 * brake_mps2 * np.maximum(s[-1] - s, 0.0)))
    # [decision] a turn tighter than the cruise speed allows: the setpoint asked for up to 5 m/s^2 of
    # centripetal acceleration (MPC_ACC_HOR is 3), the vehicle could not follow and cut inside the turn,
    # towards the obstacle the path went round (map4 under agpf up --rate 5: clearance 0.30 m)
    v_limit = np.minimum(v_limit, np.sqrt(lateral_acc_mps2 / np.maximum(np.abs(curvature), 1e-9)))
    ds = np.diff(s)
    turn_brake = brake_mps2 if turn_brake_mps2 is None else turn_brake_mps2
    for i in range(len(v_limit) - 2, -1, -1):  # brake ahead of a turn, not in it
        v_limit[i] = min(v_limit[i], math.sqrt(v_limit[i + 1] ** 2 + 2.0 * turn_brake * ds[i]))
    if v0_mps is not None:  # [decision] no step in the setpoint's speed: from the vehicle's own, within accel_mps2
        v_limit[0] = min(v_limit[0], float(v0_mps))
        for i in range(1, len(v_limit)):
            v_limit[i] = min(v_limit[i], math.sqrt(v_limit[i - 1] ** 2 + 2.0 * accel_mps2 * ds[i - 1]))
    # the along-track acceleration v dv/ds = d(v^2 / 2) / ds, within what the passes asked of the vehicle
    along = np.gradient(0.5 * v_limit ** 2, s) if len(s) >= 2 else np.zeros(len(s))
    along = np.clip(along, -max(brake_mps2, turn_brake), accel_mps2 if v0_mps is not None else turn_brake)
    return s, pts, tangents, curvature, v_limit, along


def cut_polyline(path: np.ndarray, length_m: float) -> np.ndarray:
    """The first length_m of a polyline (all of it when shorter)."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= length_m:
        return path
    k = int(np.searchsorted(s, length_m))
    f = (length_m - s[k - 1]) / max(seg[k - 1], 1e-12)
    return np.vstack([path[:k], path[k - 1] + f * (path[k] - path[k - 1])])


