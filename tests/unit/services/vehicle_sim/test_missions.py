"""The mission protocol as PX4 serves it (missions.py, at the MAVLink level): upload with requests asked again
when an item does not come, download, clear, a bad sequence refused; AUTO.MISSION flies the items; the fence."""

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from services.vehicle_sim.autopilot import InternalAutopilot
from services.vehicle_sim.mavlink_link import MemoryMavlink
from services.vehicle_sim.missions import Item, fence_from_items
from shared.geo import GeoFrame

GEO = GeoFrame()


def _pair():
    ap_end, gcs = MemoryMavlink.pair((1, 1), (255, 190))
    return InternalAutopilot(link=ap_end), gcs


def _run(ap, gcs, seconds):
    out = []
    for _ in range(int(round(seconds / 0.05))):
        ap.advance(0.05)
        out += gcs.receive()
    return out


def _item(seq, command, enu, mission_type=0, params=(0.0, 0.0, 0.0, float("nan"))):
    lat, lon, _ = GEO.to_global((enu[0], enu[1], 0.0))
    return (1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1, *params, int(round(lat * 1e7)),
            int(round(lon * 1e7)), float(enu[2]), mission_type)


def test_an_upload_is_asked_for_item_by_item_again_when_one_is_lost_then_acked_and_downloads_the_same():
    ap, gcs = _pair()
    plan = [_item(i, M.MAV_CMD_NAV_WAYPOINT, (5.0 * i, 0.0, 3.0)) for i in range(3)]
    gcs.send(gcs.mav.mission_count_encode(1, 1, 3, 0))
    asked = [m.seq for m in _run(ap, gcs, 0.1) if m.get_type() == "MISSION_REQUEST_INT"]
    assert asked == [0]
    gcs.send(gcs.mav.mission_item_int_encode(*plan[0]))
    asked = [m.seq for m in _run(ap, gcs, 0.1) if m.get_type() == "MISSION_REQUEST_INT"]
    assert asked == [1]
    # item 1 is lost: the autopilot asks for it again
    asked = [m.seq for m in _run(ap, gcs, 0.6) if m.get_type() == "MISSION_REQUEST_INT"]
    assert asked and set(asked) == {1}
    assert ap.missions.plans[0] == []  # nothing replaced until the whole plan is in
    for args in plan[1:]:
        gcs.send(gcs.mav.mission_item_int_encode(*args))
    acks = [m for m in _run(ap, gcs, 0.1) if m.get_type() == "MISSION_ACK"]
    assert [a.type for a in acks] == [M.MAV_MISSION_ACCEPTED]
    assert [it.command for it in ap.missions.plans[0]] == [M.MAV_CMD_NAV_WAYPOINT] * 3
    # download
    gcs.send(gcs.mav.mission_request_list_encode(1, 1, 0))
    count = [m for m in _run(ap, gcs, 0.1) if m.get_type() == "MISSION_COUNT"]
    assert count[0].count == 3
    gcs.send(gcs.mav.mission_request_int_encode(1, 1, 2, 0))
    item = [m for m in _run(ap, gcs, 0.1) if m.get_type() == "MISSION_ITEM_INT"][0]
    assert (item.seq, item.x, item.y, item.z) == (2, plan[2][11], plan[2][12], 3.0)
    gcs.send(gcs.mav.mission_request_int_encode(1, 1, 7, 0))
    bad = [m for m in _run(ap, gcs, 0.1) if m.get_type() == "MISSION_ACK"]
    assert bad[0].type == M.MAV_MISSION_INVALID_SEQUENCE
    gcs.send(gcs.mav.mission_clear_all_encode(1, 1, 0))
    _run(ap, gcs, 0.1)
    assert ap.missions.plans[0] == []


def test_auto_mission_takes_off_flies_each_waypoint_and_lands_on_the_last_item():
    ap, gcs = _pair()
    plan = [_item(0, M.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 4.0)),
            _item(1, M.MAV_CMD_NAV_WAYPOINT, (10.0, 0.0, 4.0), params=(1.0, 0.5, 0.0, float("nan"))),
            _item(2, M.MAV_CMD_DO_CHANGE_SPEED, (0.0, 0.0, 0.0), params=(1.0, 2.0, -1.0, 0.0)),
            _item(3, M.MAV_CMD_NAV_WAYPOINT, (10.0, 10.0, 6.0)),
            _item(4, M.MAV_CMD_NAV_LAND, (0.0, 10.0, 0.0))]
    gcs.send(gcs.mav.mission_count_encode(1, 1, len(plan), 0))
    for args in plan:
        _run(ap, gcs, 0.05)
        gcs.send(gcs.mav.mission_item_int_encode(*args))
    _run(ap, gcs, 0.1)
    gcs.send(gcs.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    gcs.send(gcs.mav.command_long_encode(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0))
    reached = []
    for _ in range(120):
        reached += [m.seq for m in _run(ap, gcs, 0.5) if m.get_type() == "MISSION_ITEM_REACHED"]
        if not ap.armed:
            break
    assert reached == [0, 1, 2, 3, 4]
    at = {seq: p for seq, _, _, p, _ in ap.mission_reached}
    assert abs(at[0][2] - 4.0) < 0.35
    assert np.linalg.norm(at[1] - [10.0, 0.0, 4.0]) <= 0.5  # its own acceptance radius
    assert np.linalg.norm(at[3] - [10.0, 10.0, 6.0]) <= ap.px4.get("NAV_ACC_RAD")
    p = ap.quad.state.position
    assert not ap.armed and np.linalg.norm(p[:2] - [0.0, 10.0]) < 0.3 and abs(p[2]) < 0.05


def test_a_fence_allows_inside_its_inclusion_areas_and_outside_its_exclusions():
    def vertex(seq, command, x, y, n=4):
        lat, lon, _ = GEO.to_global((x, y, 0.0))
        return Item(seq, M.MAV_FRAME_GLOBAL, command, 1, (float(n), 0, 0, 0), int(round(lat * 1e7)),
                    int(round(lon * 1e7)), 0.0)
    square = [vertex(i, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, x, y)
              for i, (x, y) in enumerate([(-10, -10), (10, -10), (10, 10), (-10, 10)])]
    hole = Item(4, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 1, (2.0, 0, 0, 0),
                *[int(round(v * 1e7)) for v in GEO.to_global((5.0, 5.0, 0.0))[:2]], 0.0)
    fence = fence_from_items(square + [hole], GEO)
    assert fence.allows(0.0, 0.0) and fence.allows(9.0, -9.0)
    assert not fence.allows(11.0, 0.0) and not fence.allows(5.5, 5.5)
    assert fence_from_items([], GEO).allows(1e4, 1e4)


@pytest.mark.parametrize("action, mode", [(2, "AUTO.LOITER"), (3, "AUTO.RTL"), (5, "AUTO.LAND")])
def test_beyond_gf_max_hor_dist_the_vehicle_does_gf_action(action, mode):
    ap, gcs = _pair()
    ap.px4.values.update({"GF_ACTION": float(action), "RTL_RETURN_ALT": 5.0})
    gcs.send(gcs.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    gcs.send(gcs.mav.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 3.0))
    _run(ap, gcs, 5.0)
    lat, lon, _ = GEO.to_global((20.0, 0.0, 0.0))
    gcs.send(gcs.mav.command_int_encode(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                        -1, 1, 0, float("nan"), int(lat * 1e7), int(lon * 1e7), 3.0))
    _run(ap, gcs, 0.5)
    ap.px4.values["GF_MAX_HOR_DIST"] = 8.0  # a limit the reposition's target lies beyond (set before: refused)
    texts = [m.text for m in _run(ap, gcs, 8.0) if m.get_type() == "STATUSTEXT"]
    assert ap.mode_name == mode and "Geofence violation" in texts
    assert ap.quad.state.position[0] < 14.5  # stopped past 8 m: braking from 5 m/s at MPC_ACC_HOR takes ~4 m
