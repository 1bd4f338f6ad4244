"""The local planners' coefficients (Table 4 for AGPF, Table 1 for the APF baseline) and the decisions' names."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum

from shared.errors import ParameterError
from shared.lidar import LidarParams
from shared.planning.params import PlannerParams
from shared.settings import Component
from shared.world.model import FLIGHT_BAND_M, VEHICLE_RADIUS_M, Z_VEL_MAX_DN_MPS, Z_VEL_MAX_UP_MPS


class Mode(StrEnum):
    """What a cycle does (docs/algorithm.md §3): the value is the name on the bus."""

    FOLLOW_GLOBAL = "FOLLOW_GLOBAL"  # Scenario 0/1: attraction to the global waypoints
    AVOID_STATIC = "AVOID_STATIC"  # Scenario 2: a local target behind what blocks the path (Fig. 12)
    AVOID_DYNAMIC = "AVOID_DYNAMIC"  # Scenario 3: the dynamic repulsive field (Eq. 18-20)
    RETURN = "RETURN"  # Fig. 18: back to the global path
    HOLD = "HOLD"  # stale input or no way found: brake along the last free path
    GOAL_REACHED = "GOAL_REACHED"


class Scenario(IntEnum):
    """Fig. 9's obstacle scenarios."""

    CLEAR = 0  # nothing unknown near
    NEAR = 1  # an unknown obstacle near, off the path
    ON_PATH = 2  # an unknown obstacle on the global path ahead
    DYNAMIC = 3  # a moving obstacle approaching


class Case(IntEnum):
    """Fig. 12's cases for the Scenario 2 local target."""

    NONE = 0
    BEHIND = 1  # behind the obstacle, inside the observed disc
    EDGE = 2  # the obstacle reaches the disc's edge: in the unobserved ring
    SEVERAL = 3  # several obstacles block the path: behind the farthest


MODES = tuple(Mode)
PLANNERS = ("agpf", "apf")


@dataclass(frozen=True)
class LocalParams:
    """Coefficients of the local planners: Table 4 (AGPF) and Table 1 (APF baseline) as defaults."""

    cell_m: float = 0.1  # local grid size (Table 4)
    map_size_m: float = 11.0  # l_m, side of the local grid (> 2 R_L, Eq. 16)
    lidar_range_m: float = LidarParams.range_m  # R_L: observed disc radius (Table 3; planner_local sets lidar.range_m)
    sight_m: float = LidarParams.range_m  # how far the LiDAR surely sees into the flight band (<= R_L): the safety
    # envelope's observed range (LidarParams.sight_m; planner_local sets it)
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
    lateral_acc_mps2: float = 1.5  # centripetal acceleration allowed in turns (half PX4's MPC_ACC_HOR, 3 m/s^2)
    accel_mps2: float = 1.5  # the setpoint speeds up from the vehicle's speed at most this fast (half MPC_ACC_HOR)
    closing_per_s: float = 1.0  # the setpoint's acceleration adds this x (setpoint velocity - measured velocity)
    closing_mps2: float = 3.0  # ... at most this much (MPC_ACC_HOR); closing_per_s = 0: PX4's velocity loop alone
    # the safety envelope (envelope.py): what the vehicle can stop within bounds its speed, whatever cruise_mps says
    vehicle_radius_m: float = VEHICLE_RADIUS_M  # the vehicle's body (the collision threshold)
    envelope_brake_mps2: float = 2.0  # braking the envelope counts on (2/3 of MPC_ACC_HOR); also ahead of turns
    loop_delay_s: float = 0.45  # before braking starts, besides the planning period: vehicle_sim's stale limit
    # 0.3 s + MAVLink 0.02 s + the thrust's response 0.13 s
    plan_period_s: float = 0.1  # the planning period (planner_local sets it from plan_rate_hz)
    near_time_s: float = 0.5  # near obstacles the speed is at most (clearance - vehicle radius) / near_time_s
    reference_tol_m: float = 0.2  # a cycle plans from the last plan's setpoint, at most this far from the vehicle
    speed_margin_s: float = 0.05  # danger_m and inflate_m grow by this (m per m/s) above 1 m/s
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
    observed_confirm_scans: int = 3  # a cell of the observed map comes on after static returns in this many scans
    hold_replan_s: float = 2.0  # a HOLD (way blocked) this long asks planner_global for a new route (ROUTE_BLOCKED)
    # 3-D flight (vertical.py): the height follows a 3-D global path
    climb_mps: float = 1.0  # the setpoint's height rises at most this fast (within quad.MPC_Z_VEL_MAX_UP)
    sink_mps: float = 0.7  # the setpoint's height sinks at most this fast (within quad.MPC_Z_VEL_MAX_DN)
    z_brake_mps2: float = 2.0  # vertical braking the envelope counts on (2/3 of PX4's MPC_ACC_DOWN_MAX, 3)
    z_lead_m: float = 1.0  # the height flown is the path's this far (horizontally) ahead
    z_tol_m: float = 0.3  # the setpoint's height stays within this of the vehicle's
    unseen_wait_s: float = 2.0  # > 0: a 3-D LiDAR's flight sinks only through seen voxels, or after standing this long
    dodge_vertical: bool = True  # 3-D flight: a mover whose heights the 3-D LiDAR measures may be passed over or under

    def validate(self) -> "LocalParams":
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f.name, f"must be a finite number >= 0, got {v}")
        for name in ("cell_m", "map_size_m", "lidar_range_m", "sight_m", "local_path_length_m", "l_O", "d_O", "delta_m",
                     "d_m", "cruise_mps", "brake_mps2", "stale_brake_mps2", "lateral_acc_mps2", "global_spacing_m",
                     "goal_tol_m", "stale_s", "accel_mps2", "vehicle_radius_m", "envelope_brake_mps2",
                     "plan_period_s", "near_time_s", "climb_mps", "sink_mps", "z_tol_m", "z_brake_mps2"):
            if not getattr(self, name) > 0:
                raise ParameterError(name, f"must be > 0, got {getattr(self, name)}")
        if not self.map_size_m > 2 * self.lidar_range_m:
            raise ParameterError("map_size_m", f"must exceed 2 R_L = {2 * self.lidar_range_m} m (Eq. 16)")
        if not self.sight_m <= self.lidar_range_m + 1e-9:
            raise ParameterError("sight_m", f"must not exceed R_L = {self.lidar_range_m} m")
        if not self.d_m <= self.lidar_range_m:
            raise ParameterError("d_m", "must not exceed R_L (Eq. 19)")
        if not 0 < self.c_deg <= 90:
            raise ParameterError("c_deg", f"must be in (0, 90], got {self.c_deg}")
        if not self.danger_m > self.vehicle_radius_m:
            raise ParameterError("danger_m", f"must exceed the vehicle radius {self.vehicle_radius_m} m")
        if self.arc_samples < 3:
            raise ParameterError("arc_samples", "must be >= 3")
        return self

    def rollout_params(self, apf: bool = False) -> PlannerParams:
        """The rollout's coefficients (stall detection off: a local path is short)."""
        return PlannerParams(K_G=self.K_G, K_O=self.K_O, l_O=self.l_O, d_O=self.d_O, K_A=self.K_A,
                             d_A=self.d_A, delta_m=self.delta_m, goal_tol_m=self.delta_m,
                             stall_window=10**6, progress_window=max(int(3.0 / self.global_spacing_m), 1))


@dataclass(frozen=True)
class LocalRunParams:
    """How planner_local runs its core (`local.planner`, `local.plan_rate_hz`)."""

    planner: str = "agpf"  # the local planner: agpf, or the apf baseline
    plan_rate_hz: float = 10.0  # planning cycles per second of sim time (paper: 2 Hz)

    def validate(self) -> "LocalRunParams":
        if self.planner not in PLANNERS:
            raise ParameterError("planner", f"must be one of {', '.join(PLANNERS)}, got {self.planner!r}")
        if not (math.isfinite(self.plan_rate_hz) and 0 < self.plan_rate_hz <= 50):
            raise ParameterError("plan_rate_hz", f"must be in (0, 50], got {self.plan_rate_hz}")
        return self


def flown_params(local: LocalParams, run: LocalRunParams, lidar: LidarParams,
                 z_vel_max: tuple[float, float] = (Z_VEL_MAX_UP_MPS, Z_VEL_MAX_DN_MPS)) -> LocalParams:
    """The coefficients as planner_local flies them: R_L is the LiDAR's range, the envelope's observed range what
    it surely sees of the flight band (LidarParams.sight_m), the period 1 / plan_rate_hz, the climb and sink
    rates within the vehicle's vertical speed limits (`z_vel_max`: MPC_Z_VEL_MAX_UP, _DN)."""
    try:
        return dataclasses.replace(local, plan_period_s=1.0 / run.plan_rate_hz, lidar_range_m=lidar.range_m,
                                   sight_m=lidar.sight_m(FLIGHT_BAND_M),
                                   climb_mps=min(local.climb_mps, z_vel_max[0]),
                                   sink_mps=min(local.sink_mps, z_vel_max[1])).validate()
    except ParameterError as e:  # R_L came from lidar.range_m: the local map must still hold it (Eq. 16)
        raise ParameterError(f"local.{e.field}", f"{e.problem} (with lidar.range_m={lidar.range_m:g})") from None


# [decision] R_L and the body are not the planner's to set: R_L is the LiDAR's range (lidar.range_m), the body
# the world's vehicle (VEHICLE_RADIUS_M), the period 1 / plan_rate_hz
# planner_global reads what sets the speed planner_local flies at and its margin there (envelope.speed_margin_m):
# its route keeps as far from the known obstacles as planner_local's grid does
ROUTE_MARGIN_FIELDS = ("cruise_mps", "speed_margin_s", "danger_m", "envelope_brake_mps2", "loop_delay_s",
                       "plan_rate_hz")
LOCAL = Component("local", "planner_local", (LocalParams, LocalRunParams),
                  "the local AGPF planner (paper Table 4) and its cycle",
                  field_readers=tuple((f, ("planner_global",)) for f in ROUTE_MARGIN_FIELDS),
                  hidden=frozenset({"plan_period_s", "lidar_range_m", "sight_m", "vehicle_radius_m"}))
