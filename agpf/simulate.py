"""`agpf sim`: the five services' own nodes in one process, on simulated time, over an in-memory bus.

The mission loop is the system's: vehicle_sim's node (mission sequencer,
setpoint guard, braking hold, landing) talks MAVLink 2 to the internal
autopilot, over an in-memory link instead of a UDP socket (the same packets);
sensor_sim's, planner_local's and planner_global's nodes are served from their
declared inputs and outputs (`runtime.service.serve_node`, as their shells
do) on a `MemoryBus` that carries the same validated messages as Zenoh. The
autopilot sets the clock: on each LOCAL_POSITION_NED at least a setpoint
period after the last tick, vehicle_sim's node ticks (its vehicle/state, then
agpf/sim/clock); sensor_sim scans on the clock, planner_local plans on the
state, exactly as the services do. The mission goal is put on mission/goal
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
import math
import time
from dataclasses import dataclass, field

import numpy as np

from agpf.outcome import FleetOutcome, SimRun
from runtime.bus import MemoryBus
from runtime.service import serve_node
from services.planner_global.node import GlobalNode, global_params
from services.planner_local.core import LocalParams
from services.planner_local.node import LocalNode
from services.planner_local.perception import PerceptionParams
from services.sensor_sim.lidar import LidarParams
from services.sensor_sim.node import SensorNode
from services.vehicle_sim.autopilot import AutopilotParams, InternalAutopilot
from services.vehicle_sim.estimate import StateEstimate, StateNoise
from services.vehicle_sim.mavlink_link import MemoryMavlink
from services.vehicle_sim.node import CLOCK, EVENT, VehicleNode
from services.vehicle_sim.offboard import OffboardClient
from services.vehicle_sim.quad import QuadParams
from shared.errors import ParameterError
from shared.fleet import STATES, TRUTHS, Peers, instance_seed, phase_fraction, vid_of
from shared.noise import expand_noise
from shared.planning.metrics import latency_summary
from shared.planning.params import PlannerParams, parse_settings, replace_from_strings
from shared.world.model import World, known_document

GOAL = "agpf/{vid}/mission/goal"
REPUBLISH_S = 1.0  # planner_global's republishing period (the service's: once a second of sim time)
TAKEOFF_AND_LANDING_S = 60.0  # sim time allowed besides the mission's own limit (preflight, climb, landing)
# the services' loggers: their INFO lines (take-off, arming, landing) are for a live system; a simulated run
# shows its warnings only, unless the root logger is at DEBUG (agpf -v sim ...)
SERVICE_LOGGERS = ("agpf.autopilot", "agpf.vehicle_sim", "agpf.sensor_sim", "agpf.planner_local",
                   "agpf.planner_global")


@dataclass(frozen=True)
class SimParams:
    """The simulator's own settings (`--set sim.NAME=VALUE`)."""

    plan_rate_hz: float = 10.0  # local planner cycles per second (paper: 2 Hz)
    setpoint_rate_hz: float = 50.0  # vehicle_sim's ticks at most this often (on the autopilot's 30 Hz position)
    vehicle_radius_m: float = 0.3  # the vehicle's collision sphere
    time_limit_s: float = 0.0  # mission time; 0 = 3 x the global path at cruise speed + 30 s
    record_hz: float = 10.0  # trajectory samples per second in the result
    rejoin_tol_m: float = 0.3  # back on the global path within this distance
    seed: int = 0  # seeds the LiDAR's and the state's noise (off by default: --set noise=realistic)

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
    state: StateNoise = field(default_factory=StateNoise)
    global_: PlannerParams = field(default_factory=PlannerParams)
    items: dict[str, list[str]] = field(default_factory=dict)  # the NAME=VALUE items per group, as given

    @classmethod
    def from_list(cls, items: list[str] | None) -> "Settings":
        groups: dict[str, dict[str, str]] = {"local": {}, "sim": {}, "quad": {}, "lidar": {}, "state": {},
                                             "perception": {}, "global": {}, "fleet": {}}
        for name, value in parse_settings(expand_noise(items)).items():
            prefix, _, rest = name.partition(".")
            if rest and prefix in groups:
                groups[prefix][rest] = value
            else:
                groups["local"][name] = value
        out = cls()
        out.local = out.local.with_settings(groups["local"])
        out.global_ = global_params(groups["global"])[0]  # bad input (either kind): said here
        replace_from_strings(PerceptionParams(), groups["perception"], "perception.")  # bad input: said here
        for name, value in groups["fleet"].items():
            if name != "share_states" or value.strip().lower() not in ("true", "false", "1", "0"):
                raise ParameterError(f"fleet.{name}", "the fleet's one setting is share_states=true|false")
        for key in ("sim", "quad", "lidar", "state"):
            current = getattr(out, key)
            setattr(out, key, replace_from_strings(current, groups[key], f"{key}."))
        out.items = {k: [f"{n}={v}" for n, v in g.items()] for k, g in groups.items()}
        for key in ("lidar", "state"):  # sim.seed seeds the noise unless a seed of its own is given
            if "seed" not in groups[key]:
                setattr(out, key, dataclasses.replace(getattr(out, key), seed=out.sim.seed))
        return out


class SimVehicle:
    """One vehicle's nodes in the in-process system: its autopilot behind MAVLink and its four services' nodes."""

    def __init__(self, system: "InProcessSystem", world: World, vid: str, instance: int, planner: str,
                 settings: Settings, fleet: bool):
        S, bus = settings, system.bus
        self.vid, self.world = vid, world
        origin = np.array([world.start[0], world.start[1], 0.0])
        sysid = instance + 1  # PX4 multi-vehicle: MAV_SYS_ID = instance + 1
        autopilot_end, companion_end = MemoryMavlink.pair((sysid, 1), (255, 190))
        self.autopilot = InternalAutopilot(home_enu=origin, quad_params=S.quad, link=autopilot_end,
                                           params=AutopilotParams(system_id=sysid))
        self.client = OffboardClient(origin_enu=origin, link=companion_end, target_system=sysid)
        doc = world.document if world.document is not None else {}
        local_items = S.items.get("local", []) + [f"perception.{item}" for item in S.items.get("perception", [])] \
            + [f"fleet.{item}" for item in S.items.get("fleet", [])] \
            + [f"plan_rate_hz={S.sim.plan_rate_hz:g}", f"planner={planner}"]
        # each vehicle's noise its own stream: the first keeps the seed as given (a single vehicle's as before)
        state_noise = dataclasses.replace(S.state, seed=instance_seed(S.state.seed, instance))
        self.vehicle = VehicleNode(world, self.client, estimator=StateEstimate(state_noise))
        self.global_ = GlobalNode(world, S.items.get("global", []), known_document(doc))
        self.sensor = SensorNode(world, S.lidar, seed=instance_seed(S.lidar.seed, instance),
                                 peers=system.truths, obstacle_truth=instance == 0, vid=vid,
                                 phase=phase_fraction(world, vid))
        self.local = LocalNode(world, local_items, known=self.global_.known if not S.items.get("global") else None,
                               phase=phase_fraction(world, vid))
        key, lock = (lambda template: template.format(vid=vid)), contextlib.nullcontext()
        self.vehicle_pubs = serve_node(bus, self.vehicle, key, lock)
        self.global_pubs = serve_node(bus, self.global_, key, lock)
        serve_node(bus, self.sensor, key, lock, lambda name, msg: self.sensor.tick(msg["stamp"])
                   if name == "clock" else [])
        serve_node(bus, self.local, key, lock, lambda name, msg: self.local.tick(msg["stamp"])
                   if name == "state" else [])
        if fleet:  # the others' states: cooperative tracks (fleet.share_states)
            bus.subscribe(STATES, lambda k, msg: self.local.on_peer_state(vid_of(k), msg)
                          if vid_of(k) != vid else None)
        self.goal_pub = bus.publisher(key(GOAL))
        self.goal_put = False


class InProcessSystem:
    """The five services' nodes wired on one MemoryBus, with the internal autopilot behind MAVLink; a fleet world
    has every vehicle's, on one clock (their autopilots step in lockstep, as PX4 SITL instances under one
    simulator)."""

    def __init__(self, world: World, planner: str, settings: Settings, vid: str = "uav0", record=None):
        S = settings
        self.world, self.sim = world, S.sim
        self.bus = MemoryBus(keep_log=False)
        vids = world.vids if world.vehicles else [vid]
        self.fleet = FleetOutcome(world, vids, S.sim.vehicle_radius_m, S.sim.record_hz, S.sim.rejoin_tol_m)
        self.fleet.subscribe(self.bus)  # first: it sees each message before any node answers it
        self.recording = record
        self._log_ns = -1
        if record is not None:
            self.bus.subscribe_raw("agpf/**", self._record)
        self.truths = Peers() if world.is_fleet else None
        if self.truths is not None:
            self.bus.subscribe(TRUTHS, self.truths.on_message)
        self.vehicles = [SimVehicle(self, world.for_vehicle(v), v, i, planner, S,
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
        next_tick, next_republish = 0.0, 0.0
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
                    v.goal_pub.put({"stamp": 0.0, "position": [float(c) for c in v.world.goal[:2]]})
                    v.goal_put = True
            republish = t + 1e-9 >= next_republish
            if republish:
                next_republish = t + REPUBLISH_S
            for v in self.vehicles:
                if republish:
                    for template, payload in v.global_.republish():
                        v.global_pubs[template].put(payload)
                for template, payload in v.global_.replan_if_due():  # the service checks as often (its thread)
                    v.global_pubs[template].put(payload)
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
            ended = {vid: o.landed_at_goal(self.fleet.goal_of(vid))
                     for vid, o in missions.items()}
            if all(ended.values()):
                return "landed at the goal"
            if fleet.collided:
                return "collision"
            if all(ended[vid] or o.gave_up() for vid, o in missions.items()):
                return "landed away from the goal"
            if self.outcome.world_time(t) >= mission_limit_s or t >= mission_limit_s + TAKEOFF_AND_LANDING_S:
                return f"time limit {mission_limit_s:.0f} s"


def run_sim(world: World, planner: str = "agpf", settings: Settings | None = None, record=None,
            observers=()) -> SimRun:
    """Fly the world's mission through the services' nodes; returns the result of DESIGN.md section 2 and
    the series behind it. `record`: a runtime.mcap_io.Recording that receives every message; `observers`:
    objects whose `subscribe(bus)` listens too (agpf.perception_score.PerceptionScore)."""
    S = settings or Settings()
    S.sim.validate()
    wall0 = time.perf_counter()
    system = InProcessSystem(world, planner, S, record=record)
    for observer in observers:
        observer.subscribe(system.bus)
    with _services_quiet():
        reason = system.run(lambda length_m: S.sim.time_limit_s or 3.0 * length_m / S.local.cruise_mps + 30.0,
                            extend=not S.sim.time_limit_s)
    wall = time.perf_counter() - wall0
    result = system.fleet.result()
    began, ended = system.mission_wall
    result.update(reason=reason, wall_s=wall, planner=planner, world=world.name, plan_rate_hz=S.sim.plan_rate_hz,
                  sim_clock_s=system.t, perception_ms=latency_summary(system.local.perception_ms),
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
    settings = Settings.from_list(["sim.time_limit_s=3"])
    run_sim(world, "agpf", settings)
