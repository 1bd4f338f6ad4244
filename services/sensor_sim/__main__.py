"""Sensor service: LiDAR scans and tracks at 10 Hz of simulated time, every obstacle's truth (DESIGN.md 4).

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
    node = SensorNode(ctx.world, params)
    pubs = {template: ctx.bus.publisher(ctx.key(template)) for template in node.OUTPUTS}
    lock = threading.Lock()

    def handler(name: str, method):
        def on_message(key, msg):
            with lock:
                why = method(msg)
                out = [] if why or name != "clock" else node.tick(msg["stamp"])
                if out:
                    ctx.t = msg["stamp"]
            if why:
                ctx.reject(key, why)
            for template, payload in out:
                pubs[template].put(payload)
        return on_message

    for template, (name, method) in node.INPUTS.items():
        ctx.bus.subscribe(ctx.key(template), handler(name, getattr(node, method)))
    while not ctx.stop.wait(0.25):  # with a timeout: SIGTERM may land on a Zenoh thread, and a wait without
        pass                        # one would never see the handler run (it kept an orphan alive once)
    return 0


def cli(argv=None) -> int:
    return run_service("sensor_sim", argv, main, __doc__)


if __name__ == "__main__":
    sys.exit(cli())
