"""The safety envelope (services/planner_local/envelope.py): what the vehicle can stop within bounds its speed."""

import numpy as np
import pytest

from services.planner_local.core import LocalParams, LocalPlanner, PlannerInputs, Scan
from services.planner_local.envelope import SpeedEnvelope, max_open_speed, speed_scaled, stopping_distance, v_stop
from services.planner_local.node import LocalNode
from services.planner_local.plan import path_profile
from services.sensor_sim.lidar import LidarSim
from shared.planning.planners import KnownMap, plan
from shared.types import Track
from shared.world.model import parse_world

OPEN = {"name": "open", "bounds": {"min": [-1, -1], "max": [21, 5]}, "altitude": 3, "start": [0, 2, 3],
        "goal": [20, 2, 3], "obstacles": []}


def test_v_stop_is_the_speed_whose_stopping_distance_is_the_room():
    for v in (0.5, 1.0, 3.0, 7.0):
        d = stopping_distance(v, 2.0, 0.55)
        assert float(v_stop(d, 2.0, 0.55)) == pytest.approx(v)
    assert float(v_stop(0.0, 2.0, 0.55)) == 0.0


def test_a_cruise_speed_beyond_what_the_lidar_range_allows_is_limited_and_reported():
    world = parse_world(OPEN)
    node = LocalNode(world, ["local.cruise_mps=10"])
    allowed = node.core.params.cruise_mps
    assert allowed == pytest.approx(max_open_speed(node.core.requested)) and 2.5 < allowed < 4.0
    # the local path is long enough to stop within, and stays in the observed disc
    P = node.core.params
    assert P.local_path_length_m >= stopping_distance(allowed, P.envelope_brake_mps2, 0.55) - 1e-9
    assert P.local_path_length_m <= P.lidar_range_m
    assert node._limited == {"setting": "local.cruise_mps", "requested_mps": 10.0, "allowed_mps": allowed,
                             "reason": "stopping within the 5 m LiDAR range"}
    # the paper's speed is flown as set, with Table 4's 0.8 m local path
    P1 = speed_scaled(LocalParams().validate())
    assert P1.cruise_mps == 1.0 and P1.local_path_length_m == pytest.approx(0.8, abs=0.01)


def test_a_3d_lidar_sets_the_open_space_speed_by_how_far_it_surely_sees_into_the_flight_band():
    from shared.lidar import LidarParams, SPINNING
    from shared.world.model import FLIGHT_BAND_M

    world = parse_world(OPEN)
    # a VLP-16's channels nearest the horizontal are at +-1 deg: a 0.1 m slab at its height is crossed only within
    # 0.05 / tan(1 deg) = 2.86 m; within R_L = 5 m it is the envelope's observed range, and slower than planar
    node = LocalNode(world, ["local.cruise_mps=10", "lidar.model=vlp16"])
    P = node.core.params
    assert P.sight_m == pytest.approx(0.05 / np.tan(np.radians(1.0)), abs=0.01)
    assert node._limited["allowed_mps"] == pytest.approx(max_open_speed(node.core.requested))
    assert node._limited["allowed_mps"] < 2.1
    assert "vlp16 surely sees a 0.1 m obstacle" in node._limited["reason"]
    # an OS1-64 (0.71 deg apart) with a longer R_L flies faster than the planar LiDAR's 5 m allow
    fast = LocalNode(world, ["local.cruise_mps=10", "lidar.model=os1-64", "lidar.range_m=10", "local.map_size_m=21"])
    assert 7.9 < fast.core.params.sight_m < 8.1 and fast.core.params.cruise_mps > 4.0
    # the rule itself: every slab of min_obstacle_m reaching into the band is crossed by a channel at some range
    # between sight_m and R_L (seen as the vehicle closes in from there), and some slab only up to sight_m
    for model in SPINNING:
        lidar = LidarParams(model=model, range_m=40.0, min_obstacle_m=0.1)
        r = lidar.sight_m(FLIGHT_BAND_M)
        ranges = np.linspace(r, 40.0, 4000)[:, None]
        heights = ranges * np.tan(SPINNING[model].elevations_rad())[None, :]
        farthest = []
        for z in np.linspace(-FLIGHT_BAND_M - 0.1, FLIGHT_BAND_M, 300):
            crossed = np.any((heights >= z - 1e-6) & (heights <= z + 0.1 + 1e-6), axis=1)
            assert crossed.any(), (model, z)
            farthest.append(ranges[crossed, 0].max())
        dz = (2 * FLIGHT_BAND_M + 0.1) / 299  # the slabs sampled this far apart: the worst lies between
        assert min(farthest) < r + dz / np.abs(np.tan(SPINNING[model].elevations_rad())).min() + 0.02, model
    # planner_local is given what sets it, in agpf sim and in agpf up alike
    from services.settings import parse_tree
    given = parse_tree(["lidar.model=os1-64", "lidar.min_obstacle_m=0.2", "lidar.noise_std_m=0.01"])
    assert set(given.read_by("planner_local")) == {"lidar.model=os1-64", "lidar.min_obstacle_m=0.2"}
    # and planar: R_L (it sees its plane; the band's blind part is warned of before a flight)
    assert LidarParams().sight_m(FLIGHT_BAND_M) == 5.0


def _envelope(doc):
    world = parse_world(doc)
    known = KnownMap.build(world)
    P = speed_scaled(LocalParams(cruise_mps=3.0).validate())
    from services.planner_local.local_grid import KnownLayers
    layers = KnownLayers.build(known.grid, P.danger_m)
    return P, SpeedEnvelope(P, layers)


def test_the_profile_stops_short_of_an_obstacle_on_the_path():
    P, env = _envelope(OPEN)
    path = np.column_stack([np.linspace(0, 4, 81), np.full(81, 2.0)])
    wall = np.column_stack([np.full(21, 3.0), np.linspace(1.0, 3.0, 21)])  # returns across the path at x = 3

    prof = path_profile(path, P.cruise_mps, P.brake_mps2, None, False, P.lateral_acc_mps2,
                        turn_brake_mps2=P.envelope_brake_mps2, v0_mps=3.0, accel_mps2=P.accel_mps2,
                        envelope=lambda pts, s: env.limit(pts, s, wall, np.array([0.0, 2.0]), (), 0.0))
    s, pts, v = prof[0], prof[1], prof[4]
    assert pts[-1, 0] <= 3.0 - P.danger_m + 0.06  # the profile ends before the danger zone
    assert v[-1] == pytest.approx(0.0, abs=0.05)
    # at every point the vehicle could still stop in the room left, after the loop's delay
    assert np.all(stopping_distance(v, P.envelope_brake_mps2, 0.55) <= s[-1] - s + 1e-6)
    # and the vehicle's speed falls no faster than the envelope's braking (no step in the setpoint)
    assert v[0] < 3.0 and np.all(np.diff(v ** 2) / (2 * np.diff(s)) >= -P.envelope_brake_mps2 - 1e-6)


def test_a_scan_falling_behind_slows_the_vehicle_by_itself():
    """The observed disc is centred where the scan was taken: a vehicle flying on from there has less room."""
    P, env = _envelope(OPEN)
    path = np.column_stack([np.linspace(3, 7, 81), np.full(81, 2.0)])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    fresh = env.limit(path, s, np.zeros((0, 2)), np.array([3.0, 2.0]), (), 0.0)
    stale = env.limit(path, s, np.zeros((0, 2)), np.array([1.0, 2.0]), (), 0.0)
    assert fresh.limited_by == "" and stale.limited_by == "observed range"
    assert stale.free_m < fresh.free_m and stale.v[0] < fresh.v[0]


def test_a_moving_obstacle_crossing_ahead_ends_the_free_distance_where_it_will_be():
    P, env = _envelope(OPEN)
    path = np.column_stack([np.linspace(0, 4, 81), np.full(81, 2.0)])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    # a sphere 1 s (at 3 m/s) up the path, 1.5 m to the side, coming across at 1.5 m/s
    crossing = Track("d", np.array([3.0, 0.5]), np.array([0.0, 1.5]), 0.3)
    away = Track("d", np.array([3.0, 0.5]), np.array([0.0, -1.5]), 0.3)
    hit = env.limit(path, s, np.zeros((0, 2)), np.array([0.0, 2.0]), (crossing,), 0.0)
    clear = env.limit(path, s, np.zeros((0, 2)), np.array([0.0, 2.0]), (away,), 0.0)
    assert hit.limited_by == "moving obstacle" and hit.free_m < 3.0
    assert clear.free_m == pytest.approx(s[-1])


def test_a_mover_overtaking_from_behind_sets_no_stop_in_its_way():
    """Braking short of a conflict ahead is an escape only from a mover that will not reach where the vehicle
    stands: one overtaking along the path from behind would run into the slowed vehicle (movers seed 35 at
    3 m/s), so it bounds no speed here (Scenario 3 avoids it)."""
    P, env = _envelope(OPEN)
    path = np.column_stack([np.linspace(0, 4, 81), np.full(81, 2.0)])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    # a sphere 5 m behind, 0.3 m to the side, at 5 m/s (the vehicle's 3 m/s x 1.7): it catches up on the path
    behind = Track("d", np.array([-5.0, 1.7]), np.array([5.0, 0.0]), 0.3)
    fine = env.limit(path, s, np.zeros((0, 2)), np.array([0.0, 2.0]), (behind,), 0.0)
    assert fine.limited_by != "moving obstacle" and fine.free_m == pytest.approx(s[-1])
    # the same sphere crossing ahead from the side, which will not reach the vehicle's place, still bounds it
    across = Track("d", np.array([2.0, 0.5]), np.array([0.0, 1.0]), 0.3)
    assert env.limit(path, s, np.zeros((0, 2)), np.array([0.0, 2.0]), (across,), 0.0).limited_by == \
        "moving obstacle"


def test_the_planner_at_cruise_10_never_commands_more_than_it_can_stop_within():
    """A cycle of the planner itself, at a wish of 10 m/s in the open: the setpoint speed stays within the
    envelope and the vehicle-side guard's limit."""
    world = parse_world(OPEN)
    known = KnownMap.build(world)
    lp = LocalPlanner(known.grid, world.bounds_min, world.bounds_max, world.altitude_m,
                      LocalParams(cruise_mps=10.0))
    lp.set_global_path(plan("agpf", known).path)
    lidar = LidarSim(world)
    speed, x = 0.0, 2.0
    for k in range(40):
        t = 0.1 * k
        pos = np.array([x, 2.0, 3.0])
        scan = Scan(t, lidar.scan(t, pos), lidar.params.beam_angles_rad(), pos)
        p = lp.step(PlannerInputs(t, pos, np.array([speed, 0.0, 0.0]), t, scan, ()))
        speed = float(np.hypot(*p.setpoint_at(t + 0.1).velocity[:2]))
        x += 0.1 * speed
        assert speed <= lp.params.cruise_mps + 1e-6 < 5.0
    assert speed > 0.9 * lp.params.cruise_mps  # and it does fly at what the envelope allows


def test_climb_and_sink_rates_beyond_the_vehicles_vertical_limits_are_limited_and_reported():
    """local.climb_mps / sink_mps above quad.MPC_Z_VEL_MAX_UP / _DN: flown at the vehicle's limit, said once in a
    SPEED_LIMITED event per setting; within them, nothing is said."""
    from services.planner_local.node import LocalNode
    from shared.world.model import load_world

    world = load_world("lowwall")
    node = LocalNode(world, ["local.climb_mps=5", "local.sink_mps=0.5", "quad.MPC_Z_VEL_MAX_UP=2.5",
                             "quad.MPC_Z_VEL_MAX_DN=0.4"])
    assert node.params.climb_mps == 2.5 and node.params.sink_mps == 0.4
    assert node._limited_z == {
        "climb_mps": {"setting": "local.climb_mps", "requested_mps": 5.0, "allowed_mps": 2.5,
                      "reason": "the vehicle's quad.MPC_Z_VEL_MAX_UP (2.5 m/s)"},
        "sink_mps": {"setting": "local.sink_mps", "requested_mps": 0.5, "allowed_mps": 0.4,
                     "reason": "the vehicle's quad.MPC_Z_VEL_MAX_DN (0.4 m/s)"}}
    assert LocalNode(world, []).params.climb_mps == 1.0 and not LocalNode(world, [])._limited_z


def test_the_height_setpoint_slows_to_stop_at_its_target():
    """The vertical envelope: a plan's climb rate is at most what stops at the height target after the loop's
    delay (v_stop), so a fast climb rate never carries the setpoint's feed-forward past it."""
    from services.planner_local.envelope import delay_s, v_stop
    from services.planner_local.node import LocalNode
    from shared.world.model import load_world

    core = LocalNode(load_world("lowwall"), ["local.climb_mps=3"]).core
    P = core.params
    core._z_ref = 2.0
    assert core._vertical_rates(None) == (P.climb_mps, P.sink_mps)
    far = core._vertical_rates(6.0)
    assert far[0] == 3.0  # 4 m to go: the setting's rate
    near = core._vertical_rates(2.3)
    assert near[0] == pytest.approx(v_stop(0.3, P.z_brake_mps2, delay_s(P))) and near[0] < 0.6
    assert near[1] == pytest.approx(min(P.sink_mps, near[0]))
