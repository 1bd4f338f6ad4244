"""Vehicle service: the MAVLink offboard client (DESIGN.md 5) and, by default, the internal autopilot.

A thin shell around `VehicleNode` (node.py: take-off when the planners are
ready, guard, braking hold, the landing, PHASE/LANDED/FAILSAFE events, the
mission start): it owns the link to the autopilot and the simulated clock, and
on every 20 ms of the autopilot's boot time (LOCAL_POSITION_NED) runs the
node's tick and publishes what it returns (the vehicle's truth, vehicle/state,
agpf/sim/clock, then any events). `--set NAME=VALUE` takes the state noise
(estimate.py's StateNoise: position_std_m, velocity_std_mps, bias_std_m, ...). `--autopilot udp:HOST:PORT` binds that port and talks to PX4
SITL instead (PX4's offboard port is 14540).
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np

from runtime.service import run_service
from services.vehicle_sim.autopilot import InternalAutopilot
from services.vehicle_sim.estimate import StateEstimate, StateNoise
from services.vehicle_sim.node import VehicleNode
from services.vehicle_sim.offboard import OffboardClient
from shared.planning.params import parse_settings, replace_from_strings

SETPOINT_PERIOD_S = 0.02


def main(ctx) -> int:
    world = ctx.world
    noise = replace_from_strings(StateNoise(), parse_settings(ctx.settings), "state.")  # bad input: before any link
    origin = np.array([world.start[0], world.start[1], 0.0])
    spec = ctx.args.autopilot
    autopilot = None
    if spec == "internal":
        client = OffboardClient(local_port=0, origin_enu=origin)
        autopilot = InternalAutopilot(home_enu=origin, local_port=0, remote_port=client.link.local_port)
        pilot_thread = threading.Thread(target=autopilot.run, kwargs={"rate": ctx.rate, "stop": ctx.stop},
                                        name="autopilot", daemon=True)
        pilot_thread.start()
    else:
        _, host, port = spec.split(":")
        client = OffboardClient(local_port=int(port), origin_enu=origin)
    node = VehicleNode(world, client, ctx.rate, StateEstimate(noise))
    lock = threading.Lock()
    pubs = ctx.serve_node(node, lock)
    next_tick = 0.0
    try:
        while not ctx.stop.is_set():
            client.poll(time.monotonic())
            t = client.time_boot_s
            if client.position is None or t + 1e-9 < next_tick:
                client.link.wait(0.05)  # sleeps until the autopilot's next message
                continue
            next_tick = t + SETPOINT_PERIOD_S
            ctx.t = t
            with lock:
                out = node.tick(t)
            # one session delivers in order: the state of tick t goes before the tick itself, so whoever acts on
            # tick t (planner_local, sensor_sim) holds the state of t, in the live system and in a replay
            for template, payload in out:
                pubs[template].put(payload)
    finally:
        ctx.stop.set()
        if autopilot is not None:
            pilot_thread.join(timeout=2.0)
            autopilot.close()
        client.close()
    return 0


def cli(argv=None) -> int:
    return run_service("vehicle_sim", argv, main, __doc__,
                       lambda p: p.add_argument("--autopilot", default="internal",
                                                help="internal (default) or udp:HOST:PORT for PX4 SITL"))


if __name__ == "__main__":
    sys.exit(cli())
