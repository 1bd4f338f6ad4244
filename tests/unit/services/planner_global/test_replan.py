"""planner_global replans on what planner_local observed: round a closed corridor, when asked, never needlessly,
and says so when no route is left (then lands, as PX4 does)."""

import numpy as np
import pytest

from services.planner_global.node import EVENT, PATH, GlobalNode
from shared.planning.grid import rasterize
from shared.world.model import load_world, parse_world


def observed_msg(world, ids, stamp=1.0, seq=0, full=False):
    """The cells of the named unknown obstacles as planner_local's world/observed would carry them."""
    obstacles = [o for o in world.obstacles if o.id in ids]
    g = rasterize(obstacles, world.bounds_min, world.bounds_max, world.altitude_m, 0.1, 0.5)
    iy, ix = np.nonzero(g.occupied)
    return {"stamp": stamp, "seq": seq, "origin": list(map(float, g.origin)), "cell_m": 0.1,
            "shape": list(g.shape), "version": seq + 1, "full": full,
            "added": np.column_stack([ix, iy]).tolist(), "removed": []}


def y_at_the_block(path, x: float = 10.0) -> float:
    """Where the path passes the block's middle (x = 10; or x): y < 3 is the south corridor, y > 9 the north one."""
    p = np.asarray(path["path"])
    return float(p[np.argmin(np.abs(p[:, 0] - x)), 1])


def started(world, settings=None):
    node = GlobalNode(world, settings)
    node.on_clock({"stamp": 0.5})
    node.on_state({"stamp": 0.5, "seq": 1, "position": list(world.start), "velocity": [0, 0, 0]})
    (key, path), = node.on_goal({"stamp": 0.0, "seq": 0, "position": list(world.goal[:2])})
    assert key == PATH and path["success"]
    return node, path


def test_a_closed_corridor_on_the_route_is_routed_round():
    world = load_world("gate")
    node, first = started(world)
    assert y_at_the_block(first) < 3.0  # the known map's route: the south corridor
    assert node.replan_if_due() == []  # nothing observed: nothing to do
    node.on_clock({"stamp": 1.0})
    node.on_observed(observed_msg(world, {"closed"}))
    (key, path), = node.replan_if_due()
    assert key == PATH and path["success"] and path["trigger"] == "observed obstacle on the route"
    assert path["inputs"]["observed"] == {"stamp": 1.0, "seq": 0} and path["observed_cells"] > 0
    assert y_at_the_block(path) > 9.0  # the north corridor
    assert node.replan_if_due() == []  # answered: no replanning again without a change


def test_route_blocked_replans_from_where_the_vehicle_holds():
    world = load_world("gate")
    node, _ = started(world)
    node.on_observed(observed_msg(world, {"closed"}))
    node.replan_if_due()
    node.on_clock({"stamp": 6.0})
    node.on_state({"stamp": 6.0, "seq": 9, "position": [5.0, 10.4, 3.0], "velocity": [0, 0, 0]})
    node.on_event({"stamp": 6.0, "seq": 3, "source": "planner_local", "kind": "ROUTE_BLOCKED",
                   "detail": {"reason": "no way past the obstacle on the path", "held_s": 2.0}})
    (key, path), = node.replan_if_due()
    assert path["trigger"].startswith("route blocked") and np.allclose(path["path"][0], [5.0, 10.4])


def test_no_route_is_said_once_and_after_the_timeout_the_vehicle_lands():
    doc = load_world("gate").document
    doc = {**doc, "obstacles": doc["obstacles"] + [
        {"id": "closed2", "shape": "box", "center": [10, 10.55, 3], "size": [0.3, 2.9, 6], "known": False}]}
    world = parse_world(doc)
    node, first = started(world, ["global.no_route_land_s=10"])
    node.on_clock({"stamp": 1.0})
    node.on_observed(observed_msg(world, {"closed", "closed2"}))
    (key, event), = node.replan_if_due()
    assert key == EVENT and event["kind"] == "NO_ROUTE" and "no route" in event["detail"]["reason"]
    assert node.latest_path is first  # planner_local keeps the last path and holds before what blocks it
    node.on_clock({"stamp": 5.0})
    node.on_event({"stamp": 5.0, "seq": 1, "source": "planner_local", "kind": "ROUTE_BLOCKED", "detail": {}})
    assert node.replan_if_due() == []  # tried again: still none, and said once
    node.on_clock({"stamp": 9.0})  # the clock in plausible steps (the node refuses a jump of more than 5 s)
    assert node.replan_if_due() == []
    node.on_clock({"stamp": 11.5})
    (key, land), = node.replan_if_due()
    assert land["kind"] == "LAND" and "10 s" in land["detail"]["reason"]
    node.on_clock({"stamp": 15.0})
    assert node.replan_if_due() == []


def test_a_periodic_replan_keeps_a_route_as_good():
    """An observed obstacle away from the route: the periodic replan finds nothing shorter and publishes nothing."""
    world = load_world("gate")
    node, first = started(world)
    far = dict(observed_msg(world, {"closed"}))
    far["added"] = [[x, 110] for x in range(20, 25)]  # cells at y = 11 m, far from the south route
    node.on_observed(far)
    node.on_clock({"stamp": 2.0})
    assert node.replan_if_due() == []  # not on the route, and not yet time
    node.on_clock({"stamp": 6.0})
    assert node.replan_if_due() == [] and node.latest_path is first


def fence_msg(areas, stamp=1.0, seq=0):
    return {"stamp": stamp, "seq": seq, "source": "vehicle_sim", "version": seq + 1, "areas": areas}


SOUTH_CLOSED = [{"kind": "inclusion", "polygon": [[0.5, 0.5], [19.5, 0.5], [19.5, 11.5], [0.5, 11.5]]},
                {"kind": "exclusion", "polygon": [[9, 0], [11, 0], [11, 3.2], [9, 3.2]]}]


def test_a_geofence_that_closes_the_route_replans_at_once_and_the_route_keeps_out_of_it():
    world = load_world("gate")
    node, first = started(world)
    assert y_at_the_block(first) < 3.0  # without a fence: the south corridor
    node.on_clock({"stamp": 1.0})
    node.on_fence(fence_msg(SOUTH_CLOSED))
    (key, path), = node.replan_if_due()
    assert path["success"] and path["trigger"] == "geofence changed"
    assert path["inputs"]["fence"] == {"stamp": 1.0, "seq": 0}
    assert y_at_the_block(path) > 9.0  # the north corridor
    p = np.asarray(path["path"])
    assert p[:, 0].min() >= 0.5 + 0.5 and p[:, 1].max() <= 11.5 - 0.5  # the protective zone inside the fence too
    node.on_clock({"stamp": 3.0})
    node.on_fence(fence_msg(SOUTH_CLOSED, stamp=3.0, seq=1))  # republished, the same: no replan
    assert node.replan_if_due() == []


def test_a_goal_outside_the_geofence_is_rejected_and_a_goal_inside_is_planned_within_it():
    world = load_world("gate")
    node = GlobalNode(world)
    node.on_clock({"stamp": 0.5})
    node.on_state({"stamp": 0.5, "seq": 1, "position": list(world.start), "velocity": [0, 0, 0]})
    node.on_fence(fence_msg(SOUTH_CLOSED, stamp=0.4))
    (key, event), = node.on_goal({"stamp": 0.0, "seq": 0, "position": [10.0, 1.5]})
    assert key == EVENT and event["kind"] == "GOAL_REJECTED" and event["detail"]["why"] == "outside the geofence"
    (key, path), = node.on_goal({"stamp": 0.0, "seq": 1, "position": list(world.goal[:2])})
    assert key == PATH and path["success"] and y_at_the_block(path) > 9.0  # the first plan knows the fence


def test_a_3d_flight_keeps_out_of_the_geofence_at_every_height():
    from shared.fence import Fence
    from shared.planning.params import PlannerParams
    from shared.planning.volume import VolumeMap, VolumeParams

    world = load_world("lowwall")
    vol = VolumeMap(world, PlannerParams(), VolumeParams())
    start = np.array([world.start[0], world.start[1], world.altitude_m])
    free = vol.plan(start, world.goal)
    assert free.success
    mid = free.path[len(free.path) // 2]
    # an exclusion disc round the free route's middle: the route goes round it, never over it
    fence = Fence.from_payload(fence_msg([{"kind": "exclusion", "center": [float(mid[0]), float(mid[1])],
                                           "radius_m": 1.5}]))
    assert vol.set_fence(fence)
    fenced = vol.plan(start, world.goal)
    assert fenced.success
    d = np.hypot(fenced.path[:, 0] - mid[0], fenced.path[:, 1] - mid[1])
    assert d.min() > 1.5 + 0.3, d.min()


def _random_fence(data):
    """1-4 areas on gate's map: rectangles and circles, inclusion or exclusion."""
    from hypothesis import strategies as st

    # half the fences keep the map's rim (start and goal inside): their exclusions are what the route must avoid
    areas = [{"kind": "inclusion", "polygon": [[0.3, 0.3], [19.7, 0.3], [19.7, 11.7], [0.3, 11.7]]}] \
        if data.draw(st.booleans()) else []
    for _ in range(data.draw(st.integers(1, 4))):
        inclusion = data.draw(st.booleans()) and not areas
        if data.draw(st.booleans()):
            x0, y0 = data.draw(st.floats(-1, 18)), data.draw(st.floats(-1, 10))
            big = 21 if inclusion else 8  # an exclusion that leaves the map something to fly
            w, h = data.draw(st.floats(0.5, big)), data.draw(st.floats(0.5, min(big, 13)))
            areas.append({"kind": "inclusion" if inclusion else "exclusion",
                          "polygon": [[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]]})
        else:
            areas.append({"kind": "inclusion" if inclusion else "exclusion",
                          "center": [data.draw(st.floats(0, 20)), data.draw(st.floats(0, 12))],
                          "radius_m": data.draw(st.floats(0.3, 15 if inclusion else 5))})
    return areas


def test_whatever_the_fence_a_plan_never_enters_what_it_forbids():
    """Random fences on gate: a goal outside one is rejected; a path planned keeps every point inside it."""
    from hypothesis import HealthCheck, given, settings, strategies as st

    from shared.fence import Fence

    world = load_world("gate")

    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(st.data())
    def check(data):
        msg = fence_msg(_random_fence(data), stamp=0.4)
        fence = Fence.from_payload(msg)
        node = GlobalNode(world)
        node.on_clock({"stamp": 0.5})
        node.on_state({"stamp": 0.5, "seq": 1, "position": list(world.start), "velocity": [0, 0, 0]})
        assert node.on_fence(msg) is None
        outs = node.on_goal({"stamp": 0.0, "seq": 0, "position": list(world.goal[:2])})
        if any(p.get("kind") == "GOAL_REJECTED" for k, p in outs if k == EVENT):
            assert not fence.allows(*world.goal[:2])
            return
        for key, out in outs:
            if key == PATH and out["success"]:
                p = np.asarray(out["path"])
                assert fence.allows_points(p[1:, 0], p[1:, 1]).all()  # the start is where the vehicle is
            elif key == PATH:  # no route: said, with the reason
                assert any(e.get("kind") == "NO_ROUTE" for k, e in outs if k == EVENT)
    check()


def test_at_speed_the_route_keeps_the_margin_planner_local_flies_with():
    """Two known posts 1.85 m apart (a 1.25 m gap) across the straight way: at 1 m/s the route goes between them
    (inflate_m 0.5 leaves 0.25 m); at 3 m/s planner_local's margins are 0.1 m wider (local.speed_margin_s), which
    closes the gap on its grid, and the route goes round instead of through a gap it could not fly."""
    posts = [{"id": f"p{k}", "shape": "cylinder", "center": [6.0, y, 3.0], "radius": 0.3, "height": 6.0,
              "known": True} for k, y in enumerate((4.075, 5.925))]
    world = parse_world({"name": "gap", "bounds": {"min": [0, 0], "max": [12, 10]}, "altitude": 3.0,
                         "start": [1, 5, 3], "goal": [11, 5, 3], "obstacles": posts})
    slow, fast = (started(world, settings)[1] for settings in (None, ["local.cruise_mps=3"]))
    assert abs(y_at_the_block(slow, 6.0) - 5.0) < 0.3 and not abs(y_at_the_block(fast, 6.0) - 5.0) < 0.3
    assert GlobalNode(world, ["local.cruise_mps=3"]).params.inflate_m == pytest.approx(0.6)
    capped = GlobalNode(world, ["local.cruise_mps=10"]).params.inflate_m  # the envelope's 3.19 m/s in the open
    assert capped == pytest.approx(0.5 + 0.05 * (3.19 - 1), abs=0.01)
