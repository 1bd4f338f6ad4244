"""Local planner service: the AGPF local core at plan_rate_hz of simulated time on the latest inputs.

Publishes plan/local every cycle, streams cmd/setpoint on every clock tick
(the moving setpoint of the current plan), and events on mode changes and at
the goal. Inputs older than the core's `stale_s` make it HOLD.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time

import numpy as np

from services.common import run_service
from services.planner_local.core import LocalParams, LocalPlanner, PlannerInputs
from shared import messages as m
from shared.params import parse_settings, replace_from_strings
from shared.planners import KnownMap

log = logging.getLogger("agpf.planner_local")


def main(ctx) -> int:
    settings = parse_settings(ctx.settings)
    rate_hz = float(settings.pop("plan_rate_hz", 10.0))
    planner_kind = settings.pop("planner", "agpf")
    params = replace_from_strings(LocalParams(), settings)
    world = ctx.world
    known = KnownMap.build(world)
    _warm_up(known, world, params, planner_kind)
    core = LocalPlanner(known.grid, world.bounds_min, world.bounds_max, world.altitude_m, params, planner_kind)
    plan_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/plan/local"))
    sp_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/cmd/setpoint"))
    event_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/event"))
    lock = threading.Lock()
    latest: dict = {"scan": None, "tracks": (), "state": None, "path_id": None}
    plan_state = {"next": 0.0, "plan": None, "mode": None, "goal_sent": False}
    period = 1.0 / rate_hz

    def on_scan(key, msg):
        with lock:
            latest["scan"] = m.scan_from_payload(msg)

    def on_tracks(key, msg):
        with lock:
            latest["tracks"] = m.tracks_from_payload(msg)

    def on_state(key, msg):
        with lock:
            latest["state"] = msg

    def on_global(key, msg):
        if not msg["success"] or len(msg["path"]) < 2:
            return
        path_id = (tuple(msg["goal"]), len(msg["path"]), tuple(msg["path"][0]), msg.get("length_m"))
        with lock:
            if path_id != latest["path_id"]:
                latest["path_id"] = path_id
                core.set_global_path(np.array(msg["path"], dtype=float))
                plan_state["goal_sent"] = False
                log.info("new global path: %d points, %.2f m", len(msg["path"]), msg.get("length_m", 0.0))

    tick = threading.Condition()
    clock = {"t": None}

    def on_clock(key, msg):
        with tick:  # only the latest tick matters: a slow cycle skips ticks, it never queues them
            clock["t"] = msg["stamp"]
            tick.notify()

    def cycle(t: float) -> None:
        with lock:
            vs = latest["state"]
            if vs is None:
                return
            if t + 1e-9 >= plan_state["next"]:
                plan_state["next"] = (math.floor(t / period + 1e-9) + 1) * period
                inputs = PlannerInputs(t, np.array(vs["position"], dtype=float), np.array(vs["velocity"], dtype=float),
                                       float(vs["stamp"]), latest["scan"], latest["tracks"])
                c0 = time.perf_counter()
                plan = core.step(inputs)
                cycle_ms = (time.perf_counter() - c0) * 1e3
                plan_state["plan"] = plan
                plan_pub.put({**m.local_plan_payload(t, 0, plan), "cycle_ms": cycle_ms})
                if plan.mode != plan_state["mode"]:
                    event_pub.put({"stamp": t, "source": "planner_local", "kind": "MODE",
                                   "detail": {"mode": plan.mode, "previous": plan_state["mode"],
                                              "reason": plan.reason}})
                    plan_state["mode"] = plan.mode
                if plan.mode == "GOAL_REACHED" and not plan_state["goal_sent"]:
                    event_pub.put({"stamp": t, "source": "planner_local", "kind": "GOAL_REACHED", "detail": {}})
                    plan_state["goal_sent"] = True
            plan = plan_state["plan"]
        if plan is not None and core.global_wps is not None:
            sp_pub.put(m.setpoint_payload(t, 0, plan.setpoint_at(t), plan.mode))

    for k, handler in (("agpf/{vid}/sensor/scan", on_scan), ("agpf/{vid}/sensor/tracks", on_tracks),
                       ("agpf/{vid}/vehicle/state", on_state), ("agpf/{vid}/plan/global", on_global)):
        ctx.bus.subscribe(ctx.key(k), handler)
    ctx.bus.subscribe("agpf/sim/clock", on_clock)
    last = None
    while not ctx.stop.is_set():
        with tick:
            tick.wait_for(lambda: clock["t"] != last or ctx.stop.is_set(), timeout=0.2)
            t = clock["t"]
        if t is None or t == last:
            continue
        last = t
        cycle(t)
    return 0


def _warm_up(known, world, params, planner_kind) -> None:
    """One throw-away cycle with an obstacle in view, so that the first real cycle does not load the kernels."""
    from shared.planners import warm_up
    from shared.types import Scan

    warm_up()
    scratch = LocalPlanner(known.grid, world.bounds_min, world.bounds_max, world.altitude_m, params, planner_kind)
    start, goal = world.start[:2], world.goal[:2]
    scratch.set_global_path(np.vstack([start, goal]))
    angles = np.radians(np.arange(-180.0, 180.0))
    ranges = np.full(len(angles), np.inf)
    ranges[175:186] = 1.0  # a wall 1 m ahead of a vehicle heading east
    pos = np.array([start[0], start[1], world.altitude_m])
    scratch.step(PlannerInputs(0.0, pos, np.array([1.0, 0.0, 0.0]), 0.0, Scan(0.0, ranges, angles, pos), ()))


def cli(argv=None) -> int:
    return run_service("planner_local", argv, main, __doc__)


if __name__ == "__main__":
    sys.exit(cli())
