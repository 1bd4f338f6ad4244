"""Obstacles that reach into the vehicle's body without cutting the scan plane (issue: see the volume): a pipe
just above the flight altitude, a wall just below it. The planar LiDAR cannot see them and `agpf sim` warns
before it flies; a 3-D LiDAR sees them in the flight band and the vehicle goes round."""

import numpy as np
import pytest

from agpf.mission.simulate import run_sim
from services.settings import parse_tree
from shared.planning.grid import rasterize
from shared.world.model import load_world, parse_world
from tests.harness import run_cli


@pytest.mark.parametrize("name, model", [
    ("beam", "vlp16"), ("lowwall", "vlp16"),
    *[pytest.param(*case, marks=pytest.mark.slow)  # the other worlds and sensors: make test-heavy
      for case in [("forest3d", "vlp16"), ("bridge", "vlp16"), ("beam", "mid360"), ("lowwall", "os1-32")]]])
def test_a_3d_lidar_sees_what_reaches_into_the_flight_band_and_the_vehicle_goes_round(name, model):
    # in the plane (global.dims=2): these worlds have a ceiling, and fly the volume by default (test_fly_volume)
    res = run_sim(load_world(name), None, parse_tree([f"lidar.model={model}", "global.dims=2"])).result
    assert res["reached_goal"] and not res["collided"], res["reason"]
    assert res["min_clearance_m"] > res["collision_threshold_m"]


@pytest.mark.parametrize("name, unseen", [("forest3d", ["low1", "low2", "low3"]), ("bridge", ["deck"])])
def test_the_planar_lidar_misses_what_hangs_or_spans_into_the_band(name, unseen):
    world = load_world(name)
    assert world.off_plane() == unseen
    assert run_sim(world, None, parse_tree([])).result["collided"]


def test_the_planar_lidar_is_blind_to_it_and_agpf_sim_says_so_before_it_flies():
    code, result, err = run_cli("sim", "--world", "beam", "--set", "global.dims=2")  # in the plane, into the pipe
    assert "the planar LiDAR cannot see pipe of beam" in err
    assert result["unseen_by_lidar"] == ["pipe"]
    assert result["collided"] and code != 0  # what the warning is about: the outcome's 3-D check finds it
    code, result, err = run_cli("sim", "--world", "beam", "--set", "lidar.model=vlp16", "--set", "global.dims=2")
    assert code == 0 and "cannot see" not in err and "unseen_by_lidar" not in result


def test_a_known_beam_above_the_altitude_is_in_the_known_map():
    doc = {"name": "k", "bounds": {"min": [0, 0], "max": [6, 6]}, "altitude": 2.0, "start": [1, 3, 2],
           "goal": [5, 3, 2], "obstacles": [
               {"id": "beam", "shape": "box", "center": [3, 3, 2.2], "size": [0.2, 4, 0.1], "known": True},
               {"id": "high", "shape": "box", "center": [4, 3, 3.0], "size": [0.2, 4, 0.1], "known": True},
               {"id": "ball", "shape": "sphere", "center": [2, 1, 1.3], "radius": 0.5, "known": True}]}
    world = parse_world(doc)
    grid = rasterize(world.known_static, world.bounds_min, world.bounds_max, world.altitude_m, inflate_m=0.0)

    def occupied(x, y):
        return bool(grid.occupied[int(y / grid.cell_m), int(x / grid.cell_m)])

    assert occupied(3.0, 3.0)  # 0.15 m above the altitude: in the band
    assert not occupied(4.0, 3.0)  # 0.95 m above: flown under
    # the sphere's top is 0.2 m below the altitude: its widest section within the band has a 0.43 m radius
    assert occupied(2.0, 1.0) and occupied(2.0, 1.3) and not occupied(2.0, 1.55)
    assert np.any(grid.occupied)


def test_the_3d_suite_has_every_kind_off_the_plane_and_a_way_past():
    from shared.planning.planners import plan
    from shared.world import generate as g

    kinds = set()
    for seed in range(12):
        doc = g.volume_scenario_doc(seed)
        world = parse_world(doc)
        placed = [o for o in doc["obstacles"] if o["id"].startswith("v") and o["id"].count("-") == 1]
        kinds |= {o["id"].split("-")[1] for o in placed}
        assert placed and set(world.off_plane()) >= {o["id"] for o in placed if o["id"].split("-")[1] != "canopy"}
        statics = [o for o in doc["obstacles"] if "motion" not in o]
        assert plan("agpf", g._all_known(doc, statics)).success  # the true map (band footprints) has a way past
        assert doc == g.volume_scenario_doc(seed)  # deterministic
    assert kinds == set(g.VOLUME_KINDS)  # every kind, drops and movers among them


@pytest.mark.slow  # two flights of a suite world (10 s): make test-heavy; the built-in worlds' cases stay in make test
def test_a_3d_suite_world_flies_without_collision_with_a_3d_lidar_and_not_with_the_planar_one():
    from shared.world import generate as g

    world = parse_world(g.volume_scenario_doc(1))  # a beam and a low wall across the route
    res = run_sim(world, None, parse_tree(["lidar.model=vlp16"])).result
    assert res["reached_goal"] and not res["collided"], res["reason"]
    assert run_sim(world, None, parse_tree([])).result["collided"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["map3", "map4", "dyn1", "dyn2"])
def test_the_papers_worlds_fly_the_same_with_a_3d_lidar(name):
    planar = run_sim(load_world(name), None, parse_tree([])).result
    res = run_sim(load_world(name), None, parse_tree(["lidar.model=vlp16"])).result
    assert res["reached_goal"] and not res["collided"] and planar["reached_goal"] and not planar["collided"]
    assert abs(res["path_length_m"] - planar["path_length_m"]) <= 0.1 * planar["path_length_m"]


@pytest.mark.slow
def test_the_plot_adds_a_side_view_where_something_crosses_the_band_off_the_plane(tmp_path):
    import struct

    from agpf.report.plotting import plot_sim

    def png_size(path):
        with open(path, "rb") as f:
            return struct.unpack(">II", f.read(24)[16:24])  # IHDR: width, height

    for name in ("beam", "map3"):
        world = load_world(name)
        plot_sim(world, run_sim(world, None, parse_tree(["lidar.model=vlp16"])), tmp_path / f"{name}.png")
    (w_beam, h_beam), (w_map3, h_map3) = png_size(tmp_path / "beam.png"), png_size(tmp_path / "map3.png")
    assert w_beam == w_map3 and h_beam > 1.25 * h_map3  # the side view's row below the map


def test_a_sphere_that_comes_down_onto_the_route_is_seen_in_the_band_and_avoided():
    world = load_world("descend")
    (d1,) = world.obstacles
    assert d1.center_at(0.0)[2] == pytest.approx(4.5) and d1.center_at(60.0)[2] == pytest.approx(2.5)
    assert world.off_plane() == ["d1"]
    res = run_sim(world, None, parse_tree(["lidar.model=vlp16"])).result
    assert res["reached_goal"] and not res["collided"], res["reason"]
    assert run_sim(world, None, parse_tree([])).result["collided"]  # the planar LiDAR never sees it


def test_a_3d_lidars_flight_builds_a_voxel_map_and_replays_identically(tmp_path):
    from agpf.mission.replay import load_recording, replay_service
    from runtime.mcap_io import Recording

    world = load_world("beam")
    path = tmp_path / "beam.mcap"
    rec = Recording(path, foxglove=True, world=world.document)
    try:
        run_sim(world, None, parse_tree(["lidar.model=vlp16"]), record=rec)
    finally:
        rec.finish()
    messages = load_recording(path)
    voxels = [r.msg for r in messages if r.key == "agpf/uav0/world/voxels"]
    full = [v for v in voxels if v["full"]]
    assert len(full) >= 5 and len(voxels) > len(full)
    last = full[-1]
    centres = np.asarray(last["origin"]) + (np.asarray(last["added"], dtype=float) + 0.5) * last["cell_m"]
    on_pipe = (np.abs(centres[:, 0] - 7.0) < 0.3) & (centres[:, 2] > world.altitude_m + 0.05)
    assert on_pipe.sum() >= 3  # the pipe above the scan plane is in the map
    from runtime.mcap_io import read_messages

    assert {"foxglove/uav0/voxels", "foxglove/uav0/cloud"} <= {topic for topic, *_ in read_messages(path)}
    summary = replay_service(messages, "planner_local").summary()
    assert summary["identical"] and summary["outputs_compared"] > 300
    # beam has a ceiling: a 3-D flight, replanned on the voxel map, whose route replays as well
    summary = replay_service(messages, "planner_global").summary()
    assert summary["identical"] and summary["by_key"]["plan/global"]["compared"] > 5


def test_a_sphere_coming_down_across_the_route_is_tracked_before_it_reaches_the_band(monkeypatch):
    """Seen in the band only for its last metre, it is a threat from the tracks beside the band (the approach
    perception); without them the vehicle is hit."""
    import json

    import services.planner_local.node as node
    from tests.harness import ROOT

    world = parse_world(json.loads((ROOT / "tests" / "data" / "drop79.json").read_text()))
    res = run_sim(world, None, parse_tree(["lidar.model=vlp16"])).result
    assert res["reached_goal"] and not res["collided"], res["reason"]
    monkeypatch.setattr(node.LocalNode, "_approach_tracks", lambda self: ())
    assert run_sim(world, None, parse_tree(["lidar.model=vlp16"])).result["collided"]


ABOVE = {"name": "above", "bounds": {"min": [0, 0], "max": [20, 8]}, "altitude": 3.0, "start": [2, 4, 3],
         "goal": [18, 4, 3], "obstacles": [  # a sphere crossing the route 0.6 m above the flight band
             {"id": "bird", "shape": "sphere", "radius": 0.4, "center": [10, 7.5, 4.45], "known": False,
              "motion": {"waypoints": [[10, 7.5], [10, 0.5]], "speed": 1.0, "start_s": 5.0, "loop": False}}]}


def test_a_mover_tracked_clear_above_the_band_is_flown_under(monkeypatch):
    """The movers off the band are tracked in 3-D (their points' heights, the gap's closing rate): one that
    stays clear of the band over the dynamic horizon is no threat (a Mid-360 sees it up to 52 deg)."""
    import services.planner_local.heights as heights

    res = run_sim(parse_world(ABOVE), None, parse_tree(["lidar.model=mid360"])).result
    assert res["reached_goal"] and not res["collided"] and res["min_clearance_m"] > 0.9
    # 16 m start to goal, flown straight on (a new track is a threat for its first 0.3 s: a brief swerve at most)
    assert res["path_length_m"] < 16.3
    monkeypatch.setattr(heights.TrackHeights, "clear_of_band", lambda self, track_id, horizon_s: False)
    res = run_sim(parse_world(ABOVE), None, parse_tree(["lidar.model=mid360"])).result
    assert res["path_length_m"] > 17.0  # every mover off the band a threat: it evades what passes overhead


def test_an_obstacle_thinner_than_the_envelope_counts_on_is_warned_of(caplog):
    from agpf.cli.common import warn_unseen

    world = load_world("beam")  # its pipe is 0.15 m thick
    assert world.thinner_than(0.1) == [] and world.thinner_than(0.2) == ["pipe"]
    with caplog.at_level("WARNING"):
        assert warn_unseen(world, parse_tree(["lidar.model=vlp16", "lidar.min_obstacle_m=0.2"])) == []
    assert "pipe of beam is thinner than the 0.2 m" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING"):
        warn_unseen(world, parse_tree(["lidar.model=vlp16"]))
    assert "thinner" not in caplog.text
