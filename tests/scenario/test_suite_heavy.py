"""The random closed-loop suite (issue 3's acceptance): `make test-heavy`, run by CI."""

import pytest

from agpf.simulate import run_sim
from shared.world.generate import random_scenario_doc
from shared.world.model import parse_world

N = 100


@pytest.mark.slow
def test_agpf_flies_random_scenarios_with_98_percent_success_and_no_collision():
    """AGPF on its defaults: >= 98 % of N seeded random worlds reach the goal, none collides."""
    results = [run_sim(parse_world(random_scenario_doc(seed)), "agpf").result for seed in range(1000, 1000 + N)]
    collided = [r["world"] for r in results if r["collided"]]
    success = sum(r["reached_goal"] and not r["collided"] for r in results) / N
    assert not collided, f"collisions in {collided}"
    assert success >= 0.98, f"success {success:.0%}"
