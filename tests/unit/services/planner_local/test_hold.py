"""The HOLD's braking (services/planner_local/hold.py), without a planner or a simulator."""

from types import SimpleNamespace

import numpy as np
import pytest

from services.planner_local.hold import Hold
from services.planner_local.params import LocalParams, Mode
from services.planner_local.plan import PlannerInputs

STRAIGHT = SimpleNamespace(local_path=np.column_stack([np.linspace(1.0, 4.0, 61), np.full(61, 2.0)]),
                           mode=Mode.FOLLOW_GLOBAL)  # the last plan: along y = 2


def _at(xy, v):
    return PlannerInputs(5.0, np.array([xy[0], xy[1], 3.0]), np.array([v[0], v[1], 0.0]), 5.0, None, ())


def test_a_blind_hold_begun_beside_the_last_path_brakes_the_way_the_path_goes():
    """The vehicle lags 0.09 m beside its path: the braking path starts where it is and heads along the path
    (joined straight to the path's points ahead it went off at 45 degrees, and the vehicle braked at half the
    rate), closing on it (the offset fades over BLEND_M), to a stop at the braking distance."""
    hold = Hold(LocalParams())
    d = hold.decide(_at((2.0, 2.09), (1.0, 0.0)), "stale scan", STRAIGHT)
    assert d.mode == Mode.HOLD and d.stop_at_end and d.brake_mps2 == pytest.approx(2.0)
    path = np.asarray(d.path)
    assert np.allclose(path[0], [2.0, 2.09])
    first = path[min(2, len(path) - 1)] - path[0]
    assert abs(np.degrees(np.arctan2(first[1], first[0]))) < 15.0
    assert 2.0 <= path[-1, 1] < 2.09 - 0.03
    length = float(np.hypot(*np.diff(path, axis=0).T).sum())
    assert length == pytest.approx(1.0 / (2 * 2.0), abs=0.03)  # v^2 / 2a, no margin


def test_a_vehicle_still_moving_past_the_braking_plans_stop_brakes_from_where_it_is_then_holds_there():
    hold = Hold(LocalParams())
    hold.decide(_at((2.0, 2.0), (1.0, 0.0)), "stale scan", STRAIGHT)  # the braking begins
    # the braking plan's setpoint has stopped at its end; the vehicle, which lagged, is past it at 0.4 m/s
    reference, measured = _at((2.25, 2.0), (0.0, 0.0)), _at((2.35, 2.0), (0.4, 0.0))
    d = hold.decide(reference, "stale scan", STRAIGHT, measured)
    assert d.stop_at_end and d.start_speed_mps == pytest.approx(0.4)
    assert d.brake_mps2 == pytest.approx(LocalParams().envelope_brake_mps2)
    assert np.allclose(d.path[0], [2.35, 2.0]) and np.allclose(d.path[-1], [2.35 + 0.16 / 4.0, 2.0])
    still = hold.decide(reference, "stale scan", STRAIGHT, _at((2.39, 2.0), (0.01, 0.0)))
    assert np.allclose(still.path, [[2.39, 2.0]])  # stopped: held where it is, not pulled back
    assert np.allclose(hold.decide(reference, "stale scan", STRAIGHT, measured).path, [[2.39, 2.0]])
