"""The mission protocol as PX4's mavlink_mission.cpp serves it, pure: plans held by type (mission, fence,
rally), uploaded, downloaded and cleared.

Upload: MISSION_COUNT -> the autopilot asks for each item with MISSION_REQUEST_INT (again every RETRY_S while it
does not come, at most RETRIES times) -> MISSION_ITEM_INT (or MISSION_ITEM) -> ... -> MISSION_ACK ACCEPTED, the
plan replaced as a whole only then. A count of 0 clears. Download: MISSION_REQUEST_LIST -> MISSION_COUNT ->
MISSION_REQUEST_INT / MISSION_REQUEST per item -> MISSION_ITEM_INT. MISSION_CLEAR_ALL clears one type (or all).
Items are kept as received (frame, command, params, x, y, z), the way the autopilot flies or enforces them.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from shared.fence import Area, Fence

RETRY_S = 0.25  # an item not received within this is asked for again
RETRIES = 20
TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)


@dataclass(frozen=True)
class Item:
    seq: int
    frame: int
    command: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int  # degE7 in a global frame
    y: int
    z: float

    @classmethod
    def from_message(cls, msg) -> "Item":
        """From MISSION_ITEM_INT, or MISSION_ITEM (its float degrees to degE7)."""
        if msg.get_type() == "MISSION_ITEM":
            x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
        else:
            x, y = int(msg.x), int(msg.y)
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.autocontinue),
                   (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)), x, y, float(msg.z))

    def encode(self, mav, target: tuple[int, int], mission_type: int):
        return mav.mission_item_int_encode(*target, self.seq, self.frame, self.command, 0, self.autocontinue,
                                           *self.params, self.x, self.y, self.z, mission_type)


class MissionStore:
    """What the autopilot holds, and the one transfer under way. `handle(msg, now_s)` returns what to send;
    `due(now_s)` what a stalled upload asks again."""

    def __init__(self):
        self.plans: dict[int, list[Item]] = {t: [] for t in TYPES}
        self.version = 0  # grows with every change of any plan (the autopilot restarts a mission on it)
        self._upload: dict | None = None  # type, count, items so far, partner, next request time, tries

    def _ack(self, mav, target, result: int, mission_type: int):
        return mav.mission_ack_encode(*target, result, mission_type)

    def handle(self, msg, mav, now_s: float) -> list:
        kind = msg.get_type()
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = int(getattr(msg, "mission_type", 0))
        if kind in ("MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_REQUEST_LIST") and \
                mission_type not in TYPES + (M.MAV_MISSION_TYPE_ALL,):
            return [self._ack(mav, target, M.MAV_MISSION_UNSUPPORTED, mission_type)]
        if kind == "MISSION_CLEAR_ALL":
            for t in (TYPES if mission_type == M.MAV_MISSION_TYPE_ALL else (mission_type,)):
                self.plans[t] = []
            self.version += 1
            self._upload = None
            return [self._ack(mav, target, M.MAV_MISSION_ACCEPTED, mission_type)]
        if kind == "MISSION_COUNT":
            if mission_type == M.MAV_MISSION_TYPE_ALL:
                return [self._ack(mav, target, M.MAV_MISSION_UNSUPPORTED, mission_type)]
            if msg.count == 0:
                self.plans[mission_type] = []
                self.version += 1
                self._upload = None
                return [self._ack(mav, target, M.MAV_MISSION_ACCEPTED, mission_type)]
            self._upload = {"type": mission_type, "count": int(msg.count), "items": [], "target": target,
                            "next_s": now_s + RETRY_S, "tries": 0}
            return [mav.mission_request_int_encode(*target, 0, mission_type)]
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self._upload
            if up is None or mission_type != up["type"]:
                return [self._ack(mav, target, M.MAV_MISSION_DENIED, mission_type)] if up is None else []
            if msg.seq != len(up["items"]):
                return []  # a repeat or out of order: the request stands (and is sent again when due)
            up["items"].append(Item.from_message(msg))
            up["tries"], up["next_s"] = 0, now_s + RETRY_S
            if len(up["items"]) < up["count"]:
                return [mav.mission_request_int_encode(*target, len(up["items"]), mission_type)]
            self.plans[mission_type] = up["items"]
            self.version += 1
            self._upload = None
            return [self._ack(mav, target, M.MAV_MISSION_ACCEPTED, mission_type)]
        if kind == "MISSION_REQUEST_LIST":
            return [mav.mission_count_encode(*target, len(self.plans.get(mission_type, [])), mission_type)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.plans.get(mission_type, [])
            if not 0 <= msg.seq < len(items):
                return [self._ack(mav, target, M.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
            return [items[msg.seq].encode(mav, target, mission_type)]
        return []  # MISSION_ACK of a download: nothing to answer

    def due(self, mav, now_s: float) -> list:
        """The stalled upload's request again (RETRY_S), or its end after RETRIES (MAV_MISSION_OPERATION_CANCELLED)."""
        up = self._upload
        if up is None or now_s < up["next_s"]:
            return []
        up["tries"] += 1
        up["next_s"] = now_s + RETRY_S
        if up["tries"] > RETRIES:
            self._upload = None
            return [self._ack(mav, up["target"], M.MAV_MISSION_OPERATION_CANCELLED, up["type"])]
        return [mav.mission_request_int_encode(*up["target"], len(up["items"]), up["type"])]


FENCE_POLYGON_IN, FENCE_POLYGON_OUT = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, \
    M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
FENCE_CIRCLE_IN, FENCE_CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


def fence_from_items(items, geo) -> Fence:
    """The fence plan's areas (PX4's Geofence.cpp) in the world's ENU (`geo`: shared.geo.GeoFrame): polygons (one
    vertex item each, param1 = the vertex count) and circles (param1 = the radius). Items of other commands, and
    a polygon cut short, are skipped. The inverse of fence_plan."""

    def to_enu(lat, lon):
        return geo.to_enu(lat, lon, 0.0)[:2]

    areas = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (FENCE_CIRCLE_IN, FENCE_CIRCLE_OUT):
            x, y = to_enu(it.x * 1e-7, it.y * 1e-7)
            if it.params[0] > 0:
                areas.append(Area(it.command == FENCE_CIRCLE_IN, center=(float(x), float(y)),
                                  radius_m=float(it.params[0])))
            i += 1
        elif it.command in (FENCE_POLYGON_IN, FENCE_POLYGON_OUT):
            n = max(int(it.params[0]), 1)
            group = [v for v in items[i:i + n] if v.command == it.command]
            if len(group) == n and n >= 3:
                areas.append(Area(it.command == FENCE_POLYGON_IN, polygon=tuple(
                    tuple(float(c) for c in to_enu(v.x * 1e-7, v.y * 1e-7)) for v in group)))
            i += max(len(group), 1)
        else:
            i += 1
    return Fence(tuple(areas))


def fence_plan(fence: Fence, geo) -> list[Item]:
    """A fence (world ENU) as the fence plan's items a ground station uploads: a polygon's vertices one item each
    (param1 = their count), a circle one item (param1 = its radius), MAV_FRAME_GLOBAL."""

    def point(x, y):
        lat, lon, _ = geo.to_global((x, y, 0.0))
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    items: list[Item] = []
    for a in fence.areas:
        if a.center is not None:
            items.append(Item(len(items), M.MAV_FRAME_GLOBAL, FENCE_CIRCLE_IN if a.inclusion else FENCE_CIRCLE_OUT,
                              1, (a.radius_m, 0.0, 0.0, 0.0), *point(*a.center), 0.0))
        else:
            command = FENCE_POLYGON_IN if a.inclusion else FENCE_POLYGON_OUT
            for x, y in a.polygon:
                items.append(Item(len(items), M.MAV_FRAME_GLOBAL, command, 1, (float(len(a.polygon)), 0.0, 0.0, 0.0),
                                  *point(x, y), 0.0))
    return items
