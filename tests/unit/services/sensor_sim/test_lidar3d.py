"""3-D LiDAR core: ranges against an independent oracle (FCL sphere tracing, and the ground plane) on scenes above
and below the sensor, every model's pattern, the flight band that a planar LiDAR cannot see, the ground's returns
that are no obstacle of it."""

import math

import numpy as np
import pytest

from services.sensor_sim.lidar import LidarSim
from services.sensor_sim.lidar3d import CloudSim, band_scan
from shared.errors import ParameterError
from shared.lidar import SPINNING, LidarParams
from shared.world.geometry import Clearance
from shared.world.model import FLIGHT_BAND_M, load_world, parse_world
from tests.unit.services.sensor_sim.test_lidar import sphere_trace


def scene_3d(seed: int) -> dict:
    """Boxes (yawed), cylinders and spheres whose bottoms and tops lie above, below and across the sensor's
    height (3 m): beams, low walls, canopies."""
    rng = np.random.default_rng(seed)
    obstacles = []
    for i in range(10):
        shape = ("box", "cylinder", "sphere")[i % 3]
        c = [float(v) for v in rng.uniform(-4.5, 4.5, 2)] + [float(rng.uniform(1.5, 4.5))]
        if math.hypot(c[0], c[1]) < 1.5:
            c[0] += 2.5
        o = {"id": f"o{i}", "shape": shape, "center": c, "known": False}
        if shape == "box":
            o.update(size=[float(v) for v in rng.uniform(0.2, 2.0, 3)], yaw_deg=float(rng.uniform(0, 180)))
        elif shape == "cylinder":
            o.update(radius=float(rng.uniform(0.2, 0.8)), height=float(rng.uniform(0.3, 2.0)))
        else:
            o.update(radius=float(rng.uniform(0.3, 1.0)))
        obstacles.append(o)
    return {"name": f"scene3d{seed}", "bounds": {"min": [-6, -6], "max": [6, 6]}, "altitude": 3.0,
            "start": [0, 0, 3], "goal": [5, 5, 3], "obstacles": obstacles}


@pytest.mark.parametrize("seed", range(4))
def test_every_sampled_ray_matches_fcl_sphere_tracing_in_3d(seed):
    world = parse_world(scene_3d(seed))
    params = LidarParams(model="os1-32", range_m=5.0)
    lidar = CloudSim(world, params)
    clearance = Clearance(world.obstacles)
    pos, yaw = np.array([0.0, 0.0, 3.0]), 0.4 * seed
    ranges, az0 = lidar.true_ranges(0.0, pos, yaw)
    assert np.isfinite(ranges).sum() > 500, "the scene should put obstacles in view"
    rng = np.random.default_rng(seed)
    hits = misses = 0
    for i, j in zip(rng.integers(0, ranges.shape[0], 400), rng.integers(0, ranges.shape[1], 400)):
        el, az = lidar.el[i], az0 + yaw + j * lidar.daz
        d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        expected = sphere_trace(clearance, pos, d, 12.0)
        ground = -pos[2] / d[2] if d[2] < 0 else math.inf  # the ground (z = 0), within the sensor's range
        if math.isinf(expected) and ground <= SPINNING["os1-32"].range_m:
            expected = ground
        r = ranges[i, j]
        if math.isinf(expected) or math.isinf(r):
            assert math.isinf(expected) and math.isinf(r), (i, j, r, expected)  # the scene lies within 12 m
            misses += 1
        else:
            assert abs(r - expected) <= 0.01, (i, j, r, expected)
            hits += 1
    assert hits > 30 and misses > 30


@pytest.mark.parametrize("model", sorted(SPINNING))
def test_each_model_casts_its_pattern_and_points_lie_on_surfaces(model):
    world = parse_world(scene_3d(7))
    lidar = CloudSim(world, LidarParams(model=model))
    sensor = SPINNING[model]
    pos = np.array([0.0, 0.0, 3.0])
    ranges, _ = lidar.true_ranges(0.0, pos)
    assert ranges.shape == (len(sensor.elevations_deg), sensor.columns)
    points = CloudSim(world, LidarParams(model=model)).cloud(0.0, pos).astype(float)  # the same (first) scan
    assert len(points) == np.isfinite(ranges).sum() > 100
    clearance = Clearance(world.obstacles)
    for p in points[:: max(len(points) // 50, 1)]:  # quantised to 0.1 m along the ray: within 5 cm of a surface
        assert min(clearance.point(pos + p), abs(pos[2] + p[2])) <= 0.05 + 1e-6  # an obstacle's, or the ground's
    elevation = np.degrees(np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1])))
    assert sensor.elevations_deg[0] - 0.5 <= elevation.min() and elevation.max() <= sensor.elevations_deg[-1] + 0.5


def test_a_beam_above_the_scan_plane_is_in_the_band_scan_and_not_in_the_planar_one():
    world = load_world("beam")
    at = np.array([4.0, 5.0, world.altitude_m])  # 3 m before the pipe, between its posts
    planar = LidarSim(world).scan(0.0, at)
    params = LidarParams(model="vlp16")
    band = band_scan(CloudSim(world, params).cloud(0.0, at), params)
    ahead = params.n_beams // 2  # the beam at angle 0 (angle_min -180 deg, 1 deg apart)
    assert math.isinf(planar[ahead])
    assert abs(band[ahead] - (7.0 - 0.075 - 4.0)) <= 0.1
    # the pipe lies above the plane but within the flight band; a band of half its height drops it
    narrow = band_scan(CloudSim(world, params).cloud(0.0, at), params, band_m=0.05)
    assert math.isinf(narrow[ahead])
    assert world.off_plane() == ["pipe"] and load_world("lowwall").off_plane() == ["wall"]


def test_the_band_scan_keeps_each_bins_nearest_point_and_its_field_of_view():
    points = np.array([[2.0, 0.0, 0.1], [3.0, 0.0, 0.0], [1.0, 0.0, FLIGHT_BAND_M + 0.01], [0.0, -4.0, 0.0]])
    params = LidarParams(model="vlp16")
    band = band_scan(points, params)
    assert band[180] == pytest.approx(2.0) and band[90] == pytest.approx(4.0)  # ahead; to the right (-90 deg)
    assert np.isfinite(band).sum() == 2
    front = LidarParams(model="vlp16", n_beams=91, angle_min_deg=-45.0)  # 90 deg ahead only
    assert np.isfinite(band_scan(points, front)).sum() == 1


def test_a_model_is_one_of_the_list_and_its_range_limits_the_scan():
    with pytest.raises(ParameterError, match="model"):
        LidarParams(model="hdl64").validate()
    with pytest.raises(ParameterError, match="range_m"):
        LidarParams(model="mid360", range_m=60.0).validate()
    LidarParams(model="vlp16", range_m=60.0).validate()


def test_the_mid360_pattern_shifts_from_scan_to_scan():
    world = parse_world(scene_3d(3))
    lidar = CloudSim(world, LidarParams(model="mid360"))
    first, second = (lidar.cloud(0.0, (0.0, 0.0, 3.0)) for _ in range(2))
    assert len(first) and len(second) and not np.array_equal(first[:10], second[:10])


def test_the_ground_returns_below_the_horizon_and_is_no_obstacle_of_the_band_scan():
    world = parse_world({"name": "open", "bounds": {"min": [-20, -20], "max": [20, 20]}, "altitude": 0.45,
                         "start": [0, 0, 0.45], "goal": [5, 0, 0.45], "obstacles": []})
    params = LidarParams(model="vlp16")
    lidar = CloudSim(world, params)
    at = np.array([0.0, 0.0, 0.45])  # the lowest flight (MIN_FLOOR_M): the ground lies at the band's edge
    ranges, _ = lidar.true_ranges(0.0, at)
    below = np.asarray(SPINNING["vlp16"].elevations_deg) < 0
    assert np.isfinite(ranges[below]).all() and np.isinf(ranges[~below]).all()
    expected = 0.45 / np.sin(np.radians(-np.asarray(SPINNING["vlp16"].elevations_deg)[below]))
    assert np.allclose(ranges[below], expected[:, None])
    points = lidar.cloud(0.0, at)
    assert np.isfinite(band_scan(points, params)).any()  # taken at its height alone, the ground is in the band
    assert np.isinf(band_scan(points, params, height_m=0.45)).all()
    on_ground = lidar.true_ranges(0.0, np.array([0.0, 0.0, 0.0]))[0]
    assert np.isinf(on_ground).all()  # standing on the ground, its body hides it
