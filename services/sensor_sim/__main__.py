"""Sensor service: LiDAR scans at 10 Hz of simulated time, every obstacle's truth (DESIGN.md 4).

A thin shell around `SensorNode` (node.py): it subscribes to what the node declares, feeds each message to
its handler (a refused one is counted), and publishes what the node's tick returns.
"""

from __future__ import annotations

import sys
import threading

from runtime.service import run_service
from services.sensor_sim.lidar import LidarParams
from services.sensor_sim.node import SensorNode
from shared.planning.params import parse_settings, replace_from_strings


def main(ctx) -> int:
    params = replace_from_strings(LidarParams(), parse_settings(ctx.settings), "lidar.")
    node = SensorNode(ctx.world, params)  # the noise's seed: lidar.seed

    def after(name, msg):
        """A clock tick the node took may be due for a scan."""
        out = node.tick(msg["stamp"]) if name == "clock" else []
        if out:
            ctx.t = msg["stamp"]
        return out

    ctx.serve_node(node, threading.Lock(), after)
    while not ctx.stop.wait(0.25):  # with a timeout: SIGTERM may land on a Zenoh thread, and a wait without
        pass                        # one would never see the handler run (it kept an orphan alive once)
    return 0


def cli(argv=None) -> int:
    return run_service("sensor_sim", argv, main, __doc__)


if __name__ == "__main__":
    sys.exit(cli())
