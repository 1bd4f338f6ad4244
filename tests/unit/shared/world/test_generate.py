"""Seeded random worlds (shared/world/generate.py)."""

def test_scenario_generator_is_seeded_and_keeps_a_way_round():
    from shared.world.generate import _surface_gap, random_scenario_doc
    a, b = random_scenario_doc(3), random_scenario_doc(3)
    assert a == b
    obstacles = a["obstacles"]
    assert any(not o["known"] for o in obstacles)
    static = [o for o in obstacles if "motion" not in o]
    for i, o in enumerate(static):
        for q in static[i + 1:]:
            assert _surface_gap(o, q) >= 1.6 - 1e-9
    assert any("motion" in o for o in random_scenario_doc(1, moving=True)["obstacles"])
