"""HOLD: brake to a stop along what is left of the last local path (it was free when planned), or hold still.

[decision] A position setpoint where the vehicle stands makes it brake at the controller's limit and overshoot
~0.3 m straight ahead, into whatever made the planner stop.
"""

from __future__ import annotations

import numpy as np

from services.planner_local.params import LocalParams, Mode
from services.planner_local.plan import Decision, LocalPlan, PlannerInputs, cut_polyline

STILL_MPS = 0.05  # slower than this, a braking HOLD holds still
# why a HOLD holds when the way is blocked (not for stale input): planner_local's node asks planner_global for a
# new route after hold_replan_s of one of these
NO_WAY_PAST = "no way past the obstacle on the path"
NO_WAY_BACK = "no way back to the global path"
PATH_BLOCKED = "global path blocked"
WAY_BLOCKED = (NO_WAY_PAST, NO_WAY_BACK, PATH_BLOCKED)


class Hold:
    """[decision] A HOLD brakes along the path it begins with, then holds still where the vehicle stops.

    Braking never ended before: re-cut every cycle with its 5 cm margin, the braking path moved on with the
    vehicle, which crept along it for as long as the HOLD lasted (0.6 m in 30 s before a closed corridor)."""

    def __init__(self, params: LocalParams):
        self.params = params
        self._at: np.ndarray | None = None  # where the vehicle holds still, once braked
        self._brake: tuple[np.ndarray, float] | None = None  # the braking path and its deceleration

    def release(self) -> None:
        self._at = None
        self._brake = None

    def decide(self, inputs: PlannerInputs, why: str, last: LocalPlan | None) -> Decision:
        xy = np.asarray(inputs.position, dtype=float)[:2]
        speed = float(np.hypot(*np.asarray(inputs.velocity, dtype=float)[:2]))
        if self._at is None:
            # each cycle: brake from the vehicle's speed along the path the HOLD began with (its line does not move)
            if self._brake is not None:
                line = self._brake[0]
            elif last is not None and len(last.local_path) >= 2 and last.mode != Mode.GOAL_REACHED:
                line = last.local_path
            else:
                line = None
            brake = None if line is None else self._braking_path(line, why, xy, speed)
            if brake is not None and speed > STILL_MPS:
                if self._brake is None:
                    self._brake = brake
                return Decision(Mode.HOLD, brake[0], reason=why, stop_at_end=True, brake_mps2=brake[1])
            if self._brake is not None and speed > STILL_MPS:  # past the path's end by the vehicle's lag:
                return Decision(Mode.HOLD, self._brake[0][-1:], reason=why)  # its end holds, until it stops
            self._at, self._brake = xy.copy(), None  # stopped (or nothing to brake along): held still here
        return Decision(Mode.HOLD, self._at[None, :], reason=why)

    def _braking_path(self, line: np.ndarray, why: str, xy: np.ndarray, speed: float):
        """The path to brake along, on `line` (the rest of the last local path, or of the HOLD's first braking
        path: it was free when planned), and the deceleration; None when there is none."""
        k = int(np.argmin(np.hypot(*(line - xy).T)))
        # brake from the vehicle's speed to a stop along the path last found free, no further than the
        # braking distance, without a kink where the vehicle is a little off it; blind (stale input) at the
        # harder stale_brake_mps2
        # [decision] a blocked-way HOLD flew the whole rest of the last path (0.8 m), re-profiled from
        # cruise speed every cycle and joined to the vehicle's position with a kink: the curvature
        # feed-forward asked for up to 5 m/s^2 (MPC_ACC_HOR is 3) and the vehicle cut inside the curve,
        # towards what it had stopped for (map4 under agpf up: clearance 0.30 m)
        P = self.params
        brake = P.stale_brake_mps2 if why.startswith("stale") else P.brake_mps2
        ahead = line[k + 1:]
        ahead = ahead[np.hypot(*(ahead - xy).T) > 0.1]
        way = np.vstack([xy, ahead])
        room = float(np.hypot(*np.diff(way, axis=0).T).sum()) - 0.05
        # faster than brake_mps2 can stop within what is left of the path: as hard as the envelope counts on
        brake = max(brake, min(speed * speed / (2.0 * max(room, 0.01)), P.envelope_brake_mps2))
        rest = cut_polyline(way, speed * speed / (2.0 * brake) + 0.05)
        if len(rest) >= 2 and float(np.hypot(*np.diff(rest, axis=0).T).sum()) > 0.02:
            return rest, brake
        return None
