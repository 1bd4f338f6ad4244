"""Perception from the scan alone (services/planner_local/perception.py): clusters, tracks, moving or not."""

import numpy as np
import pytest

from services.planner_local.local_grid import KnownLayers
from services.planner_local.perception import Perception, PerceptionParams
from services.sensor_sim.lidar import LidarParams, LidarSim
from shared.errors import ParameterError
from shared.planning.planners import KnownMap
from shared.types import Scan
from shared.world.model import parse_world

REALISTIC = LidarParams(noise_std_m=0.03, dropout=0.02)


def _world(obstacles, size=(20, 12)):
    return parse_world({"name": "p", "bounds": {"min": [0, 0], "max": list(size)}, "altitude": 3.0,
                        "start": [1, 1, 3], "goal": [size[0] - 1, 1, 3], "obstacles": obstacles})


def _sphere(oid, a, b, speed=1.0, r=0.35, z=3.0, start_s=0.0):
    return {"id": oid, "shape": "sphere", "center": [a[0], a[1], z], "radius": r, "known": False,
            "motion": {"waypoints": [list(a), list(b)], "speed": speed, "start_s": start_s, "loop": False}}


def _fly(world, path, seconds, lidar=LidarParams(), seed=0, pose_std=0.0):
    """Scan at 10 Hz from positions along `path(t)`; perception's result at each scan."""
    known = KnownMap.build(world)
    perception = Perception(KnownLayers.build(known.grid, 0.3))
    sim = LidarSim(world, lidar)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(int(seconds * 10)):
        t = 0.1 * k
        pos = np.array([*path(t), world.altitude_m])
        ranges = sim.scan(t, pos, 0.0, rng)
        est = pos + np.r_[rng.normal(0.0, pose_std, 2), 0.0] if pose_std else pos
        v = (np.array(path(t + 0.05)) - np.array(path(t - 0.05))) / 0.1
        out.append((t, perception.update(Scan(t, ranges, sim.params.beam_angles_rad(), est, 0.0, 5.0), v)))
    return out


def _moving(result):
    return [tr for tr in result.tracks if tr.moving]


def test_a_crossing_sphere_is_confirmed_fast_and_tracked_within_a_decimetre():
    world = _world([_sphere("d", (8, 6), (8, -4))])  # crosses 3 m ahead of a hovering vehicle, 1 m/s
    runs = _fly(world, lambda t: (5.0, 1.0), 8.0)
    truth = world.obstacles[0]
    first_return = next(t for t, r in runs if len(r.clusters))
    confirmed = next(t for t, r in runs if _moving(r))
    assert confirmed - first_return <= 0.5
    errors = [(np.hypot(*(tr.position - truth.center_at(t)[:2])), np.hypot(*(tr.velocity - truth.velocity_at(t)[:2])))
              for t, r in runs for tr in _moving(r) if t > confirmed + 0.5]
    assert len({tr.id for _, r in runs for tr in _moving(r)}) == 1  # one track, one id
    assert np.sqrt(np.mean(np.square(errors), axis=0))[0] < 0.1
    assert np.sqrt(np.mean(np.square(errors), axis=0))[1] < 0.2


@pytest.mark.parametrize("seed", [0, 1])
def test_static_clutter_is_never_a_moving_track_with_realistic_noise(seed):
    """A flight past unknown posts and short walls at any yaw, with range noise, dropouts and a noisy pose:
    no moving track, and the returns stay static for the memory (a wall's sliding centre is not a motion)."""
    obstacles = [{"id": "c1", "shape": "cylinder", "center": [5, 3, 3], "radius": 0.3, "height": 6, "known": False},
                 {"id": "w1", "shape": "box", "center": [9, 3.2, 3], "size": [1.6, 0.25, 6], "yaw_deg": 20,
                  "known": False},
                 {"id": "w2", "shape": "box", "center": [13, -0.5, 3], "size": [1.2, 0.3, 6], "yaw_deg": 75,
                  "known": False},
                 {"id": "c2", "shape": "cylinder", "center": [16, 2.5, 3], "radius": 0.45, "height": 6,
                  "known": False}]
    world = _world(obstacles, size=(20, 8))
    runs = _fly(world, lambda t: (1.0 + t, 1.0), 17.0, REALISTIC, seed=seed, pose_std=0.05)
    assert not any(_moving(r) for _, r in runs)
    static_share = np.mean([r.static_mask[r.unknown_mask].mean() for _, r in runs if r.unknown_mask.any()])
    assert static_share > 0.9


def test_two_spheres_crossing_each_other_keep_their_ids():
    world = _world([_sphere("a", (4, 9), (12, 5)), _sphere("b", (12, 9), (4, 5))], size=(16, 12))
    runs = _fly(world, lambda t: (8.0, 2.0), 9.0)  # they cross at (8, 7), 5 m ahead... 4.3 s after the start
    owner = {}
    for t, r in runs:
        for tr in _moving(r):
            near = min(world.obstacles, key=lambda o: np.hypot(*(o.center_at(t)[:2] - tr.position)))
            if np.hypot(*(near.center_at(t)[:2] - tr.position)) < 0.5:
                owner.setdefault(near.id, set()).add(tr.id)
    assert set(owner) == {"a", "b"}
    assert all(len(ids) == 1 for ids in owner.values()), owner  # no ID switch through the crossing
    assert owner["a"] != owner["b"]


@pytest.mark.parametrize("vantage", [(5.25, 3.0), (6.25, 2.0), (7.0, 2.5), (7.5, 2.0)])
def test_two_spheres_seen_as_one_cluster_while_they_cross_keep_their_ids(vantage):
    """cross2's spheres from where they merge into one cluster, twice as wide as either, while they cross: the
    tracks coast through it (the pair's centre updated one of them, then its ID switched)."""
    world = _world([_sphere("a", (4, 8), (12, 4), start_s=1.5), _sphere("b", (12, 8), (4, 4), start_s=1.5)],
                   size=(16, 12))
    owner = {}
    for t, r in _fly(world, lambda t: vantage, 9.5):
        centres = [o.center_at(t)[:2] for o in world.obstacles]
        if np.hypot(*(centres[0] - centres[1])) < 1.0:  # while they overlap, which is which is not asked
            continue
        for tr in _moving(r):
            k = int(np.argmin([np.hypot(*(c - tr.position)) for c in centres]))
            if np.hypot(*(centres[k] - tr.position)) < 0.5:
                owner.setdefault(world.obstacles[k].id, set()).add(tr.id)
    assert set(owner) == {"a", "b"}
    assert all(len(ids) == 1 for ids in owner.values()), owner
    assert owner["a"] != owner["b"]


def test_an_obstacle_behind_a_wall_or_out_of_the_scan_plane_is_not_known():
    hidden = _sphere("h", (10, 9), (10, 9.5), speed=0.1)  # behind the wall
    high = _sphere("z", (6, 4), (6, -2), r=0.3, z=3.5)  # 0.5 m above the scan plane: the LiDAR cannot see it
    wall = {"id": "w", "shape": "box", "center": [10, 6, 3], "size": [4, 0.3, 6], "yaw_deg": 0, "known": True}
    world = _world([hidden, high, wall])
    runs = _fly(world, lambda t: (10.0, 3.0), 6.0)
    assert not any(r.tracks for _, r in runs)


def test_a_bad_parameter_is_named():
    with pytest.raises(ParameterError, match="perception.confirm_m"):
        PerceptionParams(confirm_m=5, confirm_n=4).validate()
    with pytest.raises(ParameterError, match="perception.gate_m"):
        PerceptionParams(gate_m=-1.0).validate()
