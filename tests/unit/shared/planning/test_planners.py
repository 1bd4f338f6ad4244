"""The paper's global results (Table 2, Fig. 21-22) and the planners' contract."""

import numpy as np
import pytest

from shared.errors import InsideObstacle, OutsideMap, ParameterError
from shared.world.geometry import Clearance
from shared.planning.metrics import path_metrics
from shared.planning.params import PlannerParams
from shared.planning.planners import ALGOS, KnownMap, path_length, plan, step_budget
from shared.planning.rollout import AGPF, reference_rollout, rollout
from shared.world.model import parse_world

# the paper's outcomes with Table 1's coefficients: which planner reaches the goal on which map
EXPECTED = {
    ("map1", "astar"): "reached", ("map1", "apf"): "local_minimum", ("map1", "ju"): "reached",
    ("map1", "agpf"): "reached",
    ("map2", "astar"): "reached", ("map2", "apf"): "local_minimum", ("map2", "ju"): "local_minimum",
    ("map2", "agpf"): "reached",
}


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_paper_outcomes(known_maps, case):
    """A* succeeds on both maps, APF fails on both, Ju fails on map2 only, AGPF succeeds on both."""
    name, algo = case
    result = plan(algo, known_maps[name])
    assert result.reason == EXPECTED[case]
    assert result.success == (EXPECTED[case] == "reached")
    assert np.allclose(result.path[0], known_maps[name].world.start[:2])
    if result.success:
        assert np.allclose(result.path[-1], known_maps[name].world.goal[:2])


@pytest.mark.parametrize("name", ["map1", "map2"])
def test_agpf_shorter_and_smoother_than_astar(known_maps, name):
    """AGPF's path is shorter than A*'s (paper: -3.9 %, -2.9 %) with a lower jerk p95, and collision-free."""
    known = known_maps[name]
    clearance = Clearance(known.world.known_static)
    astar = path_metrics(plan("astar", known).path, clearance, known.world.altitude_m)
    agpf = path_metrics(plan("agpf", known).path, clearance, known.world.altitude_m)
    assert agpf.length_m < astar.length_m * 0.985
    assert agpf.jerk_p95 < 0.5 * astar.jerk_p95
    assert agpf.min_clearance_m > 0.3  # more than the vehicle's radius from every obstacle surface


def test_optimised_rollout_matches_the_straightforward_one(known_maps):
    """The column-field rollout follows the every-point NumPy reference to 1e-9 m on map2."""
    known = known_maps["map2"]
    params = PlannerParams()
    agpf = plan("agpf", known)
    wps = agpf.astar_path
    w, g = known.world, known.grid
    steps = step_budget(params, path_length(wps))
    ours, reason = rollout(AGPF, w.start[:2], w.goal[:2], wps, known.cloud, g.occupied, g.origin, g.cell_m,
                           params, steps)
    ref, ref_reason = reference_rollout(AGPF, w.start[:2], w.goal[:2], wps, known.cloud.points3d(), g.occupied,
                                        g.origin, g.cell_m, params, steps)
    assert reason == ref_reason == "reached"
    assert ours.shape == ref.shape
    assert np.abs(ours - ref).max() < 1e-9


def _world(obstacles, **kw):
    doc = {"name": "t", "bounds": {"min": [0, 0], "max": [10, 10]}, "altitude": 3.0, "start": [1, 1, 3],
           "goal": [9, 9, 3], "obstacles": obstacles}
    doc.update(kw)
    return parse_world(doc)


def test_bad_queries_raise_typed_errors():
    """A start inside an obstacle or a goal outside the map is an input error, for every planner."""
    world = _world([{"id": "b", "shape": "box", "center": [5, 5, 3], "size": [2, 2, 6]}])
    for algo in ALGOS:
        with pytest.raises(InsideObstacle, match="start"):
            plan(algo, world, start=[5, 5])
        with pytest.raises(OutsideMap, match="goal"):
            plan(algo, world, goal=[12, 5])


def test_walled_off_goal_is_no_path():
    """A goal enclosed by a wall: A*-based planners report no_path and return the start only."""
    wall = [{"id": f"w{i}", "shape": "box", "center": c, "size": s} for i, (c, s) in enumerate([
        ([8, 6.5, 3], [4, 0.4, 6]), ([6.5, 8, 3], [0.4, 4, 6])])]
    world = _world(wall)
    for algo in ("astar", "ju", "agpf"):
        result = plan(algo, world)
        assert (result.success, result.reason) == (False, "no_path")
        assert len(result.path) == 1


def test_start_inside_protective_zone_still_plans():
    """A start within inflate_m of an obstacle (but not in it) can still leave and reach the goal."""
    world = _world([{"id": "b", "shape": "box", "center": [3, 1, 3], "size": [2, 2, 6]}], start=[1.75, 1, 3])
    for algo in ("astar", "agpf"):
        assert plan(algo, world).success


def test_coefficients_are_settable_and_validated(known_maps):
    """--set changes a coefficient by name; unknown names and bad values are rejected by name."""
    params = PlannerParams().with_settings(["K_A=5", "d_A=2.5", "stall_window=50"])
    assert (params.K_A, params.d_A, params.stall_window) == (5.0, 2.5, 50)
    with pytest.raises(ParameterError, match="K_X: unknown parameter"):
        PlannerParams().with_settings(["K_X=1"])
    with pytest.raises(ParameterError, match="delta_m: must be > 0"):
        PlannerParams().with_settings(["delta_m=0"])
    with pytest.raises(ParameterError, match="K_O: expected a float"):
        PlannerParams().with_settings(["K_O=big"])
    # a changed coefficient changes the plan: without the waypoint attraction AGPF cannot move
    result = plan("agpf", known_maps["map1"], params=PlannerParams().with_settings(["K_A=0"]))
    assert not result.success


def test_agpf_handles_a_generated_world():
    """On a generated 30 m world with 40 obstacles AGPF reaches the goal without touching an obstacle."""
    from shared.world.generate import random_world

    world = random_world(11, size_m=30.0, n_obstacles=40)
    known = KnownMap.build(world)
    result = plan("agpf", known)
    assert result.success, result.reason
    assert Clearance(world.known_static).path(result.path, world.altitude_m) > 0.3


@pytest.mark.parametrize("name", ["map1", "map2"])
def test_d_A_sweep_without_repulsion(known_maps, name):
    """Fig. 23: with K_O = 0 a small d_A follows the A* path, a larger one departs further and is smoother."""
    import dataclasses

    from scipy.spatial import cKDTree

    from shared.world.geometry import resample_polyline

    known = known_maps[name]
    tree = cKDTree(resample_polyline(plan("astar", known).path, 0.01))
    deviation, p95 = [], []
    for d_A in (0.2, 1.0, 3.0):
        result = plan("agpf", known, params=dataclasses.replace(PlannerParams(), K_O=0.0, d_A=d_A))
        assert result.success
        deviation.append(tree.query(result.path)[0].max())
        p95.append(path_metrics(result.path).jerk_p95)
    assert deviation[0] < 0.05
    assert deviation[0] < deviation[1] < deviation[2]
    assert p95[0] > p95[1] > p95[2]


def test_collision_and_max_steps_are_reported():
    """An APF whose attraction overwhelms the repulsion drives into a thin wall (collision); a tiny step
    budget ends in max_steps; both return the partial path from the start."""
    world = _world([{"id": "w", "shape": "box", "center": [5, 5, 3], "size": [0.3, 6, 6], "yaw_deg": 45}])
    crash = plan("apf", world, params=PlannerParams(K_G=1000.0))
    assert (crash.success, crash.reason) == (False, "collision")
    assert np.allclose(crash.path[0], [1, 1]) and 3.0 < crash.path[-1][0] < 6.0
    short = plan("agpf", world, params=PlannerParams(max_steps_factor=0.1))
    assert (short.success, short.reason) == (False, "max_steps")
