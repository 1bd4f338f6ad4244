"""Dynamic avoidance (Scenario 3): the dynamic repulsive field U_DO (Eq. 18), the target of least U_DO on the
arc of radius d_m ahead (Eq. 19) within the heading constraint c (Eq. 20), and a last-resort evasion.

In a 3-D flight, a mover whose heights the 3-D LiDAR measured may also be passed over or under (`Climb`): each
heading is then judged at the heights that clear the mover's top and underside too, by the same prediction in
3-D (docs/algorithm.md §5.2)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from services.planner_local.local_grid import LocalGrid
from services.planner_local.params import LocalParams
from shared.planning.dynamic_field import field_of, u_do
from shared.types import Track


def _angles_between(a, b: np.ndarray) -> np.ndarray:
    """The signed angle (rad) from the vector a to each row of b."""
    return np.arctan2(a[0] * b[:, 1] - a[1] * b[:, 0], a[0] * b[:, 0] + a[1] * b[:, 1])


@functools.lru_cache(maxsize=8)
def _times(horizon_s: float) -> np.ndarray:
    return np.arange(0.0, horizon_s + 1e-9, 0.1)


Z_LAG_S = 0.3  # the height's response lags the setpoint's this much more than the plane's (1 / MPC_Z_P, eased)
VZ_MIN_MPS = 0.3  # a mover's measured vertical velocity below this is none (the view's change, not its motion)


@dataclass(frozen=True)
class Climb:
    """A 3-D flight's vertical state and limits, and the heights a dodge may go to (over, under the mover)."""

    z_m: float  # the vehicle's height
    vz_mps: float  # and vertical velocity
    heights: tuple[float, ...]  # the heights to try besides the route's, each within the column's free stretch
    climb_mps: float
    sink_mps: float
    accel_mps2: float
    dodging: bool = False  # the last cycles flew such a height: it is tried before the route's at each step

    def profile(self, t: np.ndarray, lag_s: float) -> np.ndarray:
        """(H, T) the vehicle's height at times t flying to each of `heights`: after lag_s, towards it at
        accel_mps2 up to the climb or sink rate, slowing to stop there (as the vertical envelope flies it)."""
        out = np.empty((len(self.heights), len(t)))
        dt = float(t[1] - t[0]) if len(t) > 1 else 0.1
        for k, goal in enumerate(self.heights):
            z, vz = self.z_m, self.vz_mps
            for j, tj in enumerate(t):
                out[k, j] = z
                if tj < lag_s:
                    z += vz * dt
                    continue
                left = goal - z
                rate = self.climb_mps if left > 0 else self.sink_mps
                want = math.copysign(min(rate, math.sqrt(2.0 * self.accel_mps2 * abs(left))), left)
                vz += max(-self.accel_mps2 * dt, min(self.accel_mps2 * dt, want - vz))
                z += vz * dt
        return out


class DynamicAvoidance:
    def __init__(self, params: LocalParams):
        self.params = params
        self._active: set[str] = set()  # ids of the tracks being avoided

    def threat(self, xy, v, tracks) -> tuple[Track | None, float | None]:
        """The most threatening approaching track (U_DO(x_V) > 0, Eq. 18) with U_DO at the vehicle.

        [decision] Avoidance starts when the predicted closest approach comes within the track's radius +
        dyn_react_m, and lasts until U_DO(x_V) <= 0 (the obstacle recedes), as the paper ends it.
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
            if tr.id in self._active or d_cpa <= tr.radius_m + P.dyn_react_m:
                still_active.add(tr.id)
                key = float(np.hypot(*rho))
                if key < best_key:
                    best, best_u, best_key = tr, u, key
        self._active = still_active
        u_here = best_u
        if best is None and tracks:
            u_here = max(float(u_do(xy, tr, v, P.d_DO)[0]) for tr in tracks)
        return best, u_here

    def targets(self, xy, v, track: Track, grid: LocalGrid, forward: np.ndarray,
                climb: Climb | None = None) -> list[tuple[np.ndarray, float | None]]:
        """The arc targets to try, best first, each with the height to fly to (None: the route's).

        [decision] A heading within c that the prediction shows safe; else a safe one beyond c (first the
        forward half plane, then any); only then the least unsafe. In a 3-D flight (`climb`, the mover's heights
        known) each of these steps first tries the route's height, then passing over or under the mover: in a
        corridor too narrow to pass a mover beside, a sphere at 1.5 x the vehicle's speed caught it fleeing back.
        """
        P = self.params
        vertical = climb is not None and len(climb.heights) > 0 and track.z_range_m is not None
        # [decision] in 3-D, judged over twice the horizon: fleeing along the line of a faster mover looked safe
        # for 3 s and was caught after them (the corridor), where passing over it stays clear
        horizon = 2.0 * P.dyn_horizon_s if vertical else P.dyn_horizon_s
        level_unsafe: list = []  # ((target, None), miss) of the step within c, then of the last step
        dodges_unsafe: list = []
        for limit in (P.c_deg, 90.0, None):
            targets, dist = self._arc(xy, v, track, grid, forward, limit, horizon)
            safe, unsafe = self._split(targets, dist.min(axis=1), self.safe_m(track))
            if limit == P.c_deg or limit is None:
                level_unsafe = [((t, None), miss) for t, miss in unsafe]
            level_safe = [(t, None) for t in safe]
            dodging = vertical and climb.dodging
            if level_safe and not dodging:
                return level_safe + [item for item, _ in level_unsafe]
            dodges_safe: list = []
            if vertical and len(targets):
                dodges_safe, dodges_unsafe = self._dodges(xy, v, targets, dist, track, climb, horizon)
            # [decision] a dodge under way goes on before the route's height is tried again: the two took turns
            # cycle by cycle, and the vehicle neither climbed nor fled
            if dodges_safe or level_safe:
                return (dodges_safe or level_safe) + [item for item, _ in level_unsafe]
        # [decision] no heading is safe: the one that misses it most, wherever it points (back the way it came
        # among them). Within c only, a mover that starts across the route close ahead left the vehicle turning
        # along the mover's line (waitstart with a 1.3 s lead)
        pool = sorted(level_unsafe + dodges_unsafe, key=lambda pair: -pair[1]) if dodges_unsafe else level_unsafe
        return [item for item, _ in pool[:6]]

    def arc_targets(self, xy, v, track: Track, grid: LocalGrid, forward: np.ndarray,
                    limit_deg: float | None) -> tuple[list, list]:
        """Eq. 19-20: points of the forward half circle of radius d_m (the whole circle when `limit_deg` is
        None) by increasing U_DO, each turned to within `limit_deg` of the heading, blocked ones left out.

        Returns (safe, unsafe): safe ones in U_DO order, unsafe ones by decreasing predicted miss.
        """
        targets, dist = self._arc(xy, v, track, grid, forward, limit_deg)
        safe, unsafe = self._split(targets, dist.min(axis=1), self.safe_m(track))
        return safe, [t for t, _ in unsafe]

    def safe_m(self, track: Track) -> float:
        """The predicted miss (centre to centre) that makes a heading safe."""
        return track.radius_m + self.params.danger_m + self.params.dyn_margin_m

    @staticmethod
    def _split(targets: np.ndarray, miss: np.ndarray, safe_m: float) -> tuple[list, list]:
        """[decision] the paper's order (least U_DO first) among the headings whose straight flight keeps
        safe_m from the obstacle's constant-velocity prediction; then the others by predicted miss.

        Returns (safe targets, [(target, miss)] unsafe)."""
        safe = list(targets[miss >= safe_m][:6])
        by_miss = np.argsort(-miss, kind="stable")
        unsafe = [(targets[k], float(miss[k])) for k in by_miss if miss[k] < safe_m][:6]
        return safe, unsafe

    def _arc(self, xy, v, track: Track, grid: LocalGrid, forward: np.ndarray,
             limit_deg: float | None, horizon_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The arc's free targets (K, 2) by increasing U_DO (one per whole degree of heading), and the predicted
        horizontal distance (K, T) to the track flying to each (`_distances`)."""
        P = self.params
        base = math.atan2(forward[1], forward[0])
        half = math.pi / 2 if limit_deg is not None else math.pi
        angles = base + np.linspace(-half, half, P.arc_samples)
        pts = xy + P.d_m * np.column_stack([np.cos(angles), np.sin(angles)])
        u = P.K_DO * u_do(pts, track, v, P.d_DO)
        limit = math.radians(limit_deg) if limit_deg is not None else math.inf
        # [decision] the arc at once, in numpy: a Python loop over its 181 points cost ~3 ms per track and call,
        # and a fleet's vehicles at the centre of cross8 each had several tracks (12 vehicles fell behind)
        order = np.argsort(u, kind="stable")
        targets = pts[order]
        alpha = _angles_between(forward, targets - xy)
        turn = np.abs(alpha) > limit  # turned to within the heading constraint
        if turn.any():
            ang = np.copysign(limit, alpha[turn]) - alpha[turn]
            dv = targets[turn] - xy
            c, s = np.cos(ang), np.sin(ang)
            targets[turn] = xy + np.column_stack([c * dv[:, 0] - s * dv[:, 1], s * dv[:, 0] + c * dv[:, 1]])
        keys = np.round(np.degrees(_angles_between(forward, targets - xy)))
        free = ~grid.blocked_at(targets)
        targets, keys = targets[free], keys[free]
        _, first = np.unique(keys, return_index=True)  # one per whole degree of heading, the least U_DO
        targets = targets[np.sort(first)]
        return targets, self._distances(xy, targets, track, v, horizon_s)

    def _dodges(self, xy, v, targets: np.ndarray, dist: np.ndarray, track: Track, climb: Climb,
                horizon_s: float) -> tuple[list, list]:
        """Each heading (K targets, their horizontal distances (K, T)) at each of the dodge's heights, judged in
        3-D: ([(target, z)] safe, by least U_DO in 3-D (Eq. 18 from the mover's centre against the relative
        velocity in 3-D); [((target, z), miss)] unsafe, by decreasing miss).

        [decision] The mover is a vertical cylinder of its radius over its measured heights (widened by the
        channels' spacing at its range, heights.py), which only grows along its vertical velocity (never taken
        as moving away); the vehicle's height follows `Climb.profile`. The surface gap is the horizontal one
        while the heights overlap, else the hypotenuse of the two."""
        P = self.params
        r = track.radius_m
        t = _times(horizon_s)
        zv = climb.profile(t, P.plan_period_s + Z_LAG_S)  # (H, T)
        lo, hi = track.z_range_m
        # [decision] a vertical velocity below VZ_MIN_MPS is taken as none: seen from a vehicle that climbs, the
        # visible part of a level sphere moves up (its underside hidden), and that "rise" made over look unsafe
        vz = track.vz_mps if track.vz_mps is not None and abs(track.vz_mps) >= VZ_MIN_MPS else 0.0
        lo_t, hi_t = lo + min(vz, 0.0) * t, hi + max(vz, 0.0) * t
        gv = np.maximum(np.maximum(lo_t[None, :] - zv, zv - hi_t[None, :]), 0.0)  # (H, T)
        gh = dist - r  # (K, T)
        gap = np.where(gv[:, None, :] > 0.0, np.hypot(np.maximum(gh, 0.0)[None], gv[:, None, :]), gh[None])
        miss = gap.min(axis=2) + r  # (H, K): as the level miss, centre to centre in the plane's terms
        # Eq. 18 in 3-D at each target at each height: from the mover's centre, against the relative velocity
        centre = np.array([*np.asarray(track.position, dtype=float)[:2], 0.5 * (lo + hi)])
        v_rel = np.array([*(np.asarray(track.velocity, dtype=float)[:2] - np.asarray(v, dtype=float)[:2]),
                          vz - climb.vz_mps])
        heights = np.asarray(climb.heights, dtype=float)
        pts = np.column_stack([np.tile(targets, (len(heights), 1)), np.repeat(heights, len(targets))])
        u = P.K_DO * field_of(pts - centre, v_rel, P.d_DO).reshape(len(heights), len(targets))
        safe_m = self.safe_m(track)
        order = np.argsort(u, axis=None, kind="stable")  # (h, k) flattened, least U_DO first
        items = [((targets[k], float(heights[h])), float(miss[h, k])) for h, k in zip(*np.unravel_index(order, u.shape))]
        safe = [item for item, m in items if m >= safe_m]
        unsafe = sorted(((item, m) for item, m in items if m < safe_m), key=lambda pair: -pair[1])
        return safe[:6], unsafe[:6]

    def path_miss(self, path: np.ndarray, speed_mps: float, track: Track) -> float:
        """The predicted miss (centre to centre, less the track's uncertainty) flying `path` on at speed_mps, then
        standing at its end, while the track keeps its velocity, over dyn_horizon_s."""
        P = self.params
        t = _times(P.dyn_horizon_s)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        along = np.minimum(t * max(speed_mps, 0.0), s[-1])
        own = np.column_stack([np.interp(along, s, path[:, 0]), np.interp(along, s, path[:, 1])])
        theirs = np.asarray(track.position, dtype=float)[:2] + t[:, None] * np.asarray(track.velocity, dtype=float)[:2]
        return float(self._less_uncertainty(np.hypot(*(own - theirs).T), track, t).min())

    def _distances(self, xy, targets: np.ndarray, track: Track, v=None, horizon_s: float | None = None) -> np.ndarray:
        """(K, T) the horizontal distance to the track's centre every 0.1 s of the horizon (dyn_horizon_s by
        default) flying to each of (K, 2) targets, less the track's uncertainty then (grown up to dyn_horizon_s).

        [decision] A velocity obstacle over the velocities the vehicle can reach, not the ones it wishes: from
        its velocity v (none given: already at cruise towards the target) it flies on for one planning period,
        then changes to cruise towards the target at envelope_brake_mps2 (braking, then back the other way, takes
        that long). The track's position and velocity uncertainty (its covariance, 1 sigma) come off the miss,
        growing with the time ahead."""
        P = self.params
        xy = np.asarray(xy, dtype=float)
        d = np.asarray(targets, dtype=float).reshape(-1, 2) - xy
        u = d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)[:, None]
        want = P.cruise_mps * u  # (K, 2)
        v0 = want if v is None else np.broadcast_to(np.asarray(v, dtype=float)[:2], want.shape)
        t = _times(P.dyn_horizon_s if horizon_s is None else horizon_s)  # (T,) every 0.1 s: the closest approach
        # within ~1 cm at 3 m/s relative
        dv = want - v0
        span = np.hypot(dv[:, 0], dv[:, 1]) / P.envelope_brake_mps2  # how long the change takes
        tau = np.maximum(t[None, :] - P.plan_period_s, 0.0)  # (K, T) after flying on for a period
        ramp = np.minimum(tau, span[:, None])
        # the change at constant acceleration during the ramp, then held: its integral over time
        gain = tau - ramp + ramp * ramp / (2.0 * np.maximum(span[:, None], 1e-9))
        r0 = xy - np.asarray(track.position, dtype=float)[:2]
        w = v0 - np.asarray(track.velocity, dtype=float)[:2]  # relative velocity before the change
        rx = r0[0] + w[:, 0:1] * t + dv[:, 0:1] * gain
        ry = r0[1] + w[:, 1:2] * t + dv[:, 1:2] * gain
        return self._less_uncertainty(np.sqrt(rx * rx + ry * ry), track, t)

    def _less_uncertainty(self, dist: np.ndarray, track: Track, t: np.ndarray) -> np.ndarray:
        """Distances to a track's predicted centre at times t ahead, less its 1-sigma position uncertainty and its
        velocity's, grown with the time ahead up to dyn_horizon_s."""
        sigma = track.std()
        if sigma is None:
            return dist
        return dist - (sigma[0] + sigma[1] * np.minimum(t, self.params.dyn_horizon_s))

    def evasion(self, xy, v, track: Track, grid: LocalGrid, forward: np.ndarray):
        """Last resort: straight towards the free point of least U_DO on the whole circle, stopping short of any
        danger cell (never HOLD in a moving obstacle's way). (target, path) or None."""
        P = self.params
        safe, unsafe = self.arc_targets(xy, v, track, grid, forward, None)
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
                return target, path[:stop]
        return None
