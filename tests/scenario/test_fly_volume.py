"""3-D flight (issue: fly the volume): the vehicle climbs onto a roof, over a low wall and under a deck, where
the plane's flight went round them or could not get there."""

import json
from pathlib import Path

import numpy as np
import pytest

from agpf.mission.simulate import run_sim
from services.settings import parse_tree
from shared.world.model import VEHICLE_RADIUS_M, load_world
from tests.harness import run_cli


def _fly(name, *settings):
    world = load_world(name)
    run = run_sim(world, None, parse_tree(list(settings)))
    res = run.result
    assert res["reached_goal"] and not res["collided"], res.get("reason")
    assert res["min_clearance_m"] > res["collision_threshold_m"]
    assert res["handler_errors"] == 0  # no node raised on the way (the bus logs and goes on)
    return world, run


def _heights_near(traj, x, half_m=0.4):
    """The trajectory's heights where it passes x (m)."""
    near = np.abs(traj[:, 1] - x) < half_m
    assert near.any()
    return traj[near, 3]


def test_agpf_sim_lands_on_the_roof():
    code, res, _ = run_cli("sim", "--world", "rooftop")
    world = load_world("rooftop")
    roof = next(o for o in world.obstacles if o.id == "building").z_range[1]
    assert code == 0 and res["reached_goal"] and not res["collided"]
    assert res["landed_at"][2] == pytest.approx(roof, abs=0.05)  # on the roof, 6 m up, not on the ground
    assert np.hypot(*np.subtract(res["landed_at"][:2], world.goal[:2])) < 0.5


def test_over_the_low_wall_not_round_its_end():
    world, run = _fly("lowwall", "lidar.model=vlp16")
    wall = next(o for o in world.obstacles if o.id == "wall")
    z = _heights_near(run.trajectory, wall.center[0])
    assert z.min() > wall.z_range[1] + VEHICLE_RADIUS_M  # above its top with the body
    assert np.abs(run.trajectory[:, 2] - world.start[1]).max() < 1.0  # straight on: its ends are 3.5 m away


@pytest.mark.slow
def test_under_the_bridge_deck_between_its_piers():
    world, run = _fly("bridge", "lidar.model=vlp16")
    deck = next(o for o in world.obstacles if o.id == "deck")
    z = _heights_near(run.trajectory, deck.center[0])
    assert z.max() < deck.z_range[0] - VEHICLE_RADIUS_M  # under its underside with the body
    assert np.abs(run.trajectory[:, 2] - world.start[1]).max() < 1.5  # between the piers, not round them


@pytest.mark.slow
@pytest.mark.parametrize("name", ["beam", "forest3d"])
def test_the_other_volume_worlds_fly_clear(name):
    _fly(name, "lidar.model=vlp16")


@pytest.mark.slow
def test_the_plane_stays_the_plane_on_the_papers_worlds():
    world, run = _fly("map3")
    assert np.abs(run.trajectory[:, 3] - world.altitude_m).max() < 0.15  # no height but the altitude
    assert run.global_route is None


@pytest.mark.slow
def test_over_the_hills_no_way_round():
    world, run = _fly("hills")
    summit = next(o for o in world.obstacles if o.id == "summit")
    assert _heights_near(run.trajectory, summit.center[0]).min() > summit.z_range[1] + VEHICLE_RADIUS_M


def test_agpf_plan_plans_a_world_flown_in_3d_in_the_volume(tmp_path):
    code, res, _ = run_cli("plan", "--world", "rooftop", "--algo", "agpf", "--plot", str(tmp_path / "p.png"))
    assert code == 0 and res["dims"] == 3 and res["success"] and res["climb_m"] > 4.5
    assert res["min_clearance_m"] > VEHICLE_RADIUS_M and (tmp_path / "p.png").stat().st_size > 10_000
    code, _, err = run_cli("plan", "--world", "rooftop", "--algo", "astar")
    assert code == 2 and "only --algo agpf" in err


def test_over_terrain_at_least_min_agl_up_and_landed_on_the_knoll():
    """valley: a height field's ridge across the world, flown over at min_agl or more, the goal on a knoll's top;
    with a VLP-16, what it sees of the known terrain below the flight band is no mover."""
    world, run = _fly("valley", "lidar.model=vlp16")
    res, traj = run.result, run.trajectory
    agl = traj[:, 3] - world.terrain.height_at(traj[:, 1], traj[:, 2])  # the mission: from take-off to the goal
    assert agl.min() > world.min_agl_m - 0.15  # the floor over terrain, within the height's tracking
    ridge = world.terrain.heights[:, 14:19].max(axis=1).min()
    assert traj[:, 3].max() > ridge + world.min_agl_m  # over the ridge, no way round
    knoll = float(world.terrain.height_at(*world.goal[:2]))
    assert res["landed_at"][2] == pytest.approx(knoll, abs=0.05)  # on the knoll's top, not the valley floor
    assert np.hypot(*np.subtract(res["landed_at"][:2], world.goal[:2])) < 0.5
    assert "AVOID_DYNAMIC" not in res["modes"]


def test_agpf_sim_names_an_eave_its_lidar_cannot_see_before_the_route_climbs_into_it(tmp_path):
    """A route that climbs steeply into an unknown eave: the VLP-16 (+-15 deg) does not see it in time, and
    `agpf sim` says so before flying (result `unseen_by_lidar`); the Mid-360 (-7..+52 deg) sees it and flies clear."""
    import json

    world = {"name": "eave", "bounds": {"min": [0, 0], "max": [16, 10]}, "altitude": 2.0, "ceiling": 8.0,
             "start": [2, 5, 2], "goal": [11, 5, 6.0], "obstacles": [
                 {"id": "building", "shape": "box", "center": [11, 5, 2.5], "size": [4, 6, 5]},
                 {"id": "eave", "shape": "box", "center": [7.75, 5, 5.0], "size": [2.5, 6, 0.2], "known": False}]}
    path = tmp_path / "eave.json"
    path.write_text(json.dumps(world))
    code, res, err = run_cli("sim", "--world", path, "--set", "lidar.model=vlp16")
    assert res["unseen_by_lidar"] == ["eave"] and "mid360" in err
    assert code == 1 and res["collided"]  # the limit it warned of (docs/algorithm.md §5.2): no look-around yet
    code, res, err = run_cli("sim", "--world", path, "--set", "lidar.model=mid360")
    assert code == 0 and "unseen_by_lidar" not in res
    assert res["reached_goal"] and not res["collided"] and res["min_clearance_m"] > res["collision_threshold_m"]


@pytest.mark.slow  # make test-heavy: two VLP-16 flights of ~25 s wall each
def test_sinking_only_through_seen_space_keeps_terrain_seed_67_off_the_canopy_it_never_saw():
    """Terrain suite seed 67: the route comes down off a hill at ~45 deg onto a canopy no VLP-16 ray hits. As it
    sinks blind (local.unseen_wait_s=0) the vehicle hits it; by default it sinks only through seen voxels (the
    ground's returns show the slope ahead) and reaches the goal clear (docs/algorithm.md §5.2)."""
    from shared.world.generate import terrain_scenario_doc
    from shared.world.model import parse_world

    world = parse_world(terrain_scenario_doc(67))
    blind = run_sim(world, None, parse_tree(["lidar.model=vlp16", "local.unseen_wait_s=0"])).result
    assert blind["collided"]  # the known limit, measured: blind below -15 deg
    seen = run_sim(world, None, parse_tree(["lidar.model=vlp16"])).result
    assert seen["reached_goal"] and not seen["collided"] and seen["min_clearance_m"] > 0.5


CORRIDOR = Path(__file__).parents[1] / "data" / "corridor.json"


def test_over_a_mover_overtaking_in_a_corridor_too_narrow_to_pass_it_beside():
    world = load_world(str(CORRIDOR))
    run = run_sim(world, None, parse_tree(["lidar.model=vlp16"]))
    res = run.result
    assert res["reached_goal"] and not res["collided"] and res["handler_errors"] == 0
    assert res["min_dynamic_distance_m"] > 0.5  # from the body's centre to the sphere's surface
    sphere = next(o for o in world.obstacles if o.id == "d1")
    top = sphere.center[2] + sphere.radius
    assert run.trajectory[:, 3].max() > top + VEHICLE_RADIUS_M + 0.3  # over it, with room
    assert np.abs(run.trajectory[:, 2] - world.start[1]).max() < 0.5  # in the corridor all along


@pytest.mark.slow
@pytest.mark.parametrize("settings", [["lidar.model=vlp16", "local.dodge_vertical=false"], ["lidar.model=planar"]])
def test_in_the_corridor_the_plane_has_no_way_out(settings):
    """The same flight with the dodge off, or with the planar LiDAR (no heights): the sphere catches it."""
    res = run_sim(load_world(str(CORRIDOR)), None, parse_tree(settings)).result
    assert res["collided"]
