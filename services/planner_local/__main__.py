"""Local planner service: the AGPF local core at plan_rate_hz of simulated time on the latest inputs.

Publishes plan/local every cycle, streams cmd/setpoint on every tick (each
vehicle state is one tick of the sim clock; the moving setpoint of the current
plan), and events on mode changes and at the goal. Inputs older than the core's `stale_s` make it HOLD.
In a fleet world it hears the other vehicles' vehicle/state too (cooperative tracks, `fleet.share_states`);
`--vid a,b` plans for each of them from this one process (a worker: one thread per vehicle).
"""

from __future__ import annotations

import logging
import sys
import threading
from collections import deque

import numpy as np

from runtime.service import run_service
from services.planner_local.core import PlannerInputs, local_planner
from services.planner_local.node import LocalNode
from shared.fleet import STATES, phase_fraction, vid_of

log = logging.getLogger("agpf.planner_local")
RING_CAPACITY = {"scan": 8, "global": 4}  # messages kept between two cycles, per input
STATES_KEPT = 64  # own vehicle states waiting for the planner's thread (a flood: the oldest go)
PEER_STATES_KEPT = 256  # the other vehicles' states between two ticks (64 vehicles at 30 Hz, ~0.1 s)


def main(ctx) -> int:
    node = LocalNode(ctx.world, ctx.settings, phase=phase_fraction(ctx.world, ctx.vid))
    _warm_up(node.known, ctx.world, node.params, node.planner_kind)
    pubs = {template: ctx.bus.publisher(ctx.key(template)) for template in LocalNode.OUTPUTS}
    keys = {name: ctx.key(template) for template, (name, _) in LocalNode.INPUTS.items()}  # from the node
    feeds = {name: getattr(node, handler) for _, (name, handler) in LocalNode.INPUTS.items()}
    feeds["global"] = on_global_path(node)
    # the vehicle state is the tick (handled at once); the others wait in bounded rings (the oldest go): a flood
    # cannot queue up work, and a repeated message cannot push a new one out
    assert set(keys) == set(RING_CAPACITY) | {"state"}, "every declared input is the tick or has a ring"
    rings = {name: ctx.bus.subscribe_latest(keys[name], capacity, dedupe=True)
             for name, capacity in RING_CAPACITY.items()}
    lock = threading.Lock()  # the node: this vehicle's thread only (no Zenoh callback waits for a cycle)
    tick = threading.Condition()
    arrived: deque = deque(maxlen=STATES_KEPT)  # own vehicle states, as they came

    def on_state(key, msg):
        # each vehicle state is a tick of the sim clock (vehicle_sim sends one per clock tick): acting on the
        # state itself, not on agpf/sim/clock, means the cycle of t always holds the state of t, whatever the
        # order in which different keys arrive. Only the latest tick matters: a slow cycle skips ticks.
        # [decision] The callback only queues: one that took the node's lock waited out a whole cycle, and with
        # several vehicles in one worker Zenoh's callback threads waited in turn (plans up to 0.7 s late).
        with tick:
            arrived.append((key, msg))
            tick.notify()

    ctx.bus.subscribe(keys["state"], on_state)
    # the other vehicles' states (cooperative tracks, fleet.share_states): a Zenoh ring, no Python per sample
    peers = ctx.bus.subscribe_latest(STATES, capacity=PEER_STATES_KEPT) if ctx.world.is_fleet else None
    ctx.ready()  # warm and listening: a global path sent from now on is not missed
    while not ctx.stop.is_set():
        with tick:
            tick.wait_for(lambda: arrived or ctx.stop.is_set(), timeout=0.2)
            states = list(arrived)
            arrived.clear()
        if not states:
            continue
        with lock:
            for key, msg in states:
                why = feeds["state"](msg)
                if why:
                    ctx.reject(key, why)
            t = node.timeline.latest
            if t is None or t == ctx.t:
                continue
            ctx.t = t
            for name, ring in rings.items():
                for key, msg in ring.drain():
                    why = feeds[name](msg)
                    if why:
                        ctx.reject(key, why)
            for key, msg in (peers.drain() if peers is not None else ()):
                if vid_of(key) != ctx.vid:
                    node.on_peer_state(vid_of(key), msg)
            out = node.tick(t)
        for template, payload in out:
            pubs[template].put(payload)
    return 0


def on_global_path(node):
    def feed(msg) -> None:
        if node.on_global(msg):
            log.info("new global path: %d points, %.2f m", len(msg["path"]), msg.get("length_m", 0.0))
    return feed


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
    return run_service("planner_local", argv, main, __doc__, ready_in_main=True)


if __name__ == "__main__":
    sys.exit(cli())
