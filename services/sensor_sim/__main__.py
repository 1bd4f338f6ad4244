"""Sensor service: LiDAR scans at 10 Hz of simulated time, every obstacle's truth (DESIGN.md 4).

A thin shell around `SensorNode` (node.py): it subscribes to what the node declares, feeds each message to
its handler (a refused one is counted), and publishes what the node's tick returns. In a fleet world it also
hears every vehicle's truth (agpf/sim/truth/*): the others' bodies are in each vehicle's scan.
"""

from __future__ import annotations

import sys
import threading

from runtime.service import run_service
from services.sensor_sim.lidar import LidarParams
from services.sensor_sim.node import SensorNode
from shared.fleet import TRUTHS, Peers, instance_seed, phase_fraction
from shared.planning.params import parse_settings, replace_from_strings


TRUTHS_KEPT = 256  # every vehicle's truth between two clock ticks (64 vehicles, a few ticks)


def main(ctx) -> int:
    params = replace_from_strings(LidarParams(), parse_settings(ctx.settings), "lidar.")
    lock = threading.Lock()
    fleet = ctx.world.is_fleet
    peers = Peers() if fleet else None  # a fleet: the other vehicles' bodies are in the scan
    # the noise's seed: lidar.seed (each vehicle of a fleet its own stream, the first the seed as given)
    node = SensorNode(ctx.world, params, seed=instance_seed(params.seed, ctx.instance),
                      peers=peers, obstacle_truth=ctx.instance == 0, vid=ctx.vid,
                      phase=phase_fraction(ctx.world, ctx.vid))
    # the vehicles' truths: a Zenoh ring (no Python per sample, no lock in a callback), taken at each tick
    truths = ctx.bus.subscribe_latest(TRUTHS, capacity=TRUTHS_KEPT) if peers is not None else None

    def after(name, msg):
        """A clock tick the node took may be due for a scan (with the others' bodies where they are now)."""
        if name != "clock":
            return []
        for key, truth in (truths.drain() if truths is not None else ()):
            peers.on_message(key, truth)
        out = node.tick(msg["stamp"])
        if out:
            ctx.t = msg["stamp"]
        return out

    ctx.serve_node(node, lock, after)
    while not ctx.stop.wait(0.25):  # with a timeout: SIGTERM may land on a Zenoh thread, and a wait without
        pass                        # one would never see the handler run (it kept an orphan alive once)
    return 0


def cli(argv=None) -> int:
    return run_service("sensor_sim", argv, main, __doc__)


if __name__ == "__main__":
    sys.exit(cli())
