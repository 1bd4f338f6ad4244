"""Global planner service: AGPF on the known map for every goal; publishes the known world and the path.

The goal is state: on start (and after a restart) the service asks for the
current one (`get agpf/<vid>/mission/goal`, answered by the supervisor) until
it has a goal, and then plans every newer goal put on that key. world/known
carries the known obstacles only (DESIGN.md 4).
"""

from __future__ import annotations

import logging
import sys
import threading
import time

from runtime.service import run_service
from services.planner_global.node import PATH, GlobalNode
from shared import messages as m
from shared.timeline import Timeline
from shared.world.model import known_world_document

log = logging.getLogger("agpf.planner_global")
NO_VEHICLE_S = 2.0  # asking for the current goal waits this long for a vehicle state (none: plan from the start)


def main(ctx) -> int:
    # world/known: the world file with its known obstacles only (agpf replay takes the planners' world from it)
    node = GlobalNode(ctx.world, ctx.settings, known_world_document(ctx.args.world))
    pubs = {template: ctx.bus.publisher(ctx.key(template)) for template in GlobalNode.OUTPUTS}
    keys = {name: ctx.key(template) for template, (name, _) in GlobalNode.INPUTS.items()}  # from the node
    lock = threading.Lock()
    goals = ctx.bus.subscribe_latest(keys["goal"], capacity=1)  # only the newest counts
    timeline = Timeline()

    def publish(out):
        for suffix, payload in out:
            pubs[suffix].put(payload)
            if suffix == PATH:
                log.info("goal %s: %s, %.2f m%s", payload["goal"], payload["reason"], payload["length_m"],
                         f" (replanned: {payload['trigger']})" if payload.get("trigger") else "")
            elif payload.get("kind") in ("NO_ROUTE", "LAND"):
                log.warning("%s: %s", payload["kind"], payload["detail"]["reason"])
            elif payload.get("kind") == "GOAL_REJECTED":
                log.warning("goal %s lies outside the map: ignored", payload["detail"]["goal"])

    def on_state(key, msg):
        with lock:
            node.on_state(msg)

    def on_clock(key, msg):
        with lock:
            if timeline.accept(msg["stamp"]):
                node.on_clock(msg)
                ctx.t = msg["stamp"]
            else:
                ctx.reject(key, f"stamp {msg['stamp']:.3f} is not on the clock's timeline")

    def on_observed(key, msg):
        with lock:
            node.on_observed(msg)

    def on_event(key, msg):
        with lock:
            node.on_event(msg)

    def current_goal() -> list[tuple[str, dict]]:
        """The mission's current goal from whoever holds it (the supervisor), while this service has none."""
        out = []
        for key, data in ctx.bus.get(keys["goal"], timeout_s=0.5):
            try:
                out.append((key, m.decode("agpf.Goal", data)))
            except m.MessageError as exc:
                ctx.reject(key, f"answer to the goal query: {exc}")
        return out[-1:]

    def plan_goals():
        """Plans the newest goal, at the planner's own pace: a flood of goals costs one plan at a time."""
        next_ask = 0.0
        started = time.monotonic()
        while not ctx.stop.wait(0.05):
            pending = goals.drain()
            with lock:
                placed = node.state is not None  # plan from where the vehicle is, not from the world's start
            if not pending and node.latest_path is None and time.monotonic() >= next_ask \
                    and (placed or time.monotonic() - started > NO_VEHICLE_S):
                pending, next_ask = current_goal(), time.monotonic() + 1.0
                if pending:
                    log.info("current goal from the mission: %s", pending[0][1]["position"])
            for key, msg in pending:
                with lock:
                    if node.is_current(msg):
                        continue  # the same goal again from where the last plan started: nothing new
                    out = node.on_goal(msg)
                publish(out)
            with lock:
                out = node.replan_if_due()
            publish(out)

    def latest_path() -> bytes | None:
        with lock:
            payload = node.latest_path
        return None if payload is None else m.encode("agpf.GlobalPath", {**payload, "seq": 0})

    ctx.bus.queryable(ctx.key("agpf/{vid}/plan/global"), latest_path)  # `get` it any time
    ctx.bus.subscribe(keys["clock"], on_clock)
    ctx.bus.subscribe(keys["state"], on_state)
    ctx.bus.subscribe(keys["observed"], on_observed)
    ctx.bus.subscribe(keys["event"], on_event)
    threading.Thread(target=plan_goals, name="goals", daemon=True).start()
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
