"""A hold as PX4 flies it: brake where the vehicle is, then hold where it stopped.

Holding the position where the hold began makes a vehicle at speed overshoot
and fly back; holding the current position every step never brakes hard.
`braking_hold` brakes at MPC_ACC_HOR (acceleration feed-forward against the
velocity) until the speed is below `latch_mps`, then latches that position.
vehicle_sim uses it when the planner falls silent, the internal autopilot on
an offboard loss.
"""

from __future__ import annotations

import numpy as np

from shared.types import Setpoint

LATCH_MPS = 0.2


def braking_hold(position, velocity, latched: np.ndarray | None, acc_mps2: float = 3.0,
                 latch_mps: float = LATCH_MPS) -> tuple[Setpoint, np.ndarray | None]:
    """(setpoint, latched position) for this step; pass the latched position back in next step."""
    position = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)[:2]
    speed = float(np.hypot(*v))
    if latched is None and speed > latch_mps:
        brake = np.zeros(3)
        brake[:2] = -acc_mps2 * v / speed
        return Setpoint(position.copy(), np.zeros(3), brake), None
    if latched is None:
        latched = position.copy()
    return Setpoint(latched.copy(), np.zeros(3)), latched
