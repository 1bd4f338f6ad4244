"""The one settings tree: the same names everywhere, and nothing that does nothing silently."""

import os
import subprocess
import sys

import pytest
import yaml

from services.settings import COMPONENTS, parse_tree, tree_rows
from shared.errors import ParameterError
from tests.harness import ROOT, run_cli


def test_every_component_builds_its_defaults_and_every_row_has_an_owner_and_a_doc():
    tree = parse_tree([])
    for name in COMPONENTS:
        assert tree.get(name) is not None
    rows = tree_rows()
    assert {r["name"].split(".")[0] for r in rows} == set(COMPONENTS)
    assert all(r["owner"] and r["doc"] for r in rows), [r["name"] for r in rows if not r["doc"]]
    assert next(r for r in rows if r["name"] == "local.K_O")["default"] == 1.0  # Table 4


@pytest.mark.parametrize("item, field, words", [
    ("K_O=3", "K_O", "local.K_O or global.K_O"),  # a bare name: which components have it
    ("planner_local.K_O=3", "planner_local.K_O", "unknown component"),
    ("local.K_Q=3", "local.K_Q", "unknown setting"),
    ("local.K_O=big", "local.K_O", "expected a float"),
    ("lidar.range_m=-1", "lidar.range_m", "> 0"),
    ("lidar.range_m=6", "local.map_size_m", "lidar.range_m=6"),  # R_L follows the LiDAR: the map must hold it
    ("noise=loud", "noise", "ideal"),
    ("local.K_O", "--set", "expected"),
])
def test_a_bad_setting_is_named(item, field, words):
    from services.planner_local.node import LocalNode
    from shared.world.model import load_world

    with pytest.raises(ParameterError) as e:
        LocalNode(load_world("map3"), parse_tree([item]).read_by("planner_local"))
    assert e.value.field == field and words in str(e.value)


def test_one_name_reaches_every_service_that_reads_it():
    tree = parse_tree(["lidar.range_m=4", "local.K_V=0.4", "sim.seed=3", "noise=realistic", "global.K_A=15"])
    assert tree.read_by("planner_local") == ["lidar.range_m=4", "local.K_V=0.4"]
    assert "lidar.range_m=4" in tree.read_by("sensor_sim") and "sim.seed=3" in tree.read_by("sensor_sim")
    assert tree.read_by("planner_global") == ["lidar.range_m=4", "global.K_A=15"]  # R_L: the speed flown
    assert tree.get("lidar").seed == 3 and tree.get("state").seed == 3  # sim.seed seeds every noise
    assert tree.get("lidar").noise_std_m == 0.03  # the profile's value
    assert parse_tree(["lidar.seed=9", "sim.seed=3"]).get("lidar").seed == 9  # its own seed wins


def test_the_planner_flies_the_lidar_range_and_the_rate_given_and_the_envelope_follows():
    from agpf.bench.core import _open_speed
    from services.planner_local.node import LocalNode
    from shared.world.model import load_world

    tree = parse_tree(["lidar.range_m=4", "local.plan_rate_hz=5"])
    P = tree.local_params()
    assert P.lidar_range_m == 4 and P.plan_period_s == 0.2
    assert LocalNode(load_world("map3"), tree.read_by("planner_local")).params == P  # the node's are the same
    assert _open_speed(tree) < _open_speed(parse_tree([]))  # a shorter range: a lower safe speed (agpf bench speed)


def test_a_setting_nothing_reads_is_refused():
    tree = parse_tree(["sim.time_limit_s=3", "sim.seed=1"])
    with pytest.raises(ParameterError, match="sim.time_limit_s.*agpf up"):
        tree.require_read(("planner_global", "planner_local", "sensor_sim", "vehicle_sim"), "agpf up")
    parse_tree(["sim.seed=1"]).require_read(("sensor_sim",), "agpf up")  # seeds the sensors: read


def test_a_settings_file_carries_the_same_tree_and_set_wins(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('noise = "realistic"\n[local]\nK_V = 0.4\ncruise_mps = 2\n[fleet]\nshare_states = false\n')
    tree = parse_tree(["local.K_V=0.3"], str(f))
    local, _ = tree.get("local")
    assert local.K_V == 0.3 and local.cruise_mps == 2 and tree.get("fleet").share_states is False
    assert tree.get("state").position_std_m == 0.05
    f.write_text("[local]\nK_Q = 1\n")
    with pytest.raises(ParameterError, match="local.K_Q"):
        parse_tree([], str(f))
    f.write_text("[local\n")
    with pytest.raises(ParameterError, match="not TOML"):
        parse_tree([], str(f))


@pytest.mark.parametrize("command", [["up", "--scenario", "map3"], ["sim", "--world", "map3"],
                                     ["replay", "tests/data/golden_map3.mcap", "--check"],
                                     ["plan", "--world", "map1", "--algo", "agpf"],
                                     ["bench", "scenarios", "--n", "1"]])
def test_every_command_refuses_a_bare_name_before_it_starts(command):
    code, result, err = run_cli(*command, "--set", "K_O=3")
    assert code == 2 and result["field"] == "K_O" and "Traceback" not in err


def test_agpf_up_refuses_what_only_agpf_sim_reads():
    code, result, _ = run_cli("up", "--scenario", "map3", "--set", "sim.time_limit_s=3")
    assert code == 2 and result["field"] == "sim.time_limit_s"


def test_agpf_settings_prints_the_tree_and_its_markdown():
    code, result, _ = run_cli("settings")
    assert code == 0 and {r["name"] for r in result["settings"]} == {r["name"] for r in tree_rows()}
    out = subprocess.run([sys.executable, "-m", "agpf", "settings", "--markdown"], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout
    assert all(f"## `{c}`" in out for c in COMPONENTS)
    assert "| `lidar.range_m` | `5.0` | m | planner_local, planner_global |" in out
    generated = ROOT / "docs" / "settings.md"
    assert generated.read_text() == out, "docs/settings.md is stale: agpf settings --markdown > docs/settings.md"


def test_a_service_refuses_a_setting_it_does_not_read_and_takes_its_own_from_the_environment():
    env = {**os.environ, "AGPF_SET": "local.K_V=0.4 lidar.range_m=4"}
    p = subprocess.run([sys.executable, "-m", "services.sensor_sim", "--world", "map3", "--connect",
                        "tcp/127.0.0.1:1", "--set", "local.K_V=0.4"], capture_output=True, text=True, cwd=ROOT,
                       env=env, timeout=60)
    assert p.returncode == 2 and "local.K_V" in p.stderr and "planner_local" in p.stderr
    env["AGPF_SET"] = "lidar.range_m=-4"
    p = subprocess.run([sys.executable, "-m", "services.sensor_sim", "--world", "map3", "--connect",
                        "tcp/127.0.0.1:1"], capture_output=True, text=True, cwd=ROOT, env=env, timeout=60)
    assert p.returncode == 2 and "lidar.range_m" in p.stderr


def test_compose_hands_every_service_the_deployment_settings():
    compose = yaml.safe_load((ROOT / "compose.yaml").read_text())
    for name, spec in compose["services"].items():
        if name != "zenohd":
            assert "AGPF_SET" in spec["environment"], name


def test_the_cli_reference_in_docs_is_the_one_the_parsers_make():
    out = subprocess.run([sys.executable, "-m", "agpf", "settings", "--cli-markdown"], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout
    assert "## `agpf up`" in out and "`--set`" in out
    assert (ROOT / "docs" / "cli.md").read_text() == out, "docs/cli.md is stale: agpf settings --cli-markdown > docs/cli.md"
