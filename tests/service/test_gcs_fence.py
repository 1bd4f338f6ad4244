"""`agpf up --gcs PORT`: the internal autopilot serves a ground-station link as PX4 SITL does, and a geofence a
ground station uploads there binds the planners of the multi-process system."""

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from services.vehicle_sim.mavlink_link import UdpMavlink
from services.vehicle_sim.missions import fence_plan
from shared.fence import Area, Fence
from tests.harness import Mission, free_udp_port, stop_leftover_missions

pytestmark = pytest.mark.slow

# gate's known route takes the south corridor (where its unknown wall stands, at x = 10): this no-fly area closes
# that corridor before the wall, so the vehicle flies the north one from the start
NO_FLY = Fence((Area(False, polygon=((6.0, -1.0), (8.0, -1.0), (8.0, 3.2), (6.0, 3.2))),))


def test_a_fence_uploaded_on_the_ground_station_link_before_take_off_is_flown_round(tmp_path):
    port = free_udp_port()
    gcs = UdpMavlink(port, None, 255, 190)  # QGroundControl's ids; learns the autopilot's address from its first heartbeat
    try:
        mission = Mission(tmp_path, "gate", extra=["--gcs", port])
        fences = []
        mission.bus.subscribe("agpf/uav0/mission/fence", lambda key, msg: fences.append(msg))
        items = fence_plan(NO_FLY, mission.world.geo)
        acked, end = [], time.monotonic() + 60
        heard = False
        while not acked and time.monotonic() < end:
            for msg in gcs.receive():
                kind = msg.get_type()
                if kind == "HEARTBEAT" and not heard:
                    heard = True
                    gcs.send(gcs.mav.mission_count_encode(1, 1, len(items), M.MAV_MISSION_TYPE_FENCE))
                elif kind == "MISSION_REQUEST_INT" and msg.mission_type == M.MAV_MISSION_TYPE_FENCE:
                    gcs.send(items[msg.seq].encode(gcs.mav, (1, 1), M.MAV_MISSION_TYPE_FENCE))
                elif kind == "MISSION_ACK" and msg.mission_type == M.MAV_MISSION_TYPE_FENCE:
                    acked.append(msg.type)
            gcs.wait(0.05)
        assert acked == [M.MAV_MISSION_ACCEPTED]
        code, res = mission.result()
    finally:
        gcs.close()
        stop_leftover_missions()
    assert code == 0 and res["reached_goal"] and not res["collided"]
    assert fences and Fence.from_payload(fences[0]) != Fence()  # external tools see the fence too
    xy = np.array([s["position"][:2] for s in mission.states])
    assert NO_FLY.allows_points(xy[:, 0], xy[:, 1]).all()
    at_block = xy[np.abs(xy[:, 0] - 10.0) < 0.2]
    assert len(at_block) and (at_block[:, 1] > 9.0).all()  # the north corridor
