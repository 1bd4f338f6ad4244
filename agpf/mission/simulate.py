"""`agpf sim`: the five services' own nodes in one process, on simulated time, over an in-memory bus.

The mission loop is the system's: vehicle_sim's node (mission sequencer,
setpoint guard, braking hold, landing) talks MAVLink 2 to the internal
autopilot, over an in-memory link instead of a UDP socket (the same packets);
every node runs from its declarations (its inputs, triggers and outputs) under
`runtime.executor.SimExecutor`, the simulated-time twin of the services'
`LiveExecutor`, on a `MemoryBus` that carries the same validated messages as
Zenoh. The autopilot sets the clock: on each LOCAL_POSITION_NED at least a
setpoint period after the last tick, vehicle_sim's node ticks (its
vehicle/state, then agpf/sim/clock); sensor_sim scans on the clock,
planner_local plans on the state, planner_global replans when due and
republishes once a second on the clock, exactly as the services do. The mission goal is put on mission/goal
once the vehicle reports, as the supervisor does. Nothing waits for the wall
clock: it runs as fast as the CPU allows.

The outcome is `agpf.outcome.FleetOutcome` (one MissionOutcome per vehicle), as for `agpf up`; `--record`
writes every message to MCAP like the recorder (log time = sim time).

A fleet world (`vehicles`) puts every vehicle's nodes on the one bus: their autopilots step in lockstep on one
clock (each tick: every vehicle's truth and state, then one agpf/sim/clock, then the events), vehicle i's
autopilot is MAVLink system i + 1, each sensor node sees the others' bodies (their truths), and each
planner_local node hears the others' states (fleet.share_states).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time

import numpy as np

from agpf.mission.outcome import FleetOutcome, SimRun
from runtime.bus import MemoryBus
from runtime.executor import SimExecutor
from services.settings import Settings, parse_tree
from services.planner_global.node import GlobalNode
from services.planner_local.node import LocalNode
from services.sensor_sim.node import SensorNode
from services.vehicle_sim.autopilot import AutopilotParams, InternalAutopilot
from services.vehicle_sim.estimate import StateEstimate
from services.vehicle_sim.mavlink_link import MemoryMavlink
from services.vehicle_sim.node import CLOCK, EVENT, VehicleNode
from services.vehicle_sim.offboard import OffboardClient
from shared import messages as m
from shared.errors import ParameterError
from shared.fleet import Peers, instance_seed, phase_fraction
from shared.planning.metrics import latency_summary
from shared.world.model import VEHICLE_RADIUS_M, World, known_document

GOAL = "agpf/{vid}/mission/goal"
TAKEOFF_AND_LANDING_S = 60.0  # sim time allowed besides the mission's own limit (preflight, climb, landing)
# the services' loggers: their INFO lines (take-off, arming, landing) are for a live system; a simulated run
# shows its warnings only, unless the root logger is at DEBUG (agpf -v sim ...)
SERVICE_LOGGERS = ("agpf.autopilot", "agpf.vehicle_sim", "agpf.sensor_sim", "agpf.planner_local",
                   "agpf.planner_global")


class SimVehicle:
    """One vehicle's nodes in the in-process system: its autopilot behind MAVLink and its four services' nodes."""

    def __init__(self, system: "InProcessSystem", world: World, vid: str, instance: int, settings: Settings,
                 fleet: bool):
        S, bus = settings, system.bus
        self.vid, self.world = vid, world
        origin = world.boot_position
        sysid = instance + 1  # PX4 multi-vehicle: MAV_SYS_ID = instance + 1
        autopilot_end, companion_end = MemoryMavlink.pair((sysid, 1), (255, 191))
        self.autopilot = InternalAutopilot(home_enu=origin, quad_params=S.get("quad"), link=autopilot_end,
                                           params=AutopilotParams(system_id=sysid), ground=world.ground_at,
                                           geo=world.geo, fence=world.geofence)
        self.client = OffboardClient(origin_enu=origin, link=companion_end, target_system=sysid)
        doc = world.document if world.document is not None else {}
        lidar, state = S.get("lidar"), S.get("state")
        # each vehicle's noise its own stream: the first keeps the seed as given (a single vehicle's as before)
        state_noise = dataclasses.replace(state, seed=instance_seed(state.seed, instance))
        self.vehicle = VehicleNode(world, self.client, estimator=StateEstimate(state_noise))
        self.global_ = GlobalNode(world, S.read_by("planner_global"), known_document(doc))
        self.sensor = SensorNode(world, lidar, seed=instance_seed(lidar.seed, instance),
                                 peers=Peers() if fleet else None, obstacle_truth=instance == 0, vid=vid,
                                 phase=phase_fraction(world, vid))
        self.local = LocalNode(world, S.read_by("planner_local"),
                               known=self.global_.known if not S.items("global") else None,
                               phase=phase_fraction(world, vid))
        key = lambda template: template.format(vid=vid)  # noqa: E731
        # every node from its declarations (its inputs, triggers and outputs), as the services run them; a fleet's
        # nodes also hear the other vehicles (their truths for the sensor, their states for the planner)
        executor = system.executor
        self.vehicle_pubs = executor.serve(self.vehicle, key)
        executor.serve(self.global_, key)
        executor.serve(self.sensor, key, own_vid=vid, peers=fleet)
        executor.serve(self.local, key, own_vid=vid, peers=fleet)
        self.goal_pub = bus.publisher(key(GOAL))
        self.goal_put = False


class InProcessSystem:
    """The five services' nodes wired on one MemoryBus, with the internal autopilot behind MAVLink; a fleet world
    has every vehicle's, on one clock (their autopilots step in lockstep, as PX4 SITL instances under one
    simulator)."""

    def __init__(self, world: World, settings: Settings, vid: str = "uav0", record=None):
        S = settings
        self.world, self.sim = world, S.get("sim")
        self.bus = MemoryBus(keep_log=False)
        vids = world.vids if world.vehicles else [vid]
        self.fleet = FleetOutcome(world, vids, VEHICLE_RADIUS_M, self.sim.record_hz, self.sim.rejoin_tol_m)
        self.fleet.subscribe(self.bus)  # first: it sees each message before any node answers it
        self.recording = record
        self._log_ns = -1
        if record is not None:
            self.bus.subscribe_raw("agpf/**", self._record)
        self.executor = SimExecutor(self.bus)
        self.vehicles = [SimVehicle(self, world.for_vehicle(v), v, i, S,
                                    world.is_fleet) for i, v in enumerate(vids)]
        first = self.vehicles[0]  # a single vehicle's system, as callers know it
        self.vid, self.outcome = first.vid, self.fleet.missions[first.vid]
        self.autopilot, self.client, self.vehicle = first.autopilot, first.client, first.vehicle
        self.global_, self.sensor, self.local = first.global_, first.sensor, first.local
        self.clock_pub = self.bus.publisher(CLOCK)
        self.t = 0.0
        self.mission_wall = [None, None]  # wall clock when the mission began (at altitude) and when it ended

    def _record(self, key: str, data: bytes, encoding: str) -> None:
        # log time = sim time, nudged by 1 ns per message so that the file keeps the order of publication
        self._log_ns = max(int(round(self.t * 1e9)), self._log_ns + 1)
        self.recording.add(key, data, log_time_ns=self._log_ns)

    def _advance(self) -> None:
        """Every autopilot on to the next telemetry message of any: one clock, in lockstep."""
        if len(self.vehicles) == 1:
            self.autopilot.advance_to_next_message()
            return
        steps = min(v.autopilot._steps_to_next_message() for v in self.vehicles)
        for v in self.vehicles:
            v.autopilot.advance(steps * v.autopilot.quad.dt_s)

    def _tick(self, t: float) -> None:
        """Each vehicle's tick. One vehicle: its messages as vehicle_sim sends them. A fleet: every vehicle's truth
        and state, then the one clock tick, then the events (whoever acts on tick t holds every state of t)."""
        if len(self.vehicles) == 1:
            v = self.vehicles[0]
            for template, payload in v.vehicle.tick(t):  # vehicle/state before agpf/sim/clock, as the service
                v.vehicle_pubs[template].put(payload)
            return
        later, clock = [], None
        for v in self.vehicles:
            for template, payload in v.vehicle.tick(t):
                if template == CLOCK:
                    clock = payload
                elif template == EVENT:
                    later.append((v, template, payload))
                else:
                    v.vehicle_pubs[template].put(payload)
        self.clock_pub.put(clock)
        for v, template, payload in later:
            v.vehicle_pubs[template].put(payload)

    def run(self, limit_of, extend: bool = True) -> str:
        """Fly until every vehicle lands at its goal, one collides, or time runs out; returns why it stopped.

        `limit_of(global_length_m)` is the mission's time limit once the global path is known; with `extend`, a
        replanned route extends it to its own time plus the limit of its length (a fleet: the longest)."""
        period = 1.0 / self.sim.setpoint_rate_hz
        fleet, first = self.fleet, self.vehicles[0]
        next_tick = 0.0
        limits = {v.vid: [0.0, None, 0.0] for v in self.vehicles}  # limit, the path it is for, the first limit
        while True:
            self._advance()
            for v in self.vehicles:
                v.client.poll(v.autopilot.time_s)
            t = first.client.time_boot_s
            if any(v.client.position is None for v in self.vehicles) or t + 1e-9 < next_tick:
                continue
            next_tick, self.t = t + period, t
            self._tick(t)
            for v in self.vehicles:
                if not v.goal_put:  # the supervisor's announce, once the vehicle reports: planned from where it is
                    v.goal_pub.put({"stamp": 0.0, "position": m.goal_position(v.world.goal, v.world.altitude_m)})
                    v.goal_put = True
            missions = fleet.missions
            if self.mission_wall[0] is None and self.outcome.mission_t0 is not None:
                self.mission_wall[0] = time.perf_counter()
            if self.mission_wall[1] is None and all(o.landing or o.landed for o in missions.values()):
                self.mission_wall[1] = time.perf_counter()
            for v in self.vehicles:
                path, lim = v.global_.latest_path, limits[v.vid]
                if path is not None and not path["success"]:
                    return f"global plan failed: {path['reason']}" if len(self.vehicles) == 1 \
                        else f"global plan failed for {v.vid}: {path['reason']}"
                if path is not None and path is not lim[1]:
                    out = missions[v.vid]
                    begun = max(out.world_time(t), 0.0) if path.get("trigger") and extend else 0.0
                    lim[2] = lim[2] or limit_of(path["length_m"])
                    # a new route extends the limit, never past 3 x the first (a planner that keeps changing its
                    # mind must still end)
                    lim[0] = min(max(lim[0], begun + limit_of(path["length_m"])), 3.0 * lim[2])
                    lim[1] = path
            mission_limit_s = max(lim[0] for lim in limits.values())
            reason = fleet.ended()
            if reason is not None:
                return reason
            if self.outcome.world_time(t) >= mission_limit_s or t >= mission_limit_s + TAKEOFF_AND_LANDING_S:
                return f"time limit {mission_limit_s:.0f} s"


def run_sim(world: World, planner: str | None = None, settings: Settings | None = None, record=None,
            observers=()) -> SimRun:
    """Fly the world's mission through the services' nodes; returns the result of docs/design.md ("agpf sim")
    and the series behind it. `planner` (agpf or apf) sets local.planner; `record`: a runtime.mcap_io.Recording
    that receives every message; `observers`: objects whose `subscribe(bus)` listens too
    (agpf.perception_score.PerceptionScore)."""
    S = settings or parse_tree()
    if planner is not None:
        S = parse_tree(S.items() + [f"local.planner={planner}"])
    (local, run), sim = S.get("local"), S.get("sim")
    planner = run.planner
    if run.plan_rate_hz > sim.setpoint_rate_hz:
        raise ParameterError("local.plan_rate_hz", f"must not exceed sim.setpoint_rate_hz ({sim.setpoint_rate_hz:g})")
    wall0 = time.perf_counter()
    system = InProcessSystem(world, S, record=record)
    for observer in observers:
        observer.subscribe(system.bus)
    with _services_quiet():
        reason = system.run(lambda length_m: sim.time_limit_s or 3.0 * length_m / local.cruise_mps + 30.0,
                            extend=not sim.time_limit_s)
    wall = time.perf_counter() - wall0
    result = system.fleet.result()
    began, ended = system.mission_wall
    result.update(reason=reason, wall_s=wall, planner=planner, world=world.name, plan_rate_hz=run.plan_rate_hz,
                  sim_clock_s=system.t, perception_ms=latency_summary(system.local.perception_ms),
                  handler_errors=system.bus.handler_errors,  # a node that raised (logged): none expected
                  mission_wall_s=(ended or time.perf_counter()) - began if began is not None else None)
    return system.fleet.run(result)


@contextlib.contextmanager
def _services_quiet():
    if logging.getLogger().getEffectiveLevel() <= logging.DEBUG:
        yield
        return
    loggers = [logging.getLogger(name) for name in SERVICE_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.WARNING)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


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
    run_sim(world, "agpf", parse_tree(["sim.time_limit_s=3"]))
    from services.sensor_sim.lidar3d import CloudSim, band_scan
    from shared.lidar import LidarParams
    from shared.voxels import VoxelMap

    params = LidarParams(model="vlp16")  # the 3-D LiDAR's kernels: one cloud, its band, the voxel map
    cloud = CloudSim(world, params).cloud(0.0, world.start)
    band_scan(cloud, params, height_m=float(world.start[2]))
    VoxelMap([0.0, 0.0, 0.0], [8.0, 4.0, 3.0]).integrate(world.start, cloud.astype(float) + world.start)
