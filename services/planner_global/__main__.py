"""Global planner service: AGPF on the known map for every goal; publishes the known world and the path.

The goal is state: on start (and after a restart) the service asks for the
current one (`get agpf/<vid>/mission/goal`, answered by the supervisor) until
it has a goal, and then plans every newer goal put on that key. world/known
carries the known obstacles only (docs/design.md §4).
"""

from __future__ import annotations

import logging
import sys
import threading
import time

from runtime.service import run_service
from services.settings import service_settings
from services.planner_global.node import PATH, GlobalNode
from shared import messages as m
from shared.world.model import known_world_document

log = logging.getLogger("agpf.planner_global")
NO_VEHICLE_S = 2.0  # asking for the current goal waits this long for a vehicle state (none: plan from the start)


def main(ctx) -> int:
    # world/known: the world file with its known obstacles only (agpf replay takes the planners' world from it)
    node = GlobalNode(ctx.world, ctx.settings.read_by(ctx.name), known_world_document(ctx.args.world))
    lock = threading.Lock()  # the node: the executor's worker, the queryable and the goal asker share it
    goal_key = ctx.key("agpf/{vid}/mission/goal")

    last_said = [None]

    def said(template, payload):
        if template == PATH:
            what = (tuple(payload["goal"]), payload["reason"], round(payload["length_m"], 2), payload.get("trigger"))
            if what == last_said[0]:
                return  # the path republished once a second (for late joiners) is no news
            last_said[0] = what
            log.info("goal %s: %s, %.2f m%s", payload["goal"], payload["reason"], payload["length_m"],
                     f" (replanned: {payload['trigger']})" if payload.get("trigger") else "")
        elif payload.get("kind") in ("NO_ROUTE", "LAND"):
            log.warning("%s: %s", payload["kind"], payload["detail"]["reason"])
        elif payload.get("kind") == "GOAL_REJECTED":
            log.warning("goal %s rejected (%s): ignored", payload["detail"]["goal"], payload["detail"]["why"])

    # node.py declares the rest: goals (the newest) planned at the next clock tick, a new route when one is due,
    # the known world and the path again once a second of sim time
    executor = ctx.run_node(node, lock=lock, on_output=said)

    def latest_path() -> bytes | None:
        with lock:
            payload = node.latest_path
        return None if payload is None else m.encode("agpf.GlobalPath", {**payload, "seq": 0})

    ctx.bus.queryable(ctx.key("agpf/{vid}/plan/global"), latest_path)  # `get` it any time
    ctx.ready()  # listening and answering: a goal put from now on is planned (before, one put was lost)
    started = next_ask = time.monotonic()
    while not ctx.stop.wait(0.1):  # the mission's current goal from whoever holds it (the supervisor), until planned
        with lock:
            planned, placed = node.latest_path is not None, node.state is not None
        # plan from where the vehicle is, not from the world's start: wait for a state, a while
        if planned or time.monotonic() < next_ask or not (placed or time.monotonic() - started > NO_VEHICLE_S):
            continue
        next_ask = time.monotonic() + 1.0
        for key, data in ctx.bus.get(goal_key, timeout_s=0.5)[-1:]:
            try:
                goal = m.decode("agpf.Goal", data)
            except m.MessageError as exc:
                ctx.reject(key, f"answer to the goal query: {exc}")
                continue
            log.info("current goal from the mission: %s", goal["position"])
            executor.inject("goal", key, goal)
    return 0


def cli(argv=None) -> int:
    return run_service("planner_global", argv, main, __doc__, settings_of=service_settings)


if __name__ == "__main__":
    sys.exit(cli())
