"""The AGPF local planner (docs/algorithm.md §3, paper section 3.2) as a short sequencer over its concerns.

A pure, clock-free state machine: `step(inputs) -> LocalPlan`. Time arrives in the inputs (`t_s`, sim
seconds); the same inputs in the same order give the same plans, in a process, in the simulator and in replay.

Each cycle: local grid from the latest scan and the remembered returns (Eq. 16-17, memory.py) -> the first of
- AVOID_DYNAMIC (Scenario 3, dynamic_avoidance.py): an approaching track; target of least U_DO on the arc of
  radius d_m (Eq. 18-20), local A*, AGPF rollout; a straight evasion as the last resort;
- AVOID_STATIC (Scenario 2, static_avoidance.py): unknown obstacles on the global path ahead; the target
  behind them (Fig. 12 Cases 1-3, latched), local A*, AGPF rollout; HOLD when there is no way;
- RETURN (Fig. 18, tracking.py): no global waypoint within d_G; a target back on the path, local A*, rollout;
- FOLLOW_GLOBAL (Scenario 0/1): the AGPF rollout attracted to the global waypoints within d_G, repelled
  (perpendicular part, Eq. 13) by the returns; round by A* when the rollout runs into something;
with HOLD (hold.py) on stale input and GOAL_REACHED at the goal. Every rollout adds the velocity-aligned
force K_V v/|v| (Eq. 21) and is local_path_length long at step delta (paths.py); the plan's speed profile
and setpoints are plan.py's. The mode is set in one place: `_finish`, from the cycle's Decision.

The APF local baseline (`APFLocalPlanner`) has the same step(): goal attraction K_G plus the full repulsion of
every return (Table 1), no global path following.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from services.planner_local.dynamic_avoidance import Climb, DynamicAvoidance, u_do
from services.planner_local.envelope import CRAWL_MPS, SpeedEnvelope, delay_s, speed_scaled, v_stop
from services.planner_local.hold import NO_WAY_BACK, NO_WAY_PAST, PATH_BLOCKED, Hold
from services.planner_local.local_grid import FenceLayers, KnownLayers, LocalGrid, build_local_grid
from services.planner_local.memory import ObstacleMemory, off_moving_tracks
from services.planner_local.observed import ObservedMap
from services.planner_local.params import MODES, PLANNERS, Case, LocalParams, Mode, Scenario
from services.planner_local.paths import PathMaker
from services.planner_local.plan import Decision, LocalPlan, PlannerInputs, path_profile
from services.planner_local.static_avoidance import StaticAvoidance
from services.planner_local.tracking import GlobalPathTracker
from services.planner_local.vertical import SLICE_M, HeightProfile, Vertical
from shared.errors import ParameterError
from shared.planning.fields import cloud_from_points
from shared.planning.grid import Grid
from shared.planning.rollout import APF, rollout
from shared.types import Scan, scan_points
from shared.world.model import FLIGHT_BAND_M

# what callers import from here (the types of a cycle and the planners)
__all__ = ["MODES", "PLANNERS", "APFLocalPlanner", "Case", "LocalParams", "LocalPlan", "LocalPlanner", "Mode",
           "PlannerInputs", "Scan", "Scenario", "local_planner", "u_do"]

TURN_ONTO_M = 1.0  # a new path is flyable from a speed at which turning onto it swings the vehicle this wide at most
STILL_LOOK_MPS = 0.2  # slower than this, the LiDAR sees nothing new below the vehicle (_sink_seen)
DODGE_MIN_M = 0.2  # a height that passes over or under a mover is tried when it is at least this far from the vehicle's


class _LocalPlannerBase:
    """What both local planners share: the global path, the stale-input HOLD, GOAL_REACHED, the plan's profile."""

    def __init__(self, known_grid: Grid, bounds_min, bounds_max, altitude_m: float,
                 params: LocalParams | None = None):
        self.requested = (params or LocalParams()).validate()
        self.params = speed_scaled(self.requested)  # cruise_mps within the envelope, margins at that speed
        self.known = KnownLayers.build(known_grid, self.params.danger_m)
        self.envelope = SpeedEnvelope(self.params, self.known)
        self._obstacles = np.zeros((0, 2))  # this cycle's returns and remembered ones (the envelope's map)
        self._measured: PlannerInputs | None = None  # this cycle's inputs as measured (before _from_reference)
        self.bounds_min = np.asarray(bounds_min, dtype=float)
        self.bounds_max = np.asarray(bounds_max, dtype=float)
        self.altitude_m = float(altitude_m)
        self.path = GlobalPathTracker(self.params)
        self.hold = Hold(self.params)
        self.mode = Mode.HOLD
        self.last_plan: LocalPlan | None = None
        self.last_grid: LocalGrid | None = None
        self.vertical: Vertical | None = None  # 3-D flight's helpers (the node sets them: it has the world)
        self.profile: HeightProfile | None = None  # the 3-D global path's heights (None: the plane's altitude)
        self._z_ref = self.altitude_m  # this cycle's setpoint height (3-D flight)
        self._slice = None  # the known layers' key (3-D flight: those of the heights flown)
        self._span = (altitude_m, altitude_m)  # the heights the body spans (3-D flight: vehicle to setpoint)
        self._unseen_still_s = 0.0  # how long the vehicle has stood still, kept from sinking into unseen space
        self._kept_z: float | None = None  # the height it is kept at above its target so (the last cycle's)
        self._dodge_z: float | None = None  # the height a dodge of a mover flies to (the last cycle's; None: none)
        self._dodge: tuple | None = None  # (track, t, height) of the dodge under way, until the mover has passed
        self._threat = None  # the track this cycle's Scenario 3 avoids (None: none)
        self.fence: FenceLayers | None = None  # the autopilot's geofence, a boundary like the world's bounds

    @property
    def global_wps(self) -> np.ndarray | None:
        return self.path.wps

    def set_global_path(self, path_xy: np.ndarray) -> None:
        """Adopt a global path (its last point is the goal); resampled to waypoints every global_spacing_m. A 3-D
        path (N, 3) is flown in the plane at the heights it gives (vertical.py)."""
        path = np.asarray(path_xy, dtype=float)
        self.path.set_path(path)
        self.profile = HeightProfile(self.path.s, path, self.params.global_spacing_m) \
            if path.shape[1] == 3 and self.vertical is not None else None
        self.mode = Mode.FOLLOW_GLOBAL

    def _fly_height(self, inputs: PlannerInputs) -> None:
        """3-D flight: the setpoint's height now (the last plan's, within z_tol_m of the vehicle), and the known
        layers of the heights the body spans between the vehicle and it."""
        P = self.params
        z = float(inputs.position[2])
        last = self._continued(inputs.t_s)
        ref = last.height_at(inputs.t_s)[0] if last is not None else z
        self._z_ref = min(max(ref, z - P.z_tol_m), z + P.z_tol_m)
        self._span = (min(z, self._z_ref), max(z, self._z_ref))
        key, layers = self.vertical.slices.layers(*self._span)
        if key != self._slice:
            self._slice = key
            self._use_layers(layers)

    def layers_ahead(self, vz: float) -> None:
        """Build the known layers the next cycles will ask for as the vehicle climbs (vz > 0) or sinks, the band's
        next slice up or down, so that a cycle seldom builds its own (called after the cycle's plan is out)."""
        if self._slice is None or abs(vz) < 0.05:
            return
        lo, hi = self._span
        step = SLICE_M if vz > 0 else -SLICE_M
        self.vertical.slices.build(lo + step, hi + step)
        self.vertical.slices.build(*((lo, hi + step) if vz > 0 else (lo + step, hi)))

    def _use_layers(self, layers: KnownLayers) -> None:
        """Plan on the known map's layers of another height band."""
        self.known = layers
        self.envelope.known = layers

    def _height_target(self, inputs: PlannerInputs, d: Decision) -> float | None:
        """3-D flight: the height to climb or sink to (the path's z_lead_m ahead; a HOLD's: where it is),
        within the free stretch of the vehicle's column (None: the plane's altitude)."""
        if self.profile is None:
            return None
        if d.mode == Mode.HOLD:
            self._dodge_z = None
            return self._z_ref
        xy = np.asarray(inputs.position, dtype=float)[:2]
        z_dodge = d.z_target if d.z_target is not None else self._dodge_held(inputs, xy)
        # [decision] after a dodge, until the vehicle is back within the band of its route's height, what the
        # route passes over or under is judged at the vehicle's height too: sinking back from 5 m, a vehicle flew
        # into an overhang the route passes under (heights suite, seed 47)
        returning = self._dodge_z is not None and \
            abs(float(inputs.position[2]) - self.profile.ahead(self.path.progress, 0.0)) > FLIGHT_BAND_M
        self._dodge_z = z_dodge if z_dodge is not None else (float(inputs.position[2]) if returning else None)
        if z_dodge is not None:  # over or under a mover (dynamic_avoidance.Climb), within the column
            self._kept_z = None
            return self.vertical.column.clamp(xy, self._z_ref, z_dodge)
        want = self.profile.goal_z if d.mode == Mode.GOAL_REACHED else \
            self.profile.ahead(self.path.progress, self.params.z_lead_m)
        return self._sink_seen(inputs, xy, self.vertical.column.clamp(xy, self._z_ref, want))

    def _sink_seen(self, inputs: PlannerInputs, xy: np.ndarray, z_target: float) -> float:
        """[decision] A height target below the vehicle, raised to what it may sink to through voxels a ray has
        reached (Column.seen_down_to): a 3-D LiDAR does not see below its lowest beam (-15 deg for a VLP-16), and
        a path that comes down at 45 deg off a hill sank onto a canopy no ray had hit (terrain suite, seed 67). It
        flies on at its height while the space below comes into view. Standing still, nothing more comes into
        view: after unseen_wait_s so, it sinks as before (blind below the lowest beam).

        The ground's returns clear the space above it (shared.voxels: ground_m), so over open ground the vehicle
        sinks as the slope ahead comes into view; unseen_wait_s = 0 sinks blind (docs/algorithm.md §5.2)."""
        P = self.params
        self._kept_z = None
        if P.unseen_wait_s <= 0.0:
            return z_target
        z_from = min(float(inputs.position[2]), self._z_ref)
        seen = self.vertical.column.seen_down_to(xy, z_from, z_target) if z_target < z_from else z_target
        if seen <= z_target + 1e-6:
            self._unseen_still_s = 0.0
            return z_target
        if math.hypot(*np.asarray(inputs.velocity, dtype=float)[:2]) < STILL_LOOK_MPS:
            self._unseen_still_s += P.plan_period_s
        if self._unseen_still_s >= P.unseen_wait_s:
            return z_target
        self._kept_z = seen
        return seen

    def step(self, inputs: PlannerInputs) -> LocalPlan:
        P = self.params
        self._measured = inputs
        if self.path.wps is None:
            return self._finish(inputs, self.hold.decide(inputs, "no global path", self.last_plan))
        if self.profile is not None:
            self._fly_height(inputs)
        scan = inputs.scan
        if scan is None or inputs.t_s - scan.stamp_s > P.stale_s or inputs.t_s - inputs.state_stamp_s > P.stale_s:
            why = "stale scan" if scan is None or inputs.t_s - scan.stamp_s > P.stale_s else "stale vehicle state"
            # [decision] from the reference, as every other cycle: braking from the measured state restarted the
            # setpoints at the lagging vehicle each cycle, with no lead for the position loop (1 m/s^2, not 2;
            # a killed sensor_sim: 0.96 m past the last scan at 1 m/s, 0.80-0.84 m from the reference)
            measured, inputs = inputs, self._from_reference(inputs)
            return self._finish(inputs, self.hold.decide(inputs, why, self.last_plan, measured))
        xy = np.asarray(inputs.position, dtype=float)[:2]
        self.path.advance(xy)
        if self.mode == Mode.GOAL_REACHED or self.path.at_goal(xy):
            return self._finish(inputs, Decision(Mode.GOAL_REACHED, self.path.goal[None, :], reason="at the goal"))
        hits = scan_points(scan.ranges, scan.angles_rad, scan.position, scan.yaw_rad)
        inputs = self._from_reference(inputs)
        decision, u_here = self._decide(inputs, np.asarray(inputs.position, dtype=float)[:2], hits)
        return self._finish(inputs, decision, u_here)

    def _from_reference(self, inputs: PlannerInputs) -> PlannerInputs:
        """The cycle plans from where the last plan's setpoint is now (its velocity, and its position, at most
        reference_tol_m from the vehicle's).

        [decision] Planned from the measured state, each new path started along the vehicle's velocity (Eq. 21)
        and put the turn round an obstacle a little farther ahead: at 3 m/s the vehicle never turned, and flew
        on into the obstacle. From the reference the turn stays where it is, and the position loop brings the
        vehicle round it (as trajectory planners replan from their reference).
        """
        P = self.params
        last = self._continued(inputs.t_s)
        if last is None:
            return inputs
        sp = last.setpoint_at(inputs.t_s)
        offset = np.asarray(sp.position[:2], dtype=float) - np.asarray(inputs.position[:2], dtype=float)
        gap = math.hypot(*offset)
        if gap > P.reference_tol_m:  # no further than reference_tol_m from the vehicle (no jump at the limit)
            offset *= P.reference_tol_m / gap
        position = np.array([inputs.position[0] + offset[0], inputs.position[1] + offset[1], inputs.position[2]])
        velocity = np.array([sp.velocity[0], sp.velocity[1], inputs.velocity[2]])
        return dataclasses.replace(inputs, position=position, velocity=velocity)

    def _decide(self, inputs: PlannerInputs, xy: np.ndarray, hits: np.ndarray) -> tuple[Decision, float | None]:
        raise NotImplementedError

    def _grid(self, xy, points: np.ndarray, envelope_points: np.ndarray | None = None) -> LocalGrid:
        """The local grid of `points`; the envelope bounds the speed by `envelope_points` (default: the same)."""
        P = self.params
        self._obstacles = points if envelope_points is None else envelope_points
        self.last_grid = build_local_grid(self.known, xy, points, P.map_size_m, P.lidar_range_m, P.inflate_m,
                                          P.danger_m, self.bounds_min, self.bounds_max, self.fence)
        return self.last_grid

    def _finish(self, inputs: PlannerInputs, d: Decision, u_here: float | None = None) -> LocalPlan:
        """The cycle's plan from its decision, with the speed profile within the safety envelope; the one place
        the mode is set."""
        P = self.params
        if d.mode != Mode.HOLD:
            self.hold.release()
        if d.mode in (Mode.HOLD, Mode.GOAL_REACHED):
            u_here = None
        limits: list = []  # the envelope's verdict on the path flown
        speed = self._start_speed(inputs, d)
        path = np.asarray(d.path, dtype=float)
        profile = self._profile(path, d, speed, inputs, limits)
        last = self._flying()
        sent = np.asarray(inputs.velocity, dtype=float)[:2]  # the reference's: the last plan's setpoint velocity
        start = self._start_limit(profile, sent)
        if limits and last is not None and start < speed - P.envelope_brake_mps2 * P.plan_period_s:
            # [decision] a new path the vehicle cannot take at its speed (it asks for a harder slowdown than the
            # envelope's braking, as a turn planned just ahead does, or it sets off at an angle to where the vehicle
            # flies): the rest of the last path, which was feasible, while it is the less abrupt of the two. At
            # 2-3 m/s the vehicle overshot such turns.
            xy = np.asarray(inputs.position, dtype=float)[:2]
            k = int(np.argmin(np.hypot(*(last.local_path - xy).T)))
            rest = np.vstack([xy, last.local_path[k + 1:]])
            kept_limits: list = []
            kept = self._profile(rest, d, speed, inputs, kept_limits)
            # [decision] never the last path into a mover's way: kept while it braked for the conflict, the
            # vehicle slowed in front of a head-on sphere, and it hit (movers seed 7 at 3 m/s)
            threat = self._threat if d.mode == Mode.AVOID_DYNAMIC else None
            if kept and self._start_limit(kept, sent) > start + 1e-6 and \
                    (threat is None or self.dynamic.path_miss(rest, speed, threat) >= self.dynamic.safe_m(threat)):
                d = Decision(Mode(last.mode), rest, Scenario(last.scenario), Case(last.case), last.local_target,
                             last.local_astar, "kept: the new path turns tighter than the vehicle can at its speed",
                             z_target=d.z_target)
                path, profile, limits = rest, kept, kept_limits
        self.mode = d.mode
        z_target = self._height_target(inputs, d)
        climb, sink = self._vertical_rates(z_target)
        self.last_plan = LocalPlan(
            t_s=float(inputs.t_s), mode=str(d.mode), scenario=int(d.scenario), case=int(d.case),
            local_target=None if d.target is None else np.asarray(d.target, dtype=float),
            local_astar=np.asarray(d.astar, dtype=float), local_path=path,
            altitude_m=self.altitude_m if self.profile is None else self._z_ref,
            u_do=u_here, reason=d.reason, stop_at_end=d.stop_at_end,
            speed_limit_mps=float(min(limits[0].v[0], P.cruise_mps)) if limits else None,
            limited_by=limits[0].limited_by if limits else "", z_target_m=z_target,
            climb_mps=climb, sink_mps=sink, closing_per_s=P.closing_per_s, closing_mps2=P.closing_mps2,
            _profile=profile)
        return self.last_plan

    def _start_limit(self, profile: tuple, v: np.ndarray) -> float:
        """The speed a profile lets the vehicle keep at its start: its first speed limit, and at most the speed
        from which the vehicle, sent at v (the cycle's reference velocity, _from_reference: the last plan's
        setpoint velocity, not the measured one), turns onto the path's first tangent swinging at
        most TURN_ONTO_M wide of it at lateral_acc_mps2. A turn of theta on the radius v^2 / a_lat swings
        (1 - cos theta) of the radius wide: v <= sqrt(a_lat TURN_ONTO_M / (1 - cos theta)), 1.22 m/s for a right
        angle, 0.87 m/s to turn back (so never at 1 m/s, where the rule asks for more than 0.2 m/s less).

        [decision] The profile knows the path's own turns, not the one onto it: a new path setting off at 100 deg
        to the vehicle's way looked as flyable as the last one (movers seed 26 at 3 m/s flew on, into a cylinder,
        while the plans switched between its two sides)."""
        if not profile:
            return 0.0
        speed = float(np.hypot(*v))
        limit = float(profile[4][0])
        if speed < CRAWL_MPS:
            return limit
        tangent = profile[2][0]
        theta = math.acos(max(-1.0, min(1.0, float(v @ tangent) / speed)))
        return min(limit, math.sqrt(self.params.lateral_acc_mps2 * TURN_ONTO_M / max(1.0 - math.cos(theta), 1e-9)))

    def _vertical_rates(self, z_target: float | None) -> tuple[float, float]:
        """The climb and sink rates of a plan: the vertical envelope, as the horizontal one (envelope.py): at most
        what stops at the height target (itself within the free stretch of the column) after the loop's delay,
        braking at z_brake_mps2."""
        P = self.params
        if z_target is None:
            return P.climb_mps, P.sink_mps
        stop = float(v_stop(abs(z_target - self._z_ref), P.z_brake_mps2, delay_s(P)))
        return min(P.climb_mps, stop), min(P.sink_mps, stop)

    def _dodge_held(self, inputs: PlannerInputs, xy: np.ndarray) -> float | None:
        """The height of the dodge under way while its mover has not passed: its last track, predicted on at its
        velocity, still comes (closing, within R_L) or is within radius + danger_m + dyn_margin_m across, or that track's own position
        (where it stopped, or left the band) is, or the vehicle flies towards it within twice that; None once it
        has (or twice dyn_horizon_s after it was last seen).

        [decision] Above a sphere, the vehicle's band no longer holds it: its track ended there, the cycle
        planned on the route's height again, and the vehicle sank back onto it (0.36 m in the corridor). A mover
        that stops is static (no threat), predicted on it was gone, and the vehicle sank onto it (corridors suite,
        seed 2: a stopped mover's points were kept out of the voxel map while it moved, and from above the
        vehicle no longer saw it)."""
        if self._dodge is None:
            return None
        P = self.params
        track, t0, z = self._dodge
        age = inputs.t_s - t0
        position, velocity = np.asarray(track.position, dtype=float)[:2], np.asarray(track.velocity, dtype=float)[:2]
        v_own = np.asarray(inputs.velocity, dtype=float)[:2]
        rho = xy - (position + age * velocity)
        v_rel = velocity - v_own
        reach = track.radius_m + P.danger_m + P.dyn_margin_m
        near = math.hypot(*rho) < reach or math.hypot(*(xy - position)) < reach
        towards = math.hypot(*(xy - position)) < 2.0 * reach and float((position - xy) @ v_own) > 0.0  # to where it
        # was last seen
        # still coming: closing, within the LiDAR's range (a dropper 7 m off kept a vehicle 3 m above its route)
        coming = float(rho @ v_rel) > 0.0 and math.hypot(*rho) < P.lidar_range_m
        if age > 2.0 * P.dyn_horizon_s or not (near or towards or coming):
            self._dodge = None
            return None
        return z

    def _climb(self, inputs: PlannerInputs, xy: np.ndarray, track) -> Climb | None:
        """3-D flight: the heights that pass over and under a mover whose heights the 3-D LiDAR measured (its top
        and underside, each danger_m + dyn_margin_m beyond), within the free stretch of the vehicle's column,
        sinking only through space seen (`unseen_wait_s`); None when there is no such height."""
        P = self.params
        if self.profile is None or not P.dodge_vertical or track.z_range_m is None:
            return None
        lo, hi = track.z_range_m
        z, need, column = float(inputs.position[2]), P.danger_m + P.dyn_margin_m, self.vertical.column
        heights = []
        # [decision] a dodge under way keeps its side: one that turned from over to under half-way up sank back
        # through the mover's heights into it (corridors suite, seed 0)
        side = None if self._dodge is None else self._dodge[2] > 0.5 * (lo + hi)
        up = column.clamp(xy, self._z_ref, hi + need)
        if up > z + DODGE_MIN_M and side in (None, True):
            heights.append(up)
        down = column.clamp(xy, self._z_ref, lo - need)
        if P.unseen_wait_s > 0.0 and down < z:
            down = column.seen_down_to(xy, min(z, self._z_ref), down)
        if down < z - DODGE_MIN_M and side in (None, False):
            heights.append(down)
        if not heights:
            return None
        return Climb(z, float(inputs.velocity[2]), tuple(heights), P.climb_mps, P.sink_mps, P.z_brake_mps2,
                     dodging=self._dodge is not None)

    def _start_speed(self, inputs: PlannerInputs, d: Decision) -> float:
        """The speed a new plan starts from: what the last plan commands now.

        [decision] Not the measured one: the vehicle lags its setpoint, and each plan restarting from the lagging
        speed never got it going. A HOLD brakes from its inputs' speed (the reference's while a plan
        continues, else the measured one, as a plan after a gap), or from the start speed its decision names.
        """
        if d.start_speed_mps is not None:
            return float(d.start_speed_mps)
        last = self._continued(inputs.t_s)
        if last is not None and d.mode != Mode.HOLD:
            return float(np.hypot(*last.setpoint_at(inputs.t_s).velocity[:2]))
        return float(np.hypot(*np.asarray(inputs.velocity, dtype=float)[:2]))

    def _flying(self) -> LocalPlan | None:
        """The last plan when it flies a path (not a HOLD, not at the goal)."""
        last = self.last_plan
        if last is None or last.mode in (Mode.HOLD, Mode.GOAL_REACHED) or len(last.local_path) < 2:
            return None
        return last

    def _continued(self, t_s: float) -> LocalPlan | None:
        """The last plan when this cycle continues it: flying or holding, made at most 2.5 planning periods ago.

        [decision] A HOLD too: a cycle after it (a new global path, the way free again) planned from the measured
        position, and the setpoint jumped back to the vehicle by its lag (0.19 m when gate's route was replanned
        while the vehicle braked)."""
        last = self.last_plan
        if last is None or last.mode == Mode.GOAL_REACHED or not len(last.local_path):
            return None
        return last if t_s - last.t_s <= 2.5 * self.params.plan_period_s else None

    def _profile(self, path: np.ndarray, d: Decision, speed: float, inputs: PlannerInputs, limits: list) -> tuple:
        """plan.path_profile of `path`, within the envelope (its verdict appended to `limits`) unless a HOLD (it
        brakes along a path found free) or at the goal."""
        P = self.params
        if len(path) < 2:
            return ()

        def envelope(pts, s):
            limits.append(self.envelope.limit(pts, s, self._obstacles, np.asarray(inputs.scan.position)[:2],
                                              inputs.tracks, inputs.t_s - inputs.state_stamp_s))
            return limits[-1]

        bounded = d.mode not in (Mode.HOLD, Mode.GOAL_REACHED) and inputs.scan is not None
        cruise = max(P.cruise_mps, speed) if d.mode == Mode.HOLD else P.cruise_mps  # a HOLD brakes from the speed
        return path_profile(path, cruise, d.brake_mps2 or P.brake_mps2, self.path.goal, d.stop_at_end,
                            P.lateral_acc_mps2, turn_brake_mps2=P.envelope_brake_mps2, v0_mps=speed,
                            accel_mps2=P.accel_mps2, envelope=envelope if bounded else None)


class LocalPlanner(_LocalPlannerBase):
    """AGPF local planning over a known map and a global path."""

    def __init__(self, known_grid: Grid, bounds_min, bounds_max, altitude_m: float,
                 params: LocalParams | None = None):
        super().__init__(known_grid, bounds_min, bounds_max, altitude_m, params)
        self.memory = ObstacleMemory(self.known, self.params)
        self.observed = ObservedMap(self.known.grid, self.params.observed_confirm_scans)
        self.static = StaticAvoidance(self.params, self.path)
        self.dynamic = DynamicAvoidance(self.params)
        self.paths = PathMaker(self.params)

    def _use_layers(self, layers: KnownLayers) -> None:
        super()._use_layers(layers)
        self.memory.known = layers  # what it remembers stays: a beam through a cell at the new height forgets it

    def _decide(self, inputs, xy, hits):
        P = self.params
        v = np.asarray(inputs.velocity, dtype=float)
        all_hits = hits
        if self.profile is not None:  # 3-D flight: what the path passes over or under is no obstacle of the plan
            passed = self.vertical.passed(self.path, self.profile, hits, P.danger_m + FLIGHT_BAND_M - P.vehicle_radius_m,
                                          P.map_size_m / 2, self._kept_z,
                                          None if self._dodge_z is None else (float(inputs.position[2]), self._dodge_z))
            hits = hits[~passed]
            static_hits = None if inputs.static_hits is None else inputs.static_hits[~passed]
            inputs = dataclasses.replace(inputs, static_hits=static_hits)
        unknown = self.memory.unknown_mask(hits)
        still = unknown & off_moving_tracks(hits, inputs.tracks, P)  # unknown, and no moving track's
        keep = still if inputs.static_hits is None else still & inputs.static_hits  # nor in free space
        remembered = self.memory.remember(inputs.t_s, xy, hits[keep], inputs.free_space)
        self.observed.update(inputs.t_s, hits[keep], inputs.free_space, np.asarray(inputs.scan.position)[:2],
                             P.lidar_range_m)
        grid = self._grid(xy, np.vstack([hits, remembered]), np.vstack([all_hits, remembered]))
        unknown_pts = np.vstack([hits[unknown], remembered])
        cloud = cloud_from_points(np.vstack([hits, remembered]) if P.repel_known else unknown_pts, P.l_O, P.d_O)
        v_dir = v[:2] / math.hypot(*v[:2]) if math.hypot(*v[:2]) > 0.1 else np.zeros(2)

        def via_astar(target, mode: Mode, scenario: Scenario, case: Case = Case.NONE) -> Decision | None:
            made = self.paths.via_astar(xy, grid, cloud, v_dir, target, self.path.goal)
            if made is None:
                return None
            wps, path, why = made
            return Decision(mode, path, scenario, case, np.asarray(target, dtype=float), wps, why)

        # Scenario 3: a dynamic obstacle approaching (Eq. 18), judged by the vehicle's measured motion (the
        # reference's velocity turns with each new plan: the threat came and went cycle by cycle)
        measured = self._measured or inputs
        v_meas = np.asarray(measured.velocity, dtype=float)
        if self._dodge is not None:  # the dodge's mover as last seen (its id among the tracks)
            seen = next((tr for tr in inputs.tracks if tr.id == self._dodge[0].id), None)
            if seen is not None:
                self._dodge = (seen, inputs.t_s, self._dodge[2])
        threat, u_here = self.dynamic.threat(xy, v_meas, inputs.tracks)
        self._threat = threat
        if threat is not None:
            forward = self.path.forward(xy, v_meas)
            climb = self._climb(inputs, xy, threat)
            for target, z in self.dynamic.targets(xy, v_meas, threat, grid, forward, climb):
                d = via_astar(target, Mode.AVOID_DYNAMIC, Scenario.DYNAMIC)
                if d is not None and z is not None:  # 3-D flight: over or under the mover
                    way = "over" if z > float(inputs.position[2]) else "under"
                    d = dataclasses.replace(d, z_target=z, reason=f"{way} the moving obstacle; {d.reason}")
                    self._dodge = (threat, inputs.t_s, z)
                if d is not None:
                    return d, u_here
            evasion = self.dynamic.evasion(xy, v_meas, threat, grid, forward)
            if evasion is not None:
                target, path = evasion
                return Decision(Mode.AVOID_DYNAMIC, path, Scenario.DYNAMIC, target=target, reason="evade"), u_here

        # Scenario 2: unknown static obstacle(s) on the global path ahead (a moving one is Scenario 3's, or
        # receding: the rollout and the envelope keep clear of it without a detour latched behind it)
        blocking = self.static.blocking(xy, grid, np.vstack([hits[still], remembered]))
        if blocking:
            target, case = self.static.target(xy, grid, blocking)
            kept = self._keep_avoidance(xy, grid, target, cloud, v_dir)
            if kept is not None:
                return kept, u_here
            d = via_astar(target, Mode.AVOID_STATIC, Scenario.ON_PATH, case) if target is not None else None
            return d or self.hold.decide(inputs, NO_WAY_PAST, self.last_plan), u_here

        near = len(unknown_pts) and np.min(np.hypot(*(unknown_pts - xy).T)) <= P.d_O + P.inflate_m
        scenario = Scenario.NEAR if near else Scenario.CLEAR
        # Fig. 18: back to the global path when no global waypoint lies within d_G
        if self.path.off_path(xy):
            target = self.path.return_target(xy, grid)
            d = via_astar(target, Mode.RETURN, scenario) if target is not None else None
            return d or self.hold.decide(inputs, NO_WAY_BACK, self.last_plan), u_here
        # Scenario 1 / plain following: attraction to the global waypoints within d_G
        path, why = self.paths.rollout(xy, self.path.attracting(), cloud, grid, v_dir, P.d_G, self.path.goal)
        if why == "collision" or len(path) < 2:
            # the global path runs into something the rollout cannot pass: go round it with A*
            target = self.path.return_target(xy, grid, min_ahead_m=P.map_size_m / 4)
            d = via_astar(target, Mode.AVOID_STATIC, Scenario.ON_PATH, Case.BEHIND) if target is not None else None
            return d or self.hold.decide(inputs, PATH_BLOCKED, self.last_plan), u_here
        return Decision(Mode.FOLLOW_GLOBAL, path, scenario, reason=why), u_here

    def set_global_path(self, path_xy: np.ndarray) -> None:
        super().set_global_path(path_xy)
        self.static.reset()  # its latch indexes the old path's waypoints

    def _keep_avoidance(self, xy, grid: LocalGrid, target, cloud, v_dir) -> Decision | None:
        """The rollout along the last AVOID_STATIC plan's A* waypoints, while they stay free and lead to the same
        target (A* runs again when they do not).

        [decision] Round an obstacle met head-on both sides are equally short: A* took one, then the other,
        cycle after cycle, and at 3 m/s the vehicle flew the average of the two, into the obstacle.
        """
        P = self.params
        last = self.last_plan
        if last is None or last.mode != Mode.AVOID_STATIC or target is None or last.local_target is None \
                or np.hypot(*(last.local_target - target)) > 1e-6 or len(last.local_astar) < 2:
            return None
        wps = last.local_astar
        k = int(np.argmin(np.hypot(*(wps - xy).T)))
        wps = np.vstack([xy, wps[k + 1:]]) if k + 1 < len(wps) else np.vstack([xy, wps[-1]])
        ahead = wps[np.hypot(*(wps - xy).T) > P.inflate_m + grid.cell_m]  # the vehicle may stand in a zone
        if len(ahead) == 0 or grid.blocked_at(ahead).any():
            return None
        path, why = self.paths.rollout(xy, wps, cloud, grid, v_dir, P.d_A, self.path.goal)
        if why == "collision" or len(path) < 2:
            return None
        return Decision(Mode.AVOID_STATIC, path, Scenario.ON_PATH, Case(last.case), last.local_target.copy(),
                        wps, why)


class APFLocalPlanner(_LocalPlannerBase):
    """The APF local baseline: goal attraction K_G plus the full repulsion of every return (Table 1)."""

    def __init__(self, known_grid: Grid, bounds_min, bounds_max, altitude_m: float,
                 params: LocalParams | None = None):
        super().__init__(known_grid, bounds_min, bounds_max, altitude_m, params)
        self._rp = self.params.rollout_params()

    def _use_layers(self, layers: KnownLayers) -> None:
        super()._use_layers(layers)
        self.memory.known = layers  # what it remembers stays: a beam through a cell at the new height forgets it

    def _decide(self, inputs, xy, hits):
        P = self.params
        grid = self._grid(xy, hits)
        cloud = cloud_from_points(hits, P.l_O, P.d_O)
        steps = int(round(P.local_path_length_m / P.delta_m))
        path, why = rollout(APF, xy, self.path.goal, None, cloud, grid.danger, grid.origin, grid.cell_m, self._rp,
                            steps)
        if why == "collision":
            path = path[:-1]
        if len(path) < 2:
            return self.hold.decide(inputs, f"apf: {why}", self.last_plan), None
        return Decision(Mode.FOLLOW_GLOBAL, path, reason=why), None


def local_planner(kind: str, known_grid: Grid, bounds_min, bounds_max, altitude_m: float,
                  params: LocalParams | None = None) -> _LocalPlannerBase:
    """The local planner named `kind` ("agpf" or "apf"), each with the same step()."""
    if kind == "agpf":
        return LocalPlanner(known_grid, bounds_min, bounds_max, altitude_m, params)
    if kind == "apf":
        return APFLocalPlanner(known_grid, bounds_min, bounds_max, altitude_m, params)
    raise ParameterError("planner", f"must be one of {PLANNERS}, got {kind!r}")
