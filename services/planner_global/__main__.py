"""Global planner service: AGPF on the known map for every goal; publishes the known world and the path."""

from __future__ import annotations

import logging
import sys
import threading

import numpy as np

from services.common import run_service
from shared import messages as m
from shared.planners import KnownMap, plan
from shared.params import PlannerParams
from shared.world import world_document

log = logging.getLogger("agpf.planner_global")


def main(ctx) -> int:
    params = PlannerParams().with_settings(ctx.settings)
    known = KnownMap.build(ctx.world, params)
    path_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/plan/global"))
    world_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/world/known"))
    event_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/event"))
    world_doc = world_document(ctx.args.world)  # the whole world file: tools (agpf plot) draw from it
    latest: dict = {}
    lock = threading.Lock()
    clock = {"t": 0.0}

    def on_clock(key, msg):
        clock["t"] = msg["stamp"]

    def on_goal(key, msg):
        goal = np.array(msg["position"][:2], dtype=float)
        start = latest.get("position", ctx.world.start[:2])
        if not ctx.world.contains_xy(goal):
            log.warning("goal %s lies outside the map: ignored", goal.tolist())
            event_pub.put({"stamp": clock["t"], "source": "planner_global", "kind": "GOAL_REJECTED",
                           "detail": {"goal": goal.tolist(), "why": "outside the map"}})
            return
        result = plan("agpf", known, start, goal, params)
        payload = {"stamp": clock["t"], "goal": goal.tolist(), "path": result.path.tolist(),
                   "astar": [] if result.astar_path is None else result.astar_path.tolist(),
                   "success": bool(result.success), "reason": result.reason, "length_m": result.length_m}
        with lock:
            latest["path"] = payload
        path_pub.put(payload)
        log.info("goal %s: %s, %.2f m", goal.tolist(), result.reason, result.length_m)

    def on_state(key, msg):
        latest["position"] = np.array(msg["position"][:2], dtype=float)

    def latest_path() -> bytes | None:
        with lock:
            payload = latest.get("path")
        return None if payload is None else m.encode("agpf.GlobalPath", {**payload, "seq": 0})

    ctx.bus.queryable(ctx.key("agpf/{vid}/plan/global"), latest_path)  # `get` it any time
    ctx.bus.subscribe("agpf/sim/clock", on_clock)
    ctx.bus.subscribe(ctx.key("agpf/{vid}/vehicle/state"), on_state)
    ctx.bus.subscribe(ctx.key("agpf/{vid}/mission/goal"), on_goal)
    while not ctx.stop.wait(1.0 / ctx.rate):  # about once a second of sim time: late joiners get both
        world_pub.put({"stamp": clock["t"], "world": world_doc})
        with lock:
            payload = latest.get("path")
        if payload is not None:
            path_pub.put({**payload, "stamp": clock["t"]})
    return 0


def cli(argv=None) -> int:
    return run_service("planner_global", argv, main, __doc__)


if __name__ == "__main__":
    sys.exit(cli())
