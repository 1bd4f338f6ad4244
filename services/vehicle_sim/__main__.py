"""Vehicle service: the MAVLink offboard client (docs/design.md §5) and, by default, the internal autopilot.

A thin shell around `VehicleNode` (node.py: take-off when the planners are
ready, guard, braking hold, the landing, PHASE/LANDED/FAILSAFE events, the
mission start): it owns the link to the autopilot and the simulated clock, and
on every 20 ms of the autopilot's boot time (LOCAL_POSITION_NED) runs the
node's tick and publishes what it returns (the vehicle's truth, vehicle/state,
agpf/sim/clock, then any events). It reads `state.*` (the noise of
the state it reports), `quad.*` (the internal autopilot's quadrotor) and `sim.seed`. `--autopilot udp:HOST:PORT`
binds that port and talks to PX4 SITL instead (PX4's offboard port is 14540).

A fleet (`--vid uav0,uav1,...`) is served by one vehicle_sim: one simulated clock for every vehicle. Vehicle i
of the world is PX4 instance i, as in PX4's multi-vehicle SITL: MAV_SYS_ID = i + 1, and with
`--autopilot udp:HOST:PORT` its offboard port is PORT + i (14540, 14541, ...).
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time

import numpy as np

from runtime.service import run_service
from services.settings import service_settings
from services.vehicle_sim.autopilot import AutopilotParams, InternalAutopilot, run_together
from services.vehicle_sim.mavlink_link import PX4_GCS_LOCAL_PORT, LinkSet, UdpMavlink
from services.vehicle_sim.estimate import StateEstimate
from services.vehicle_sim.node import CLOCK, EVENT, VehicleNode
from services.vehicle_sim.offboard import OffboardClient
from shared.fleet import instance_seed

SETPOINT_PERIOD_S = 0.02


def main(ctx) -> int:
    """Every vehicle of this process on one clock: vehicle i of the world is PX4 instance i (MAV_SYS_ID i + 1;
    PX4 SITL's offboard port 14540 + i); the internal autopilots step together in one thread."""
    settings = ctx.settings
    noise, quad = settings.get("state"), settings.get("quad")
    spec = ctx.args.autopilot
    if spec != "internal":
        _, host, port = spec.split(":")
    vehicles, autopilots = [], []
    lock = threading.Lock()
    for vid in ctx.vids:
        vctx = ctx.for_vehicle(vid)
        world, sysid = vctx.world, vctx.instance + 1
        origin = world.boot_position
        if spec == "internal":
            client = OffboardClient(local_port=0, origin_enu=origin, target_system=sysid)
            link = UdpMavlink(0, client.link.local_port, sysid, 1)
            if ctx.args.gcs:  # PX4 SITL's ground-station link too: a fence uploaded there binds the planners
                link = LinkSet([link, UdpMavlink(PX4_GCS_LOCAL_PORT + vctx.instance, ctx.args.gcs, sysid, 1)])
            autopilots.append(InternalAutopilot(home_enu=origin, link=link, params=AutopilotParams(system_id=sysid),
                                                quad_params=quad, ground=world.ground_at, geo=world.geo,
                                                fence=world.geofence))
        else:
            client = OffboardClient(local_port=int(port) + vctx.instance, origin_enu=origin, target_system=sysid)
        estimate = StateEstimate(dataclasses.replace(noise, seed=instance_seed(noise.seed, vctx.instance)))
        node = VehicleNode(world, client, ctx.rate, estimate)
        vehicles.append((client, node, vctx.serve_node(node, lock)))
    clock = ctx.bus.publisher(CLOCK)
    ctx.ready()  # every vehicle's setpoints subscribed
    if autopilots:
        pilot_thread = threading.Thread(target=run_together, args=(autopilots, ctx.rate, ctx.stop),
                                        name="autopilot", daemon=True)
        pilot_thread.start()
    next_tick = 0.0
    try:
        while not ctx.stop.is_set():
            now = time.monotonic()
            for client, _, _ in vehicles:
                client.poll(now)
            if any(client.position is None for client, _, _ in vehicles):
                vehicles[0][0].link.wait(0.05)
                continue
            t = min(client.time_boot_s for client, _, _ in vehicles)  # every vehicle has reported time t
            if t + 1e-9 < next_tick:
                if max(client.time_boot_s for client, _, _ in vehicles) + 1e-9 >= next_tick:
                    time.sleep(0.001)  # the others' messages of this instant are on their way (lockstep)
                else:
                    vehicles[0][0].link.wait(0.05)  # sleeps until the autopilot's next message
                continue
            next_tick = t + SETPOINT_PERIOD_S
            ctx.t = t
            with lock:
                outs = [(pubs, node.tick(t)) for _, node, pubs in vehicles]
            # one session delivers in order: every vehicle's state of tick t goes before the tick itself, so
            # whoever acts on tick t (planner_local, sensor_sim) holds the states of t, live and in a replay
            for pubs, out in outs:
                for template, payload in out:
                    if template not in (CLOCK, EVENT):
                        pubs[template].put(payload)
            clock.put(next(payload for template, payload in outs[0][1] if template == CLOCK))
            for pubs, out in outs:
                for template, payload in out:
                    if template == EVENT:
                        pubs[template].put(payload)
    finally:
        ctx.stop.set()
        if autopilots:
            pilot_thread.join(timeout=2.0)
            for autopilot in autopilots:
                autopilot.close()
        for client, _, _ in vehicles:
            client.close()
    return 0


def _arguments(p) -> None:
    p.add_argument("--autopilot", default="internal", help="internal (default) or udp:HOST:PORT for PX4 SITL")
    p.add_argument("--gcs", type=int, metavar="PORT",
                   help="the internal autopilot's ground-station link, as PX4 SITL's: bound on 127.0.0.1:18570 + "
                        "instance, sending to 127.0.0.1:PORT (QGroundControl listens on 14550)")


def cli(argv=None) -> int:
    return run_service("vehicle_sim", argv, main, __doc__,
                       _arguments,
                       fleet_main=True, settings_of=service_settings)


if __name__ == "__main__":
    sys.exit(cli())
