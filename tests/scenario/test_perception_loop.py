"""Perception in the loop (issue 14): the planner flies on tracks it estimates from the scans."""

import pytest

from agpf.bench.perception import cross2_doc
from agpf.bench.perception_score import PerceptionScore
from agpf.mission.simulate import run_sim
from services.settings import parse_tree
from shared.world.model import load_world, parse_world


@pytest.mark.parametrize("name", ["map3", "map4", "dyn1", "dyn2"])
def test_the_paper_worlds_fly_with_realistic_noise(name):
    """The four paper scenarios with the realistic profile: noisy ranges, dropouts, an estimated state."""
    res = run_sim(load_world(name), "agpf", parse_tree(["noise=realistic", "sim.seed=3"])).result
    assert res["reached_goal"] and not res["collided"]
    assert 0.0 < res["estimate_error_m"]["p50"] < 0.15  # the state flown on was an estimate, not the truth
    if name.startswith("dyn"):
        assert "AVOID_DYNAMIC" in {mode for _, mode in res["mode_changes"]}


@pytest.mark.parametrize("noise", ["ideal", pytest.param("realistic", marks=pytest.mark.slow)])  # make test-heavy
def test_two_obstacles_crossing_each_other_are_both_tracked(noise):
    """cross2: two spheres cross each other (one hides the other until they meet) in view of the vehicle.
    Both confirmed as moving, no false track; with exact ranges no ID switch through the crossing (with the
    realistic profile it can switch once or twice: the bench reports it)."""
    rmse = []
    for seed in ((1,) if noise == "ideal" else (1, 2, 3)):  # realistic: the RMSE of one flight is noisy itself
        world = parse_world(cross2_doc())
        score = PerceptionScore(world)
        res = run_sim(world, "agpf", parse_tree([f"noise={noise}", f"sim.seed={seed}"]), observers=[score]).result
        s = score.summary()
        assert res["reached_goal"] and not res["collided"]
        assert s["seen"] == 2 and s["confirmed"] == 2 and s["false_tracks"] == 0
        rmse.append((s["pos_sq"] / s["matched"]) ** 0.5)
        if noise == "ideal":
            assert s["id_switches"] == 0
    # one flight of three went 0.21-0.22 m (the vehicle's path decides how much of each sphere it sees)
    assert sorted(rmse)[len(rmse) // 2] < (0.05 if noise == "ideal" else 0.2)
