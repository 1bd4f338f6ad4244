"""sensor_sim without the bus: vehicle states and clock ticks in, scans, tracks and truth out (pure, clock-free).

The node scans at the LiDAR's rate (`rate_hz`, 10 Hz) of sim time: a tick at or
after the next due time gives a scan from the latest vehicle state. A clock that
starts again (vehicle_sim restarted) restarts the schedule. The world's time
(obstacle motion, `start_s`) counts from the mission start that the vehicle
state names (`mission_start_s`): the vehicle at its altitude, as in `agpf sim`,
so take-off time does not shift the scenario, and a restarted sensor_sim keeps
the world's time.
"""

from __future__ import annotations

import math

import numpy as np

from services.sensor_sim.lidar import LidarParams, LidarSim
from shared import messages as m
from shared.timeline import Timeline, world_time

SCAN, TRACKS, TRUTH = "agpf/{vid}/sensor/scan", "agpf/{vid}/sensor/tracks", "agpf/sim/truth"


class SensorNode:
    # what the node reads (key template -> name, handler) and writes; its shell subscribes and publishes from this
    INPUTS = {"agpf/sim/clock": ("clock", "on_clock"), "agpf/{vid}/vehicle/state": ("state", "on_state")}
    OUTPUTS = (SCAN, TRACKS, TRUTH)

    def __init__(self, world, params: LidarParams | None = None, seed: int = 0):
        self.world = world
        self.params = params or LidarParams()
        self.lidar = LidarSim(world, self.params)
        self.rng = np.random.default_rng(seed)
        self.period = 1.0 / self.params.rate_hz
        self.timeline = Timeline()
        self.state: dict | None = None
        self._next = 0.0
        self._due: float | None = None  # the tick accepted by on_clock, for tick()

    def on_state(self, msg: dict) -> str | None:
        self.state = msg
        return None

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
        """The messages of tick t (key template, payload without seq): a scan, tracks and truth when one is due."""
        if self.state is None or self._due != t or t + 1e-9 < self._next:
            return []
        self._next = (math.floor(t / self.period + 1e-9) + 1) * self.period
        vs = self.state
        world_t = world_time(t, vs.get("mission_start_s"))
        pos = np.array(vs["position"], dtype=float)
        p = self.params
        ranges = self.lidar.scan(world_t, pos, vs["yaw_rad"], self.rng)
        angles = p.beam_angles_rad()
        return [
            (SCAN, m.scan_payload(t, 0, ranges, float(angles[0]), math.radians(p.angle_increment_deg), pos,
                                  vs["yaw_rad"], p.range_m)),
            (TRACKS, m.tracks_payload(t, 0, self.lidar.tracks(world_t, pos, self.rng))),
            (TRUTH, {"stamp": t, "obstacles": [
                {"id": o.id, "position": o.center_at(world_t).tolist(), "velocity": o.velocity_at(world_t).tolist()}
                for o in self.world.obstacles]}),
        ]
