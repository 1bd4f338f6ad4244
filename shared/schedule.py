"""A node's triggers and the one rule that says which are due (runtime/executor.py runs them; pure, clock-free:
time is the stamp of the input that arrived)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Trigger:
    """When input `on` arrives (stamp t), call `method(t)`; at most once per `period_s` of sim time. `then`: a
    method the executor calls with the same t once `method`'s messages are published (work whose results no
    other node waits for, kept off the path from input to output: a 3-D LiDAR's voxel map)."""

    on: str
    method: str
    period_s: float = 0.0
    then: str = ""


class Schedule:
    """Which of a node's triggers are due when an input arrives: the one rule of every executor."""

    def __init__(self, node):
        self.node = node
        self.triggers = tuple(getattr(node, "TRIGGERS", ()))
        self._next = [float("-inf")] * len(self.triggers)
        self._last = [None] * len(self.triggers)
        self._then: list[tuple[str, float]] = []  # the `then` methods of the triggers that last ran

    def is_tick(self, name: str) -> bool:
        return any(trig.on == name for trig in self.triggers)

    def run(self, name: str, t: float) -> list:
        """The messages of the triggers on `name` that are due at t, in their declared order."""
        out = []
        for i, trig in enumerate(self.triggers):
            if trig.on != name or t == self._last[i]:  # a tick runs once (a repeated message is no new tick)
                continue
            self._last[i] = t
            if trig.period_s > 0:
                if t + 1e-9 < self._next[i] and t > self._next[i] - 2 * trig.period_s:
                    continue
                self._next[i] = t + trig.period_s  # (a clock that went back: due again at once)
            out += getattr(self.node, trig.method)(t) or []
            if trig.then:
                self._then.append((trig.then, t))
        return out

    def run_then(self) -> list:
        """The messages of the `then` methods of the triggers that ran since the last call (publish `run`'s first)."""
        todo, self._then = self._then, []
        out = []
        for method, t in todo:
            out += getattr(self.node, method)(t) or []
        return out
