"""Path metrics: jerk and heading change behave as their definitions say."""

import math

import numpy as np
import pytest

from shared.planning.metrics import jerk_samples, max_heading_change_deg_per_m, path_metrics


def test_straight_line_has_no_jerk():
    line = np.column_stack([np.linspace(0, 10, 7), np.linspace(0, 5, 7)])
    m = path_metrics(line)
    assert m.length_m == pytest.approx(math.hypot(10, 5))
    assert m.jerk_max < 1e-6 and m.max_heading_change_deg_per_m < 1e-6
    assert math.isnan(m.min_clearance_m)  # no clearance query was given


def test_circle_jerk_is_v3_over_r2():
    """Uniform motion on a circle of radius R at v = 1 m/s has |jerk| = v^3 / R^2."""
    R = 2.0
    a = np.linspace(0, math.pi, 4000)
    arc = np.column_stack([R * np.cos(a), R * np.sin(a)])
    jerk = jerk_samples(arc)
    assert np.median(jerk) == pytest.approx(1 / R**2, rel=0.02)
    assert max_heading_change_deg_per_m(arc) == pytest.approx(math.degrees(1 / R), rel=0.02)


def test_corner_has_high_jerk():
    corner = np.array([[0, 0], [5, 0], [5, 5]], dtype=float)
    assert jerk_samples(corner).max() > 100
    assert max_heading_change_deg_per_m(corner) == pytest.approx(90 / 0.05, rel=0.01)


def test_latency_summary_is_the_one_p50_p99_max():
    from shared.planning.metrics import latency_summary

    assert latency_summary([]) == {"p50": None, "p99": None, "max": None}
    s = latency_summary([0.001 * k for k in range(1, 101)], 1e3)
    assert s["p50"] == pytest.approx(50.5) and s["p99"] == pytest.approx(99.01) and s["max"] == pytest.approx(100.0)
