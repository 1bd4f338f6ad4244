"""Global planner service: AGPF on the known map for every goal; publishes the known world and the path."""

from __future__ import annotations

import logging
import sys
import threading

from services.common import run_service
from services.planner_global.node import EVENT, PATH, WORLD, GlobalNode
from shared import messages as m
from shared.world import world_document

log = logging.getLogger("agpf.planner_global")


def main(ctx) -> int:
    # the whole world file goes out on world/known: tools (agpf plot, agpf replay) take the world from there
    node = GlobalNode(ctx.world, ctx.settings, world_document(ctx.args.world))
    pubs = {suffix: ctx.bus.publisher(ctx.key("agpf/{vid}/" + suffix)) for suffix in (PATH, WORLD, EVENT)}
    lock = threading.Lock()

    def publish(out):
        for suffix, payload in out:
            pubs[suffix].put(payload)
            if suffix == PATH:
                log.info("goal %s: %s, %.2f m", payload["goal"], payload["reason"], payload["length_m"])
            elif payload.get("kind") == "GOAL_REJECTED":
                log.warning("goal %s lies outside the map: ignored", payload["detail"]["goal"])

    def on_goal(key, msg):
        with lock:
            out = node.on_goal(msg)
        publish(out)

    def on_state(key, msg):
        with lock:
            node.on_state(msg)

    def on_clock(key, msg):
        with lock:
            node.on_clock(msg)

    def latest_path() -> bytes | None:
        with lock:
            payload = node.latest_path
        return None if payload is None else m.encode("agpf.GlobalPath", {**payload, "seq": 0})

    ctx.bus.queryable(ctx.key("agpf/{vid}/plan/global"), latest_path)  # `get` it any time
    ctx.bus.subscribe("agpf/sim/clock", on_clock)
    ctx.bus.subscribe(ctx.key("agpf/{vid}/vehicle/state"), on_state)
    ctx.bus.subscribe(ctx.key("agpf/{vid}/mission/goal"), on_goal)
    while not ctx.stop.wait(1.0 / ctx.rate):  # about once a second of sim time: late joiners get both
        with lock:
            out = node.republish()
        for suffix, payload in out:
            pubs[suffix].put(payload)
    return 0


def cli(argv=None) -> int:
    return run_service("planner_global", argv, main, __doc__)


if __name__ == "__main__":
    sys.exit(cli())
