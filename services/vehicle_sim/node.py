"""vehicle_sim without the bus: planner setpoints in, vehicle states, clock ticks and events out.

The node is the offboard companion's logic, clock-free: on each tick of the
autopilot's clock it publishes the vehicle state (before the clock tick, so
whoever acts on tick t holds the state of t), steps the mission sequencer
(offboard.py) and sends the setpoint to the autopilot through its link. The
link is an interface (`AutopilotLink`): the MAVLink client of offboard.py in
the service, anything that answers the same in a test.

- Take-off only when the system can fly the vehicle: planner_local's first
  fresh setpoint (it streams them only once it has a global path), and the
  first download of the autopilot's geofence is over.
- The planner's setpoints pass the guard (guard.py) and, while the autopilot
  flies them, go on to it as they come; older than STALE_S they are replaced by
  a braking hold (hold.py).
- The landing follows planner_local's setpoints: their mode says GOAL_REACHED
  and the vehicle is within LANDING_GOAL_TOL_M of them. No event decides it.
- Events: PHASE on each phase change, LANDED at the end, FAILSAFE when the
  autopilot leaves OFFBOARD on its own.
- Each state names the mission start (`mission_start_s`, world time 0: the
  vehicle at its altitude), so a restarted service knows it too.
- The autopilot's geofence (downloaded by offboard.FenceSync) goes on mission/fence in the world's ENU, when
  it changes and every FENCE_REPUBLISH_S after the first one (for late joiners): the planners take it as a
  boundary, and a planner setpoint beyond it never reaches the autopilot (the guard's last word).
- vehicle/state is the estimate (estimate.py: the truth plus the `state.*`
  noise of the profile); the truth goes on agpf/sim/truth/<vid>, first, for
  sensor_sim's ray-cast and the mission's evaluation only.
"""

from __future__ import annotations

import logging
from typing import Protocol

import numpy as np

from services.vehicle_sim.estimate import StateEstimate
from services.vehicle_sim.guard import is_fresh, setpoint_problem
from services.vehicle_sim.hold import braking_hold
from services.vehicle_sim.missions import fence_from_items
from services.vehicle_sim.offboard import LIMITS, MissionSequencer
from shared import messages as m
from shared.fence import Fence
from shared.planning.params import within_landing_tolerance
from shared.types import Setpoint, VehicleState

log = logging.getLogger("agpf.vehicle_sim")
STATE, CLOCK, EVENT = "agpf/{vid}/vehicle/state", "agpf/sim/clock", "agpf/{vid}/event"
FENCE = "agpf/{vid}/mission/fence"
FENCE_REPUBLISH_S = 2.0
TRUTH = "agpf/sim/truth/{vid}"  # the vehicle's true state: the simulator's, never a planner input
STALE_S = 0.3  # ~10 missed setpoints: the vehicle stops within the 0.8 m the last local path was checked for
HOLD_BRAKE_MPS2 = 3.0  # braking deceleration (PX4's MPC_ACC_HOR default)
FAILSAFE_MODES = ("AUTO.LOITER", "AUTO.LAND", "AUTO.RTL", "POSCTL", "ALTCTL")  # the autopilot took over


class AutopilotLink(Protocol):
    """What the node needs of the autopilot (offboard.OffboardClient over MAVLink is one)."""

    position: np.ndarray | None
    velocity: np.ndarray | None
    attitude: tuple[float, float, float]
    armed: bool
    mode: str
    landed_state: int
    connected: bool

    def send_setpoint(self, sp: Setpoint, time_boot_ms: int = 0) -> None: ...
    def set_offboard(self) -> None: ...
    def set_message_interval(self, message_id: int, interval_s: float | None) -> None: ...
    def arm(self) -> None: ...
    def land(self) -> None: ...


def at_goal(setpoint_mode: str | None, setpoint_position, position) -> bool:
    """Whether to land: planner_local's setpoint holds the goal (mode GOAL_REACHED) and the vehicle is there."""
    return setpoint_mode == "GOAL_REACHED" and within_landing_tolerance(position, setpoint_position)


class VehicleNode:
    # what the node reads (key template -> name, handler) and writes; its shell subscribes and publishes from this
    INPUTS = {"agpf/{vid}/cmd/setpoint": ("setpoint", "on_setpoint"), "agpf/{vid}/event": ("event", "on_event")}
    OUTPUTS = (TRUTH, STATE, CLOCK, EVENT, FENCE)

    def __init__(self, world, link: AutopilotLink, rate: float = 1.0, estimator: StateEstimate | None = None):
        self.world = world
        self.link = link
        self.estimator = estimator or StateEstimate()
        self.rate = rate
        self.seq = MissionSequencer(altitude_m=world.altitude_m, ready=False)
        self.t = 0.0  # the latest tick: the guard judges setpoint stamps by it
        self.setpoint: Setpoint | None = None
        self.setpoint_stamp = -1.0
        self.setpoint_mode: str | None = None
        self.mission_start: float | None = None  # sim time of world time 0
        self._own_hold: np.ndarray | None = None
        self._forwarded = False  # the planner's latest setpoint went out on arrival, since the last tick
        self._phase: str | None = None
        self._last_mode: str | None = None
        self.fence = Fence()  # the autopilot's, in the world's ENU
        self._fence_version = None  # what it was made from: the download, the limits and home
        self._fence_count = 0  # its changes (the message's version)
        self._fence_next_s: float | None = None  # when to publish it again (None: never published)

    def on_setpoint(self, msg: dict) -> str | None:
        """Take a planner setpoint (None) or say why it never reaches the autopilot."""
        why = setpoint_problem(msg, self.t, self.world)
        if not why and not self.fence.allows(*msg["position"]):
            why = "position ({:.1f}, {:.1f}, {:.1f}) outside the geofence".format(*msg["position"])
        if why:
            return why  # the vehicle keeps the last good one, then holds
        self.setpoint, self.setpoint_stamp = m.setpoint_from_payload(msg), float(msg["stamp"])
        self.setpoint_mode = msg.get("mode")
        if self._flying_planner():
            # [decision] straight on to the autopilot, not at the next tick: waiting for it put the setpoint a
            # tick (~33 ms) behind the vehicle, a tracking error the planner's 0.1 m margin did not allow for
            self.link.send_setpoint(self.setpoint, int(self.setpoint_stamp * 1000))
            self._forwarded = True
        return None

    def on_event(self, msg: dict) -> None:
        """planner_global's LAND (no route to the goal for its timeout): land where the vehicle is (AUTO.LAND)."""
        if msg.get("kind") == "LAND" and msg.get("source") == "planner_global" and self.seq.phase == "FLY" \
                and not self.seq.land_requested:
            self.seq.land_requested = True
            log.warning("t=%.2f planner_global: %s; landing here", self.t, (msg.get("detail") or {}).get("reason"))

    def _fence_messages(self, t: float) -> list[tuple[str, dict]]:
        """mission/fence when the autopilot's geofence changed (its fence plan, GF_MAX_HOR_DIST, GF_MAX_VER_DIST or
        home), and again every FENCE_REPUBLISH_S once there was one."""
        sync = getattr(self.link, "fence_sync", None)
        if sync is None or sync.items is None:
            return []
        hor, ver = (float(self.link.params.get(name, 0.0)) for name in LIMITS)
        home = self.link.home if hor > 0 or ver > 0 else None
        key = (sync.version, hor, ver, None if home is None else tuple(np.round(home, 2)))
        changed = key != self._fence_version
        if changed:
            self._fence_version = key
            self.fence = Fence.with_limits(fence_from_items(sync.items, self.world.geo).areas, home, hor, ver)
            if self.fence.empty and self._fence_next_s is None:
                return []  # no fence, and none ever: nothing to say
            log.info("t=%.2f the autopilot's geofence: %s", t, self.fence.describe())
        if not changed and (self._fence_next_s is None or t + 1e-9 < self._fence_next_s):
            return []
        self._fence_next_s = t + FENCE_REPUBLISH_S
        self._fence_count += changed
        return [(FENCE, self.fence.payload(t, "vehicle_sim", self._fence_count))]

    def _flying_planner(self) -> bool:
        """Whether the autopilot flies planner_local's setpoints now (OFFBOARD, in the FLY phase, no landing)."""
        return self.seq.phase == "FLY" and not self.seq.land_requested and self.link.mode == "OFFBOARD"

    def tick(self, t: float) -> list[tuple[str, dict]]:
        """Tick t of the autopilot's clock: the state and the clock tick, the setpoint sent, any events."""
        link, seq = self.link, self.seq
        self.t = t
        truth = VehicleState(link.position, link.velocity, *link.attitude, landed=link.landed_state == 1)
        position, velocity = self.estimator.estimate(t, link.position, link.velocity)
        state = VehicleState(position, velocity, *link.attitude, landed=truth.landed)
        mode = link.mode or "UNKNOWN"
        out = [(TRUTH, m.vehicle_state_payload(t, 0, truth, link.armed, mode, self.mission_start)),
               (STATE, m.vehicle_state_payload(t, 0, state, link.armed, mode, self.mission_start)),
               (CLOCK, {"stamp": t, "rate": self.rate})]
        planner_sp = self.setpoint if is_fresh(self.setpoint_stamp, t, STALE_S) else None
        if seq.phase == "FLY" and not seq.land_requested and planner_sp is not None \
                and at_goal(self.setpoint_mode, planner_sp.position, link.position):
            seq.land_requested = True
            log.info("t=%.2f planner_local holds the goal and the vehicle is there: landing", t)
        sync = getattr(link, "fence_sync", None)
        if not seq.ready and planner_sp is not None and (sync is None or sync.settled):
            # planner_local streams only with a global path; and the planners have had the fence, if any
            seq.ready = True
            log.info("t=%.2f planner_local flies a global path: taking off", t)
        if seq.phase == "FLY" and planner_sp is None:
            was_latched = self._own_hold is not None
            planner_sp, self._own_hold = braking_hold(link.position, link.velocity, self._own_hold, HOLD_BRAKE_MPS2)
            if self._own_hold is not None and not was_latched:
                log.warning("t=%.2f no fresh setpoint for %.2f s: holding at %s", t, STALE_S,
                            np.round(self._own_hold, 2).tolist())
        elif planner_sp is not None:
            self._own_hold = None
        sp = seq.step(t, link, planner_sp)
        if sp is not None and not (sp is self.setpoint and self._forwarded):
            link.send_setpoint(sp, int(t * 1000))  # the stream goes on; the planner's went out when it came
        self._forwarded = False
        if seq.phase == "FLY" and link.mode != self._last_mode and link.mode in FAILSAFE_MODES \
                and not seq.land_requested:
            log.warning("t=%.2f the autopilot left OFFBOARD for %s", t, link.mode)
            out.append((EVENT, {"stamp": t, "source": "vehicle_sim", "kind": "FAILSAFE",
                                "detail": {"mode": link.mode, "position": link.position.tolist()}}))
        self._last_mode = link.mode
        out += self._fence_messages(t)
        if seq.phase == "FLY" and self.mission_start is None:
            self.mission_start = t  # world time 0: the vehicle at its altitude (docs/design.md §8)
        if seq.phase != self._phase:
            out.append((EVENT, {"stamp": t, "source": "vehicle_sim", "kind": "PHASE",
                                "detail": {"phase": seq.phase, "mode": link.mode}}))
            if seq.phase == "DONE":
                out.append((EVENT, {"stamp": t, "source": "vehicle_sim", "kind": "LANDED", "detail": {}}))
            self._phase = seq.phase
        return out
