"""The mission outcome's geometry: distances to the global path, as a user reads them in the result."""

import numpy as np
import pytest

from agpf.mission.outcome import avoidance_episodes, distance_to_polyline


def every_segment(points, poly):
    """The reference: each point against every segment of the polyline."""
    a, ab = poly[:-1], poly[1:] - poly[:-1]
    L2 = np.maximum(np.sum(ab**2, axis=1), 1e-18)
    out = np.empty(len(points))
    for k, p in enumerate(points):
        t = np.clip(np.sum((p - a) * ab, axis=1) / L2, 0.0, 1.0)
        out[k] = np.min(np.hypot(*(a + t[:, None] * ab - p).T))
    return out


@pytest.mark.parametrize("shape", ["walk", "scatter", "jump"])
def test_distance_to_polyline_is_the_nearest_segment_exactly(shape):
    rng = np.random.default_rng(["walk", "scatter", "jump"].index(shape))
    for _ in range(8):
        m = int(rng.integers(2, 700))
        if shape == "walk":  # a route: small steps
            poly = np.cumsum(rng.normal(0.0, 0.3, (m, 2)), axis=0)
        elif shape == "scatter":  # long segments criss-crossing
            poly = rng.uniform(0.0, 30.0, (m, 2))
        else:  # dense, with one long segment and a repeated vertex (zero length)
            poly = np.cumsum(rng.normal(0.0, 0.05, (m, 2)), axis=0)
            poly[m // 2:] += 5.0
            poly[min(3, m - 1)] = poly[min(2, m - 1)]
        points = np.vstack([rng.uniform(-5.0, 30.0, (int(rng.integers(1, 900)), 2)),
                            poly[rng.integers(0, m, 50)] + rng.normal(0.0, 0.2, (50, 2))])
        for some in (points[:1], points[:3], points):  # a state's cross-track error, a flight's offsets
            assert np.array_equal(distance_to_polyline(some, poly), every_segment(some, poly))


def test_distance_to_a_single_vertex_and_of_no_points():
    assert distance_to_polyline(np.array([[3.0, 4.0]]), np.array([[0.0, 0.0]])).tolist() == [5.0]
    assert distance_to_polyline(np.zeros((0, 2)), np.array([[0.0, 0.0], [1.0, 0.0]])).shape == (0,)


def test_an_avoidance_reports_its_largest_offset_and_when_it_rejoined():
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    t = np.arange(0.0, 10.0, 0.1)
    y = np.where((t > 3.0) & (t < 6.0), np.sin(np.pi * (t - 3.0) / 3.0), 0.0)  # 1 m out and back
    trajectory = np.c_[t, t, y, np.full_like(t, 3.0)]
    spans = avoidance_episodes(trajectory, [(0.0, "FOLLOW_GLOBAL"), (3.0, "AVOID_STATIC"), (6.0, "FOLLOW_GLOBAL")],
                               path, tol_m=0.1)
    assert len(spans) == 1
    assert spans[0]["modes"] == ["AVOID_STATIC"]
    assert spans[0]["max_offset_m"] == pytest.approx(1.0, abs=0.01)
    assert 5.9 <= spans[0]["rejoined_at_s"] <= 6.1
