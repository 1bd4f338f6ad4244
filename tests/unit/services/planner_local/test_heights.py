"""Heights of the movers off the flight band (services/planner_local/heights.py): which threaten it."""

import numpy as np

from services.planner_local.heights import TrackHeights
from shared.types import Track

BAND = 0.45


def _sphere_points(centre_xy, z, r=0.4, n=200, rng=np.random.default_rng(0)):
    """Points on a sphere's surface (relative heights), those beyond the band only, as the approach sees them."""
    u = rng.normal(size=(n, 3))
    p = u / np.linalg.norm(u, axis=1, keepdims=True) * r + [centre_xy[0], centre_xy[1], z]
    return p[np.abs(p[:, 2]) > BAND]


def _fly(zs, dt=0.1, spacing_deg=0.0, range_m=5.0):
    heights = TrackHeights(BAND, np.radians(spacing_deg))
    tr = Track("t1", np.array([range_m, 0.0]), np.array([0.0, 1.0]), 0.4)
    verdicts = []
    for k, z in enumerate(zs):
        p = _sphere_points((range_m, 0.0), z)
        heights.observe(k * dt, [tr], p[:, :2], p[:, 2], sensor_z=3.0)
        verdicts.append(heights.clear_of_band("t1", 3.0))
    return heights, tr, verdicts


def test_a_mover_steady_well_above_the_band_is_clear_once_its_rate_is_known():
    heights, tr, verdicts = _fly([1.6] * 8)  # its underside 0.75 m over the band
    assert verdicts[:3] == [False] * 3 and verdicts[-1]  # unknown rate: a threat, until measured
    lo, hi = heights.annotate(tr).z_range_m
    assert 4.15 < lo < 4.25 and 4.95 < hi < 5.05 and abs(heights.annotate(tr).vz_mps) < 0.05


def test_the_channels_spacing_at_its_range_counts_against_the_gap():
    # 2 deg apart (a VLP-16): its true underside may be 0.17 m lower at 5 m, 0.70 m at 20 m than the points say
    assert _fly([1.6] * 8, spacing_deg=2.0, range_m=5.0)[2][-1]
    assert not any(_fly([1.6] * 8, spacing_deg=2.0, range_m=20.0)[2])


def test_a_mover_coming_down_or_spanning_the_band_is_a_threat():
    _, _, down = _fly([1.6 - 0.25 * k for k in range(8)])  # 0.25 m a step (2.5 m/s) down
    assert not any(down)
    _, _, low = _fly([-1.0] * 8)  # below: its top 0.15 m under the band, less than the margin
    assert not any(low)
    heights = TrackHeights(BAND)
    tr = Track("t2", np.array([5.0, 0.0]), np.array([0.0, 1.0]), 0.6)
    for k in range(8):  # points above and below the band: it spans it
        p = np.array([[5.0, 0.0, 0.6], [5.1, 0.0, -0.6]])
        heights.observe(k * 0.1, [tr], p[:, :2], p[:, 2])
    assert not heights.clear_of_band("t2", 3.0)
    heights.observe(1.0, [], np.zeros((0, 2)), np.zeros(0))  # a track no longer there is forgotten
    assert heights.rates("t2") is None


def test_a_level_mover_seen_from_a_climbing_vehicle_has_no_vertical_velocity_of_its_own():
    heights = TrackHeights(BAND)
    tr = Track("t3", np.array([5.0, 0.0]), np.array([-1.0, 0.0]), 0.4)
    for k in range(8):  # the sphere at 3 m; the sensor climbs 1 m/s from 2 m, so it sinks relative to it
        sensor_z = 2.0 + 0.1 * k
        u = np.random.default_rng(k).normal(size=(200, 3))
        p = u / np.linalg.norm(u, axis=1, keepdims=True) * 0.4 + [5.0, 0.0, 3.0 - sensor_z]
        heights.observe(k * 0.1, [tr], p[:, :2], p[:, 2], sensor_z=sensor_z)
    lo, hi = heights.annotate(tr).z_range_m
    assert 2.55 < lo < 2.65 and 3.35 < hi < 3.45 and abs(heights.annotate(tr).vz_mps) < 0.02

