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
            # brake from the vehicle's speed to a stop along the path last found free, no further than the
            # braking distance, without a kink where the vehicle is a little off it; blind (stale input) at the
            # harder stale_brake_mps2
            # [decision] a blocked-way HOLD flew the whole rest of the last path (0.8 m), re-profiled from
            # cruise speed every cycle and joined to the vehicle's position with a kink: the curvature
            # feed-forward asked for up to 5 m/s^2 (MPC_ACC_HOR is 3) and the vehicle cut inside the curve,
            # towards what it had stopped for (map4 under agpf up: clearance 0.30 m)
            P = self.params
            brake = P.stale_brake_mps2 if why.startswith("stale") else P.brake_mps2
            ahead = last.local_path[k + 1:]
            ahead = ahead[np.hypot(*(ahead - xy).T) > 0.1]
            speed = float(np.hypot(*np.asarray(inputs.velocity, dtype=float)[:2]))
            way = np.vstack([xy, ahead])
            room = float(np.hypot(*np.diff(way, axis=0).T).sum()) - 0.05
            # faster than brake_mps2 can stop within what is left of the path: as hard as the envelope counts on
            brake = max(brake, min(speed * speed / (2.0 * max(room, 0.01)), P.envelope_brake_mps2))
            rest = cut_polyline(way, speed * speed / (2.0 * brake) + 0.05)
            if len(rest) >= 2 and float(np.hypot(*np.diff(rest, axis=0).T).sum()) > 0.02:
                self._at = None
                return Decision(Mode.HOLD, rest, reason=why, stop_at_end=True, brake_mps2=brake)
        if self._at is None:
            self._at = xy.copy()
        return Decision(Mode.HOLD, self._at[None, :], reason=why)
