"""The offboard companion side of the vehicle link: what a PX4 offboard client does, over MAVLink 2 / UDP.

`OffboardClient` keeps the autopilot's reported state (HEARTBEAT mode and armed
flag, LOCAL_POSITION_NED, ATTITUDE, EXTENDED_SYS_STATE; converted to ENU here,
the only place NED exists) and sends commands and setpoints.
`MissionSequencer` is the offboard recipe as a clock-free state machine: wait
for the heartbeat, stream setpoints, switch to OFFBOARD, arm, climb to the
flight altitude (an offboard takeoff: the setpoint rises from the ground), fly
the planner's setpoints, land when told. Commands are retried until acked.
`FenceSync` downloads the autopilot's fence plan as a ground station does, again every few seconds: the
planners take a fence a ground station uploaded as a boundary (vehicle_sim publishes it).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from services.vehicle_sim.mavlink_link import (PX4_MAIN, PX4_OFFBOARD_PORT, UdpMavlink, enu_to_ned, ned_to_enu,
                                               px4_mode_name, yaw_enu_to_ned, yaw_ned_to_enu)
from services.vehicle_sim.missions import Item
from shared.types import Setpoint

IGNORE_ACC = 0b111000000
IGNORE_VEL = 0b111000
IGNORE_YAW = 1 << 10
IGNORE_YAW_RATE = 1 << 11


class OffboardClient:
    """A MAVLink client bound to 127.0.0.1:`local_port` (PX4's offboard port 14540 by default), system 255 and
    component MAV_COMP_ID_ONBOARD_COMPUTER (191): a ground station (QGroundControl: 255, 190) never shares its ids."""

    def __init__(self, local_port: int = PX4_OFFBOARD_PORT, origin_enu=(0.0, 0.0, 0.0), system_id: int = 255,
                 component_id: int = 191, target_system: int = 1, target_component: int = 1, link=None):
        # `link`: any MAVLink endpoint with UdpMavlink's interface (agpf sim passes an in-memory one)
        self.link = link or UdpMavlink(local_port, None, system_id, component_id)
        self.origin = np.array(origin_enu, dtype=float)  # the autopilot's local origin in the world frame
        self.target = (target_system, target_component)
        self.heartbeat = None
        self.heartbeat_time_s: float | None = None
        self.armed = False
        self.mode = ""
        self.position = None  # ENU, world frame
        self.velocity = None
        self.attitude = (0.0, 0.0, 0.0)  # roll, pitch, yaw (ENU)
        self.landed_state = mavlink.MAV_LANDED_STATE_UNDEFINED
        self.time_boot_s = 0.0
        self.acks: dict[int, int] = {}
        self._pending: dict[int, tuple[str, object]] = {}  # command -> (attribute, value) once it is accepted
        self.autopilot_version = None
        self.fence_sync = FenceSync()
        self.params: dict[str, float] = {}  # the parameters the autopilot reported (PARAM_VALUE), by name
        self.home: np.ndarray | None = None  # HOME_POSITION, world frame

    @property
    def connected(self) -> bool:
        return self.heartbeat is not None

    def poll(self, now_s: float | None = None) -> int:
        """Read everything waiting; returns how many messages arrived."""
        msgs = self.link.receive()
        for msg in msgs:
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                self.heartbeat = msg
                self.heartbeat_time_s = now_s
                self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.mode = px4_mode_name(msg.custom_mode) if msg.autopilot == mavlink.MAV_AUTOPILOT_PX4 else ""
            elif kind == "LOCAL_POSITION_NED":
                self.position = ned_to_enu((msg.x, msg.y, msg.z)) + self.origin
                self.velocity = ned_to_enu((msg.vx, msg.vy, msg.vz))
                self.time_boot_s = msg.time_boot_ms / 1000.0
            elif kind == "ATTITUDE":
                self.attitude = (msg.roll, -msg.pitch, math.remainder(yaw_ned_to_enu(msg.yaw), 2 * math.pi))
            elif kind == "EXTENDED_SYS_STATE":
                self.landed_state = msg.landed_state
            elif kind == "COMMAND_ACK":
                self.acks[msg.command] = msg.result
                effect = self._pending.pop(msg.command, None)
                if effect is not None and msg.result == mavlink.MAV_RESULT_ACCEPTED:
                    # the autopilot acks a mode change or arming once done: known now, not at the next
                    # 1 Hz heartbeat (which still has the last word)
                    setattr(self, *effect)
            elif kind == "AUTOPILOT_VERSION":
                self.autopilot_version = msg
            elif kind in FenceSync.KINDS:
                self.fence_sync.on_message(msg, self)
            elif kind == "PARAM_VALUE":
                self.params[msg.param_id] = float(msg.param_value)  # REAL32 ones only are read here
            elif kind == "HOME_POSITION":
                self.home = ned_to_enu((msg.x, msg.y, msg.z)) + self.origin
        if self.connected:
            self.fence_sync.step(self.time_boot_s, self)
        return len(msgs)

    def ours(self, msg) -> bool:
        """Whether a targeted message (MISSION_*) is addressed to this client."""
        return msg.target_system == self.link.mav.srcSystem and \
            msg.target_component in (0, self.link.mav.srcComponent)

    def command(self, command: int, *params: float, effect: tuple[str, object] | None = None) -> None:
        """COMMAND_LONG (up to 7 params); the answer lands in `acks[command]`. `effect`: (attribute, value)
        of this client that an accepted answer sets (the mode, the armed flag)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(command, None)
        self._pending.pop(command, None)
        if effect is not None:
            self._pending[command] = effect
        self.link.send(self.link.mav.command_long_encode(*self.target, command, 0, *p))

    def set_message_interval(self, message_id: int, interval_s: float | None) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: the autopilot streams that message every interval_s (None: not at all,
        the protocol's -1)."""
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, -1 if interval_s is None else interval_s * 1e6)

    def arm(self) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, effect=("armed", True))

    def disarm(self, force: bool = False) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0, effect=("armed", False))

    def set_offboard(self) -> None:
        self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN["OFFBOARD"],
                     effect=("mode", "OFFBOARD"))

    def land(self) -> None:
        self.command(mavlink.MAV_CMD_NAV_LAND, effect=("mode", "AUTO.LAND"))

    def send_setpoint(self, sp: Setpoint, time_boot_ms: int = 0) -> None:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, with the fields the setpoint has."""
        mask = IGNORE_YAW_RATE
        pos = enu_to_ned(np.asarray(sp.position, dtype=float) - self.origin)
        vel = np.zeros(3)
        acc = np.zeros(3)
        if sp.velocity is None:
            mask |= IGNORE_VEL
        else:
            vel = enu_to_ned(sp.velocity)
        if sp.acceleration is None:
            mask |= IGNORE_ACC
        else:
            acc = enu_to_ned(sp.acceleration)
        yaw = 0.0
        if sp.yaw_rad is None:
            mask |= IGNORE_YAW
        else:
            yaw = yaw_enu_to_ned(sp.yaw_rad)
        self.link.send(self.link.mav.set_position_target_local_ned_encode(
            int(time_boot_ms) & 0xFFFFFFFF, *self.target, mavlink.MAV_FRAME_LOCAL_NED, mask,
            *map(float, pos), *map(float, vel), *map(float, acc), float(yaw), 0.0))

    def close(self) -> None:
        self.link.close()


LIMITS = ("GF_MAX_HOR_DIST", "GF_MAX_VER_DIST")  # PX4's geofence limits from home (0: none)


class FenceSync:
    """The autopilot's fence plan, downloaded as a ground station downloads it (MISSION_REQUEST_LIST of type
    FENCE -> MISSION_COUNT -> MISSION_REQUEST_INT per item -> MISSION_ITEM_INT -> MISSION_ACK): at connection
    and again every POLL_S of the autopilot's clock, since this dialect's MISSION_CURRENT carries no fence_id
    to say it changed. A request not answered within RETRY_S is sent again, RETRIES times, then the download
    starts over at the next poll. `items`: the last whole plan (None before the first); `version` counts its
    changes. With each poll it also asks for GF_MAX_HOR_DIST, GF_MAX_VER_DIST and HOME_POSITION (the client
    keeps the answers)."""

    KINDS = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK")
    POLL_S = 2.0
    RETRY_S = 0.5
    RETRIES = 6
    TYPE = mavlink.MAV_MISSION_TYPE_FENCE

    def __init__(self):
        self.items: list[Item] | None = None
        self.version = 0
        self._count: int | None = None  # the plan's size, once MISSION_COUNT came (None: asking for it)
        self._got: list[Item] = []
        self._busy = False
        self._next_s = 0.0  # the next poll, or while busy the next retry
        self._tries = 0
        self._now = 0.0
        self.settled = False  # the first download is over (done, or given up: an autopilot without fences)

    @staticmethod
    def _ask_limits(client) -> None:
        """PX4's distance limits of the geofence and the home they are measured from (answers: PARAM_VALUE,
        HOME_POSITION), with each poll."""
        mav, target = client.link.mav, client.target
        for name in LIMITS:
            client.link.send(mav.param_request_read_encode(*target, name.encode(), -1))
        client.link.send(mav.command_long_encode(*target, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0))

    def _ask(self, client) -> None:
        mav, target = client.link.mav, client.target
        if self._count is None:
            client.link.send(mav.mission_request_list_encode(*target, self.TYPE))
        else:
            client.link.send(mav.mission_request_int_encode(*target, len(self._got), self.TYPE))
        self._next_s = self._now + self.RETRY_S

    def step(self, now_s: float, client) -> None:
        self._now = now_s
        if now_s < self._next_s:
            return
        if not self._busy:
            self._busy, self._count, self._got, self._tries = True, None, [], 0
            self._ask_limits(client)
        else:
            self._tries += 1
            if self._tries > self.RETRIES:
                self._busy, self._next_s, self.settled = False, now_s + self.POLL_S, True
                return
        self._ask(client)

    def on_message(self, msg, client) -> None:
        if not self._busy or getattr(msg, "mission_type", 0) != self.TYPE or not client.ours(msg):
            return
        kind = msg.get_type()
        if kind == "MISSION_COUNT" and self._count is None:
            self._count, self._tries = int(msg.count), 0
            if self._count == 0:
                return self._finish(client)
            self._ask(client)
        elif kind == "MISSION_ITEM_INT" and self._count is not None and msg.seq == len(self._got):
            self._got.append(Item.from_message(msg))
            self._tries = 0
            if len(self._got) == self._count:
                return self._finish(client)
            self._ask(client)
        elif kind == "MISSION_ACK" and msg.type != mavlink.MAV_MISSION_ACCEPTED:
            # the plan changed under the download (a sequence past its end): start again at once
            self._busy, self._next_s = False, self._now

    def _finish(self, client) -> None:
        if self._count:
            client.link.send(client.link.mav.mission_ack_encode(*client.target, mavlink.MAV_MISSION_ACCEPTED,
                                                                self.TYPE))
        if self.items is None or self._got != self.items:
            self.items, self.version = list(self._got), self.version + 1
        self._busy, self._next_s, self.settled = False, self._now + self.POLL_S, True


# what the companion asks of the autopilot's onboard link once connected: ATTITUDE at the rate of
# LOCAL_POSITION_NED (30 Hz; PX4 sends it at 100 Hz there), so both describe the same instant, and none of the
# global streams it does not read (a ground station reads them on its own link; HOME_POSITION it requests itself,
# FenceSync)
STREAM_INTERVALS_S = {mavlink.MAVLINK_MSG_ID_ATTITUDE: 1 / 30, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: None,
                      mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: None, mavlink.MAVLINK_MSG_ID_ALTITUDE: None,
                      mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: None, mavlink.MAVLINK_MSG_ID_HOME_POSITION: None}
AT_ALTITUDE_TOL_M = 0.15  # the take-off ends this close below the flight altitude


class MissionSequencer:
    """The offboard recipe, one `step(now, client, planner_setpoint)` per setpoint period.

    Phases: CONNECT (wait for a heartbeat; ask for the stream rates it needs) -> PREFLIGHT (stream the ground
    setpoint;
    once `ready` says the system can fly the vehicle, request OFFBOARD, then arm;
    retried every `retry_s` until acked) -> TAKEOFF
    (the setpoint climbs at `climb_mps` to `altitude_m`) -> FLY (the planner's
    setpoints; the hover point while there is none) -> LAND -> DONE.
    """

    def __init__(self, altitude_m: float, climb_mps: float = 1.0, retry_s: float = 0.5, ready: bool = True):
        self.altitude_m = altitude_m
        self.ready = ready  # the shell's explicit condition for the first take-off (planner and path in place)
        self.climb_mps = climb_mps
        self.retry_s = retry_s
        self.phase = "CONNECT"
        self._hold: np.ndarray | None = None
        self._last_try = -math.inf
        self._climb_z: float | None = None
        self.land_requested = False
        self._last_now: float | None = None

    def step(self, now_s: float, client: OffboardClient, planner_sp: Setpoint | None) -> Setpoint | None:
        """What to send now (None = nothing yet); issues mode and arming commands as the phase needs."""
        dt = 0.0 if self._last_now is None else max(now_s - self._last_now, 0.0)
        self._last_now = now_s
        if self.phase == "CONNECT":
            if not client.connected or client.position is None:
                return None
            self._hold = client.position.copy()
            self.phase = "PREFLIGHT"
            for message_id, interval_s in STREAM_INTERVALS_S.items():
                client.set_message_interval(message_id, interval_s)
        if self.phase == "PREFLIGHT":
            sp = Setpoint(self._hold.copy(), np.zeros(3))
            if client.mode == "OFFBOARD" and client.armed:
                self.phase = "TAKEOFF"
                self._climb_z = float(client.position[2])
            elif self.ready and now_s - self._last_try >= self.retry_s:
                self._last_try = now_s
                if client.mode != "OFFBOARD":
                    client.set_offboard()
                else:
                    client.arm()
            return sp
        if self.phase == "TAKEOFF":
            self._climb_z = min(self._climb_z + self.climb_mps * dt, self.altitude_m)
            target = np.array([self._hold[0], self._hold[1], self._climb_z])
            if client.position is not None and client.position[2] >= self.altitude_m - AT_ALTITUDE_TOL_M:
                self.phase = "FLY"
                self._hold = np.array([self._hold[0], self._hold[1], self.altitude_m])
            return Setpoint(target, np.array([0.0, 0.0, self.climb_mps if self._climb_z < self.altitude_m else 0.0]))
        if self.phase == "FLY":
            if self.land_requested:
                self.phase = "LAND"
                self._last_try = -math.inf
            elif not client.armed and client.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
                self.phase = "PREFLIGHT"  # the autopilot's failsafe landed it: arm and climb again
                self._hold = client.position.copy()
                return Setpoint(self._hold.copy(), np.zeros(3))
            else:
                # after an offboard loss (a stalled companion) the autopilot holds: take over again
                if client.mode not in ("OFFBOARD", "AUTO.LAND") and now_s - self._last_try >= self.retry_s:
                    self._last_try = now_s
                    client.set_offboard()
                return planner_sp if planner_sp is not None else Setpoint(self._hold.copy(), np.zeros(3))
        if self.phase == "LAND":
            if not client.armed and client.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
                self.phase = "DONE"
                return None
            if client.mode != "AUTO.LAND" and now_s - self._last_try >= self.retry_s:
                self._last_try = now_s
                client.land()
            return None
        return None
