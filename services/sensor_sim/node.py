"""sensor_sim without the bus: the vehicle's truth and estimate and clock ticks in, scans and truth out (pure,
clock-free).

The node scans at the LiDAR's rate (`rate_hz`, 10 Hz) of sim time: a tick at or
after the next due time gives a scan. The rays leave from the vehicle's true
pose (agpf/sim/truth/<vid>, vehicle_sim's); the scan carries the pose the
vehicle's estimator gave at that time (vehicle/state), as a LiDAR driver stamps
its scans with the navigation solution: a planner sees the ranges and the
estimate, never the truth. A clock that starts again (vehicle_sim restarted)
restarts the schedule. The world's time (obstacle motion, `start_s`) counts
from the mission start that the vehicle state names (`mission_start_s`): the
vehicle at its altitude, as in `agpf sim`, so take-off time does not shift the
scenario, and a restarted sensor_sim keeps the world's time.

With a 3-D LiDAR (`lidar.model`, not planar) each scan is a point cloud
(sensor/cloud), and the scan is that cloud's flight band (lidar3d.band_scan):
[decision] the band is cut here, as a pointcloud_to_laserscan node beside a
LiDAR driver does, so that the planners and their replay read scans whatever
the sensor.

There are no tracks here: moving obstacles are what planner_local's perception
makes of the scans (services/planner_local/perception.py).

In a fleet, the other vehicles' bodies are in the scan: spheres of VEHICLE_RADIUS_M at their true poses
(`peers`: their agpf/sim/truth/<vid> within TRUTH_AGE_S of the tick), ray-cast as the obstacles are.
"""

from __future__ import annotations

import math

import numpy as np

from services.sensor_sim.lidar import LidarParams, LidarSim
from services.sensor_sim.lidar3d import CloudSim, band_scan
from shared import messages as m
from shared.schedule import Trigger
from shared.timeline import Timeline, world_time

SCAN, CLOUD, TRUTH = "agpf/{vid}/sensor/scan", "agpf/{vid}/sensor/cloud", "agpf/sim/truth"
TRUTH_AGE_S = 0.1  # the vehicle's truth is used within this of the tick (vehicle_sim sends it with the tick)


class SensorNode:
    # what the node reads (key template -> name, handler) and writes; its shell subscribes and publishes from this
    INPUTS = {"agpf/sim/clock": ("clock", "on_clock"), "agpf/{vid}/vehicle/state": ("state", "on_state"),
              "agpf/sim/truth/{vid}": ("vehicle_truth", "on_vehicle_truth")}
    OUTPUTS = (CLOUD, SCAN, TRUTH)
    TRIGGERS = (Trigger("clock", "tick"),)  # each clock tick: a scan when one is due (runtime/executor.py)
    PEERS = ("agpf/sim/truth/*", "on_peer_truth")  # a fleet: every vehicle's truth (the others are in the scan)

    def __init__(self, world, params: LidarParams | None = None, seed: int | None = None, peers=None,
                 obstacle_truth: bool = True, vid: str = "uav0", phase: float = 0.0):
        """`peers`: a shared.fleet.Peers of every vehicle's truth (a fleet: the others, not `vid`, are in the scan);
        `obstacle_truth`: this node publishes agpf/sim/truth (one node of a fleet does); `phase`: where in each
        scan period the scans fall, as a fraction of it (shared.fleet.phase_fraction)."""
        self.world = world
        self.vid = vid
        self.peers = peers
        self.obstacle_truth = obstacle_truth
        self.params = params or LidarParams()
        self.lidar = LidarSim(world, self.params) if self.params.spinning is None else CloudSim(world, self.params)
        self.rng = np.random.default_rng(self.params.seed if seed is None else seed)
        self.period = 1.0 / self.params.rate_hz
        self.phase_s = phase * self.period
        self.timeline = Timeline()
        self.state: dict | None = None  # the estimate: what the scan is stamped with
        self.truth: dict | None = None  # where the rays leave from
        self._next = 0.0
        self._due: float | None = None  # the tick accepted by on_clock, for tick()
        self._static_truth: list | None = None  # the static obstacles' agpf/sim/truth entries (None: a mover's)

    def on_state(self, msg: dict) -> str | None:
        self.state = msg
        return None

    def on_vehicle_truth(self, msg: dict) -> str | None:
        latest = self.timeline.latest
        if latest is not None and not latest - TRUTH_AGE_S <= msg["stamp"] <= latest + TRUTH_AGE_S:
            return f"stamp {msg['stamp']:.3f} is not near the clock's {latest:.3f}"
        self.truth = msg
        return None

    def on_peer_truth(self, vid: str, msg: dict) -> None:
        """Another vehicle's true state (a fleet): its body is in this vehicle's scan."""
        if self.peers is not None:
            self.peers.add(vid, msg)

    def on_clock(self, msg: dict) -> str | None:
        """Take a clock tick (None) or say why it is refused."""
        t = msg["stamp"]
        if not self.timeline.accept(t):
            return f"stamp {t:.3f} is not on the clock's timeline (latest {self.timeline.latest:.3f})"
        if t + 1e-9 < self._next - self.period - 1e-9:
            self._next = 0.0  # the clock restarted
        self._due = t
        return None

    def tick(self, t: float) -> list[tuple[str, dict]]:
        """The messages of tick t (key template, payload without seq): a scan and truth when one is due."""
        if self.state is None or self._due != t or t + 1e-9 < self._next:
            return []
        fresh = self.truth is not None and abs(self.truth["stamp"] - t) <= TRUTH_AGE_S
        true = self.truth if fresh else self.state  # a vehicle_sim without truth: its state
        self._next = (math.floor((t - self.phase_s) / self.period + 1e-9) + 1) * self.period + self.phase_s
        world_t = world_time(t, true.get("mission_start_s"))
        p = self.params
        others = [msg["position"] for msg in self.peers.newest(t, False, TRUTH_AGE_S, exclude=self.vid).values()] \
            if self.peers is not None else ()
        at, est = np.array(true["position"], dtype=float), np.array(self.state["position"], dtype=float)
        out = []
        if p.spinning is None:
            ranges = self.lidar.scan(world_t, at, true["yaw_rad"], self.rng, others)
        else:  # the cloud, and its flight band as the planners' scan
            points = self.lidar.cloud(world_t, at, true["yaw_rad"], self.rng, others)
            out.append((CLOUD, m.cloud_payload(t, 0, points, est, self.state["yaw_rad"], p.spinning.range_m)))
            ranges = band_scan(points, p, height_m=float(est[2]))
        angles = p.beam_angles_rad()
        out.append((SCAN, m.scan_payload(t, 0, ranges, float(angles[0]), math.radians(p.angle_increment_deg), est,
                                         self.state["yaw_rad"], p.range_m)))
        if self.obstacle_truth:
            out.append((TRUTH, {"stamp": t, "obstacles": self._obstacle_truth(world_t)}))
        return out

    def _obstacle_truth(self, world_t: float) -> list[dict]:
        """Every obstacle's pose and velocity at world time world_t, in the world's order (the static ones' entries
        made once: a terrain of 200 boxes cost 2 ms a scan)."""
        if self._static_truth is None:
            self._static_truth = [None if o.is_moving else {"id": o.id, "position": o.center_at(0.0).tolist(),
                                                            "velocity": [0.0, 0.0, 0.0]} for o in self.world.obstacles]
        return [entry or {"id": o.id, "position": o.center_at(world_t).tolist(),
                          "velocity": o.velocity_at(world_t).tolist()}
                for o, entry in zip(self.world.obstacles, self._static_truth)]
