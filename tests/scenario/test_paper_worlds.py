"""The paper's closed-loop scenarios (docs/algorithm.md §3.5, Fig. 27-32) flown by `agpf sim`, and any valid world."""

import numpy as np
import pytest

from agpf.mission.simulate import run_sim
from services.settings import parse_tree
from shared.world.model import load_world, parse_world


# the paper's system: one global path, no replanning on what the LiDAR observes (the project's default replans
# round the unknown cylinders as they are seen, so that planner_local meets fewer of them: map4's pair, Case 3)
PAPERS = parse_tree(["global.replan_observed=false"])


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name in ("map3", "map4", "dyn1", "dyn2"):
        out[name] = run_sim(load_world(name), "agpf", PAPERS)
    return out


@pytest.mark.parametrize("name", ["map3", "map4"])
def test_with_replanning_the_vehicle_reaches_the_goal_without_collision(name):
    res = run_sim(load_world(name), "agpf").result
    assert res["reached_goal"] and not res["collided"] and res["replans"]
    assert res["min_clearance_m"] > res["collision_threshold_m"]


def _modes(run):
    return [m for _, m in run.mode_changes]


@pytest.mark.parametrize("name", ["map3", "map4", "dyn1", "dyn2"])
def test_agpf_reaches_the_goal_without_collision(runs, name):
    res = runs[name].result
    assert res["reached_goal"] and not res["collided"]
    assert res["min_clearance_m"] > res["collision_threshold_m"]


@pytest.mark.parametrize("name", ["map3", "map4", "dyn1", "dyn2"])
def test_the_vehicle_rejoins_the_global_path_after_each_avoidance(runs, name):
    episodes = runs[name].result["avoidances"]
    assert episodes, "an avoidance was expected"
    for e in episodes:
        assert e["max_offset_m"] > 0.3  # it really left the path...
        assert e["rejoined_at_s"] is not None  # ...and came back within 0.3 m


def test_map3_avoids_unknown_static_obstacles_on_the_path(runs):
    run = runs["map3"]
    assert _modes(run).count("AVOID_STATIC") >= 2  # two unknown cylinders on the global path
    assert "AVOID_DYNAMIC" not in _modes(run)
    assert set(run.result["cases"]) & {1, 2}


def test_map4_has_two_obstacles_close_together_case_3(runs):
    run = runs["map4"]
    assert "AVOID_STATIC" in _modes(run)
    assert 3 in run.result["cases"]


@pytest.mark.parametrize("name", ["dyn1", "dyn2"])
def test_dynamic_obstacle_is_avoided_then_the_vehicle_returns(runs, name):
    modes = _modes(runs[name])
    first = modes.index("AVOID_DYNAMIC")
    assert "FOLLOW_GLOBAL" in modes[first:]
    assert any(m in ("RETURN", "FOLLOW_GLOBAL") for m in modes[first + 1:])
    u = runs[name].u_series
    assert np.nanmax(u[:, 1]) > 0 and np.nanmin(u[:, 1]) < 0  # approaching, then receding (Eq. 18)


@pytest.mark.parametrize("name", ["dyn1", "dyn2"])
def test_apf_baseline_comes_closer_than_the_threshold_as_in_the_paper(name):
    res = run_sim(load_world(name), "apf").result
    assert res["min_dynamic_distance_m"] < res["collision_threshold_m"]
    assert res["collided"]


def test_the_papers_2_hz_planning_rate_works():
    res = run_sim(load_world("dyn1"), "agpf", parse_tree(["local.plan_rate_hz=2"])).result
    assert res["reached_goal"] and not res["collided"]


def test_any_valid_world_file_is_handled(tmp_path):
    """A world with every shape, a known sphere and a looping moving box still flies to its goal."""
    doc = {"name": "mixed", "bounds": {"min": [0, 0], "max": [14, 8]}, "altitude": 2.0, "start": [1, 4, 2],
           "goal": [13, 4, 2], "obstacles": [
               {"id": "k", "shape": "sphere", "center": [5, 6.5, 2], "radius": 1.0, "known": True},
               {"id": "u", "shape": "box", "center": [7, 4, 2], "size": [0.6, 0.6, 4], "yaw_deg": 30,
                "known": False},
               {"id": "m", "shape": "box", "center": [10, 1, 2], "size": [0.5, 0.5, 4], "known": False,
                "motion": {"waypoints": [[10, 1], [10, 7]], "speed": 0.4, "loop": True}}]}
    res = run_sim(parse_world(doc), "agpf").result
    assert res["reached_goal"] and not res["collided"]
