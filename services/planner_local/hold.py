"""HOLD: brake to a stop along what is left of the last local path (it was free when planned), or hold still.

[decision] A position setpoint where the vehicle stands makes it brake at the controller's limit and overshoot
~0.3 m straight ahead, into whatever made the planner stop.
"""

from __future__ import annotations

import numpy as np

from services.planner_local.params import LocalParams, Mode
from services.planner_local.plan import Decision, LocalPlan, PlannerInputs, cut_polyline


class Hold:
    def __init__(self, params: LocalParams):
        self.params = params
        self._at: np.ndarray | None = None  # where the vehicle holds still once there is no path to brake along

    def release(self) -> None:
        self._at = None

    def decide(self, inputs: PlannerInputs, why: str, last: LocalPlan | None) -> Decision:
        xy = np.asarray(inputs.position, dtype=float)[:2]
        if last is not None and len(last.local_path) >= 2 and last.mode != Mode.GOAL_REACHED:
            k = int(np.argmin(np.hypot(*(last.local_path - xy).T)))
            ahead = last.local_path[k + 1:]
            brake = None
            if why.startswith("stale"):
                # blind: stop sooner than for a blocked way (no further than the braking distance from the
                # vehicle's speed), along the path last found free, without a kink where the vehicle is a
                # little off it
                brake = self.params.stale_brake_mps2
                ahead = ahead[np.hypot(*(ahead - xy).T) > 0.1]
                speed = float(np.hypot(*np.asarray(inputs.velocity, dtype=float)[:2]))
                rest = cut_polyline(np.vstack([xy, ahead]), speed * speed / (2.0 * brake) + 0.05)
            else:
                rest = np.vstack([xy, ahead])
            if len(rest) >= 2 and float(np.hypot(*np.diff(rest, axis=0).T).sum()) > 0.02:
                self._at = None
                return Decision(Mode.HOLD, rest, reason=why, stop_at_end=True, brake_mps2=brake)
        if self._at is None:
            self._at = xy.copy()
        return Decision(Mode.HOLD, self._at[None, :], reason=why)
