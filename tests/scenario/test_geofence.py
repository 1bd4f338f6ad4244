"""A geofence from the autopilot binds the planners in the closed loop: the `fenced` world's fence closes the
short corridor (the vehicle flies the long one, never beyond the fence, and the flight replays exactly), and a
fence a ground station uploads mid-flight across the route is flown round."""

import numpy as np
import pytest

from agpf.mission.replay import load_recording, replay_service
from agpf.mission.simulate import InProcessSystem
from services.settings import parse_tree
from services.vehicle_sim.mavlink_link import LinkSet, MemoryMavlink
from services.vehicle_sim.missions import fence_plan
from shared import messages as m
from shared.fence import Area, Fence
from shared.world.model import VEHICLE_RADIUS_M, load_world, parse_world
from tests.harness import recorded_sim


@pytest.fixture(scope="module")
def fenced_flight(tmp_path_factory):
    return recorded_sim("fenced", tmp_path_factory.mktemp("sim") / "fenced.mcap")


def _margin_m(fence: Fence, traj: np.ndarray) -> float:
    """The least distance of the flown points from the fence's forbidden cells (0.05 m cells)."""
    from shared.fence import distance_to_outside

    origin, cell = np.array([-1.0, -1.0]), 0.05
    out = fence.outside_cells(origin, cell, (int(14 / cell), int(22 / cell)))
    dist = distance_to_outside(out, cell)
    ij = np.floor((traj[:, 1:3] - origin) / cell).astype(int)
    return float(dist[ij[:, 1], ij[:, 0]].min())


def test_the_fenced_world_is_flown_through_the_corridor_the_fence_leaves_open(fenced_flight):
    run, _ = fenced_flight
    res = run.result
    assert res["reached_goal"] and not res["collided"] and res["handler_errors"] == 0
    assert [r[1] for r in res["replans"]][:1] == ["geofence changed"]  # the fence came with the first download
    world = load_world("fenced")
    traj = run.trajectory
    at_block = traj[np.abs(traj[:, 1] - 10.0) < 0.2]
    assert len(at_block) and (at_block[:, 2] > 9.0).all()  # the north corridor
    assert _margin_m(world.geofence, traj) > VEHICLE_RADIUS_M  # the body inside the fence all the way


@pytest.mark.parametrize("service", ["planner_global", "planner_local"])
def test_a_fenced_flight_replays_exactly(fenced_flight, service):
    _, path = fenced_flight
    records = load_recording(path)
    assert any(r.key == "agpf/uav0/mission/fence" for r in records)
    summary = replay_service(records, service).summary()
    assert summary["identical"] and summary["outputs_compared"] > 10


class _GroundStation:
    """Uploads a fence plan over its own link to the autopilot once the vehicle is past `at_x`, answering the
    autopilot's requests as they come (pumped on every vehicle state)."""

    def __init__(self, link, items, at_x: float):
        self.link, self.items, self.at_x = link, items, at_x
        self.sent_at = None
        self.acks = []

    def subscribe(self, bus) -> None:
        bus.subscribe("agpf/uav0/vehicle/state", self._on_state)

    def _on_state(self, key, msg) -> None:
        from pymavlink.dialects.v20 import common as M

        if self.sent_at is None and msg["position"][0] > self.at_x and msg.get("mission_start_s") is not None:
            self.sent_at = msg["stamp"]
            self.link.send(self.link.mav.mission_count_encode(1, 1, len(self.items), M.MAV_MISSION_TYPE_FENCE))
        for reply in self.link.receive():
            if reply.get_type() == "MISSION_REQUEST_INT" and reply.mission_type == M.MAV_MISSION_TYPE_FENCE:
                self.link.send(self.items[reply.seq].encode(self.link.mav, (1, 1), M.MAV_MISSION_TYPE_FENCE))
            elif reply.get_type() == "MISSION_ACK":
                self.acks.append(reply.type)


def test_a_fence_a_ground_station_uploads_mid_flight_across_the_route_is_flown_round():
    """gate without its unknown wall: the south corridor is the route; 3 m into the flight a ground station closes
    it with an exclusion area. The planners replan at once and the vehicle never enters the area."""
    doc = load_world("gate").document
    world = parse_world({**doc, "name": "gate-open", "obstacles": doc["obstacles"][:1]})
    no_fly = Fence((Area(False, polygon=((9.0, -1.0), (11.0, -1.0), (11.0, 3.2), (9.0, 3.2))),))
    system = InProcessSystem(world, parse_tree())
    ap_gcs, gcs_link = MemoryMavlink.pair((1, 1), (255, 190))  # QGroundControl's ids
    system.autopilot.link = LinkSet([system.autopilot.link, ap_gcs])
    gcs = _GroundStation(gcs_link, fence_plan(no_fly, world.geo), at_x=3.0)
    gcs.subscribe(system.bus)
    fences = []
    system.bus.subscribe("agpf/uav0/mission/fence", lambda key, msg: fences.append(msg))
    reason = system.run(lambda length_m: 3.0 * length_m + 30.0)
    res = system.fleet.result()
    assert gcs.sent_at is not None and gcs.acks == [0]  # MAV_MISSION_ACCEPTED
    assert fences and fences[0]["stamp"] - gcs.sent_at <= 2.5  # the companion's next poll found it
    m.validate("agpf.Fence", fences[0])
    assert res["reached_goal"] and not res["collided"], reason
    assert "geofence changed" in [r[1] for r in res["replans"]]
    traj = system.outcome.run(res).trajectory  # (t, x, y, z)
    xy = traj[:, 1:3]
    assert no_fly.allows_points(xy[:, 0], xy[:, 1]).all()  # never into the area
    at_block = traj[np.abs(traj[:, 1] - 10.0) < 0.2]
    assert len(at_block) and (at_block[:, 2] > 9.0).all()  # round the block the other way
