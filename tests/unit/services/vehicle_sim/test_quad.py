"""Quadrotor core: PX4-like cascade tracks setpoints, respects its limits, takes off and lands."""

import math

import numpy as np
import pytest

from services.vehicle_sim.quad import QuadParams, Quadrotor, Setpoint
from shared.errors import ParameterError


def fly_circle(radius_m=3.0, speed_mps=1.0, laps=1.5, feed_forward=True):
    quad = Quadrotor(position=(0.0, 0.0, 3.0))
    w = speed_mps / radius_m
    errors = []
    t, dt = 0.0, 0.02
    while t < laps * 2 * math.pi / w:
        th = w * t
        p = np.array([radius_m * math.cos(th) - radius_m, radius_m * math.sin(th), 3.0])
        v = np.array([-radius_m * w * math.sin(th), radius_m * w * math.cos(th), 0.0])
        a = -w * w * (p - np.array([-radius_m, 0.0, 3.0])) if feed_forward else None
        quad.advance(Setpoint(p, v, a), dt)
        t += dt
        x = quad.state.position
        if t > 10.0:  # after the start-up transient from hover
            errors.append(abs(math.hypot(x[0] + radius_m, x[1]) - radius_m))
    return np.array(errors)


def test_tracks_a_curved_path_at_cruise_speed_within_a_few_centimetres():
    errors = fly_circle()
    assert errors.max() < 0.06


def test_without_acceleration_feed_forward_the_error_is_larger():
    assert fly_circle(feed_forward=False).mean() > 2 * fly_circle().mean()


def test_position_step_respects_tilt_and_settles():
    quad = Quadrotor(position=(0.0, 0.0, 3.0))
    tilts, xs = [], []
    for _ in range(1000):
        quad.advance(Setpoint(np.array([10.0, 0.0, 3.0])), 0.02)
        st = quad.state
        tilts.append(math.degrees(math.hypot(st.roll_rad, st.pitch_rad)))
        xs.append(st.position[0])
    assert max(tilts) <= QuadParams().MPC_TILTMAX_AIR + 1e-6
    assert max(xs) < 10.5  # a raw 10 m step overshoots (~0.4 m, as PX4's cascade does without smoothing)
    assert np.allclose(quad.state.position, [10, 0, 3], atol=0.05)
    assert np.linalg.norm(quad.state.velocity) < 0.05


def test_takes_off_from_the_ground_and_rests_when_disarmed():
    quad = Quadrotor(position=(0.0, 0.0, 0.0))
    assert quad.state.landed
    for _ in range(400):
        quad.advance(Setpoint(np.array([0.0, 0.0, 3.0])), 0.02)
    assert abs(quad.state.position[2] - 3.0) < 0.05 and not quad.state.landed
    for _ in range(300):
        quad.advance(Setpoint(np.array([0.0, 0.0, 3.0])), 0.02, armed=False)
    assert quad.state.landed and quad.state.position[2] == 0.0


def test_fixed_step_integration_is_deterministic():
    a, b = Quadrotor(position=(0, 0, 3)), Quadrotor(position=(0, 0, 3))
    for q in (a, b):
        for k in range(50):
            q.advance(Setpoint(np.array([k * 0.1, 1.0, 3.0]), np.array([1.0, 0, 0])), 0.02)
    assert np.array_equal(a.s, b.s)


def test_bad_parameters_are_named():
    with pytest.raises(ParameterError, match="MPC_TILTMAX_AIR"):
        QuadParams(MPC_TILTMAX_AIR=120).validate()
    with pytest.raises(ParameterError, match="rate_hz"):
        QuadParams(rate_hz=50).validate()


def test_touches_down_instead_of_sinking_through_the_ground():
    quad = Quadrotor(position=(0.0, 0.0, 1.0))
    for _ in range(200):
        p = quad.state.position
        quad.advance(Setpoint(np.array([p[0], p[1], p[2] - 0.5]), np.array([0.0, 0.0, -0.7])), 0.02)
    assert quad.state.landed and quad.state.position[2] == 0.0
