"""Sensor service: LiDAR scans and tracks at 10 Hz of simulated time, every obstacle's truth (DESIGN.md 4)."""

from __future__ import annotations

import math
import sys
import threading

import numpy as np

from runtime.service import run_service
from services.sensor_sim.lidar import LidarParams, LidarSim
from shared import messages as m
from shared.timeline import Timeline
from shared.planning.params import parse_settings, replace_from_strings


def main(ctx) -> int:
    settings = parse_settings(ctx.settings)
    params = replace_from_strings(LidarParams(), settings, "lidar.")
    lidar = LidarSim(ctx.world, params)
    rng = np.random.default_rng(0)
    scan_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/sensor/scan"))
    tracks_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/sensor/tracks"))
    truth_pub = ctx.bus.publisher("agpf/sim/truth")
    latest = {}
    lock = threading.Lock()
    period = 1.0 / params.rate_hz
    state = {"next": 0.0}
    timeline = Timeline()

    def on_state(key, msg):
        with lock:
            latest["state"] = msg

    def on_clock(key, msg):
        t_clock = msg["stamp"]
        with lock:
            if not timeline.accept(t_clock):
                ctx.reject(key, f"stamp {t_clock:.3f} is not on the clock's timeline (latest {timeline.latest:.3f})")
                return
            if t_clock + 1e-9 < state["next"] - period - 1e-9:
                state["next"] = 0.0  # the clock restarted
            vs = latest.get("state")
            if vs is None or t_clock + 1e-9 < state["next"]:
                return
            state["next"] = (math.floor(t_clock / period + 1e-9) + 1) * period
            ctx.t = t_clock
        # [decision] the world's time (motion start_s) counts from the start of the mission: the vehicle
        # at its altitude, as in `agpf sim`; take-off time does not shift the scenario
        t0 = vs.get("mission_start_s")
        t = max(t_clock - t0, 0.0) if t0 is not None else 0.0
        pos = np.array(vs["position"], dtype=float)
        ranges = lidar.scan(t, pos, vs["yaw_rad"], rng)
        angles = params.beam_angles_rad()
        scan_pub.put(m.scan_payload(t_clock, 0, ranges, float(angles[0]), math.radians(params.angle_increment_deg), pos,
                                    vs["yaw_rad"], params.range_m))
        tracks_pub.put(m.tracks_payload(t_clock, 0, lidar.tracks(t, pos, rng)))
        truth_pub.put({"stamp": t_clock, "obstacles": [
            {"id": o.id, "position": o.center_at(t).tolist(), "velocity": o.velocity_at(t).tolist()}
            for o in ctx.world.obstacles]})

    ctx.bus.subscribe(ctx.key("agpf/{vid}/vehicle/state"), on_state)
    ctx.bus.subscribe("agpf/sim/clock", on_clock)
    while not ctx.stop.wait(0.25):  # with a timeout: SIGTERM may land on a Zenoh thread, and a wait without
        pass                        # one would never see the handler run (it kept an orphan alive once)
    return 0


def cli(argv=None) -> int:
    return run_service("sensor_sim", argv, main, __doc__)


if __name__ == "__main__":
    sys.exit(cli())
