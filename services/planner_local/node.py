"""planner_local without the bus: latest inputs in, messages out (the service and `agpf replay` share it).

`LocalNode` keeps the latest scan, tracks, vehicle state and global path, and
on each clock tick returns the messages the service publishes: `plan/local`
at plan_rate_hz of sim time, MODE and GOAL_REACHED events, and the moving
setpoint of the current plan. Each `plan/local` names the inputs its cycle
used (`inputs`: stamp and seq of each) and the `--set` items of the node
(`settings`), so that a recording alone replays the cycle exactly.

Which inputs a cycle at tick t uses does not depend on arrival races: the
newest vehicle state stamped <= t (vehicle_sim sends it before the tick) and
the newest scan and tracks stamped < t (sensor_sim answers tick t, so its
scan of t may or may not be here yet: it is left for the next cycle).
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

from services.planner_local.core import LocalParams, LocalPlanner, PlannerInputs
from shared import messages as m
from shared.params import parse_settings, replace_from_strings
from shared.planners import KnownMap

PLAN, SETPOINT, EVENT = "plan/local", "cmd/setpoint", "event"
HISTORY = 8  # recent messages kept per input: enough to pick the right one when a newer one is already here


def ref(msg: dict | None) -> dict | None:
    """What identifies a received message: its stamp and its publisher's seq."""
    return None if msg is None else {"stamp": msg["stamp"], "seq": msg["seq"]}


def global_path_id(msg: dict) -> tuple:
    """Republishing the same plan (1 Hz) must not reset the local planner: a path is new when this changes."""
    return tuple(msg["goal"]), len(msg["path"]), tuple(msg["path"][0]), msg.get("length_m")


class LocalNode:
    def __init__(self, world, settings: list[str] | None = None, known: KnownMap | None = None):
        self.settings = list(settings or [])
        pairs = parse_settings(self.settings)
        self.rate_hz = float(pairs.pop("plan_rate_hz", 10.0))
        self.planner_kind = pairs.pop("planner", "agpf")
        self.params = replace_from_strings(LocalParams(), pairs)
        self.world = world
        self.known = known or KnownMap.build(world)
        self.core = LocalPlanner(self.known.grid, world.bounds_min, world.bounds_max, world.altitude_m,
                                 self.params, self.planner_kind)
        self.period = 1.0 / self.rate_hz
        self.scan = self.tracks = self.state = self.global_msg = None  # what the last cycle used
        self._scans: deque = deque(maxlen=HISTORY)  # (message, decoded)
        self._tracks: deque = deque(maxlen=HISTORY)
        self._states: deque = deque(maxlen=HISTORY)
        self._path_id = None
        self._next = 0.0
        self.plan = None
        self.mode = None
        self._goal_sent = False

    # inputs: each keeps the latest message
    def on_scan(self, msg: dict) -> None:
        self._scans.append((msg, m.scan_from_payload(msg)))

    def on_tracks(self, msg: dict) -> None:
        self._tracks.append((msg, m.tracks_from_payload(msg)))

    def on_state(self, msg: dict) -> None:
        self._states.append((msg, msg))

    def on_global(self, msg: dict) -> bool:
        """Take a new global path (True), ignore a republished or failed one (False)."""
        if not msg["success"] or len(msg["path"]) < 2 or global_path_id(msg) == self._path_id:
            return False
        self._path_id = global_path_id(msg)
        self.global_msg = msg
        self.core.set_global_path(np.array(msg["path"], dtype=float))
        self._goal_sent = False
        return True

    def inputs_ref(self) -> dict:
        return {"scan": ref(self.scan), "tracks": ref(self.tracks), "state": ref(self.state),
                "global": ref(self.global_msg)}

    @staticmethod
    def _newest(history: deque, t: float, strict: bool):
        """The newest (message, decoded) stamped <= t (strict: < t), (None, None) if there is none."""
        for item in reversed(history):
            stamp = item[0]["stamp"]
            if stamp < t - 1e-9 or (not strict and stamp <= t + 1e-9):
                return item
        return None, None

    def ready(self, t: float) -> bool:
        """Whether a cycle at t has a vehicle state to plan from."""
        return self._newest(self._states, t, strict=False)[0] is not None

    def tick(self, t: float) -> list[tuple[str, dict]]:
        """The messages of clock tick t (without seq: the publisher numbers them)."""
        if not self.ready(t):
            return []
        out = []
        if t + 1e-9 >= self._next:
            out += self.cycle(t)
        if self.plan is not None and self.core.global_wps is not None:
            out.append((SETPOINT, m.setpoint_payload(t, 0, self.plan.setpoint_at(t), self.plan.mode)))
        return out

    def cycle(self, t: float) -> list[tuple[str, dict]]:
        """One planning cycle on the latest inputs: plan/local, then any MODE / GOAL_REACHED event."""
        self._next = (math.floor(t / self.period + 1e-9) + 1) * self.period
        self.state, vs = self._newest(self._states, t, strict=False)
        self.scan, scan = self._newest(self._scans, t, strict=True)
        self.tracks, tracks = self._newest(self._tracks, t, strict=True)
        inputs = PlannerInputs(t, np.array(vs["position"], dtype=float), np.array(vs["velocity"], dtype=float),
                               float(vs["stamp"]), scan, tracks or ())
        c0 = time.perf_counter()
        plan = self.core.step(inputs)
        cycle_ms = (time.perf_counter() - c0) * 1e3
        self.plan = plan
        out = [(PLAN, {**m.local_plan_payload(t, 0, plan), "cycle_ms": cycle_ms, "inputs": self.inputs_ref(),
                       "settings": self.settings})]
        if plan.mode != self.mode:
            out.append((EVENT, {"stamp": t, "source": "planner_local", "kind": "MODE",
                                "detail": {"mode": plan.mode, "previous": self.mode, "reason": plan.reason}}))
            self.mode = plan.mode
        if plan.mode == "GOAL_REACHED" and not self._goal_sent:
            out.append((EVENT, {"stamp": t, "source": "planner_local", "kind": "GOAL_REACHED", "detail": {}}))
            self._goal_sent = True
        return out
