"""The local planner's pieces and cycle, without a simulator (services/planner_local)."""

import math

import numpy as np
import pytest

from services.settings import parse_tree
from services.planner_local.core import LocalParams, LocalPlanner, PlannerInputs, Scan, u_do
from services.sensor_sim.lidar import LidarSim
from shared.errors import ParameterError
from shared.planning.planners import KnownMap, plan
from shared.types import Track
from shared.world.model import load_world, parse_world


def test_u_do_is_positive_ahead_of_an_approaching_obstacle_and_one_inside_d_DO():
    tr = Track("d", np.array([5.0, 0.0]), np.array([-1.0, 0.0]), 0.4)
    v = np.array([1.0, 0.0, 0.0])
    pts = np.array([[0.0, 0.0], [8.0, 0.0], [5.5, 0.0]])
    u = u_do(pts, tr, v, d_DO=1.0)
    assert u[0] == pytest.approx(1.0) and u[1] == pytest.approx(-1.0) and u[2] == 1.0


def _planner_on(doc):
    world = parse_world(doc)
    known = KnownMap.build(world)
    lp = LocalPlanner(known.grid, world.bounds_min, world.bounds_max, world.altitude_m)
    lp.set_global_path(plan("agpf", known).path)
    return world, lp


def _inputs(world, t, xy, v=(0.0, 0.0)):
    lidar = LidarSim(world)
    pos = np.array([xy[0], xy[1], world.altitude_m])
    scan = Scan(t, lidar.scan(t, pos), lidar.params.beam_angles_rad(), pos)
    return PlannerInputs(t, pos, np.array([v[0], v[1], 0.0]), t, scan, _true_tracks(world, t, pos))


def _true_tracks(world, t, pos):
    """The moving obstacles within range as exact tracks (the core's input, here without perception)."""
    out = []
    for o in world.obstacles:
        c, r = o.center_at(t)[:2], o.section_radius_bound()
        if o.is_moving and np.hypot(*(c - pos[:2])) - r <= 5.0:
            out.append(Track(o.id, c, o.velocity_at(t)[:2], r))
    return tuple(out)


def test_an_obstacle_on_the_path_gives_a_target_behind_it_and_a_clear_local_path():
    doc = {"name": "t", "bounds": {"min": [-1, -1], "max": [11, 5]}, "altitude": 3, "start": [0, 2, 3],
           "goal": [10, 2, 3], "obstacles": [{"id": "u", "shape": "cylinder", "center": [3, 2, 3], "radius": 0.4,
                                              "height": 6, "known": False}]}
    world, lp = _planner_on(doc)
    inputs = _inputs(world, 0.0, (0.0, 2.0), (1.0, 0.0))
    p = lp.step(inputs)
    assert p.mode == "AVOID_STATIC" and p.case == 1
    assert p.local_target[0] > 3.4  # behind the obstacle, on the global path
    assert abs(p.local_target[1] - 2.0) < 0.05
    assert len(p.local_astar) > 2
    from shared.types import scan_points
    hits = scan_points(inputs.scan.ranges, inputs.scan.angles_rad, inputs.scan.position)
    gaps = np.hypot(p.local_astar[:, None, 0] - hits[None, :, 0], p.local_astar[:, None, 1] - hits[None, :, 1])
    assert gaps[1:].min() > 0.5 - 0.1  # the protective zone around every return (one cell of rasterisation)
    assert math.hypot(*(p.local_path[-1] - p.local_path[0])) == pytest.approx(0.8, abs=0.05)


def test_stale_scan_commands_hold():
    doc = {"name": "t", "bounds": {"min": [-1, -1], "max": [11, 5]}, "altitude": 3, "start": [0, 2, 3],
           "goal": [10, 2, 3], "obstacles": []}
    world, lp = _planner_on(doc)
    inp = _inputs(world, 0.0, (0.0, 2.0))
    late = PlannerInputs(2.0, inp.position, inp.velocity, 2.0, inp.scan, ())
    p = lp.step(late)
    assert p.mode == "HOLD" and "stale" in p.reason
    sp = p.setpoint_at(2.5)
    assert np.allclose(sp.position[:2], [0, 2]) and np.allclose(sp.velocity, 0)


def test_bad_local_parameters_are_named():
    with pytest.raises(ParameterError, match="map_size_m"):
        LocalParams(map_size_m=9.0).validate()
    with pytest.raises(ParameterError, match="local.nope"):
        parse_tree(["local.nope=1"])
    with pytest.raises(ParameterError, match="local.plan_rate_hz"):
        parse_tree(["local.plan_rate_hz=0"])


def test_same_inputs_give_the_same_plans():
    """The planner is a pure state machine: one input sequence, two planners, identical outputs (replayable)."""
    world = load_world("map3")
    known = KnownMap.build(world)
    gpath = plan("agpf", known).path
    planners = []
    for _ in range(2):
        lp = LocalPlanner(known.grid, world.bounds_min, world.bounds_max, world.altitude_m)
        lp.set_global_path(gpath)
        planners.append(lp)
    lidar = LidarSim(world)
    for k in range(30):
        t = 0.1 * k
        xy = (0.05 * k, 0.15 * k)
        pos = np.array([xy[0], xy[1], world.altitude_m])
        inputs = PlannerInputs(t, pos, np.array([0.3, 0.9, 0.0]), t,
                               Scan(t, lidar.scan(t, pos), lidar.params.beam_angles_rad(), pos), ())
        a, b = (lp.step(inputs) for lp in planners)
        assert a.mode == b.mode and a.case == b.case
        assert np.array_equal(a.local_path, b.local_path) and np.array_equal(a.local_astar, b.local_astar)
        sa, sb = a.setpoint_at(t + 0.05), b.setpoint_at(t + 0.05)
        assert np.array_equal(sa.position, sb.position) and np.array_equal(sa.velocity, sb.velocity)


def test_hold_brakes_to_a_stop_along_the_last_path():
    """When the scan goes stale mid-flight the vehicle stops along the path it was flying (no overshoot)."""
    doc = {"name": "t", "bounds": {"min": [-1, -1], "max": [11, 5]}, "altitude": 3, "start": [0, 2, 3],
           "goal": [10, 2, 3], "obstacles": []}
    world, lp = _planner_on(doc)
    inp = _inputs(world, 0.0, (2.0, 2.0), (1.0, 0.0))
    flying = lp.step(inp)
    assert flying.mode == "FOLLOW_GLOBAL"
    held = lp.step(PlannerInputs(1.0, inp.position, inp.velocity, 1.0, inp.scan, ()))
    assert held.mode == "HOLD" and held.stop_at_end
    assert np.allclose(held.local_path[0], [2.0, 2.0])
    # it stops within the braking distance at stale_brake_mps2 (1 m/s: 0.25 m, +0.05), on the last free path
    stop = held.local_path[-1]
    assert np.hypot(*(stop - [2.0, 2.0])) <= 1.0 / (2 * lp.params.stale_brake_mps2) + 0.05 + 1e-9
    assert np.min(np.hypot(*(flying.local_path - stop).T)) < 0.02
    assert held.setpoint_at(1.0).velocity[0] > 0.5  # it does not slam to a stop...
    assert held.setpoint_at(1.05).acceleration[0] < -0.5  # ... it brakes, and says so to the controller
    end = held.setpoint_at(10.0)
    assert np.allclose(end.velocity, 0.0, atol=1e-9) and np.allclose(end.position[:2], stop)


def test_an_avoidance_keeps_out_of_the_geofence_and_goes_round_the_other_side():
    """The local grid takes a geofence as it takes the world's bounds: an unknown obstacle on the path is passed on
    the side the fence leaves open, its zone kept."""
    from services.planner_local.local_grid import FenceLayers
    from shared.fence import Area, Fence

    doc = {"name": "t", "bounds": {"min": [-1, -1], "max": [11, 5]}, "altitude": 3, "start": [0, 2, 3],
           "goal": [10, 2, 3], "obstacles": [{"id": "u", "shape": "cylinder", "center": [3, 2, 3], "radius": 0.4,
                                              "height": 6, "known": False}]}
    world, lp = _planner_on(doc)
    p = lp.step(_inputs(world, 0.0, (0.0, 2.0), (1.0, 0.0)))
    side = np.sign(p.local_astar[:, 1].mean() - 2.0)  # the side it takes without a fence
    assert p.mode == "AVOID_STATIC" and side != 0
    edge = 2.0 + side * 0.45  # a fence shutting that side, its edge just past the obstacle's (r 0.4)
    fence = Fence((Area(False, polygon=((2.0, edge), (4.5, edge), (4.5, edge + side * 4), (2.0, edge + side * 4))),))
    world, lp = _planner_on(doc)
    P = lp.params
    lp.fence = FenceLayers.build(fence, lp.known.grid, P.inflate_m, P.danger_m)
    p = lp.step(_inputs(world, 0.0, (0.0, 2.0), (1.0, 0.0)))
    assert p.mode == "AVOID_STATIC" and np.sign(p.local_astar[:, 1].mean() - 2.0) == -side
    inside = fence.allows_points(p.local_path[:, 0], p.local_path[:, 1])
    assert inside.all()


def test_a_vehicle_deep_in_a_danger_zone_finds_the_way_out_and_never_further_in():
    """A mover stopped 0.46 m beside the vehicle (danger_m 0.5 at 3 m/s) with a wall behind it: A* leaves by the
    cells no nearer the returns than the vehicle, round to a target past the mover (movers seed 31 held 140 s)."""
    from services.planner_local.envelope import speed_scaled
    from services.planner_local.local_grid import KnownLayers, build_local_grid
    from services.planner_local.paths import PathMaker
    from shared.planning.fields import cloud_from_points
    from shared.planning.grid import rasterize

    P = speed_scaled(LocalParams(cruise_mps=3.0))
    known = KnownLayers.build(rasterize([], (-5.0, -5.0), (15.0, 15.0), 3.0), P.danger_m)
    angles = np.linspace(0.0, 2 * np.pi, 90, endpoint=False)
    mover = np.column_stack([4.66 + 0.45 * np.cos(angles), 5.65 + 0.45 * np.sin(angles)])
    wall = np.column_stack([np.linspace(3.9, 4.9, 11), np.full(11, 3.85)])
    hits = np.vstack([mover, wall])
    xy, target = np.array([4.39, 4.95]), np.array([6.56, 4.90])
    grid = build_local_grid(known, xy, hits, P.map_size_m, P.lidar_range_m, P.inflate_m, P.danger_m,
                            (-5.0, -5.0), (15.0, 15.0))
    assert grid.danger[grid.cell_of(xy)[1], grid.cell_of(xy)[0]]  # it stands in the danger zone
    cloud = cloud_from_points(hits, P.l_O, P.d_O)
    made = PathMaker(P).via_astar(xy, grid, cloud, np.zeros(2), target, np.array([14.0, 14.0]))
    assert made is not None
    wps = made[0]
    gap = np.hypot(wps[:, None, 0] - hits[None, :, 0], wps[:, None, 1] - hits[None, :, 1]).min(axis=1)
    start_gap = gap[0]
    assert np.all(gap >= start_gap - grid.cell_m)  # never further in (a cell of rasterisation)
    assert np.hypot(*(wps[-1] - target)) < 1e-9


def _planner_at_3_mps(doc):
    world = parse_world(doc)
    known = KnownMap.build(world)
    return world, LocalPlanner(known.grid, world.bounds_min, world.bounds_max, world.altitude_m,
                               parse_tree(["local.cruise_mps=3"]).local_params())


def test_a_new_path_setting_off_across_the_vehicles_way_at_speed_waits_until_it_can_be_flown():
    """At 2.5 m/s east, a new route north is not taken at once (a 90 deg turn at 2.5 m/s swings the vehicle ~4 m
    wide at lateral_acc_mps2): the planner keeps the rest of the last path, which slows to its end, and turns onto
    the new route once the vehicle is slow enough to. The vehicle here flies its setpoints exactly."""
    world, lp = _planner_at_3_mps({"name": "t", "bounds": {"min": [-1, -11], "max": [21, 11]}, "altitude": 3,
                                   "start": [0, 0, 3], "goal": [20, 0, 3], "obstacles": []})
    lp.set_global_path(np.array([[x, 0.0] for x in np.arange(0.0, 20.5, 0.5)]))
    t, xy, v = 0.0, np.array([5.0, 0.0]), np.array([2.5, 0.0])
    plan_ = lp.step(_inputs(world, t, xy, v))
    assert plan_.mode == "FOLLOW_GLOBAL" and plan_.setpoint_at(t).velocity[0] > 2.0
    lp.set_global_path(np.array([[5.5, y] for y in np.arange(0.0, 10.5, 0.5)]))  # the route turns north here
    kept = []
    for _ in range(40):
        sp = plan_.setpoint_at(t + 0.1)
        t, xy, v = t + 0.1, sp.position[:2], sp.velocity[:2]
        plan_ = lp.step(_inputs(world, t, xy, v))
        if not plan_.reason.startswith("kept"):
            break
        kept.append(float(np.hypot(*v)))
    assert kept and kept[0] > 2.0  # the first cycles keep flying east, as the vehicle does...
    assert plan_.local_path[-1][1] > 1.0  # ... then the new route north is taken
    speed = float(np.hypot(*v))
    assert speed <= math.sqrt(lp.params.lateral_acc_mps2 * 1.0) + 0.1  # slow enough to turn 90 deg within ~1 m


def test_a_path_into_a_movers_way_is_not_kept_over_its_avoidance():
    """At 2.5 m/s east, a sphere comes head-on along the route. The avoidance's path sets off across the vehicle's
    way, sharper than it can turn at its speed, but the rest of the last path leads into the sphere: it is not
    kept, the avoidance is flown (kept, it braked in front of a head-on sphere: movers seed 7 at 3 m/s)."""
    doc = {"name": "t", "bounds": {"min": [-1, -11], "max": [31, 11]}, "altitude": 3, "start": [0, 0, 3],
           "goal": [30, 0, 3], "obstacles": [
               {"id": "d0", "shape": "sphere", "radius": 0.3, "center": [11.0, 0.0, 3.0], "known": False,
                "motion": {"waypoints": [[11.0, 0.0], [-10.0, 0.0]], "speed": 2.0, "start_s": 0.0}}]}
    world, lp = _planner_at_3_mps(doc)
    lp.set_global_path(np.array([[x, 0.0] for x in np.arange(0.0, 30.5, 0.5)]))
    t, xy, v = 0.0, np.array([4.0, 0.0]), np.array([2.5, 0.0])
    modes = []
    for _ in range(8):
        plan_ = lp.step(_inputs(world, t, xy, v))
        modes.append((plan_.mode, plan_.reason))
        sp = plan_.setpoint_at(t + 0.1)
        t, xy, v = t + 0.1, sp.position[:2], sp.velocity[:2]
    dodging = [reason for mode, reason in modes if mode == "AVOID_DYNAMIC"]
    assert dodging, modes  # the sphere is avoided ...
    assert not any(reason.startswith("kept") for _, reason in modes), modes  # ... not flown into on the old path


def test_the_setpoint_closes_the_vehicles_velocity_error_within_its_limit():
    """local.closing_per_s: the acceleration feed-forward gains closing_per_s x (setpoint velocity - measured
    velocity), at most closing_mps2; without a measured velocity (a stale state) the setpoint is the path's."""
    doc = {"name": "t", "bounds": {"min": [-1, -1], "max": [11, 5]}, "altitude": 3, "start": [0, 2, 3],
           "goal": [10, 2, 3], "obstacles": []}
    world, lp = _planner_on(doc)
    p = lp.step(_inputs(world, 0.0, (0.0, 2.0), v=(1.0, 0.0)))
    path_sp = p.setpoint_at(0.05)
    slow = p.setpoint_at(0.05, np.array([0.8, 0.1, 0.0]))  # 0.2 m/s behind and 0.1 m/s aside of the setpoint
    error = np.asarray(path_sp.velocity[:2]) - [0.8, 0.1]
    assert np.allclose(slow.acceleration[:2], np.asarray(path_sp.acceleration[:2]) + error)  # closing_per_s 1
    assert np.allclose(slow.position, path_sp.position) and np.allclose(slow.velocity, path_sp.velocity)
    fast = p.setpoint_at(0.05, np.array([6.0, 0.0, 0.0]))  # far faster than sent: at most closing_mps2 (3)
    assert np.hypot(*(np.asarray(fast.acceleration[:2]) - path_sp.acceleration[:2])) == pytest.approx(3.0)
    assert fast.acceleration[0] < -2.5  # braking
    from services.planner_local.node import safe_setpoint
    state = {"stamp": 0.05, "position": [0.0, 2.0, 3.0], "velocity": [0.8, 0.1, 0.0]}
    assert safe_setpoint(p, 0.05, world, state)[0]["acceleration"][:2] == pytest.approx(list(slow.acceleration[:2]))
    stale = dict(state, stamp=-0.5)  # no measure of the velocity now: the path's setpoint
    assert safe_setpoint(p, 0.05, world, stale)[0]["acceleration"][:2] == pytest.approx(list(path_sp.acceleration[:2]))
