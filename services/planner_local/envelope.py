"""The safety envelope: the fastest the vehicle may fly along its local path and still stop, after the loop's
delay, short of everything it knows of. No setting can lift it: `cruise_mps` is a wish.

The rule, at each point of arc length s along the local path:

    v(s) <= v_stop(d_free - s),   v_stop(d) = sqrt((a t_d)^2 + 2 a d) - a t_d

(flying v for t_d, then braking at a, covers v t_d + v^2 / 2a = d). The numbers, for the internal quad model
and PX4 v1.14 defaults:
- a = envelope_brake_mps2 = 2.0 m/s^2, two thirds of PX4's MPC_ACC_HOR (3.0): the last third is the
  controller's room to take out the tracking error while it brakes;
- t_d = plan_period_s + loop_delay_s + the age of the vehicle state the cycle planned from = 0.55 s + age: the
  planning period (0.1 s at 10 Hz: the vehicle flies a plan until the next one comes), vehicle_sim's stale limit
  (0.3 s: a silent planner is noticed that late, then the vehicle brakes at MPC_ACC_HOR), MAVLink (0.02 s) and
  the thrust's response (0.13 s: the attitude lag 1 / MC_ROLL_P = 0.15 s, the motors', less the acceleration
  feed-forward);
- d_free, the arc length to the first of
  - a point closer than danger_m (vehicle radius + margin) to an obstacle of the observed map: the known map,
    this scan's returns and the remembered ones;
  - a point farther than sight_m - danger_m from where the scan was taken: beyond, an unknown obstacle may stand
    unseen (so a stale scan slows the vehicle by itself, as it falls behind). sight_m is R_L for the planar
    LiDAR; for a 3-D LiDAR, the range within which it surely sees an obstacle lidar.min_obstacle_m thick in the
    flight band (LidarParams.sight_m: its channels' spacing, at most R_L);
  - a point a moving obstacle's constant-velocity prediction comes within its radius + danger_m of, while the
    vehicle may be there (from arriving at the wished speed to t_d later);
  - the path's end: nothing is planned beyond it.

With sight_m = R_L = 5 m the envelope allows at most ~3.2 m/s in the open (`max_open_speed`; a VLP-16's 2.86 m for
0.1 m: ~2.0 m/s; an OS1-64 with lidar.range_m=10: 8.0 m, ~4.4 m/s); the local path is made
long enough to stop within (`speed_scaled`). Near obstacles the speed is also limited to
(clearance - vehicle radius) / near_time_s: the tracking error a turn at speed leaves must fit in the clearance.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from services.planner_local.local_grid import KnownLayers
from services.planner_local.memory import off_moving_tracks
from services.planner_local.params import LocalParams

CRAWL_MPS = 0.3  # leaving a danger zone the vehicle already stands in
SCAN_LAG_M = 0.3  # the vehicle's way since the scan (10 Hz, at ~3 m/s) when the open-space speed is set


def v_stop(d_m, brake_mps2: float, delay_s: float):
    """The speed from which the vehicle stops within d_m: delay_s at that speed, then braking at brake_mps2."""
    at = brake_mps2 * delay_s
    return np.sqrt(at * at + 2.0 * brake_mps2 * np.maximum(d_m, 0.0)) - at


def stopping_distance(v_mps: float, brake_mps2: float, delay_s: float) -> float:
    return v_mps * delay_s + v_mps * v_mps / (2.0 * brake_mps2)


def delay_s(P: LocalParams, state_age_s: float = 0.0) -> float:
    """t_d: how long the vehicle may fly on before it brakes."""
    return P.plan_period_s + P.loop_delay_s + max(state_age_s, 0.0)


def max_open_speed(P: LocalParams) -> float:
    """The envelope's speed in open space: stopping within what the LiDAR surely sees, from where the scan was
    taken."""
    return float(v_stop(P.sight_m - P.danger_m - SCAN_LAG_M, P.envelope_brake_mps2, delay_s(P)))


def flown_speed(P: LocalParams) -> float:
    """The speed the vehicle will fly: the wish (cruise_mps), limited by the envelope in open space."""
    return min(P.cruise_mps, max_open_speed(P))


def speed_margin_m(P: LocalParams) -> float:
    """What danger_m and inflate_m grow by at the speed the vehicle will fly (speed_scaled): speed_margin_s per
    m/s above 1 m/s. planner_global's inflation grows by as much (services/settings.py `route_margin_m`)."""
    return P.speed_margin_s * max(flown_speed(P) - 1.0, 0.0)


def speed_scaled(P: LocalParams) -> LocalParams:
    """The coefficients at the speed the vehicle will fly: the wish, limited by the envelope in open space.

    The local path is at least the stopping distance long (0.8 m at 1 m/s: Table 4's), within the observed disc;
    the braking into the goal grows with the speed (up to envelope_brake_mps2: 0.8 m/s^2 from 3 m/s took 5.6 m);
    the margins
    (danger_m, inflate_m) grow by speed_margin_s per m/s above 1 m/s; the dynamic-avoidance arc d_m and the
    Scenario 2 target's distance past the obstacle keep the same time ahead as at 1 m/s.
    """
    v = flown_speed(P)
    extra = speed_margin_m(P)
    length = min(stopping_distance(v, P.envelope_brake_mps2, delay_s(P)), P.sight_m - P.danger_m - extra)
    return dataclasses.replace(
        P, cruise_mps=v, brake_mps2=max(P.brake_mps2, min(P.envelope_brake_mps2, P.brake_mps2 * v)),
        danger_m=P.danger_m + extra, inflate_m=P.inflate_m + extra,
        local_path_length_m=max(P.local_path_length_m, length), d_m=min(max(P.d_m, P.d_m * v), P.lidar_range_m),
        behind_margin_m=max(P.behind_margin_m, P.behind_margin_m * v))


@dataclass(frozen=True)
class EnvelopeLimit:
    v: np.ndarray  # speed limit at each profile point
    free_m: float  # d_free: the profile is cut there
    limited_by: str  # what holds the vehicle below the wished speed now ("" when nothing): "obstacle",
    # "observed range", "moving obstacle", "path end" (d_free), "near obstacle" (the clearance rule)


class SpeedEnvelope:
    def __init__(self, params: LocalParams, known: KnownLayers):
        self.params = params
        self.known = known

    def clearance(self, pts: np.ndarray, obstacle_pts: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest known obstacle cell or observed return."""
        c = self.known.distance_at(pts, outside=0.0)  # outside the known map: no room
        if len(obstacle_pts):
            lo, hi = pts.min(axis=0) - 2.0, pts.max(axis=0) + 2.0
            near = obstacle_pts[np.all((obstacle_pts >= lo) & (obstacle_pts <= hi), axis=1)]
            if len(near):
                d = np.hypot(pts[:, None, 0] - near[None, :, 0], pts[:, None, 1] - near[None, :, 1]).min(axis=1)
                c = np.minimum(c, d)
        return c

    def limit(self, pts: np.ndarray, s: np.ndarray, obstacle_pts: np.ndarray, scan_xy, tracks,
              state_age_s: float) -> EnvelopeLimit:
        """The envelope's speed limit along a profile (points pts at arc lengths s).

        [decision] The returns of a moving obstacle count through its prediction only: held to a crawl by
        the clearance rule while it evaded one, the vehicle was caught (seed 1016 at 1 m/s)."""
        P = self.params
        a, t_d = P.envelope_brake_mps2, delay_s(P, state_age_s)
        obstacle_pts = obstacle_pts[off_moving_tracks(obstacle_pts, tracks, P)]
        clear = self.clearance(pts, obstacle_pts)
        danger = clear < P.danger_m
        lead = int(np.argmin(danger)) if not danger.all() else len(danger)  # a danger zone the vehicle is in
        free_m, why = float(s[-1]), "path end"
        hit = np.nonzero(danger[lead:])[0]
        if len(hit):
            free_m, why = float(s[lead + hit[0]]), "obstacle"
        deeper = np.nonzero(clear[:lead] < clear[0] - 0.02)[0]  # out of a danger zone, never further in
        if len(deeper):
            free_m, why = float(s[deeper[0]]), "obstacle"
        if scan_xy is not None:
            out = np.nonzero(np.hypot(*(pts - scan_xy).T) > P.sight_m - P.danger_m)[0]
            if len(out) and s[out[0]] < free_m:
                free_m, why = float(s[out[0]]), "observed range"
        k = self._moving_conflict(pts, s, tracks, t_d)
        if k is not None and s[k] < free_m:
            free_m, why = float(s[k]), "moving obstacle"
        v_free = v_stop(free_m - s, a, t_d)
        v_near = np.maximum((clear - P.vehicle_radius_m) / P.near_time_s, 0.0)
        v_near[:lead] = CRAWL_MPS  # leaving the danger zone the vehicle stands in
        v = np.minimum(v_free, v_near)
        if v[0] >= P.cruise_mps - 0.05:
            why = ""
        elif v_near[0] < v_free[0]:
            why = "near obstacle"
        return EnvelopeLimit(v, free_m, why)

    def _moving_conflict(self, pts, s, tracks, t_d: float) -> int | None:
        """The first point a moving obstacle may reach (its radius + danger_m) while the vehicle may be there."""
        P = self.params
        first = None
        for tr in tracks:
            vo = np.asarray(tr.velocity, dtype=float)[:2]
            if math.hypot(*vo) < P.dyn_min_speed_mps:
                continue
            t0 = s / max(P.cruise_mps, 0.1)
            now = np.asarray(tr.position, dtype=float)[:2]
            a = now + t0[:, None] * vo  # where it is when the vehicle
            b = a + t_d * vo  # arrives at the wished speed, and t_d later
            d = _to_segments(pts, a, b - a)
            reach = tr.radius_m + P.danger_m
            hit = np.nonzero(d < reach)[0]
            if len(hit) and (hit[0] == 0 or _to_segments(pts[:1], now[None], P.dyn_horizon_s * vo[None])[0] < reach):
                # it may reach the vehicle where it is, now or within dyn_horizon_s: stopping is no escape, the
                # avoidance is. [decision] Braking for the conflict ahead of a sphere overtaking from behind, the
                # vehicle slowed in its way, and it hit (movers seed 35 at 3 m/s)
                continue
            if len(hit) and (first is None or hit[0] < first):
                first = int(hit[0])
        return first


def _to_segments(pts: np.ndarray, a: np.ndarray, ab: np.ndarray) -> np.ndarray:
    """The distance from each of (N, 2) points to its segment from a to a + ab ((N, 2) each), the segments all as
    long as the first (a mover's constant velocity over a fixed time)."""
    u = np.clip(np.einsum("ij,ij->i", pts - a, ab) / max(float(ab[0] @ ab[0]), 1e-12), 0.0, 1.0)
    return np.hypot(*(pts - a - u[:, None] * ab).T)
