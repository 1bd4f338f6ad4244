"""HOLD: brake to a stop along what is left of the last local path (it was free when planned), or hold still.

[decision] A position setpoint where the vehicle stands makes it brake at the controller's limit and overshoot
~0.3 m straight ahead, into whatever made the planner stop.
"""

from __future__ import annotations

import numpy as np

from services.planner_local.params import LocalParams, Mode
from services.planner_local.plan import Decision, LocalPlan, PlannerInputs, cut_polyline

STILL_MPS = 0.05  # slower than this, a braking HOLD holds still
BLEND_M = 0.5  # a braking HOLD joins the last path over this far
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

    def decide(self, inputs: PlannerInputs, why: str, last: LocalPlan | None,
               measured: PlannerInputs | None = None) -> Decision:
        """The HOLD of this cycle; `inputs` from the reference (the last plan's setpoint), `measured` the vehicle's
        state when that differs."""
        xy = np.asarray(inputs.position, dtype=float)[:2]
        velocity = np.asarray(inputs.velocity, dtype=float)[:2]
        speed = float(np.hypot(*velocity))
        if self._at is None:
            # each cycle: brake from the vehicle's speed along the path the HOLD began with (its line does not move)
            if self._brake is not None:
                line = self._brake[0]
            elif last is not None and len(last.local_path) >= 2 and last.mode != Mode.GOAL_REACHED:
                line = last.local_path
            else:
                line = None
            brake = self._braking_path(line, why, xy, velocity) if speed > STILL_MPS else None
            if brake is not None:
                if self._brake is None:
                    self._brake = brake
                return Decision(Mode.HOLD, brake[0], reason=why, stop_at_end=True, brake_mps2=brake[1])
            measured = measured or inputs
            m_xy = np.asarray(measured.position, dtype=float)[:2]
            m_velocity = np.asarray(measured.velocity, dtype=float)[:2]
            m_speed = float(np.hypot(*m_velocity))
            stop_m = m_speed * m_speed / (2.0 * self.params.envelope_brake_mps2)
            if self._brake is not None and m_speed > STILL_MPS and stop_m > 0.02:
                # [decision] the braking plan has stopped, the vehicle (it lags) not yet: it brakes from where it
                # is, straight on, as hard as the envelope counts on. A position setpoint behind it left the
                # braking to the velocity loop (tau 0.55 s): 0.2 m further at 0.4 m/s
                way = np.vstack([m_xy, m_xy + m_velocity * (stop_m / m_speed)])
                return Decision(Mode.HOLD, way, reason=why, stop_at_end=True,
                                brake_mps2=self.params.envelope_brake_mps2, start_speed_mps=m_speed)
            self._at, self._brake = m_xy.copy(), None  # stopped: held still here
        return Decision(Mode.HOLD, self._at[None, :], reason=why)

    def _braking_path(self, line: np.ndarray | None, why: str, xy: np.ndarray, velocity: np.ndarray):
        """The path to brake along and the deceleration: on `line` (the rest of the last local path, or of the
        HOLD's first braking path: it was free when planned), joined from where the vehicle is without a kink;
        straight on along the velocity past its end (or without a line). None when the vehicle has stopped."""
        # brake from the vehicle's speed to a stop along the path last found free, no further than the
        # braking distance; blind (stale input) at the harder stale_brake_mps2
        # [decision] a blocked-way HOLD flew the whole rest of the last path (0.8 m), re-profiled from
        # cruise speed every cycle and joined to the vehicle's position with a kink: the curvature
        # feed-forward asked for up to 5 m/s^2 (MPC_ACC_HOR is 3) and the vehicle cut inside the curve,
        # towards what it had stopped for (map4 under agpf up: clearance 0.30 m)
        P = self.params
        speed = float(np.hypot(*velocity))
        brake = P.stale_brake_mps2 if why.startswith("stale") else P.brake_mps2
        way = xy[None, :] if line is None else _joined(line, xy)
        room = float(np.hypot(*np.diff(way, axis=0).T).sum())
        # faster than brake_mps2 can stop within what is left of the path: as hard as the envelope counts on
        brake = max(brake, min(speed * speed / (2.0 * max(room, 0.01)), P.envelope_brake_mps2))
        # [decision] to a stop at the braking distance, no margin: planned from the reference (the last braking
        # plan's setpoint), each cycle then ends where the first did. A margin of 5 cm re-cut every cycle flew the
        # first 5 cm of each plan at full speed, and halved the braking
        stop_m = speed * speed / (2.0 * brake)
        if room < stop_m:
            # [decision] the vehicle cannot stop within what is left: the path goes on straight, so that the
            # setpoints brake at `brake` to where it can stop. A stop it cannot make (a position setpoint behind
            # it) left the braking to the velocity loop, tau 0.55 s: 0.4-0.5 m further at 1 m/s
            heading = way[-1] - way[-2] if len(way) >= 2 else velocity
            heading = heading / max(float(np.hypot(*heading)), 1e-9)
            way = np.vstack([way, way[-1] + heading * (stop_m - room + 0.01)])
        rest = cut_polyline(way, stop_m)
        if len(rest) >= 2 and float(np.hypot(*np.diff(rest, axis=0).T).sum()) > 0.02:
            return rest, brake
        return None


def _joined(line: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """What is left of `line` past the point nearest `xy`, from `xy`: the vehicle's offset from the line fades out
    over the first BLEND_M, so the path starts where the vehicle is and heads the way the line does.

    [decision] Joined straight to the line's points 0.1 m ahead, a vehicle 0.09 m off the line (it lags its
    reference) was sent 45 degrees across its velocity: the setpoints braked it at ~1 m/s^2, not 2."""
    seg = np.diff(line, axis=0)
    length2 = np.maximum((seg * seg).sum(axis=1), 1e-12)
    f = np.clip(((xy - line[:-1]) * seg).sum(axis=1) / length2, 0.0, 1.0)
    feet = line[:-1] + f[:, None] * seg
    k = int(np.argmin(np.hypot(*(feet - xy).T)))
    ahead = np.vstack([feet[k], line[k + 1:]])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ahead, axis=0).T))])
    fade = np.clip(1.0 - s / BLEND_M, 0.0, 1.0)[:, None]
    way = ahead + fade * (xy - feet[k])
    keep = np.concatenate([[True], np.hypot(*np.diff(way, axis=0).T) > 1e-6])
    return way[keep]
