"""planner_local without the bus: latest inputs in, messages out (the service and `agpf replay` share it).

`LocalNode` keeps the latest scans, vehicle states and global path, and on
each clock tick returns the messages the service publishes: `plan/local` at
plan_rate_hz of sim time, MODE and GOAL_REACHED events, the moving setpoint of
the current plan, and for every scan, in stamp order, what perception made of
it (`perception/tracks`, perception.py: the planner's moving obstacles).

[decision] Perception runs here, not as a sixth service: it needs the known map
planner_local holds, a process hop would add a scan period of latency to every
track on a 2-core machine, and in here `agpf replay --check` recomputes the
tracks along with the plans from the recorded scans.

Each `plan/local` names the inputs its cycle used (`inputs`: stamp and seq of
each, and of every scan perception took in the cycle, `perceived`) and the
`--set` items of the node (`settings`), so that a recording alone replays the
cycle exactly.

Which inputs a cycle at tick t uses does not depend on arrival races: the
newest vehicle state stamped <= t (vehicle_sim sends it before the tick) and
the newest scan stamped < t (sensor_sim answers tick t, so its scan of t may
or may not be here yet: it is left for the next cycle).
"""

from __future__ import annotations

import bisect
import dataclasses
import logging
import math
import time
from collections import deque

import numpy as np

from services.planner_local.core import PlannerInputs, local_planner
from services.planner_local.heights import TrackHeights
from services.planner_local.hold import WAY_BLOCKED
from services.planner_local.params import LOCAL, flown_params
from services.planner_local.plan import FRESH_STATE_S
from services.planner_local.perception import PERCEPTION, Perception, PerceptionResult
from services.planner_local.vertical import Vertical
from services.planner_local.local_grid import FenceLayers
from shared import messages as m
from shared.fence import Fence
from shared.fleet import FLEET, PEER_MAX_AGE_S, Peers, peer_tracks
from shared.lidar import LIDAR
from shared.schedule import Trigger
from shared.settings import group
from shared.planning.planners import KnownMap
from shared.timeline import Timeline
from shared.types import Scan, Setpoint
from shared.world.model import FLIGHT_BAND_M, GROUND_M, Z_VEL_MAX_DN_MPS, Z_VEL_MAX_UP_MPS

log = logging.getLogger("agpf.planner_local")

PLAN, SETPOINT, EVENT = "agpf/{vid}/plan/local", "agpf/{vid}/cmd/setpoint", "agpf/{vid}/event"
TRACKS = "agpf/{vid}/perception/tracks"
OBSERVED = "agpf/{vid}/world/observed"
VOXELS = "agpf/{vid}/world/voxels"
VOXEL_CEILING_M = 4.0  # the voxel map reaches this far above the flight altitude (and down to the ground)
APPROACH_M = 1.5  # a 3-D LiDAR's movers are tracked this far above and below the flight band too ...
APPROACH_RANGE = 2.0  # ... out to this times R_L (the vertical field of view reaches higher farther out)
OBSERVED_FULL_S = 2.0  # the whole observed map this often (sim s), for late joiners; changes as they happen
HISTORY = 8  # recent messages kept per input: enough to pick the right one when a newer one is already here
FUTURE_S = 1.0  # a scan stamped further ahead of the vehicle's clock is refused


def world_points(cloud: dict, p: np.ndarray) -> np.ndarray:
    """A cloud's points (its sensor's level frame) in the world frame, at the pose it was stamped with."""
    c, s = math.cos(cloud["yaw_rad"]), math.sin(cloud["yaw_rad"])
    return np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]]) + \
        np.asarray(cloud["position"], dtype=float)


def sight_reason(lidar, params) -> str:
    """Why the envelope holds the speed in the open: the range the LiDAR surely sees (LidarParams.sight_m)."""
    if params.sight_m >= params.lidar_range_m - 1e-9:
        return f"stopping within the {params.lidar_range_m:g} m LiDAR range"
    return (f"stopping within the {params.sight_m:.2f} m at which the {lidar.model} surely sees a "
            f"{lidar.min_obstacle_m:g} m obstacle in the flight band (lidar.min_obstacle_m)")


def ref(msg: dict | None) -> dict | None:
    """What identifies a received message: its stamp and its publisher's seq."""
    return None if msg is None else {"stamp": msg["stamp"], "seq": msg["seq"]}


def global_path_id(msg: dict) -> tuple:
    """Republishing the same plan (1 Hz) must not reset the local planner: a path is new when this changes."""
    return tuple(msg["goal"]), len(msg["path"]), tuple(msg["path"][0]), msg.get("length_m")


def safe_setpoint(plan, t: float, world, state: dict, fence: Fence | None = None) -> tuple[dict, bool]:
    """The plan's setpoint at t, closing the vehicle's velocity error (`state`: its newest vehicle/state at t,
    when at most FRESH_STATE_S old), and whether it was replaced: a hold where the vehicle is should it ever be
    non-finite, off the map or beyond the geofence. `agpf replay` computes it the same."""
    fresh = t - state["stamp"] <= FRESH_STATE_S + 1e-9
    sp = plan.setpoint_at(t, state["velocity"] if fresh else None)
    p = np.asarray(sp.position, dtype=float)
    parts = [p] + [np.asarray(v, dtype=float) for v in (sp.velocity, sp.acceleration) if v is not None]
    lo, hi = world.bounds_min, world.bounds_max
    if np.isfinite(np.concatenate(parts)).all() and lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1] \
            and (fence is None or fence.allows(*p)):
        return m.setpoint_payload(t, 0, sp, plan.mode), False
    position = np.array(state["position"], dtype=float)
    position[:2] = np.clip(position[:2], lo, hi)
    return m.setpoint_payload(t, 0, Setpoint(position, np.zeros(3)), "HOLD"), True


class LocalNode:
    # what the node reads (key template -> its name in plan/local's `inputs`, its handler) and writes: the service
    # shell subscribes from this, `agpf replay` feeds and republishes from it; nothing restates it
    INPUTS = {"agpf/{vid}/sensor/scan": ("scan", "on_scan"), "agpf/{vid}/vehicle/state": ("state", "on_state"),
              "agpf/{vid}/plan/global": ("global", "on_global"), "agpf/{vid}/sensor/cloud": ("cloud", "on_cloud"),
              "agpf/{vid}/mission/fence": ("fence", "on_fence")}
    OUTPUTS = (TRACKS, PLAN, OBSERVED, VOXELS, SETPOINT, EVENT)
    # the executor's schedule (runtime/executor.py): each vehicle state is a tick of the sim clock (vehicle_sim sends
    # one per clock tick): acting on the state itself, not on agpf/sim/clock, means the cycle of t always holds the
    # state of t, whatever the order in which different keys arrive. Scans and global paths wait in bounded rings
    # until the tick (a flood cannot queue up work, a repeated message cannot push a new one out); a fleet's other
    # vehicles' states too (cooperative tracks, fleet.share_states)
    TRIGGERS = (Trigger("state", "tick", then="after_plan"),)  # layers ahead, voxel map: after plan and setpoint
    BATCHED = {"scan": 8, "global": 4, "cloud": 4}
    PEERS = ("agpf/*/vehicle/state", "on_peer_state")

    def __init__(self, world, settings: list[str] | None = None, known: KnownMap | None = None,
                 phase: float = 0.0):
        """`phase`: where in each plan period the cycles fall, as a fraction of it (a fleet's vehicles apart,
        shared.fleet.phase_fraction)."""
        self.settings = list(settings or [])  # `local.*`, `perception.*`, `fleet.*` and `lidar.range_m` items
        local, run = LOCAL.build(group(self.settings, "local"))
        self.rate_hz, self.planner_kind = run.plan_rate_hz, run.planner
        self.share_states = FLEET.build(group(self.settings, "fleet"))[0].share_states
        perception_params = PERCEPTION.build(group(self.settings, "perception"))[0]
        self.voxel_params = (perception_params.voxel_m, perception_params.voxel_range_m)
        lidar = LIDAR.build(group(self.settings, "lidar"))[0]
        quad = group(self.settings, "quad")  # the vehicle's vertical limits (validated with the tree)
        z_vel_max = (float(quad.get("MPC_Z_VEL_MAX_UP", Z_VEL_MAX_UP_MPS)),
                     float(quad.get("MPC_Z_VEL_MAX_DN", Z_VEL_MAX_DN_MPS)))
        self.params = flown_params(local, run, lidar, z_vel_max)
        self.world = world
        self.known = known or KnownMap.build(world)
        self.core = local_planner(self.planner_kind, self.known.grid, world.bounds_min, world.bounds_max,
                                  world.altitude_m, self.params)
        self.perception = Perception(self.core.known, perception_params, self.params.known_margin_m)
        # [decision] a 3-D LiDAR's movers above and below the flight band, tracked in the band's two neighbours
        # (the cloud's points up to APPROACH_M beyond it, as a scan): their moving tracks are the planner's too,
        # so that a sphere coming down onto the route is a threat before it is in the band (docs/algorithm.md §3.1)
        sensor = lidar.spinning
        self._approach_params = dataclasses.replace(lidar, range_m=min(APPROACH_RANGE * lidar.range_m,
                                                                       sensor.range_m if sensor else lidar.range_m))
        self._beam_angles = lidar.beam_angles_rad()
        self.approach = Perception(self.core.known, perception_params, self.params.known_margin_m)
        spacing = float(np.diff(sensor.elevations_rad()).max()) if sensor else 0.0
        self.heights = TrackHeights(FLIGHT_BAND_M, spacing)  # their heights, from the clouds: which threaten the band
        self.band_heights = TrackHeights(FLIGHT_BAND_M, spacing)  # the band's movers' heights (a 3-D dodge)
        self._threats: tuple = ()  # the approach tracks the last cloud made threats (annotated, ids marked)
        self._clouds_now: list[dict] = []  # the clouds this cycle took (plan/local's inputs)
        self.perceived: PerceptionResult | None = None  # of the newest scan perception has taken
        self._perceived_msg: dict | None = None
        self.perception_ms: list[float] = []  # the cost of each scan's perception (wall ms)
        self._perceived_now: list[dict] = []  # the scans perception took in this cycle (plan/local's inputs)
        self.fence = Fence()  # the autopilot's geofence (mission/fence)
        self._fence_msg: dict | None = None  # the message of the fence in force, as plan/local's inputs name it
        self.period = 1.0 / self.rate_hz
        self.phase_s = phase * self.period
        wished, allowed = self.core.requested.cruise_mps, self.core.params.cruise_mps
        self._limited = None  # a cruise speed the envelope does not allow: said once, in an event and the log
        if allowed < wished - 1e-9:
            self._limited = {"setting": "local.cruise_mps", "requested_mps": wished, "allowed_mps": allowed,
                             "reason": sight_reason(lidar, self.params)}
            log.warning("cruise_mps=%g is more than the vehicle can stop within %s: flying at most %.2f m/s",
                        wished, self._limited["reason"].removeprefix("stopping within "), allowed)
        # a climb or sink rate above the vehicle's vertical limit: flown at the limit, said in the log and the event
        self._limited_z = {name: {"setting": f"local.{name}", "requested_mps": getattr(local, name), "allowed_mps": getattr(self.params, name),
                                  "reason": f"the vehicle's quad.{px4} ({limit:g} m/s)"}
                           for name, px4, limit in (("climb_mps", "MPC_Z_VEL_MAX_UP", z_vel_max[0]),
                                                    ("sink_mps", "MPC_Z_VEL_MAX_DN", z_vel_max[1]))
                           if getattr(self.params, name) < getattr(local, name) - 1e-9}
        for name, why in self._limited_z.items():
            log.warning("local.%s=%g is more than %s: flying at most %g m/s", name, why["requested_mps"],
                        why["reason"], why["allowed_mps"])
        self.scan = self.state = self.global_msg = None  # what the last cycle used
        self.peers = Peers()  # the other vehicles' states (a fleet, fleet.share_states): cooperative tracks
        self._peers_used: dict[str, dict] = {}
        self._scans: deque = deque(maxlen=HISTORY + 1)  # (message, decoded), sorted by stamp
        self._states: deque = deque(maxlen=HISTORY + 1)
        self.timeline = Timeline()
        self._path_id = None
        self._next = 0.0
        self.plan = None
        self.mode = None
        self._goal_sent = False
        self.unsafe_setpoints = 0  # setpoints replaced by a hold (none expected: a guard, not a path)
        self._observed_full_at = 0.0  # when the whole observed map goes out next
        self._held_since = None  # a blocked-way HOLD began (sim s)
        self._blocked_asked = None  # when ROUTE_BLOCKED last went out in this HOLD
        self.voxels = None  # a 3-D LiDAR's map (shared.voxels.VoxelMap), made at its first cloud
        self._clouds: deque = deque(maxlen=HISTORY)  # clouds no cycle has taken yet, by stamp
        self._voxels_full_at = 0.0
        self._unmapped: list[tuple[dict, np.ndarray]] = []  # clouds the cycles took, for map_voxels

    # inputs: each keeps its newest messages by stamp; each returns why it refused one (None: taken)
    def on_scan(self, msg: dict) -> str | None:
        return self._keep(self._scans, msg, m.scan_from_payload)

    def forget_scans(self) -> None:
        """Drop the scans held (replay: a recorded cycle that names no scan had none to take)."""
        self._scans.clear()

    def on_cloud(self, msg: dict) -> str | None:
        """A 3-D LiDAR's cloud, for the tracks beside the flight band and the voxel map (the band itself comes as
        the scan)."""
        if self.timeline.latest is not None and msg["stamp"] > self.timeline.latest + FUTURE_S:
            return f"stamped {msg['stamp'] - self.timeline.latest:.2f} s ahead of the vehicle's clock"
        if self._clouds and msg["stamp"] <= self._clouds[-1]["stamp"]:
            return None if msg["stamp"] == self._clouds[-1]["stamp"] else "older than a cloud already taken"
        self._clouds.append(msg)
        return None

    def on_state(self, msg: dict) -> str | None:
        if not self.timeline.accept(msg["stamp"]):
            return f"stamp {msg['stamp']:.3f} is not on the vehicle's timeline (latest {self.timeline.latest:.3f})"
        if self.timeline.latest == msg["stamp"] and self._states and msg["stamp"] < self._states[-1][0]["stamp"]:
            self._states.clear()  # the clock restarted: what came before is another timeline
            self._next = 0.0
            self.perception.reset()
            self.peers.clear()
            self.perceived = self._perceived_msg = None
            self._observed_full_at = 0.0  # sim times of the old timeline: the whole map goes out again now
            self._voxels_full_at = 0.0
            self._clouds.clear()
            self.approach.reset()
            self.heights.reset()
            self.band_heights.reset()
            self._threats = ()
            self._held_since = self._blocked_asked = None
        why = self._keep(self._states, msg, lambda x: x)
        horizon = msg["stamp"] + FUTURE_S
        while self._scans and self._scans[-1][0]["stamp"] > horizon:  # what came before a clock to judge it by
            self._scans.pop()
        return why

    def _keep(self, history: deque, msg: dict, decode) -> str | None:
        stamp = msg["stamp"]
        if history is not self._states and self.timeline.latest is not None \
                and stamp > self.timeline.latest + FUTURE_S:
            return f"stamped {stamp - self.timeline.latest:.2f} s ahead of the vehicle's clock"
        stamps = [item[0]["stamp"] for item in history]
        i = bisect.bisect_left(stamps, stamp)
        if i < len(stamps) and stamps[i] == stamp:
            return None if m.same_payload(history[i][0], msg) else "a second message with the same stamp"
        if len(history) >= HISTORY and i == 0:
            return None  # older than everything kept: of no use, and no fault either
        history.insert(i, (msg, decode(msg)))
        if len(history) > HISTORY:
            history.popleft()
        return None

    def on_peer_state(self, vid: str, msg: dict) -> None:
        """Another vehicle's vehicle/state (the shell subscribes to agpf/*/vehicle/state in a fleet)."""
        if self.share_states:
            self.peers.add(vid, msg)

    def on_fence(self, msg: dict) -> str | None:
        """The autopilot's geofence (mission/fence): a boundary of the local grid, as the world's bounds are, and
        of the setpoints (one beyond it is replaced by a hold)."""
        why = Fence.problem(msg)
        if why:
            return why
        fence = Fence.from_payload(msg)
        if fence != self.fence:
            self.fence, self._fence_msg = fence, msg
            P = self.core.params
            self.core.fence = FenceLayers.build(fence, self.known.grid, P.inflate_m, P.danger_m)
        elif self._fence_msg is None:
            self._fence_msg = msg

    def on_global(self, msg: dict) -> bool:
        """Take a new global path (True), ignore a republished or failed one (False)."""
        if not msg["success"] or len(msg["path"]) < 2 or global_path_id(msg) == self._path_id:
            return False
        self._path_id = global_path_id(msg)
        log.debug("new global path: %d points, %.2f m", len(msg["path"]), msg.get("length_m", 0.0))
        self.global_msg = msg
        path = np.array(msg["path"], dtype=float)
        if path.shape[1] == 3 and self.core.vertical is None:  # a 3-D flight: its helpers, once
            self.core.vertical = Vertical.build(self.world, self.known.grid, self.core.params.danger_m,
                                                lambda: self.voxels)
        self.core.set_global_path(path)
        self._goal_sent = False
        self._held_since = self._blocked_asked = None  # a new route: the HOLD is judged afresh
        return True

    def inputs_ref(self) -> dict:
        refs = {"scan": ref(self.scan), "state": ref(self.state), "global": ref(self.global_msg),
                "perceived": list(self._perceived_now)}
        if self._clouds_now:  # a 3-D LiDAR's clouds the cycle took (approach tracks, voxel map)
            refs["clouds"] = [ref(msg) for msg in self._clouds_now]
        if self._peers_used:  # a fleet's cycle names the other vehicles' states it used
            refs["peers"] = [{"vid": vid, **ref(msg)} for vid, msg in self._peers_used.items()]
        if self._fence_msg is not None:  # the geofence's message (the first of the fence in force)
            refs["fence"] = ref(self._fence_msg)
        return refs

    @staticmethod
    def _newest(history: deque, t: float, strict: bool):
        """The newest (message, decoded) stamped <= t (strict: < t), (None, None) if there is none."""
        for item in reversed(history):
            stamp = item[0]["stamp"]
            if stamp < t - 1e-9 or (not strict and stamp <= t + 1e-9):
                return item
        return None, None

    def ready(self, t: float) -> bool:
        """Whether a cycle at t has a vehicle state to plan from."""
        return self._newest(self._states, t, strict=False)[0] is not None

    def tick(self, t: float) -> list[tuple[str, dict]]:
        """The messages of clock tick t (without seq: the publisher numbers them)."""
        if not self.ready(t):
            return []
        planned = self.cycle(t) if t + 1e-9 >= self._next else []
        # [decision] the setpoint goes out first: it is what the vehicle waits for, and the plan's and the tracks'
        # messages (their encoding and their checks, ~1 ms) come after it, not before
        if self.plan is not None and self.core.global_wps is not None:
            return [(SETPOINT, self._safe_setpoint(t))] + planned
        return planned

    def _safe_setpoint(self, t: float) -> dict:
        """The plan's setpoint at t (`safe_setpoint`); counted when it had to be replaced by a hold."""
        payload, held = safe_setpoint(self.plan, t, self.world, self._newest(self._states, t, strict=False)[0],
                                      self.fence)
        self.unsafe_setpoints += held
        return payload

    def _perceive(self, t: float, velocity) -> list[tuple[str, dict]]:
        """Perception on every scan stamped < t it has not taken, in stamp order: a perception/tracks each.
        `velocity`: the vehicle's, from the cycle's state (the same in replay, which feeds `perceived`)."""
        out = []
        self._perceived_now = []
        for msg, scan in list(self._scans):
            stamp = msg["stamp"]
            if stamp >= t - 1e-9 or (self._perceived_msg is not None and stamp <= self._perceived_msg["stamp"]):
                continue
            c0 = time.perf_counter()
            self.perceived = self.perception.update(scan, velocity)
            self._perceived_msg = msg
            self._perceived_now.append(ref(msg))
            self.perception_ms.append((time.perf_counter() - c0) * 1e3)
            out.append((TRACKS, m.tracks_payload(stamp, 0, self.perceived.tracks, ref(msg))))
        return out

    def _observed_out(self, t: float) -> list[tuple[str, dict]]:
        """world/observed: the cells added and removed this cycle, and every OBSERVED_FULL_S the whole map."""
        observed = getattr(self.core, "observed", None)
        if observed is None:
            return []
        changes = observed.take_changes()
        g = observed.grid
        head = {"stamp": t, "origin": [float(v) for v in g.origin], "cell_m": float(g.cell_m),
                "shape": [int(v) for v in g.shape], "version": observed.version}
        out = []
        if changes is not None:
            out.append((OBSERVED, {**head, "full": False, "added": changes[0], "removed": changes[1]}))
        if t + 1e-9 >= self._observed_full_at:
            self._observed_full_at = t + OBSERVED_FULL_S
            out.append((OBSERVED, {**head, "full": True, "added": observed.cells(), "removed": []}))
        return out

    def _take_clouds(self, t: float, velocity) -> tuple[list[tuple[dict, np.ndarray]], list[tuple[str, dict]]]:
        """The clouds stamped before t, in stamp order, with their points (sensor frame), and a perception/tracks
        of each: its approach scan (the points beyond the flight band by at most APPROACH_M, nearest per bin)
        tracked, each moving track's heights from its points, and which of them threaten the band."""
        from services.sensor_sim.lidar3d import band_scan

        taken, out = [], []
        while self._clouds and self._clouds[0]["stamp"] < t - 1e-9:
            msg = self._clouds.popleft()
            taken.append((msg, np.asarray(msg["points"], dtype=float).reshape(-1, 3)))
        P = self.core.params
        band_movers = self.perceived.moving() if self.perceived is not None else ()
        for msg, p in taken:
            height = float(msg["position"][2])
            above_ground = p[:, 2] >= GROUND_M - height
            beyond = p[(np.abs(p[:, 2]) > FLIGHT_BAND_M) & above_ground]  # (not the ground's)
            ranges = band_scan(beyond, self._approach_params, FLIGHT_BAND_M + APPROACH_M)
            stamp, position = float(msg["stamp"]), np.asarray(msg["position"], dtype=float)
            scan = Scan(stamp, ranges, self._beam_angles, position, float(msg["yaw_rad"]), self._approach_params.range_m)
            moving = self.approach.update(scan, velocity).moving()
            near = world_points(msg, beyond)[:, :2] if moving else np.zeros((0, 2))  # (no mover: no heights)
            self.heights.observe(stamp, moving, near, beyond[:, 2], position[:2], float(position[2]))
            annotated = [self.heights.annotate(tr) for tr in moving]
            if band_movers:  # the band's movers: their heights from the points of the band and beyond it
                around = p[(np.abs(p[:, 2]) <= FLIGHT_BAND_M + APPROACH_M) & above_ground]
                self.band_heights.observe(stamp, band_movers, world_points(msg, around)[:, :2], around[:, 2],
                                          position[:2], float(position[2]))
            threats = {tr.id for tr in moving if not self.heights.clear_of_band(tr.id, P.dyn_horizon_s)}
            self._threats = tuple(dataclasses.replace(tr, id=f"off-band-{tr.id}") for tr in annotated
                                  if tr.id in threats)
            out.append((TRACKS, m.tracks_payload(stamp, 0, annotated, cloud_ref=ref(msg), threats=threats)))
        self._clouds_now = [msg for msg, _ in taken]
        return taken, out

    def _approach_layers(self, z: float):
        """The known map of the approach scan's heights (the band and APPROACH_M beyond it, above and below, round
        the sensor's height z), so that what it sees of a known obstacle beyond the band (terrain below a 3-D
        flight) is known, not tracked; the plane's layers in a 2-D flight."""
        if self.core.vertical is None:
            return self.core.known
        return self.core.vertical.slices.layers(z - APPROACH_M, z + APPROACH_M)[1]

    def _approach_tracks(self) -> tuple:
        """The moving tracks above and below the band that threaten it (their ids marked, apart from the band's
        own): a mover surely clear of the band over the dynamic horizon is no obstacle of the plan."""
        return self._threats

    def after_plan(self, t: float) -> list[tuple[str, dict]]:
        """After tick t's messages went out: the known layers of the heights the next cycles will fly, the voxel
        map."""
        if self.core.vertical is not None and self.state is not None:
            self.core.layers_ahead(float(self.state["velocity"][2]))
        return self.map_voxels(t)

    def map_voxels(self, t: float) -> list[tuple[str, dict]]:
        """world/voxels, after tick t's messages went out: its cycle's clouds into the voxel map (in the world
        frame, at the pose each was stamped with), the voxels that changed, and every OBSERVED_FULL_S all the
        occupied ones. Nothing the plan depends on, so the plan and the setpoint do not wait for it (a VLP-16
        cloud: p99 ~20 ms at 0.2 m)."""
        from shared.voxels import VoxelMap

        taken, self._unmapped = self._unmapped, []

        if self.voxels is None and not taken:
            return []
        if self.voxels is None:
            cell, reach = self.voxel_params
            lo, hi = self.world.bounds_min, self.world.bounds_max
            top = max(self.world.altitude_m + VOXEL_CEILING_M, self.world.top_m)
            self.voxels = VoxelMap([lo[0], lo[1], 0.0], [hi[0] - lo[0], hi[1] - lo[1], top], cell, reach)
            self.voxels.mark_known(self.world.known_static)
        added, removed = [], []
        # [decision] a mover's points are mapped too: kept out while it moved, one that stopped in a corridor was
        # never mapped (from above, the vehicle no longer saw it), and the vehicle sank onto it; its trail is
        # cleared by the rays that pass through it later (and the 3-D route may go round it meanwhile)
        for msg, p in taken:
            a, r = self.voxels.integrate(msg["position"], world_points(msg, p), GROUND_M)
            added.append(a)
            removed.append(r)
        v = self.voxels
        head = {"stamp": t, "origin": [float(x) for x in v.lo], "cell_m": v.cell_m, "shape": list(v.shape),
                "version": v.version}
        out = []
        if any(len(a) for a in added) or any(len(r) for r in removed):
            out.append((VOXELS, {**head, "full": False, "added": np.concatenate(added).astype(np.int32),
                                 "removed": np.concatenate(removed).astype(np.int32)}))
        if t + 1e-9 >= self._voxels_full_at:
            self._voxels_full_at = t + OBSERVED_FULL_S
            out.append((VOXELS, {**head, "full": True, "added": v.occupied().astype(np.int32),
                                 "removed": np.zeros((0, 3), np.int32)}))
        return out

    def _route_blocked(self, t: float, plan, vs: dict) -> list[tuple[str, dict]]:
        """ROUTE_BLOCKED for planner_global after hold_replan_s of HOLD with the way blocked, and again every
        hold_replan_s while it lasts (planner_global answers with a new route, or NO_ROUTE)."""
        if plan.mode != "HOLD" or plan.reason not in WAY_BLOCKED:
            self._held_since = self._blocked_asked = None
            return []
        if self._held_since is None:
            self._held_since = t
        wait = self.core.params.hold_replan_s
        if t - self._held_since + 1e-9 < wait or (self._blocked_asked is not None
                                                  and t - self._blocked_asked + 1e-9 < wait):
            return []
        self._blocked_asked = t
        observed = getattr(self.core, "observed", None)
        return [(EVENT, {"stamp": t, "source": "planner_local", "kind": "ROUTE_BLOCKED", "detail": {
            "reason": plan.reason, "held_s": round(t - self._held_since, 3),
            "position": [float(v) for v in vs["position"][:2]],
            "observed_version": observed.version if observed is not None else 0}})]

    def cycle(self, t: float) -> list[tuple[str, dict]]:
        """One planning cycle on the latest inputs: plan/local, then any MODE / GOAL_REACHED event."""
        self._next = (math.floor((t - self.phase_s) / self.period + 1e-9) + 1) * self.period + self.phase_s
        self.state, vs = self._newest(self._states, t, strict=False)
        self.scan, scan = self._newest(self._scans, t, strict=True)
        out = self._perceive(t, vs["velocity"])
        clouds, cloud_tracks = self._take_clouds(t, vs["velocity"])
        out += cloud_tracks
        seen = self.perceived if self.scan is not None and self._perceived_msg is self.scan else None
        # the other vehicles' newest states stamped before t (the same in replay, which feeds `peers`)
        self._peers_used = self.peers.newest(t, True, PEER_MAX_AGE_S) if self.share_states else {}
        band = tuple(self.band_heights.annotate(tr) for tr in seen.moving()) if seen else ()
        tracks = band + self._approach_tracks() + \
            peer_tracks(self._peers_used, t, self.world.altitude_m, vs["position"], self.core.params.lidar_range_m)
        inputs = PlannerInputs(t, np.array(vs["position"], dtype=float), np.array(vs["velocity"], dtype=float),
                               float(vs["stamp"]), scan, tracks,
                               seen.static_mask if seen else None, seen.free if seen else None)
        c0 = time.perf_counter()
        plan = self.core.step(inputs)
        cycle_ms = (time.perf_counter() - c0) * 1e3
        self.plan = plan
        self.perception.known = self.core.known  # a 3-D flight's layers of its height
        self.approach.known = self._approach_layers(float(vs["position"][2]))
        out += [(PLAN, {**m.local_plan_payload(t, 0, plan), "cycle_ms": cycle_ms, "inputs": self.inputs_ref(),
                       "settings": self.settings})]
        out += self._observed_out(t)
        self._unmapped += clouds  # into the voxel map by map_voxels, once this tick's messages are out
        out += self._route_blocked(t, plan, vs)
        for detail in ([self._limited] if self._limited is not None else []) + list(self._limited_z.values()):
            out.append((EVENT, {"stamp": t, "source": "planner_local", "kind": "SPEED_LIMITED", "detail": detail}))
        self._limited, self._limited_z = None, {}
        if plan.mode != self.mode:
            out.append((EVENT, {"stamp": t, "source": "planner_local", "kind": "MODE",
                                "detail": {"mode": plan.mode, "previous": self.mode, "reason": plan.reason}}))
            self.mode = plan.mode
        if plan.mode == "GOAL_REACHED" and not self._goal_sent:
            out.append((EVENT, {"stamp": t, "source": "planner_local", "kind": "GOAL_REACHED", "detail": {}}))
            self._goal_sent = True
        return out
