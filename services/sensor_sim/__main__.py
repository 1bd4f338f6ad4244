"""Sensor service: LiDAR scans at 10 Hz of simulated time, every obstacle's truth (docs/design.md §4).

A thin shell around `SensorNode` (node.py), run by the live executor (runtime/executor.py) from what the node
declares: its inputs (a refused one is counted), its tick on each clock message, what the tick publishes. In a
fleet world it also hears every vehicle's truth (agpf/sim/truth/*): the others' bodies are in each vehicle's scan.
"""

from __future__ import annotations

import sys

from runtime.service import run_service
from services.settings import service_settings
from services.sensor_sim.node import SensorNode
from shared.fleet import Peers, instance_seed, phase_fraction


def main(ctx) -> int:
    params = ctx.settings.get("lidar")
    fleet = ctx.world.is_fleet
    # the noise's seed: lidar.seed (each vehicle of a fleet its own stream, the first the seed as given); a fleet:
    # the other vehicles' bodies are in the scan (their truths, agpf/sim/truth/*, taken at each tick)
    node = SensorNode(ctx.world, params, seed=instance_seed(params.seed, ctx.instance),
                      peers=Peers() if fleet else None, obstacle_truth=ctx.instance == 0, vid=ctx.vid,
                      phase=phase_fraction(ctx.world, ctx.vid))
    ctx.run_node(node, peers=fleet)
    ctx.ready()  # listening: no clock tick of the mission goes unanswered
    ctx.wait()
    return 0


def cli(argv=None) -> int:
    return run_service("sensor_sim", argv, main, __doc__, settings_of=service_settings)


if __name__ == "__main__":
    sys.exit(cli())
