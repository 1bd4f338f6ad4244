"""planner_global without the bus: goals in, AGPF global paths out (the service and `agpf replay` share it).

Each fresh `plan/global` names the goal and vehicle state it was planned from
(`inputs`) and the node's `--set` items (`settings`); the 1 Hz republishing
repeats it with the current stamp.

Replanning (`replan_if_due`, called by the shell a few times a second and by `agpf sim` each tick): the
observed map (`world/observed`, from planner_local) joins the known one in a `RouteMap` (route.py, D* Lite),
and the route to the goal is planned again from where the vehicle is
- at once when planner_local reports its way blocked (a ROUTE_BLOCKED event: HOLD for hold_replan_s);
- when an observed obstacle's protective zone crosses the rest of the route;
- every replan_period_s while the observed map changes otherwise, published only when it is shorter by
  replan_gain_m and 10 % (a route as good as the one flown is not worth a change).
A replan's `plan/global` says why (`trigger`) and on which observed map (`inputs.observed`). When there is no
route at all: a NO_ROUTE event with the reason, the last path kept (planner_local holds still before what
blocks it), a new try at every change of the observed map, and after no_route_land_s a LAND event: the vehicle
lands where it holds, as PX4 lands when offboard control ends with no way to return (COM_OBL_RC_ACT = Land).

The autopilot's geofence (`mission/fence`, from vehicle_sim) is a boundary of every plan: a goal outside it is
rejected (GOAL_REJECTED), and a new or changed fence replans at once (trigger "geofence changed").
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from services.planner_global.route import RouteMap
from services.planner_local.node import ref
from shared.errors import ParameterError
from shared.fence import Fence
from shared.planning.params import PlannerParams
from shared.schedule import Trigger
from shared.settings import Component, group
from shared.timeline import Timeline
from shared.planning.planners import KnownMap, Result, path_length, plan
from shared.planning.volume import VolumeMap, VolumeParams
from shared.world.model import VEHICLE_RADIUS_M

PATH, WORLD, EVENT = "agpf/{vid}/plan/global", "agpf/{vid}/world/known", "agpf/{vid}/event"
REPUBLISH_S = 1.0  # the known world and the latest path again this often (sim s), for late joiners


@dataclass(frozen=True)
class ReplanParams:
    """When planner_global replans (`--set global.NAME=VALUE` in agpf sim and up)."""

    replan_period_s: float = 5.0  # the low-rate replan while the observed map changes off the route
    replan_gain_m: float = 1.0  # ... is taken only when shorter by this and 10 % of the rest of the route
    no_route_land_s: float = 30.0  # no route this long: LAND (PX4 lands on offboard loss with nowhere to go)
    retry_s: float = 0.5  # at most this often on changes of the observed map
    replan_engine: str = "dstar"  # dstar (D* Lite, incremental) or astar (from scratch each time)
    observed_margin_m: float = 0.3  # an observed obstacle's zone: the known map's inflate_m and this
    replan_observed: bool = True  # replan on what the LiDAR observes (False: the paper's one global path)

    def validate(self) -> "ReplanParams":
        for f in ("replan_period_s", "replan_gain_m", "no_route_land_s", "retry_s", "observed_margin_m"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"global.{f}", f"must be a finite number >= 0, got {v}")
        if self.replan_engine not in ("dstar", "astar"):
            raise ParameterError("global.replan_engine", f"must be dstar or astar, got {self.replan_engine!r}")
        return self


GLOBAL = Component("global", "planner_global", (PlannerParams, ReplanParams, VolumeParams),
                   "the global AGPF planner (paper Table 1), its replanning and its 3-D flight")


def global_params(settings: list[str]) -> tuple[PlannerParams, ReplanParams, VolumeParams]:
    """planner_global's settings (`global.NAME=VALUE` items): the planner's coefficients, its replanning and its
    3-D flight."""
    return GLOBAL.build(group(settings, "global"))


class GlobalNode:
    # what the node reads (key template -> its name in plan/global's `inputs`, its handler) and writes; the shell
    # subscribes from this (goals through a bounded ring, planned at the planner's pace), `agpf replay` too
    INPUTS = {"agpf/sim/clock": ("clock", "on_clock"), "agpf/{vid}/vehicle/state": ("state", "on_state"),
              "agpf/{vid}/mission/goal": ("goal", "on_new_goal"), "agpf/{vid}/world/observed": ("observed", "on_observed"),
              "agpf/{vid}/world/voxels": ("voxels", "on_voxels"), "agpf/{vid}/event": ("event", "on_event"),
              "agpf/{vid}/mission/fence": ("fence", "on_fence")}
    OUTPUTS = (PATH, WORLD, EVENT)
    # the executor's schedule (runtime/executor.py): on each clock tick a new route when one is due, and once a second
    # of sim time the known world and the latest path again, for late joiners; goals are planned as they come, the
    # newest of those waiting only (a flood of goals costs one plan at a time)
    TRIGGERS = (Trigger("clock", "republish", REPUBLISH_S), Trigger("clock", "replan_if_due"))
    NEWEST = ("goal",)

    def __init__(self, world, settings: list[str] | None = None, world_doc: dict | None = None):
        self.settings = list(settings or [])
        self.params, self.replan, volume = global_params(self.settings)
        from services.settings import route_margin_m  # the tree (it imports this module)

        # the route keeps planner_local's margin at the speed it flies
        self.params = dataclasses.replace(self.params, inflate_m=self.params.inflate_m + route_margin_m(self.settings))
        self.world = world
        self.world_doc = world_doc
        self.known = KnownMap.build(world, self.params)
        self.route = RouteMap(self.known, self.replan.replan_engine, self.replan.observed_margin_m)
        # 3-D flight (volume.py): A* and the rollout on voxels, replanned on planner_local's voxel map
        self.volume = VolumeMap(world, self.params, volume, self.replan.observed_margin_m,
                                self.replan.replan_engine) if volume.flies_volume(world) else None
        self._voxels = None  # the last world/voxels message applied
        self.fence = Fence()  # the autopilot's geofence (mission/fence)
        self._fence_msg = None  # the last mission/fence message applied
        self._fence_changed = False  # ... and it changed the map since the last (re)plan
        self.t = 0.0
        self.timeline = Timeline()
        self.state = None
        self.latest_path = None
        self._route_cache: tuple = (None, None)  # (plan/global payload, its path as an array)
        self.goal_msg = None
        self._observed = None  # the last world/observed message applied
        self._changed = False  # the observed map changed since the last (re)plan
        self._blocked = None  # planner_local's ROUTE_BLOCKED detail, not yet answered
        self._tried_t = self._planned_t = -1e9
        self._no_route_since = None  # sim time the route was found closed (None: there is one)
        self._landing_asked = False

    def on_clock(self, msg: dict) -> str | None:
        if not self.timeline.accept(msg["stamp"]):
            return f"stamp {msg['stamp']:.3f} is not on the clock's timeline"
        self.t = msg["stamp"]
        return None

    def on_state(self, msg: dict) -> None:
        self.state = msg

    def is_current(self, msg: dict, moved_m: float = 0.5) -> bool:
        """Whether a goal repeats the latest plan's, with the vehicle still within moved_m of where it began."""
        last = self.latest_path
        if last is None or not last["success"] or self._goal_of(msg).tolist() != last["goal"]:
            return False
        here = self._here()
        return float(np.linalg.norm(here - np.array(last["path"][0])[:len(here)])) <= moved_m

    def on_observed(self, msg: dict) -> None:
        """Apply planner_local's observed cells (a change, or the whole map when `full`)."""
        if self.route.apply(msg.get("added", []), msg.get("removed", []), bool(msg.get("full"))):
            self._changed = True
        self._observed = msg

    def on_voxels(self, msg: dict) -> None:
        """Apply planner_local's voxel map (a change, or all of it when `full`): a 3-D flight replans on it."""
        if self.volume is not None and self.volume.apply(msg["origin"], msg["cell_m"], msg["shape"],
                                                         msg.get("added", []), msg.get("removed", []),
                                                         bool(msg.get("full"))):
            self._changed = True
        self._voxels = msg

    def on_fence(self, msg: dict) -> str | None:
        """The autopilot's geofence: a boundary of the plans from now on (replanned at once when it changed)."""
        why = Fence.problem(msg)
        if why:
            return why
        fence = Fence.from_payload(msg)
        if fence == self.fence and self._fence_msg is not None:
            return None  # the same fence again (republished every 2 s): nothing to redo over the map
        changed = self.route.set_fence(fence)
        if self.volume is not None:
            changed = self.volume.set_fence(fence) or changed
        if changed or self._fence_msg is None:
            self._fence_msg = msg  # the message a plan names: the first of the fence it was planned with
        self.fence = fence
        self._fence_changed = self._fence_changed or changed

    def _inputs(self, **refs) -> dict:
        """A plan's `inputs`, with the fence's message when there is one."""
        return {**refs, "fence": ref(self._fence_msg)} if self._fence_msg is not None else refs

    def _goal_of(self, msg: dict) -> np.ndarray:
        """A goal's position as planned: (x, y) in the plane; in 3-D flight (x, y, z), z the altitude when the
        goal names none."""
        p = [float(v) for v in msg["position"]]
        if self.volume is None:
            return np.array(p[:2])
        return np.array([p[0], p[1], self.world.goal_height(p)])  # none, or on the ground: at the altitude

    def _plan(self, start, goal):
        """A route from start (the vehicle) to goal on the known and observed maps: in the plane or the volume."""
        if self.volume is None:
            ceiling = self.fence.ceiling_m
            if ceiling is not None and self.world.altitude_m > ceiling - VEHICLE_RADIUS_M:
                return Result("agpf", False, f"no_path: the flight altitude lies above the geofence's ceiling "
                                             f"({ceiling:g} m)", np.asarray(start[:2], dtype=float)[None, :])
            return self.route.plan(start[:2], goal)
        return self.volume.plan(start, goal)

    def on_event(self, msg: dict) -> None:
        if msg.get("kind") == "ROUTE_BLOCKED" and msg.get("source") == "planner_local":
            self._blocked = msg.get("detail") or {}

    def _here(self) -> np.ndarray:
        """The vehicle's latest position (the world's start before any state)."""
        if self.state is None:
            return self.world.start[:2] if self.volume is None else \
                np.array([*self.world.start[:2], self.world.altitude_m])
        p = np.array(self.state["position"], dtype=float)
        if self.volume is None:
            return p[:2]
        if self.state.get("mission_start_s") is None:  # on the ground or taking off: the flight begins at altitude
            p[2] = max(p[2], self.world.altitude_m)
        return p

    def on_new_goal(self, msg: dict) -> list[tuple[str, dict]]:
        """A goal from mission/goal: planned, unless it repeats the latest plan's from where that began."""
        return [] if self.is_current(msg) else self.on_goal(msg)

    def on_goal(self, msg: dict) -> list[tuple[str, dict]]:
        """Plan from the vehicle's latest position (the world's start before any state) to the goal."""
        goal = self._goal_of(msg)
        inputs = self._inputs(goal=ref(msg), state=ref(self.state))
        why = "outside the map" if not self.world.contains_xy(goal) else None
        if why is None and not self.fence.allows(goal[0], goal[1]):
            why = "outside the geofence"
        ceiling = self.fence.ceiling_m
        if why is None and ceiling is not None and max(self.world.altitude_m, goal[-1] if len(goal) == 3 else 0.0) \
                > ceiling - VEHICLE_RADIUS_M:
            why = (f"the flight would rise above the geofence's ceiling ({ceiling:g} m: home + GF_MAX_VER_DIST) less "
                   f"the body ({VEHICLE_RADIUS_M:g} m)")
        if why is None and len(goal) == 3 and goal[2] > self.world.top_m - VEHICLE_RADIUS_M:
            why = (f"its height {goal[2]:g} m is above the flight's ceiling ({self.world.top_m:g} m) less the "
                   f"body ({VEHICLE_RADIUS_M:g} m)")
        if why is not None:
            return [(EVENT, {"stamp": self.t, "source": "planner_global", "kind": "GOAL_REJECTED",
                             "detail": {"goal": goal.tolist(), "why": why, "inputs": inputs}})]
        self.goal_msg = msg
        self._no_route_since, self._landing_asked, self._blocked = None, False, None
        self._fence_changed = False
        if self.route.count or (self.volume is not None and self.volume.count) or not self.fence.empty:
            return self.replan_now("new goal")  # what the vehicle found (and the fence) counts for a new goal too
        result = plan("agpf", self.known, self._here(), goal, self.params) if self.volume is None \
            else self.volume.plan(self._here(), goal)
        self._planned_t = self.t
        self._changed = False
        self.latest_path = self._payload(result, goal, inputs)
        return [(PATH, self.latest_path)]

    def _payload(self, result, goal, inputs: dict, trigger: str | None = None) -> dict:
        out = {"stamp": self.t, "goal": goal.tolist(), "path": result.path.tolist(),
               "astar": [] if result.astar_path is None else result.astar_path.tolist(),
               "success": bool(result.success), "reason": result.reason,
               "length_m": result.length_m, "inputs": inputs, "settings": self.settings}
        if trigger is not None:
            searched = self.route if self.volume is None else self.volume
            out.update(trigger=trigger, observed_cells=searched.count, expanded=int(searched.expanded))
        return out

    def replan_if_due(self, t: float | None = None) -> list[tuple[str, dict]]:
        """A new route when one is due (the module's docstring), with its events."""
        last, R = self.latest_path, self.replan
        if self.goal_msg is None or last is None or self.state is None:
            return []
        out = []
        if self._no_route_since is not None and not self._landing_asked \
                and self.t - self._no_route_since >= R.no_route_land_s:
            self._landing_asked = True
            out.append((EVENT, {"stamp": self.t, "source": "planner_global", "kind": "LAND", "detail": {
                "reason": f"no route to the goal for {R.no_route_land_s:g} s"}}))
        why = None
        if self._fence_changed:
            why = "geofence changed"
        elif self._blocked is not None:
            why = f"route blocked: {self._blocked.get('reason', '')}"
        elif self._changed and R.replan_observed and self.t - self._tried_t >= R.retry_s:
            here = self._here()
            if self._no_route_since is not None:
                why = "observed map changed"
            elif last["success"] and self._crosses(self._route_array(last), here):
                why = "observed obstacle on the route"
            elif self.t - self._planned_t >= R.replan_period_s:
                why = "periodic"
        if why is None:
            return out
        return out + self.replan_now(why)

    def replan_now(self, why: str) -> list[tuple[str, dict]]:
        """Plan the route again from where the vehicle is, on the known and observed map; `why` is the trigger
        (`agpf replay` calls it with the recorded one)."""
        self._blocked, self._changed, self._tried_t = None, False, self.t
        self._fence_changed = False
        goal = self._goal_of(self.goal_msg)
        here = self._here()
        result = self._plan(here, goal)
        inputs = self._inputs(goal=ref(self.goal_msg), state=ref(self.state), observed=ref(self._observed))
        if self.volume is not None:
            inputs["voxels"] = ref(self._voxels)
        if not result.success:
            out = []
            if self._no_route_since is None:
                self._no_route_since = self.t
                out.append((EVENT, {"stamp": self.t, "source": "planner_global", "kind": "NO_ROUTE", "detail": {
                    "reason": f"no route from ({', '.join(f'{v:.2f}' for v in here)}) to the goal on the known and "
                              f"observed map ({result.reason})", "trigger": why,
                    "observed_cells": self.route.count if self.volume is None else self.volume.count,
                    "inputs": inputs}}))
            if self.latest_path is None or why == "new goal":
                self.latest_path = self._payload(result, goal, inputs, why)
                out.append((PATH, self.latest_path))
            return out
        self._no_route_since, self._landing_asked = None, False
        if why == "periodic" and self.latest_path is not None:
            old = np.asarray(self.latest_path["path"], dtype=float)[:, :len(here)]
            k = int(np.argmin(np.linalg.norm(old - here, axis=1)))
            rest = path_length(old[k:]) + float(np.linalg.norm(old[k] - here))
            if result.length_m > rest - max(self.replan.replan_gain_m, 0.1 * rest):
                return []  # not worth a change of route
        self._planned_t = self.t
        self.latest_path = self._payload(result, goal, inputs, why)
        return [(PATH, self.latest_path)]

    def _route_array(self, path_msg: dict) -> np.ndarray:
        """The route of a plan/global payload as an array, made once per payload (replan_if_due asks each tick)."""
        if self._route_cache[0] is not path_msg:
            self._route_cache = (path_msg, np.asarray(path_msg["path"], dtype=float))
        return self._route_cache[1]

    def _crosses(self, path: np.ndarray, here: np.ndarray) -> bool:
        """Whether an observed obstacle's zone meets the rest of the route (beyond its own reach from here)."""
        if self.volume is None:
            return self.route.crosses(path, here, skip_m=self.route.reach_m + 0.1)
        return path.shape[1] == 3 and self.volume.crosses(path, here, skip_m=self.volume.reach_m + 0.1)

    def republish(self, t: float | None = None) -> list[tuple[str, dict]]:
        """The known world and the latest path at the current stamp, for late joiners."""
        out = [(WORLD, {"stamp": self.t, "world": self.world_doc})]
        if self.latest_path is not None:
            out.append((PATH, {**self.latest_path, "stamp": self.t}))
        return out
