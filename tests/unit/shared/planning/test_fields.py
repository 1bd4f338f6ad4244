"""The column repulsion field equals the per-point sum of Eq. 6 over the 3-D surface cloud."""

import math

import numpy as np
import pytest

from shared.planning.fields import build_cloud, repulsion_at
from shared.world.model import parse_world

OBSTACLES = [
    {"id": "b", "shape": "box", "center": [2, 2, 2.0], "size": [1.5, 1.0, 3.4], "yaw_deg": 30},
    {"id": "c", "shape": "cylinder", "center": [4.5, 2, 3.5], "radius": 0.4, "height": 2.0},
    {"id": "s", "shape": "sphere", "center": [3, 4.2, 3.6], "radius": 0.7},
]


def field(cloud, x, y, K_O=1.0):
    return np.array(repulsion_at(x, y, cloud.xy, cloud.profile, cloud.prof_start, cloud.prof_dz2, cloud.prof_cum,
                                 cloud.bucket_origin, cloud.bucket_m, cloud.bucket_shape[0], cloud.bucket_shape[1],
                                 cloud.bucket_start, K_O, cloud.l_O, cloud.d_O))


def brute_force(points, x, y, K_O, l_O, d_O):
    diff = np.column_stack([x - points[:, 0], y - points[:, 1]])
    r2 = np.sum(diff**2, axis=1) + points[:, 2] ** 2
    near = r2 <= d_O**2
    weights = K_O * l_O * np.exp(-l_O * r2[near])
    return (weights[:, None] * diff[near]).sum(axis=0)


@pytest.mark.parametrize("cloud_kind", ["surface3d", "footprint2d"])
def test_columns_equal_point_sum(cloud_kind):
    """At random positions the bucketed column sum matches the brute-force sum over every point."""
    world = parse_world({"name": "f", "bounds": {"min": [0, 0], "max": [6, 6]}, "altitude": 3.0,
                         "start": [0, 0, 3], "goal": [6, 6, 3], "obstacles": OBSTACLES})
    cloud = build_cloud(world.obstacles, 3.0, d_O=1.5, l_O=1.5, spacing_m=0.1, cloud=cloud_kind)
    points = cloud.points3d()
    assert len(points) == cloud.n_points > 50
    if cloud_kind == "surface3d":
        assert np.abs(points[:, 2]).max() <= 1.5 + 1e-12 and np.abs(points[:, 2]).max() > 0.5
    else:
        assert np.all(points[:, 2] == 0)
    rng = np.random.default_rng(1)
    for x, y in rng.uniform(0, 6, (200, 2)):
        assert field(cloud, x, y, 2.0) == pytest.approx(brute_force(points, x, y, 2.0, 1.5, 1.5), abs=1e-9)


def test_single_point_force_peaks_at_A():
    """One point's force |F| = K_O l_O r exp(-l_O r^2) peaks at A = 1/sqrt(2 l_O) with B = K_O sqrt(l_O/2) e^-1/2."""
    l_O = 1.5
    r = np.linspace(0.01, 1.5, 3000)
    mag = l_O * r * np.exp(-l_O * r**2)
    assert r[np.argmax(mag)] == pytest.approx(1 / math.sqrt(2 * l_O), abs=1e-3)
    assert mag.max() == pytest.approx(math.sqrt(l_O / 2) * math.exp(-0.5), abs=1e-6)


def test_force_points_away_from_obstacle():
    """Beside a wall the repulsion pushes away from it."""
    world = parse_world({"name": "f", "bounds": {"min": [0, 0], "max": [6, 6]}, "altitude": 3.0,
                         "start": [0, 0, 3], "goal": [6, 6, 3],
                         "obstacles": [{"id": "w", "shape": "box", "center": [3, 3, 3], "size": [0.2, 4, 6]}]})
    cloud = build_cloud(world.obstacles, 3.0, d_O=1.5, l_O=1.5)
    fx, fy = field(cloud, 3.8, 3.0)
    assert fx > 1.0 and abs(fy) < 1e-9 * abs(fx) + 1e-9
    assert np.allclose(field(cloud, 5.5, 3.0), 0.0)  # beyond d_O
