"""A geofence a ground station uploads reaches the planners: the autopilot's links apart (answers to whoever
asked), the companion downloads the fence plan as a ground station does, vehicle_sim publishes it in the world's
ENU, and refuses a planner setpoint beyond it."""

import numpy as np
from pymavlink.dialects.v20 import common as M

from services.vehicle_sim.autopilot import InternalAutopilot
from services.vehicle_sim.mavlink_link import LinkSet, MemoryMavlink
from services.vehicle_sim.missions import fence_from_items, fence_plan
from services.vehicle_sim.node import FENCE, VehicleNode
from services.vehicle_sim.offboard import FenceSync, OffboardClient
from shared import messages as m
from shared.fence import Area, Fence
from shared.world.model import load_world

SOUTH_CLOSED = Fence((Area(True, polygon=((0.5, 0.5), (19.5, 0.5), (19.5, 11.5), (0.5, 11.5))),
                      Area(False, polygon=((9.0, 0.0), (11.0, 0.0), (11.0, 3.2), (9.0, 3.2))),
                      Area(False, center=(3.0, 9.0), radius_m=1.5)))


class Gcs:
    """A ground station's side of the mission protocol: uploads a fence plan item by item as it is asked."""

    def __init__(self, link):
        self.link, self.items, self.acks, self.command_acks = link, [], [], []

    def upload(self, items) -> None:
        self.items = items
        self.link.send(self.link.mav.mission_count_encode(1, 1, len(items), M.MAV_MISSION_TYPE_FENCE))

    def pump(self) -> None:
        for msg in self.link.receive():
            kind = msg.get_type()
            if kind == "MISSION_REQUEST_INT" and msg.mission_type == M.MAV_MISSION_TYPE_FENCE:
                self.link.send(self.items[msg.seq].encode(self.link.mav, (1, 1), M.MAV_MISSION_TYPE_FENCE))
            elif kind == "MISSION_ACK":
                self.acks.append(msg.type)
            elif kind == "COMMAND_ACK":
                self.command_acks.append(msg.command)


def system(world):
    """An autopilot with two links: the companion's (sys 255, MAV_COMP_ID_ONBOARD_COMPUTER 191) and a ground
    station's (255, MAV_COMP_ID_MISSIONPLANNER 190, as QGroundControl)."""
    ap_companion, companion = MemoryMavlink.pair((1, 1), (255, 191))
    ap_gcs, gcs = MemoryMavlink.pair((1, 1), (255, 190))
    home = np.array([world.start[0], world.start[1], 0.0])
    ap = InternalAutopilot(home_enu=home, link=LinkSet([ap_companion, ap_gcs]), geo=world.geo)
    client = OffboardClient(origin_enu=home, link=companion)
    return ap, client, Gcs(gcs)


def run(ap, client, gcs, seconds):
    for _ in range(int(round(seconds / 0.02))):
        ap.advance(0.02)
        client.poll(ap.time_s)
        gcs.pump()


def test_a_fence_uploaded_by_a_ground_station_is_downloaded_by_the_companion_and_answers_stay_apart():
    world = load_world("gate")
    ap, client, gcs = system(world)
    run(ap, client, gcs, 1.0)
    assert client.fence_sync.items == [] and client.fence_sync.version == 1  # asked at once: no fence yet
    gcs.upload(fence_plan(SOUTH_CLOSED, world.geo))
    run(ap, client, gcs, 0.5)
    assert gcs.acks == [M.MAV_MISSION_ACCEPTED]  # the upload's ack went to the ground station ...
    assert client.fence_sync.version == 1  # ... and the companion learns of it at its next poll
    run(ap, client, gcs, FenceSync.POLL_S)
    assert client.fence_sync.version == 2
    fence = fence_from_items(client.fence_sync.items, world.geo)
    for a, b in zip(fence.areas, SOUTH_CLOSED.areas):  # the round trip through degE7 keeps the areas to 1 cm
        assert a.inclusion == b.inclusion
        assert np.allclose(a.polygon or [a.center], b.polygon or [b.center], atol=0.01)
    assert fence.allows(5.0, 2.0) and not fence.allows(10.0, 2.0) and not fence.allows(3.0, 9.0)
    run(ap, client, gcs, 3 * FenceSync.POLL_S)
    assert client.fence_sync.version == 2  # the same plan downloaded again is no change
    client.arm()  # a command's ack goes to the one that sent it, not to the ground station
    run(ap, client, gcs, 0.1)
    assert client.acks.get(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    assert M.MAV_CMD_COMPONENT_ARM_DISARM not in gcs.command_acks


def test_a_lost_request_is_asked_again_and_a_cleared_fence_is_downloaded_empty():
    world = load_world("gate")
    ap, client, gcs = system(world)
    gcs.upload(fence_plan(SOUTH_CLOSED, world.geo))
    run(ap, client, gcs, 0.5)
    dropped = []
    send = client.link.send

    def lossy(msg):  # the first request for item 2 is lost on the way
        if msg.get_type() == "MISSION_REQUEST_INT" and msg.seq == 2 and not dropped:
            dropped.append(msg)
            return
        send(msg)
    client.link.send = lossy
    run(ap, client, gcs, FenceSync.POLL_S + 3 * FenceSync.RETRY_S)
    assert dropped and len(client.fence_sync.items) == len(fence_plan(SOUTH_CLOSED, world.geo))
    gcs.upload([])  # a count of 0 clears the plan
    run(ap, client, gcs, FenceSync.POLL_S + 0.5)
    assert client.fence_sync.items == [] and client.fence_sync.version == 3


def test_vehicle_sim_publishes_the_fence_in_the_worlds_frame_and_refuses_setpoints_beyond_it():
    world = load_world("gate")
    ap, client, gcs = system(world)
    node = VehicleNode(world, client)
    sent = []
    t = 0.0
    for _ in range(100):  # 2 s, no fence: nothing published
        ap.advance(0.02)
        client.poll(ap.time_s)
        sent += [p for k, p in node.tick(ap.time_s) if k == FENCE]
    assert sent == []
    gcs.upload(fence_plan(SOUTH_CLOSED, world.geo))
    for _ in range(int(2.5 * FenceSync.POLL_S / 0.02)):
        ap.advance(0.02)
        client.poll(ap.time_s)
        gcs.pump()
        t = ap.time_s
        sent += [p for k, p in node.tick(t) if k == FENCE]
    assert len(sent) >= 2 and sent[0]["version"] == 1  # on the change, then again for late joiners
    m.validate("agpf.Fence", {**sent[0], "seq": 0})
    fence = Fence.from_payload(sent[0])
    assert not fence.allows(10.0, 1.0) and fence.allows(10.0, 10.0)
    why = node.on_setpoint({"stamp": t, "seq": 0, "position": [10.0, 1.0, 3.0], "velocity": None,
                            "acceleration": None, "yaw_rad": None, "mode": "FOLLOW_GLOBAL"})
    assert why and "geofence" in why
    assert node.on_setpoint({"stamp": t, "seq": 1, "position": [10.0, 10.0, 3.0], "velocity": None,
                             "acceleration": None, "yaw_rad": None, "mode": "FOLLOW_GLOBAL"}) is None


def test_fence_areas_allow_inside_an_inclusion_and_outside_every_exclusion():
    f = SOUTH_CLOSED
    xs, ys = np.array([5.0, 10.0, 0.2, 3.0, 3.0]), np.array([5.0, 1.0, 5.0, 9.0, 10.6])
    assert f.allows_points(xs, ys).tolist() == [True, False, False, False, True]
    assert Fence().allows(1e6, -1e6)  # no fence: everywhere
    out = f.outside_cells(np.array([0.0, 0.0]), 0.5, (24, 40))
    assert out[0, :].all() and out[:, 0].all()  # the map's rim lies outside the inclusion area
    assert out[2, 20] and not out[10, 20]  # (10.25, 1.25) in the exclusion, (10.25, 5.25) free
    assert Fence.from_payload(f.payload(1.0, "test", 3)) == f


def test_a_fence_too_big_to_plan_with_is_refused_by_the_planners_and_a_world_outside_its_fence_is_refused():
    import pytest

    from services.planner_global.node import GlobalNode
    from services.planner_local.node import LocalNode
    from shared.errors import WorldError
    from shared.fence import MAX_VERTICES
    from shared.world.model import parse_world

    world = load_world("gate")
    ring = [[10 + 5 * np.cos(a), 6 + 5 * np.sin(a)] for a in np.linspace(0, 6.28, 1000, endpoint=False)]
    msg = {"stamp": 1.0, "seq": 0, "source": "x", "version": 1,
           "areas": [{"kind": "exclusion", "polygon": ring}] * (MAX_VERTICES // 1000 + 1)}
    m.validate("agpf.Fence", msg)  # well-formed ...
    for node in (GlobalNode(world), LocalNode(world)):
        assert "vertices" in node.on_fence(msg)  # ... but refused, named
        assert node.fence.empty
    doc = {**world.document, "geofence": [{"kind": "inclusion", "polygon": [[5, 0], [20, 0], [20, 12], [5, 12]]}]}
    with pytest.raises(WorldError, match="outside the world's geofence"):
        parse_world(doc)  # the start (1.5, 4) lies outside


def test_the_scanline_cells_of_a_fence_agree_with_the_point_test_on_random_polygons():
    rng = np.random.default_rng(1)
    xs, ys = np.arange(0, 100, 0.37), np.arange(0, 100, 0.41)
    for k in range(30):
        n = int(rng.integers(3, 30))
        ang, r = np.sort(rng.uniform(0, 2 * np.pi, n)), rng.uniform(5, 40, n)
        poly = tuple((50 + a * np.cos(b), 50 + a * np.sin(b)) for a, b in zip(r, ang))
        f = Fence((Area(bool(k % 2), polygon=poly), Area(False, center=(50.0, 50.0), radius_m=3.0)))
        assert (f._allows_grid(xs, ys) == f.allows_points(xs[None, :], ys[:, None])).all(), k


def test_px4s_distance_limits_reach_the_planners_with_home():
    """GF_MAX_HOR_DIST and GF_MAX_VER_DIST, set on the autopilot, come with the fence: a goal beyond the first is
    refused, a flight altitude above home + the second is no route."""
    from services.planner_global.node import EVENT, PATH, GlobalNode

    world = load_world("gate")
    ap, client, gcs = system(world)
    node = VehicleNode(world, client)
    ap.px4.values.update({"GF_MAX_HOR_DIST": 12.0})
    sent = []
    for _ in range(int(1.5 * FenceSync.POLL_S / 0.02)):
        ap.advance(0.02)
        client.poll(ap.time_s)
        sent += [p for k, p in node.tick(ap.time_s) if k == FENCE]
    assert sent and sent[-1]["max_hor_dist_m"] == 12.0 and np.allclose(sent[-1]["home"][:2], world.start[:2])
    m.validate("agpf.Fence", {**sent[-1], "seq": 0})
    planner = GlobalNode(world)
    planner.on_clock({"stamp": 1.0})
    planner.on_state({"stamp": 1.0, "seq": 0, "position": list(world.start), "velocity": [0, 0, 0]})
    planner.on_fence(sent[-1])
    (key, event), = planner.on_goal({"stamp": 0.0, "seq": 0, "position": list(world.goal[:2])})  # 17 m away
    assert key == EVENT and event["detail"]["why"] == "outside the geofence"
    (key, path), = planner.on_goal({"stamp": 0.0, "seq": 1, "position": [10.0, 1.5]})  # 8.6 m away
    assert key == PATH and path["success"]
    assert np.hypot(*(np.asarray(path["path"]) - world.start[:2]).T).max() < 12.0 - 0.5
    ceiling = Fence.from_payload({**sent[-1], "max_ver_dist_m": 2.0})  # home + 2 m: below the 3 m altitude
    assert ceiling.ceiling_m == 2.0 and not ceiling.allows(5.0, 4.0, 3.0) and ceiling.allows(5.0, 4.0, 1.0)
    planner.on_fence(ceiling.payload(2.0, "test", 9))
    (key, event), = planner.on_goal({"stamp": 0.0, "seq": 2, "position": [10.0, 1.5]})
    assert key == EVENT and "ceiling" in event["detail"]["why"]
