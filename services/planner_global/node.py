"""planner_global without the bus: goals in, AGPF global paths out (the service and `agpf replay` share it).

Each fresh `plan/global` names the goal and vehicle state it was planned from
(`inputs`) and the node's `--set` items (`settings`); the 1 Hz republishing
repeats it with the current stamp.
"""

from __future__ import annotations

import numpy as np

from services.planner_local.node import ref
from shared.planning.params import PlannerParams
from shared.planning.planners import KnownMap, plan

PATH, WORLD, EVENT = "agpf/{vid}/plan/global", "agpf/{vid}/world/known", "agpf/{vid}/event"


class GlobalNode:
    # what the node reads (key template -> its name in plan/global's `inputs`, its handler) and writes; the shell
    # subscribes from this (goals through a bounded ring, planned at the planner's pace), `agpf replay` too
    INPUTS = {"agpf/sim/clock": ("clock", "on_clock"), "agpf/{vid}/vehicle/state": ("state", "on_state"),
              "agpf/{vid}/mission/goal": ("goal", "on_goal")}
    OUTPUTS = (PATH, WORLD, EVENT)

    def __init__(self, world, settings: list[str] | None = None, world_doc: dict | None = None):
        self.settings = list(settings or [])
        self.params = PlannerParams().with_settings(self.settings)
        self.world = world
        self.world_doc = world_doc
        self.known = KnownMap.build(world, self.params)
        self.t = 0.0
        self.state = None
        self.latest_path = None

    def on_clock(self, msg: dict) -> None:
        self.t = msg["stamp"]

    def on_state(self, msg: dict) -> None:
        self.state = msg

    def is_current(self, msg: dict, moved_m: float = 0.5) -> bool:
        """Whether a goal repeats the latest plan's, with the vehicle still within moved_m of where it began."""
        last = self.latest_path
        if last is None or not last["success"] or list(msg["position"][:2]) != last["goal"]:
            return False
        here = self.world.start[:2] if self.state is None else np.array(self.state["position"][:2], dtype=float)
        return float(np.hypot(*(here - np.array(last["path"][0])))) <= moved_m

    def on_goal(self, msg: dict) -> list[tuple[str, dict]]:
        """Plan from the vehicle's latest position (the world's start before any state) to the goal."""
        goal = np.array(msg["position"][:2], dtype=float)
        inputs = {"goal": ref(msg), "state": ref(self.state)}
        if not self.world.contains_xy(goal):
            return [(EVENT, {"stamp": self.t, "source": "planner_global", "kind": "GOAL_REJECTED",
                             "detail": {"goal": goal.tolist(), "why": "outside the map", "inputs": inputs}})]
        start = self.world.start[:2] if self.state is None else np.array(self.state["position"][:2], dtype=float)
        result = plan("agpf", self.known, start, goal, self.params)
        self.latest_path = {"stamp": self.t, "goal": goal.tolist(), "path": result.path.tolist(),
                            "astar": [] if result.astar_path is None else result.astar_path.tolist(),
                            "success": bool(result.success), "reason": result.reason,
                            "length_m": result.length_m, "inputs": inputs, "settings": self.settings}
        return [(PATH, self.latest_path)]

    def republish(self) -> list[tuple[str, dict]]:
        """The known world and the latest path at the current stamp, for late joiners."""
        out = [(WORLD, {"stamp": self.t, "world": self.world_doc})]
        if self.latest_path is not None:
            out.append((PATH, {**self.latest_path, "stamp": self.t}))
        return out
