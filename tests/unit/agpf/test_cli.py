"""The command line as users and tools call it (docs/design.md §2)."""

import json

import pytest

from tests.harness import run_cli

PLAN_KEYS = {"algo", "success", "reason", "length_m", "plan_time_s", "n_waypoints", "metrics"}
METRIC_KEYS = {"jerk_p50", "jerk_p95", "jerk_max", "max_heading_change_deg_per_m", "min_clearance_m"}


def test_plan_success_writes_result_waypoints_and_plot(tmp_path):
    """A successful plan exits 0 with the result JSON; --out adds waypoints; --plot writes a PNG."""
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    code, result, _ = run_cli("plan", "--world", "map2", "--algo", "agpf", "--out", out, "--plot", png)
    assert code == 0
    assert PLAN_KEYS <= set(result) and set(result["metrics"]) == METRIC_KEYS
    assert result["success"] and result["reason"] == "reached" and result["algo"] == "agpf"
    saved = json.loads(out.read_text())
    assert saved["waypoints"][0] == [0.0, 0.0] and saved["waypoints"][-1] == [10.0, 10.0]
    assert len(saved["waypoints"]) == result["n_waypoints"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_failure_exits_1():
    """A plan that runs but fails (APF's local minimum on map1) exits 1 and says why."""
    code, result, _ = run_cli("plan", "--world", "map1", "--algo", "apf")
    assert code == 1
    assert result["success"] is False and result["reason"] == "local_minimum"


@pytest.mark.parametrize("args, field", [
    (["--world", "nowhere.json", "--algo", "agpf"], "--world"),
    (["--world", "map1", "--algo", "agpf", "--set", "K_Q=1"], "K_Q"),
    (["--world", "map1", "--algo", "agpf", "--start", "5.4,4.6"], "start"),
    (["--world", "map1", "--algo", "agpf", "--goal", "40,4"], "goal"),
    (["--world", "map1", "--algo", "agpf", "--goal", "a,b"], "--goal"),
    (["--world", "map1", "--algo", "dstar"], "usage"),
])
def test_bad_input_exits_2_with_one_line(args, field):
    """Bad input exits 2 with a one-line error naming the field, and no traceback."""
    code, result, err = run_cli("plan", *args)
    assert code == 2
    assert result["field"] == field
    assert "Traceback" not in err
    assert len([line for line in err.splitlines() if line.startswith("agpf: error:")]) == 1


def test_malformed_world_file(tmp_path):
    """A world file with a bad field is rejected naming it."""
    bad = tmp_path / "w.json"
    bad.write_text(json.dumps({"name": "w", "bounds": {"min": [0, 0], "max": [5, 5]}, "altitude": 2,
                               "start": [0, 0, 2], "goal": [4, 4, 2],
                               "obstacles": [{"id": "x", "shape": "box", "center": [2, 2, 1], "size": [1, -1, 2]}]}))
    code, result, err = run_cli("plan", "--world", bad, "--algo", "astar")
    assert code == 2 and result["field"] == "world.obstacles[0].size[1]"
    assert "Traceback" not in err


def test_scenarios_lists_builtin_worlds():
    code, result, _ = run_cli("scenarios")
    assert code == 0
    assert {"map1", "map2"} <= {s["name"] for s in result["scenarios"]}


def test_report_reproduces_the_paper(tmp_path):
    """`agpf report` writes Fig. 21-23 and Table 2 and finds the paper's outcomes reproduced."""
    code, result, _ = run_cli("report", "--out", tmp_path, "--runs", "1")
    assert code == 0 and result["paper_outcomes_reproduced"]
    for name in ("fig21_paths.png", "fig22_jerk.png", "fig23_dA_sweep.png", "table2.md", "table2.json"):
        assert (tmp_path / name).stat().st_size > 0
    rows = json.loads((tmp_path / "table2.json").read_text())
    assert len(rows) == 8 and all(r["success"] == r["paper_success"] for r in rows)
    assert "| map2 | AGPF | reached |" in (tmp_path / "table2.md").read_text()


SIM_KEYS = {"reached_goal", "collided", "min_clearance_m", "min_dynamic_distance_m", "sim_time_s", "path_length_m",
            "wall_s", "planner_cycle_ms", "modes"}


def test_sim_writes_the_design_result_trajectory_and_plot(tmp_path):
    """`agpf sim` prints docs/design.md's result keys; --out adds the flown trajectory and mode changes."""
    out, png = tmp_path / "run.json", tmp_path / "run.png"
    code, result, err = run_cli("sim", "--world", "map3", "--out", out, "--plot", png)
    assert code == 0, err
    assert SIM_KEYS <= set(result)
    assert result["reached_goal"] and not result["collided"]
    assert set(result["planner_cycle_ms"]) == {"p50", "p99", "max"}
    full = json.loads(out.read_text())
    assert len(full["trajectory"][0]) == 4 and full["mode_changes"][0][1] == "FOLLOW_GLOBAL"
    assert png.stat().st_size > 20_000


def test_sim_failure_exits_1_and_bad_setting_exits_2():
    code, result, _ = run_cli("sim", "--world", "dyn1", "--planner", "apf")
    assert code == 1 and result["collided"]
    code, result, err = run_cli("sim", "--world", "map3", "--set", "local.plan_rate_hz=-2")
    assert code == 2 and result["field"] == "local.plan_rate_hz" and "Traceback" not in err


@pytest.mark.slow  # make test-heavy: make test came to 291 s on a fresh clone
@pytest.mark.serial  # a subprocess that runs its own pool of flights
def test_bench_scenarios_runs_agpf_and_apf_side_by_side():
    """A suite prints both planners' figures; AGPF flies the sampled blocked worlds (their known route closed)
    round the closures, without collision."""
    code, result, err = run_cli("bench", "scenarios", "--kind", "blocked", "--n", "1", "--seed", "0")
    assert code == 0, err
    assert result["suite"] == "blocked"
    for planner in ("agpf", "apf"):
        assert {"success_rate", "collisions", "min_clearance_m", "flown_over_global_length",
                "flown_over_hindsight_route", "replans", "planner_cycle_ms"} <= set(result[planner])
    assert result["agpf"]["collisions"] == 0 and result["agpf"]["success_rate"] == 1.0
    assert result["agpf"]["replans"]["p50"] >= 1
    assert "success (goal, no collision)" in err and "hindsight" in err


def test_sim_flies_a_min_agl_the_body_cannot_keep_at_the_least_it_can_and_says_so(tmp_path):
    """... and a start on the terrain boots there (it booted at z 0, inside the terrain: a collision at take-off)."""
    world = {"name": "lowagl", "bounds": {"min": [0, 0], "max": [8, 4]}, "altitude": 2.0, "min_agl": 0.2,
             "start": [1, 2, 2], "goal": [7, 2, 0], "obstacles": [],
             "terrain": {"origin": [0, 0], "cell_m": 1.0, "heights": [[0.5] * 8] * 4}}
    path = tmp_path / "lowagl.json"
    path.write_text(json.dumps(world))
    code, result, err = run_cli("sim", "--world", path)
    assert "world.min_agl 0.2 m is flown at 0.45 m" in err
    assert result["world_limited"] == ["world.min_agl 0.2 m is flown at 0.45 m: lower, the 0.3 m body comes "
                                       "within 0.15 m of the ground"]
    assert code == 0 and result["reached_goal"] and not result["collided"]
