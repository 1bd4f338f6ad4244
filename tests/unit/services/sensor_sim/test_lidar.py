"""LiDAR core: every range against an independent oracle (FCL sphere tracing), tracks, quantisation."""

import math

import numpy as np
import pytest

from services.sensor_sim.lidar import LidarParams, LidarSim
from shared.types import scan_points
from shared.world.geometry import Clearance
from shared.world.model import parse_world


def random_scene(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    obstacles = []
    for i in range(8):
        shape = ("box", "cylinder", "sphere")[i % 3]
        c = [float(v) for v in rng.uniform(-4.5, 4.5, 2)] + [3.0 + float(rng.uniform(-0.3, 0.3))]
        if math.hypot(c[0], c[1]) < 1.2:
            c[0] += 2.0
        o = {"id": f"o{i}", "shape": shape, "center": c, "known": False}
        if shape == "box":
            o.update(size=[float(v) for v in rng.uniform(0.3, 1.5, 2)] + [4.0], yaw_deg=float(rng.uniform(0, 180)))
        elif shape == "cylinder":
            o.update(radius=float(rng.uniform(0.2, 0.8)), height=4.0)
        else:
            o.update(radius=float(rng.uniform(0.4, 1.0)))
        obstacles.append(o)
    return {"name": f"scene{seed}", "bounds": {"min": [-6, -6], "max": [6, 6]}, "altitude": 3.0,
            "start": [0, 0, 3], "goal": [5, 5, 3], "obstacles": obstacles}


def sphere_trace(clearance: Clearance, origin, direction, max_range: float) -> float:
    """Independent oracle: march along the ray by the FCL distance to the nearest surface."""
    t = 0.0
    for _ in range(20000):
        d = clearance.point(origin + t * direction)
        if d < 1e-5:
            return t
        t += d
        if t > max_range:
            return math.inf
    return math.inf


@pytest.mark.parametrize("seed", range(4))
def test_every_range_matches_fcl_sphere_tracing(seed):
    """Exact ranges agree with FCL sphere tracing to 1 cm on random box/cylinder/sphere scenes."""
    world = parse_world(random_scene(seed))
    lidar = LidarSim(world)
    clearance = Clearance(world.obstacles)
    pos = np.array([0.0, 0.0, 3.0])
    yaw = 0.3 * seed
    ranges = lidar.true_ranges(0.0, pos, yaw)
    assert np.isfinite(ranges).sum() > 20, "the scene should put obstacles in view"
    for a, r in zip(lidar.params.beam_angles_rad() + yaw, ranges):
        d = np.array([math.cos(a), math.sin(a), 0.0])
        expected = sphere_trace(clearance, pos, d, lidar.params.range_m)
        if math.isinf(expected) or math.isinf(r):
            # a grazing beam may stop the oracle just short of R_L; both must then be near the range limit
            assert math.isinf(expected) == math.isinf(r) or min(r, expected) > lidar.params.range_m - 0.01
        else:
            assert abs(r - expected) <= 0.01


def test_scan_quantises_and_limits_range():
    world = parse_world(random_scene(1))
    lidar = LidarSim(world)
    pos = (0.0, 0.0, 3.0)
    exact, scan = lidar.true_ranges(0.0, pos), lidar.scan(0.0, pos)
    finite = np.isfinite(scan)
    assert np.array_equal(finite, np.isfinite(exact) & (np.round(exact / 0.1) * 0.1 <= 5.0))
    assert np.allclose(scan[finite] / 0.1, np.round(scan[finite] / 0.1))
    assert np.all(np.abs(scan[finite] - exact[finite]) <= 0.05 + 1e-9)


def test_moving_obstacle_is_scanned_at_its_pose():
    doc = {"name": "m", "bounds": {"min": [-10, -10], "max": [10, 10]}, "altitude": 3.0, "start": [0, 0, 3],
           "goal": [5, 0, 3], "obstacles": [{"id": "d", "shape": "sphere", "center": [9, 0, 3], "radius": 0.5,
                                             "known": False, "motion": {"waypoints": [[9, 0], [0, 0]], "speed": 1.0}}]}
    lidar = LidarSim(parse_world(doc))
    assert not np.isfinite(lidar.scan(0.0, (0, 0, 3))).any()  # 8.5 m away: out of range
    ranges = lidar.true_ranges(6.0, (0, 0, 3))  # centre at x = 3
    assert ranges[180] == pytest.approx(2.5)  # beam at 0 deg


def test_points_from_a_scan_lie_on_the_obstacle():
    world = parse_world(random_scene(2))
    lidar = LidarSim(world)
    pos = (0.0, 0.0, 3.0)
    pts = scan_points(lidar.true_ranges(0.0, pos, 0.5), lidar.params.beam_angles_rad(), pos, 0.5)
    clearance = Clearance(world.obstacles)
    assert max(clearance.point((x, y, 3.0)) for x, y in pts) < 1e-6


def test_noise_and_dropout_are_seeded():
    world = parse_world(random_scene(3))
    lidar = LidarSim(world, LidarParams(noise_std_m=0.05, dropout=0.2))
    a = lidar.scan(0.0, (0, 0, 3), rng=np.random.default_rng(1))
    b = lidar.scan(0.0, (0, 0, 3), rng=np.random.default_rng(1))
    assert np.array_equal(a, b)
    assert np.isfinite(a).sum() < np.isfinite(lidar.scan(0.0, (0, 0, 3))).sum()


def test_bad_lidar_parameters_are_named():
    from shared.errors import ParameterError
    with pytest.raises(ParameterError, match="dropout"):
        LidarParams(dropout=1.5).validate()
