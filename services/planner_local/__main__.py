"""Local planner service: the AGPF local core at plan_rate_hz of simulated time on the latest inputs.

Publishes plan/local every cycle, streams cmd/setpoint on every tick (each
vehicle state is one tick of the sim clock; the moving setpoint of the current
plan), and events on mode changes and at the goal. Inputs older than the core's `stale_s` make it HOLD.
In a fleet world it hears the other vehicles' vehicle/state too (cooperative tracks, `fleet.share_states`);
`--vid a,b` plans for each of them from this one process (a worker: one thread per vehicle).
"""

from __future__ import annotations

import sys

import numpy as np

from runtime.service import run_service
from services.settings import service_settings
from services.planner_local.core import PlannerInputs, local_planner
from services.planner_local.node import LocalNode
from shared.fleet import phase_fraction

def main(ctx) -> int:
    node = LocalNode(ctx.world, ctx.settings.read_by(ctx.name), phase=phase_fraction(ctx.world, ctx.vid))
    _warm_up(node.known, ctx.world, node.params, node.planner_kind)
    # the node's own declarations (node.py: the tick on each vehicle state, scans and paths in rings until it, a
    # fleet's other states too), run by the live executor: no Zenoh callback ever waits for a cycle
    ctx.run_node(node, peers=ctx.world.is_fleet)
    ctx.ready()  # warm and listening: a global path sent from now on is not missed
    ctx.wait()
    return 0


def _warm_up(known, world, params, planner_kind) -> None:
    """One throw-away cycle with an obstacle in view, so that the first real cycle does not load the kernels."""
    from shared.planning.planners import warm_up
    from shared.types import Scan

    warm_up()
    scratch = local_planner(planner_kind, known.grid, world.bounds_min, world.bounds_max, world.altitude_m, params)
    start, goal = world.start[:2], world.goal[:2]
    scratch.set_global_path(np.vstack([start, goal]))
    angles = np.radians(np.arange(-180.0, 180.0))
    ranges = np.full(len(angles), np.inf)
    ranges[175:186] = 1.0  # a wall 1 m ahead of a vehicle heading east
    pos = np.array([start[0], start[1], world.altitude_m])
    scratch.step(PlannerInputs(0.0, pos, np.array([1.0, 0.0, 0.0]), 0.0, Scan(0.0, ranges, angles, pos), ()))


def cli(argv=None) -> int:
    return run_service("planner_local", argv, main, __doc__, settings_of=service_settings)


if __name__ == "__main__":
    sys.exit(cli())
