"""The internal autopilot: the quadrotor core behind a real MAVLink 2 UDP endpoint, behaving as PX4 does
towards an offboard companion (docs/design.md §5).

- HEARTBEAT as a PX4 quadrotor: autopilot MAV_AUTOPILOT_PX4, main mode in bits
  16-23 of custom_mode (OFFBOARD = 6, AUTO = 4 with TAKEOFF/LOITER/LAND in bits
  24-31), MAV_MODE_FLAG_SAFETY_ARMED in base_mode when armed.
- COMMAND_LONG answered with COMMAND_ACK: DO_SET_MODE (param1 = 1, param2 =
  main mode, param3 = AUTO sub-mode), COMPONENT_ARM_DISARM (arming checks: on
  the ground, position valid; disarm only on the ground unless forced with
  21196), NAV_TAKEOFF (param7 = altitude above home, m), NAV_LAND,
  SET_MESSAGE_INTERVAL, REQUEST_MESSAGE (AUTOPILOT_VERSION); others UNSUPPORTED.
- OFFBOARD is accepted while the latest SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED,
  type_mask honoured) is younger than COM_OF_LOSS_T, as PX4's offboardCheck.cpp
  decides (`data_is_recent`; one setpoint is enough). When setpoints stop for
  longer than COM_OF_LOSS_T (1.0 s) it leaves OFFBOARD: hold (AUTO.LOITER) for
  `failsafe_hold_s`, then land and disarm.
- The parameter protocol as PX4's mavlink_parameters.cpp answers it
  (px4_params.py): PARAM_REQUEST_LIST (the _HASH_CHECK first, then every
  parameter), PARAM_REQUEST_READ by name or index and PARAM_SET, each answered
  with PARAM_VALUE; an unknown name or a wrong type gets no PARAM_VALUE. A set
  value takes effect at once (the quad core's gains and limits, take-off
  altitude, land speed, offboard loss time).
- AUTO.LAND as PX4's FlightTaskAuto: x, y held where the landing began, descent
  at gradual(altitude, MPC_LAND_ALT2, MPC_LAND_ALT1, MPC_LAND_SPEED,
  MPC_Z_V_AUTO_DN) (0.7 m/s below 5 m); the land detector says landed after
  LNDMC_TRIG_TIME of ground contact, and the vehicle disarms COM_DISARM_LAND
  later.
- Telemetry at PX4's onboard-link rates (src/modules/mavlink/mavlink_main.cpp, MAVLINK_MODE_ONBOARD):
  HEARTBEAT 1 Hz, LOCAL_POSITION_NED 30 Hz, ATTITUDE 100 Hz, SYS_STATUS and EXTENDED_SYS_STATE 5 Hz,
  GLOBAL_POSITION_INT 50 Hz, GPS_RAW_INT 10 Hz (PX4: each GPS sample), ALTITUDE 10 Hz, HOME_POSITION and
  BATTERY_STATUS 0.5 Hz. Global positions are the world's ENU on WGS-84 (shared/geo.py: the world's `origin`,
  PX4 SITL's home without one). SYS_STATUS sets its present / enabled / health bits as PX4's SYS_STATUS.hpp
  fills them from the health report (every sensor of the model healthy) and MAV_SYS_STATUS_PREARM_CHECK while
  arming would pass: MAVSDK's health() is all OK. Home is where the vehicle boots, and is set again at arming
  (PX4's commander); HOME_POSITION also answers REQUEST_MESSAGE and MAV_CMD_GET_HOME_POSITION.
- Commands in COMMAND_LONG or COMMAND_INT (global positions as degE7 in x, y). MAV_CMD_DO_REPOSITION
  (MAVSDK's goto_location): AUTO.LOITER flies a straight leg to the position (altitude AMSL, or above home in
  a relative frame; NaN keeps the current one) at MPC_XY_CRUISE, or the command's ground speed, and holds
  there, as PX4's navigator repositions. MAV_CMD_DO_CHANGE_SPEED sets that speed. MAV_CMD_NAV_RETURN_TO_LAUNCH
  (or DO_SET_MODE AUTO.RTL): climb to RTL_RETURN_ALT above home (if lower), fly home, descend to
  RTL_DESCEND_ALT, land there (PX4's rtl.cpp, without its RTL_MIN_DIST shortcut and land delay).
Time is simulated: `advance(dt)` moves the vehicle; `run(rate, stop)` paces it
against the wall clock at `rate` x real time.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from services.vehicle_sim.mavlink_link import (PX4_LOCAL_PORT, PX4_MAIN, PX4_OFFBOARD_PORT, UdpMavlink,
                                               enu_to_ned, ned_to_enu, px4_custom_mode, px4_mode_name,
                                               yaw_ned_to_enu)
from services.vehicle_sim.hold import braking_hold
from services.vehicle_sim.legs import Battery, StraightLeg
from services.vehicle_sim.missions import MissionStore, fence_from_items, fence_plan
from services.vehicle_sim.px4_params import (HASH_CHECK, UINT32, ParameterStore, TABLE, decode_value,
                                             encode_value, gradual)
from services.vehicle_sim.quad import QuadParams, Quadrotor
from shared.fence import Fence
from shared.geo import GeoFrame
from shared.types import Setpoint

log = logging.getLogger("agpf.autopilot")

FORCE_MAGIC = 21196  # PX4's param2 that forces disarm in the air
DEFAULT_INTERVALS_S = {  # PX4's onboard-link stream rates
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1 / 30,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 1 / 100,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1 / 5,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1 / 5,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1 / 50,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1 / 10,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 1 / 10,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
# the model's sensors, present, enabled and healthy in SYS_STATUS (PX4's SYS_STATUS.hpp health components)
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_AHRS)
GPS_SATELLITES = 16
RTL_ACCEPT_M = 1.0  # an AUTO.RTL leg is flown when the vehicle is this close to its end
GEOFENCE_CHECK_S = 0.1  # how often the geofence is checked
ORBIT_MAX_RADIUS_M = 1000.0  # a larger radius is refused
MISSION_KINDS = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
                 "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL")
GLOBAL_FRAMES_RELATIVE = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True)
class AutopilotParams:
    """What is not a PX4 parameter; PX4's own (COM_OF_LOSS_T, MPC_LAND_SPEED, ...) are in px4_params.py."""
    failsafe_hold_s: float = 5.0  # after offboard loss: hold this long, then land
    system_id: int = 1
    component_id: int = 1


class InternalAutopilot:
    """PX4's behaviour towards an offboard companion, around the quadrotor core."""

    def __init__(self, home_enu=(0.0, 0.0, 0.0), quad_params: QuadParams | None = None,
                 params: AutopilotParams | None = None, local_port: int = PX4_LOCAL_PORT,
                 remote_port: int = PX4_OFFBOARD_PORT, px4_params: dict[str, float] | None = None, link=None,
                 ground=None, geo: GeoFrame | None = None, fence: Fence | None = None):
        """`home_enu`: where it boots (the local frame's origin, in the world's ENU); `ground(x, y, z)`: the height
        of the surface under the vehicle (World.ground_at: a roof it lands on), None: flat ground at 0; `geo`:
        the world's ENU on WGS-84 (World.geo); `fence`: the fence plan it boots with (World.geofence), as if a
        ground station had uploaded it."""
        self.params = params or AutopilotParams()
        base = quad_params or QuadParams()
        self.px4 = ParameterStore({**{n: getattr(base, n) for n in TABLE if hasattr(base, n)},
                                   "MAV_SYS_ID": self.params.system_id, **(px4_params or {})})
        self._quad_base = base
        self.quad = Quadrotor(self.px4.quad_params(base), position=home_enu)
        self.home = np.array(home_enu, dtype=float)  # the local frame's origin (LOCAL_POSITION_NED is from here)
        self.home_position = self.home.copy()  # HOME_POSITION: where it booted, then where it last armed
        self.geo = geo or GeoFrame()
        self.battery = Battery()
        self._leg: StraightLeg | None = None  # AUTO.LOITER's reposition, or AUTO.RTL's current leg
        self._leg_t = 0.0
        self._rtl_phase: str | None = None  # AUTO.RTL: climb, return, descend, land
        self._speed_mps: float | None = None  # DO_CHANGE_SPEED's (None: MPC_XY_CRUISE)
        self._yaw_rate: float | None = None  # offboard: the latest setpoint's yaw rate (rad/s, ENU), if any
        self._velocity_only = False  # ... and whether it gave no position (velocity control)
        self.missions = MissionStore()  # the mission, fence and rally plans (missions.py)
        if fence is not None and not fence.empty:
            self.missions.plans[mavlink.MAV_MISSION_TYPE_FENCE] = fence_plan(fence, self.geo)
        self._mission_seq = 0  # the current mission item
        self._mission_version = -1  # the plan it belongs to
        self._mission_step: dict | None = None  # how the current item is being flown
        # (seq, command, sim time, position, the leg's target) of each item reached
        self.mission_reached: list[tuple] = []
        self._fence: tuple | None = None  # (plan version, the fence plan's areas)
        self._orbit: dict | None = None  # POSCTL.ORBIT: centre, height, radius, sense, speed, yaw behaviour
        self._fence_next_s = 0.0
        self._breached = False
        self.ground = ground
        self.link = link or UdpMavlink(local_port, remote_port, self.params.system_id, self.params.component_id)
        self._requester = (0, 0)  # the system and component of the message being handled
        self.armed = False
        self.mode = ("AUTO", "LOITER")  # PX4 boots into hold
        self.time_s = 0.0
        self.intervals = dict(DEFAULT_INTERVALS_S)
        self._next_send = {mid: 0.0 for mid in self.intervals}
        self.offboard_sp: Setpoint | None = None
        self._sp_last_s = -math.inf
        self._hold_sp: Setpoint | None = None
        self._failsafe_since: float | None = None
        self._takeoff_alt: float | None = None
        self._land_xy: np.ndarray | None = None  # where AUTO.LAND began: x, y are held there
        self._param_queue: list[str] = []  # what a PARAM_REQUEST_LIST still has to send
        self.landed = True  # the land detector's verdict (PX4 boots on the ground)
        self._contact_since: float | None = 0.0  # ground contact began (None: in the air)
        self._landed_since: float | None = None  # when a landing after a flight was detected
        self.events: list[tuple[float, str]] = []

    # ---------------------------------------------------------------- state

    @property
    def mode_name(self) -> str:
        return px4_mode_name(px4_custom_mode(*self.mode))

    def _event(self, what: str) -> None:
        self.events.append((self.time_s, what))
        log.info("t=%.2f %s", self.time_s, what)

    def _hold_here(self) -> Setpoint:
        p = self.quad.state.position
        return Setpoint(p.copy(), np.zeros(3), None, None)

    # ---------------------------------------------------------------- commands

    def _ack(self, command: int, result: int) -> None:
        # addressed to whoever asked, as PX4's acks are (a ground station's link and the companion's apart)
        self.link.send(self.link.mav.command_ack_encode(command, result, 0, 0, *self._requester))

    def _handle_command(self, msg) -> None:
        c = msg.command
        M = mavlink
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                if self.armed:
                    return self._ack(c, M.MAV_RESULT_ACCEPTED)
                if not self.landed:  # arming check: on the ground
                    return self._ack(c, M.MAV_RESULT_DENIED)
                self.armed = True
                self.home_position = self.quad.state.position.copy()  # PX4's commander: home set at arming
                self._event("armed")
                return self._ack(c, M.MAV_RESULT_ACCEPTED)
            if self.landed or int(round(msg.param2)) == FORCE_MAGIC:
                self.armed = False
                self._event("disarmed")
                return self._ack(c, M.MAV_RESULT_ACCEPTED)
            return self._ack(c, M.MAV_RESULT_DENIED)
        if c == M.MAV_CMD_DO_SET_MODE:
            if int(msg.param1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED == 0:
                return self._ack(c, M.MAV_RESULT_UNSUPPORTED)
            main = int(msg.param2)
            if main == PX4_MAIN["OFFBOARD"]:
                if not self._offboard_signal_ok():
                    return self._ack(c, M.MAV_RESULT_TEMPORARILY_REJECTED)
                self._set_mode(("OFFBOARD", None))
                self._failsafe_since = None  # a companion that takes over again ends the failsafe
                return self._ack(c, M.MAV_RESULT_ACCEPTED)
            if main == PX4_MAIN["AUTO"]:
                sub = {3: "LOITER", 6: "LAND", 2: "TAKEOFF", 5: "RTL", 4: "MISSION"}.get(int(msg.param3))
                if sub is None:
                    return self._ack(c, M.MAV_RESULT_UNSUPPORTED)
                if sub == "TAKEOFF" and self._takeoff_alt is None:
                    self._takeoff_alt = self.home[2] + self.px4.get("MIS_TAKEOFF_ALT")
                if sub == "RTL":
                    return self._ack(c, self._return_to_launch())
                if sub == "MISSION":
                    return self._ack(c, self._start_mission())
                self._land_xy = None
                self._leg = None
                if sub == "LOITER":
                    self._hold_sp = self._hold_here()
                self._set_mode(("AUTO", sub))
                return self._ack(c, M.MAV_RESULT_ACCEPTED)
            return self._ack(c, M.MAV_RESULT_UNSUPPORTED)
        if c == M.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return self._ack(c, M.MAV_RESULT_TEMPORARILY_REJECTED)
            alt = msg.param7 if math.isfinite(msg.param7) and msg.param7 > 0 else self.px4.get("MIS_TAKEOFF_ALT")
            self._takeoff_alt = self.home[2] + float(alt)
            self._set_mode(("AUTO", "TAKEOFF"))
            return self._ack(c, M.MAV_RESULT_ACCEPTED)
        if c == M.MAV_CMD_NAV_LAND:
            self._land_xy = None
            self._leg = None
            self._set_mode(("AUTO", "LAND"))
            return self._ack(c, M.MAV_RESULT_ACCEPTED)
        if c == M.MAV_CMD_DO_REPOSITION:
            return self._ack(c, self._reposition(msg))
        if c == M.MAV_CMD_DO_CHANGE_SPEED:
            if math.isfinite(msg.param2) and msg.param2 > 0:
                self._speed_mps = min(float(msg.param2), self.quad.params.MPC_XY_VEL_MAX)
                if self._leg is not None:
                    self._leg.speed_mps = self._speed_mps
            return self._ack(c, M.MAV_RESULT_ACCEPTED)
        if c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._ack(c, self._return_to_launch())
        if c == M.MAV_CMD_MISSION_START:
            return self._ack(c, self._start_mission())
        if c == M.MAV_CMD_DO_ORBIT:
            return self._ack(c, self._start_orbit(msg))
        if c == M.MAV_CMD_GET_HOME_POSITION:
            self._ack(c, M.MAV_RESULT_ACCEPTED)
            return self.link.send(self._telemetry(M.MAVLINK_MSG_ID_HOME_POSITION, self.quad.state))
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, interval_us = int(msg.param1), msg.param2
            if interval_us < 0:
                self.intervals.pop(mid, None)
            elif interval_us > 0:
                interval = self.intervals[mid] = interval_us * 1e-6
                # streams run on multiples of their interval since boot: streams of one rate go out together
                self._next_send[mid] = math.ceil(self.time_s / interval - 1e-9) * interval
            return self._ack(c, M.MAV_RESULT_ACCEPTED)
        if c == M.MAV_CMD_REQUEST_MESSAGE:
            if int(msg.param1) in DEFAULT_INTERVALS_S:  # a stream's message, once now
                self._ack(c, M.MAV_RESULT_ACCEPTED)
                return self.link.send(self._telemetry(int(msg.param1), self.quad.state))
            if int(msg.param1) == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._ack(c, M.MAV_RESULT_ACCEPTED)
                caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                        | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
                self.link.send(self.link.mav.autopilot_version_encode(
                    caps, (1 << 24) | (14 << 16), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0))
                return None
            return self._ack(c, M.MAV_RESULT_UNSUPPORTED)
        return self._ack(c, M.MAV_RESULT_UNSUPPORTED)

    def _reposition(self, msg) -> int:
        """MAV_CMD_DO_REPOSITION (PX4's navigator): AUTO.LOITER flies to lat, lon (param5, 6), altitude param7
        (AMSL; above home in a relative frame; NaN: the current one) at the ground speed param1 (<= 0: the
        cruise speed), yaw param4 (deg; NaN: kept)."""
        M = mavlink
        if not self.armed or self.landed:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        p = self.quad.state.position
        x, y, z = self._global_point(msg.param5, msg.param6, msg.param7, getattr(msg, "frame", M.MAV_FRAME_GLOBAL),
                                     p)
        if not self._fence_allows([x, y, z]):  # PX4's navigator: a reposition outside the geofence is refused
            self._event("reposition outside the geofence: refused")
            return M.MAV_RESULT_DENIED
        speed = float(msg.param1) if math.isfinite(msg.param1) and msg.param1 > 0 else self._cruise()
        yaw = yaw_ned_to_enu(math.radians(msg.param4)) if math.isfinite(msg.param4) else None
        self._set_mode(("AUTO", "LOITER"))
        self._start_leg([x, y, z], speed, yaw)
        self._event(f"reposition to ({x:.1f}, {y:.1f}, {z:.1f}) at {speed:g} m/s")
        return M.MAV_RESULT_ACCEPTED

    def _start_orbit(self, msg) -> int:
        """MAV_CMD_DO_ORBIT (PX4's FlightTaskOrbit, mode POSCTL.ORBIT): round the centre (param5, 6; NaN or 0:
        here) at radius |param1| (> 0: clockwise), tangential speed param2 (NaN: 1 m/s), height param7 (AMSL;
        NaN: here); yaw by param3, ORBIT_YAW_BEHAVIOUR: 0 (NaN) the nose to the centre, 1 the heading it had, 2 and 4
        left as it is, 3 along the circle."""
        M = mavlink
        if not self.armed or self.landed:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        p = self.quad.state.position
        radius = float(msg.param1) if math.isfinite(msg.param1) and abs(msg.param1) >= 1.0 else None
        if radius is None or abs(radius) > ORBIT_MAX_RADIUS_M:
            return M.MAV_RESULT_DENIED
        cx, cy, z = self._global_point(msg.param5, msg.param6, msg.param7, M.MAV_FRAME_GLOBAL, p)  # height AMSL
        speed = float(msg.param2) if math.isfinite(msg.param2) and msg.param2 > 0 else 1.0
        self._set_mode(("POSCTL", "ORBIT"))
        self._orbit = {"centre": np.array([cx, cy]), "z": float(z), "radius": abs(radius),
                       "sense": -1.0 if radius > 0 else 1.0,  # clockwise seen from above: the ENU angle falls
                       "speed": min(speed, self.quad.params.MPC_XY_VEL_MAX),
                       "yaw": 0 if not math.isfinite(msg.param3) else int(msg.param3),
                       "yaw0": float(self.quad.state.yaw_rad)}
        return M.MAV_RESULT_ACCEPTED

    def _orbit_setpoint(self, p) -> Setpoint:
        """The point of the circle at the vehicle's angle, the tangential velocity and the centripetal acceleration
        as feed-forward: the position loop corrects only the radial error, and the vehicle joins the circle from
        wherever it is."""
        o = self._orbit
        d = p[:2] - o["centre"]
        angle = math.atan2(d[1], d[0]) if np.hypot(*d) > 1e-6 else 0.0
        r = o["radius"]
        radial = np.array([math.cos(angle), math.sin(angle)])
        tangent = o["sense"] * np.array([-math.sin(angle), math.cos(angle)])
        pos = np.array([*(o["centre"] + r * radial), o["z"]])
        vel = np.array([*(o["speed"] * tangent), 0.0])
        acc = np.array([*(-(o["speed"] ** 2 / r) * radial), 0.0])
        yaw = {0: math.atan2(-radial[1], -radial[0]), 1: o["yaw0"],
               3: math.atan2(tangent[1], tangent[0])}.get(o["yaw"])
        return Setpoint(pos, vel, acc, yaw)

    def _cruise(self) -> float:
        return self._speed_mps if self._speed_mps is not None else self.px4.get("MPC_XY_CRUISE")

    def _start_leg(self, target, speed_mps: float, yaw=None) -> None:
        """A straight leg from where the vehicle is (StraightLeg), braked at half MPC_ACC_HOR."""
        self._leg = StraightLeg(self.quad.state.position, target, min(speed_mps, self.quad.params.MPC_XY_VEL_MAX),
                                0.5 * self.quad.params.MPC_ACC_HOR, yaw)
        self._leg_t = self.time_s

    def _return_to_launch(self) -> int:
        """AUTO.RTL (PX4's rtl.cpp): climb, return, descend, land at home."""
        if not self.armed or self.landed:
            return mavlink.MAV_RESULT_DENIED
        p = self.quad.state.position
        z = max(p[2], self.home_position[2] + self.px4.get("RTL_RETURN_ALT"))
        self._set_mode(("AUTO", "RTL"))
        self._rtl_phase = "climb"
        self._start_leg([p[0], p[1], z], self.px4.get("MPC_Z_V_AUTO_UP"))
        self._land_xy = None
        return mavlink.MAV_RESULT_ACCEPTED

    def _rtl_next(self) -> None:
        """The next leg of AUTO.RTL once this one is flown."""
        h = self.home_position
        if self._rtl_phase == "climb":
            self._rtl_phase = "return"
            self._start_leg([h[0], h[1], self._leg.target[2]], self._cruise())
        elif self._rtl_phase == "return":
            self._rtl_phase = "descend"
            self._start_leg([h[0], h[1], min(self._leg.target[2], h[2] + self.px4.get("RTL_DESCEND_ALT"))],
                            self.px4.get("MPC_Z_V_AUTO_DN"))
        else:
            self._rtl_phase, self._leg = "land", None
            self._land_xy = h[:2].copy()

    def _leg_setpoint(self) -> Setpoint:
        sp = self._leg.advance(max(self.time_s - self._leg_t, 0.0))
        self._leg_t = self.time_s
        return sp

    def _set_mode(self, mode) -> None:
        if mode != self.mode:
            self.mode = mode
            self._leg, self._rtl_phase = None, None  # a reposition or a return ends with its mode
            self._event(f"mode {self.mode_name}")

    def _handle_setpoint(self, msg) -> None:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, or MAV_FRAME_BODY_NED for velocity and
        acceleration (forward, right, down: turned by the vehicle's yaw, as PX4's mavlink_receiver.cpp does; a
        body-frame position is not taken), with yaw or yaw rate."""
        body = msg.coordinate_frame == mavlink.MAV_FRAME_BODY_NED
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED and not body:
            return  # PX4 takes more frames; this autopilot these two
        mask = msg.type_mask
        if body and not mask & 0b111:
            return
        turn = self.quad.state.yaw_rad - math.pi / 2 if body else 0.0  # body x forward: NED north when yaw 0

        def ned(x, y, z):
            v = ned_to_enu((x, y, z))
            return np.array([v[0] * math.cos(turn) - v[1] * math.sin(turn),
                             v[0] * math.sin(turn) + v[1] * math.cos(turn), v[2]]) if body else v
        pos = None if mask & 0b111 else ned_to_enu((msg.x, msg.y, msg.z)) + self.home  # local frame: from home
        vel = None if mask & 0b111000 else ned(msg.vx, msg.vy, msg.vz)
        acc = None if mask & 0b111000000 else ned(msg.afx, msg.afy, msg.afz)
        yaw = None if mask & (1 << 10) else yaw_ned_to_enu(msg.yaw)
        rate = None if mask & (1 << 11) or yaw is not None else -float(msg.yaw_rate)  # NED clockwise: ENU minus
        values = [v for v in (pos, vel, acc) if v is not None]
        if not values or not all(np.all(np.isfinite(v)) for v in values) or (yaw is not None and not math.isfinite(yaw)) \
                or (rate is not None and not math.isfinite(rate)):
            return  # PX4 ignores setpoints it cannot use
        self._velocity_only = pos is None
        if pos is None:  # velocity control: no position to hold (the position loop follows the vehicle)
            pos = self.quad.state.position.copy()
        self._sp_last_s = self.time_s
        self._yaw_rate = rate
        self.offboard_sp = Setpoint(pos, vel, acc, yaw)

    def _offboard_signal_ok(self) -> bool:
        """PX4's offboardCheck.cpp: available while the latest setpoint is younger than COM_OF_LOSS_T."""
        return self.offboard_sp is not None and self.time_s - self._sp_last_s <= self.px4.get("COM_OF_LOSS_T")

    # ---------------------------------------------------------------- parameters (PX4's mavlink_parameters.cpp)

    def _param_value(self, name: str):
        p = TABLE[name]
        return self.link.mav.param_value_encode(name.encode(), encode_value(self.px4.get(name), p.type), p.type,
                                                len(TABLE), self.px4.index(name))

    def _for_me(self, msg) -> bool:
        return msg.target_system == self.params.system_id and msg.target_component in (0, self.params.component_id)

    def _handle_param(self, msg) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            self._param_queue = [HASH_CHECK] + self.px4.names  # sent a burst per step, like PX4's send()
            return
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\x00")
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                name = self.px4.names[msg.param_index] if msg.param_index < len(TABLE) else None
            elif name == HASH_CHECK:
                return self.link.send(self._hash_value())
            if name in TABLE:
                self.link.send(self._param_value(name))
            else:
                log.warning("unknown parameter %r requested: no answer (as PX4)", name)
            return
        if kind == "PARAM_SET":
            if name not in TABLE or msg.param_type != TABLE[name].type:
                log.warning("PARAM_SET %s refused: unknown, or type %d (no answer, as PX4)", name, msg.param_type)
                return
            why = self.px4.set(name, decode_value(msg.param_value, msg.param_type), msg.param_type)
            if why:
                log.warning("PARAM_SET %s refused: %s (the current value is sent back)", name, why)
            else:
                self._event(f"param {name} = {self.px4.get(name):g}")
                self._apply_params()
            self.link.send(self._param_value(name))  # the spec: always answer a write with the value now held

    def _hash_value(self):
        return self.link.mav.param_value_encode(HASH_CHECK.encode(), encode_value(self.px4.hash(), UINT32), UINT32,
                                                len(TABLE), 0xFFFF)  # index -1 as uint16

    def _apply_params(self) -> None:
        """A set parameter takes effect at once: the quad core's gains and limits are rebuilt."""
        self.quad.set_params(self.px4.quad_params(self._quad_base))

    def _send_params(self, burst: int = 20) -> None:
        queue = self._param_queue
        while queue and burst > 0:
            name = queue.pop(0)
            self.link.send(self._hash_value() if name == HASH_CHECK else self._param_value(name))
            burst -= 1

    # ---------------------------------------------------------------- the loop

    def handle_incoming(self) -> None:
        for msg in self.link.receive():
            kind = msg.get_type()
            self._requester = (msg.get_srcSystem(), msg.get_srcComponent())
            if kind == "COMMAND_LONG":
                if msg.target_system in (0, self.params.system_id):
                    self._handle_command(msg)
            elif kind == "COMMAND_INT":
                if msg.target_system in (0, self.params.system_id):
                    self._handle_command(_CommandFields(msg))
            elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                if msg.target_system in (0, self.params.system_id):
                    self._handle_setpoint(msg)
            elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
                if self._for_me(msg):
                    self._handle_param(msg)
            elif kind in MISSION_KINDS:
                if self._for_me(msg):
                    for out in self.missions.handle(msg, self.link.mav, self.time_s):
                        self.link.send(out)
            elif kind == "MISSION_SET_CURRENT":
                if self._for_me(msg) and 0 <= msg.seq < self._mission_count():
                    self._mission_seq, self._mission_step = int(msg.seq), None
                    self._mission_version = self.missions.version
                    self._send_mission_current()

    def _setpoint_now(self) -> Setpoint:
        """What the vehicle flies in its current mode (offboard failsafe included)."""
        P = self.params
        main, sub = self.mode
        if main == "OFFBOARD":
            if self._offboard_signal_ok():
                sp = self.offboard_sp
                if self._velocity_only or self._yaw_rate:
                    # velocity control, as PX4's with the position NaN: the position setpoint is where the vehicle
                    # is, so the velocity is the command's; a yaw rate leads the yaw by rate x its time constant
                    pos = self.quad.state.position.copy() if self._velocity_only else sp.position
                    yaw = self.quad.state.yaw_rad + self._yaw_rate * self.quad.params.yaw_tau_s if self._yaw_rate \
                        else sp.yaw_rad
                    return Setpoint(pos, sp.velocity, sp.acceleration, yaw)
                return sp
            self._event("offboard signal lost: hold")
            self._failsafe_since = self.time_s
            self._hold_sp = None  # brake first, then hold where it stopped (PX4's hold)
            self._set_mode(("AUTO", "LOITER"))
            main, sub = self.mode
        if main == "AUTO" and sub == "LOITER":
            if self._failsafe_since is not None and self.time_s - self._failsafe_since >= P.failsafe_hold_s:
                self._event("failsafe: land")
                self._failsafe_since = None
                self._set_mode(("AUTO", "LAND"))
                return self._setpoint_now()
            if self._leg is not None:  # a reposition: to its target, then held there
                return self._leg_setpoint()
            if self._hold_sp is None:
                sp, latched = braking_hold(self.quad.state.position, self.quad.state.velocity, None,
                                           self.quad.params.MPC_ACC_HOR)
                if latched is None:
                    return sp
                self._hold_sp = sp
            return self._hold_sp
        p = self.quad.state.position
        if main == "AUTO" and sub == "TAKEOFF":
            if p[2] >= self._takeoff_alt - 0.1:
                self._hold_sp = Setpoint(np.array([p[0], p[1], self._takeoff_alt]), np.zeros(3))
                self._set_mode(("AUTO", "LOITER"))
                return self._hold_sp
            target = np.array([p[0], p[1], min(self._takeoff_alt, p[2] + 0.5)])
            return Setpoint(target, np.array([0, 0, self.px4.get("MPC_TKO_SPEED")]))
        if main == "AUTO" and sub == "RTL" and self._rtl_phase != "land":
            if self._leg.reached(p, RTL_ACCEPT_M):
                self._rtl_next()
            if self._leg is not None:
                return self._leg_setpoint()
        if main == "AUTO" and sub == "MISSION":
            return self._mission_setpoint(p)
        if main == "POSCTL" and sub == "ORBIT":
            return self._orbit_setpoint(p)
        if main == "AUTO" and sub in ("LAND", "RTL"):
            return self._land_setpoint(p)
        return self._hold_here()

    def _land_setpoint(self, p) -> Setpoint:
        if self._land_xy is None:
            self._land_xy = p[:2].copy()
        # FlightTaskAuto::_prepareLandSetpoints: x, y held, z by velocity only (its position is the vehicle's)
        speed = gradual(p[2] - self.home[2], self.px4.get("MPC_LAND_ALT2"), self.px4.get("MPC_LAND_ALT1"),
                        self.px4.get("MPC_LAND_SPEED"), self.px4.get("MPC_Z_V_AUTO_DN"))
        return Setpoint(np.array([*self._land_xy, p[2]]), np.array([0.0, 0.0, -speed]))

    # ---------------------------------------------------------------- AUTO.MISSION (PX4's navigator mission.cpp)

    def _start_mission(self) -> int:
        if not self.missions.plans[mavlink.MAV_MISSION_TYPE_MISSION]:
            return mavlink.MAV_RESULT_DENIED
        if self._mission_version != self.missions.version or self._mission_seq >= self._mission_count():
            self._mission_version, self._mission_seq = self.missions.version, 0
        self._set_mode(("AUTO", "MISSION"))
        self._mission_step = None
        self._send_mission_current()
        return mavlink.MAV_RESULT_ACCEPTED

    def _mission_count(self) -> int:
        return len(self.missions.plans[mavlink.MAV_MISSION_TYPE_MISSION])

    def _global_point(self, lat: float, lon: float, alt: float, frame: int, p) -> np.ndarray:
        """A command's or a mission item's position in the world's ENU: lat, lon (NaN or 0, 0: here), alt above
        home in a relative frame, above mean sea level in a global one, else (or NaN) the current height."""
        M = mavlink
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0 and lon == 0):
            x, y = p[0], p[1]
        else:
            x, y, _ = self.geo.to_enu(lat, lon, 0.0)
        if not math.isfinite(alt):
            z = p[2]
        elif frame in GLOBAL_FRAMES_RELATIVE:
            z = self.home_position[2] + alt
        elif frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
            z = alt - self.geo.alt_m
        else:
            z = p[2]
        return np.array([x, y, z])

    def _mission_reached(self, p) -> None:
        seq = self._mission_seq
        items = self.missions.plans[mavlink.MAV_MISSION_TYPE_MISSION]
        command = items[seq].command if seq < len(items) else -1
        target = self._leg.target.copy() if self._leg is not None else None
        self.mission_reached.append((seq, command, self.time_s, np.array(p, dtype=float), target))
        self.link.send(self.link.mav.mission_item_reached_encode(seq))
        self._mission_seq += 1
        self._mission_step = None
        self._send_mission_current()

    def _send_mission_current(self) -> None:
        self.link.send(self._telemetry(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, self.quad.state))

    def _mission_setpoint(self, p) -> Setpoint:
        """The current item flown: a waypoint (its acceptance radius, else NAV_ACC_RAD; held param1 s), a take-off,
        a landing, a return, a change of speed; an implicit take-off to MIS_TAKEOFF_ALT when it starts landed."""
        M = mavlink
        items = self.missions.plans[M.MAV_MISSION_TYPE_MISSION]
        if self._mission_version != self.missions.version:  # a new plan during the flight: from its start
            self._mission_version, self._mission_seq, self._mission_step = self.missions.version, 0, None
        if not self.armed:
            return self._hold_here()
        while self._mission_step is None and self._mission_seq < len(items):
            item = items[self._mission_seq]
            target = self._global_point(item.x * 1e-7, item.y * 1e-7, item.z, item.frame, p)
            if self.landed and item.command != M.MAV_CMD_NAV_TAKEOFF:
                self._start_leg([p[0], p[1], self.home_position[2] + self.px4.get("MIS_TAKEOFF_ALT")],
                                self.px4.get("MPC_TKO_SPEED"))
                self._mission_step = {"kind": "implicit_takeoff", "radius": 0.3, "hold_s": 0.0}
            elif item.command == M.MAV_CMD_NAV_WAYPOINT:
                self._start_leg(target, self._cruise())
                radius = item.params[1] if item.params[1] > 0 else self.px4.get("NAV_ACC_RAD")
                self._mission_step = {"kind": "waypoint", "radius": radius, "hold_s": max(item.params[0], 0.0)}
            elif item.command == M.MAV_CMD_NAV_TAKEOFF:
                self._start_leg([p[0], p[1], target[2]], self.px4.get("MPC_TKO_SPEED"))
                self._mission_step = {"kind": "takeoff", "radius": 0.3, "hold_s": 0.0}
            elif item.command == M.MAV_CMD_NAV_LAND:
                self._start_leg([target[0], target[1], p[2]], self._cruise())
                self._mission_step = {"kind": "land", "radius": 0.3, "hold_s": 0.0, "xy": target[:2]}
            elif item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._mission_reached(p)
                self._return_to_launch()
                return self._setpoint_now()
            else:
                if item.command == M.MAV_CMD_DO_CHANGE_SPEED and math.isfinite(item.params[1]) and item.params[1] > 0:
                    self._speed_mps = min(item.params[1], self.quad.params.MPC_XY_VEL_MAX)
                self._mission_reached(p)  # a DO item: done as it is met
        step = self._mission_step
        if step is None:  # flown to its end: hold there, as PX4 loiters after the last item
            if self._leg is None:
                self._start_leg(p, 0.0)
            return self._leg_setpoint()
        if step["kind"] == "landing":
            return self._land_setpoint(p)
        sp = self._leg_setpoint()
        if self._leg.reached(p, step["radius"]):
            if step["kind"] == "implicit_takeoff":
                self._mission_step = None
            elif step["kind"] == "land":
                step["kind"], self._land_xy = "landing", np.array(step["xy"], dtype=float)
            elif step.setdefault("since", self.time_s) + step["hold_s"] <= self.time_s:
                self._mission_reached(p)
        return sp

    # ---------------------------------------------------------------- the geofence (PX4's Geofence.cpp)

    def _check_fence(self) -> None:
        """At GEOFENCE_CHECK_S: outside the fence plan's areas, or beyond GF_MAX_HOR_DIST / GF_MAX_VER_DIST of home,
        GF_ACTION (once a breach, until the vehicle is back inside)."""
        if self.time_s < self._fence_next_s:
            return
        self._fence_next_s = self.time_s + GEOFENCE_CHECK_S
        if not self.armed or self.landed:
            self._breached = False
            return
        p = self.quad.state.position
        ok = self._fence_allows(p)
        if ok or self._breached:
            self._breached = not ok
            return
        self._breached = True
        action = int(self.px4.get("GF_ACTION"))
        self._event(f"geofence breached (GF_ACTION {action})")
        self.link.send(self.link.mav.statustext_encode(mavlink.MAV_SEVERITY_CRITICAL, b"Geofence violation"))
        if action == 2:
            self._set_mode(("AUTO", "LOITER"))
            self._hold_sp, self._leg = None, None  # a reposition under way ends too: brake and hold
        elif action == 3:
            self._return_to_launch()
        elif action in (4, 5):
            self._land_xy = None
            self._set_mode(("AUTO", "LAND"))

    def _fence_allows(self, p) -> bool:
        """Inside the fence plan's areas and within GF_MAX_HOR_DIST / GF_MAX_VER_DIST of home (shared.fence: the
        rule the planners keep to as well)."""
        if self._fence is None or self._fence[0] != self.missions.version:
            items = self.missions.plans[mavlink.MAV_MISSION_TYPE_FENCE]
            self._fence = (self.missions.version, fence_from_items(items, self.geo).areas)
        fence = Fence.with_limits(self._fence[1], self.home_position, self.px4.get("GF_MAX_HOR_DIST"),
                                  self.px4.get("GF_MAX_VER_DIST"))
        return fence.allows(float(p[0]), float(p[1]), float(p[2]))

    def _detect_landing(self) -> None:
        """PX4's land detector, simplified: landed after LNDMC_TRIG_TIME of ground contact, in the air at once
        when the vehicle leaves the ground; auto-disarm COM_DISARM_LAND after landing."""
        contact = self.quad.on_ground
        if not contact:
            self._contact_since = None
            if self.landed:
                self.landed = False
                self._landed_since = None
            return
        if self._contact_since is None:
            self._contact_since = self.time_s
        if not self.landed and self.time_s - self._contact_since >= self.px4.get("LNDMC_TRIG_TIME") - 1e-9:
            self.landed = True
            self._landed_since = self.time_s
            self._event("land detected")
        disarm_after = self.px4.get("COM_DISARM_LAND")
        if self.armed and self._landed_since is not None and disarm_after >= 0 \
                and self.time_s - self._landed_since >= disarm_after - 1e-9:
            self.armed = False
            self._landed_since = None
            self._event("landed: disarmed")
            if self.mode == ("AUTO", "MISSION") and self._mission_step and self._mission_step["kind"] == "landing":
                self._mission_reached(self.quad.state.position)
            if self.mode in (("AUTO", "LAND"), ("AUTO", "RTL"), ("AUTO", "MISSION")):
                self._set_mode(("AUTO", "LOITER"))
                self._hold_sp, self._leg, self._rtl_phase = None, None, None

    def advance(self, dt_s: float) -> None:
        """Move simulated time on by dt_s (whole physics steps of the quad core).

        The autopilot's logic (commands in, the mode's setpoint, the land detector, telemetry out) runs at the
        start of each stretch that ends at the next telemetry instant; the quad core integrates that stretch at
        its own 250 Hz under the setpoint. Called a step at a time, it is a step at a time."""
        steps = int(round(dt_s / self.quad.dt_s))
        while steps > 0:
            self.handle_incoming()
            for out in self.missions.due(self.link.mav, self.time_s):
                self.link.send(out)
            self._check_fence()
            sp = self._setpoint_now()
            n = min(steps, self._steps_to_next_message())
            if self.ground is not None:
                self.quad.ground_z = self.ground(*self.quad.s[:3])
            self.quad.advance(sp, n * self.quad.dt_s, armed=self.armed)
            self.battery.advance(n * self.quad.dt_s, self.armed, self.px4.get("SIM_BAT_DRAIN"),
                                 self.px4.get("SIM_BAT_MIN_PCT") / 100.0)
            steps -= n
            self.time_s = self.quad.time_s
            self._detect_landing()
            self._send_telemetry()
            self._send_params()

    def advance_to_next_message(self) -> None:
        """Advance until the next telemetry message has gone out (what a companion waits for)."""
        self.advance(self._steps_to_next_message() * self.quad.dt_s)

    def _steps_to_next_message(self) -> int:
        """Physics steps until the next telemetry message is due (1 while a parameter list is being sent)."""
        if self._param_queue or not self._next_send:
            return 1
        due = min(self._next_send.get(mid, self.time_s) for mid in self.intervals)
        return max(int(math.ceil((due - self.time_s) / self.quad.dt_s - 1e-9)), 1)

    def _send_telemetry(self) -> None:
        st = None  # the vehicle's state of this instant, made once for every message due
        for mid, interval in self.intervals.items():
            due = self._next_send.get(mid, 0.0)
            if self.time_s + 1e-9 >= due:
                nxt = due + interval  # keeps the average rate on the 4 ms physics grid
                self._next_send[mid] = nxt if nxt > self.time_s else self.time_s + interval
                st = self.quad.state if st is None else st
                msg = self._telemetry(mid, st)
                if msg is not None:
                    self.link.send(msg)

    def _telemetry(self, mid: int, st):
        M = mavlink
        mav = self.link.mav
        t_ms = int(self.time_s * 1000) & 0xFFFFFFFF
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
            return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                        px4_custom_mode(*self.mode), status)
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            p, v = enu_to_ned(st.position - self.home), enu_to_ned(st.velocity)
            return mav.local_position_ned_encode(t_ms, *map(float, p), *map(float, v))
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            # ENU roll/pitch/yaw -> NED (FRD body): roll keeps its sign, pitch and yaw flip
            return mav.attitude_encode(t_ms, float(st.roll_rad), float(-st.pitch_rad),
                                       float(math.remainder(yaw_ned_to_enu(st.yaw_rad), 2 * math.pi)), 0.0, 0.0, 0.0)
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            b = self.battery
            # MAV_SYS_STATUS_PREARM_CHECK: arming would pass now (the arming check: on the ground), or it is armed
            health = SENSORS | (M.MAV_SYS_STATUS_PREARM_CHECK if self.landed or self.armed else 0)
            return mav.sys_status_encode(SENSORS, SENSORS, health, 200, int(b.voltage_v * 1000),
                                         int(b.current_a * 100), int(math.ceil(b.remaining * 100)), 0, 0, 0, 0, 0, 0)
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self.geo.to_global(st.position)
            v = enu_to_ned(st.velocity)
            heading = math.degrees(yaw_ned_to_enu(st.yaw_rad)) % 360.0
            return mav.global_position_int_encode(
                t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                int(round((st.position[2] - self.home_position[2]) * 1000)),
                *(int(round(c * 100)) for c in v), int(round(heading * 100)) % 36000)
        if mid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon, alt = self.geo.to_global(st.position)
            speed = float(np.hypot(st.velocity[0], st.velocity[1]))
            cog = math.degrees(math.atan2(st.velocity[0], st.velocity[1])) % 360.0 if speed > 0.1 else 0.0
            return mav.gps_raw_int_encode(int(self.time_s * 1e6), M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                                          int(round(lon * 1e7)), int(round(alt * 1000)), 70, 100,
                                          int(round(speed * 100)), int(round(cog * 100)) % 36000, GPS_SATELLITES,
                                          int(round(alt * 1000)), 500, 800, 200, 0, 0)
        if mid == M.MAVLINK_MSG_ID_ALTITUDE:
            amsl = self.geo.alt_m + float(st.position[2])
            local = float(st.position[2] - self.home[2])
            relative = float(st.position[2] - self.home_position[2])
            ground = self.ground(*st.position) if self.ground is not None else 0.0
            return mav.altitude_encode(int(self.time_s * 1e6), amsl, amsl, local, relative,
                                       float(st.position[2] - ground), float(st.position[2] - ground))
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            h = self.home_position
            lat, lon, alt = self.geo.to_global(h)
            local = enu_to_ned(h - self.home)
            return mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                            *map(float, local), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                            int(self.time_s * 1e6))
        if mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            n = self._mission_count()
            state = M.MISSION_STATE_NO_MISSION if n == 0 else M.MISSION_STATE_COMPLETE if self._mission_seq >= n \
                else M.MISSION_STATE_ACTIVE if self.mode == ("AUTO", "MISSION") else M.MISSION_STATE_NOT_STARTED
            return mav.mission_current_encode(min(self._mission_seq, max(n - 1, 0)), n, state)
        if mid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            b = self.battery
            cells = [b.cell_mv] * b.CELLS + [0xFFFF] * (10 - b.CELLS)
            return mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 0x7FFF, cells,
                                             int(b.current_a * 100), int(b.consumed_mah), -1,
                                             int(math.ceil(b.remaining * 100)))
        if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            if self.landed:
                landed = M.MAV_LANDED_STATE_ON_GROUND
            elif self.mode == ("AUTO", "TAKEOFF"):
                landed = M.MAV_LANDED_STATE_TAKEOFF
            elif self.mode == ("AUTO", "LAND"):
                landed = M.MAV_LANDED_STATE_LANDING
            else:
                landed = M.MAV_LANDED_STATE_IN_AIR
            return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)
        return None

    def run(self, rate: float = 1.0, stop: threading.Event | None = None, step_s: float = 0.004,
            until_s: float = math.inf) -> None:
        """Pace simulated time at `rate` x the wall clock until `stop` is set (or until_s of sim time)."""
        run_together([self], rate, stop, step_s, until_s)

    def close(self) -> None:
        self.link.close()


MAX_LAG_S = 0.25  # sim time the pacing catches up at most (a quarter of COM_OF_LOSS_T); behind by more, it slows


def run_together(autopilots: list[InternalAutopilot], rate: float = 1.0, stop: threading.Event | None = None,
                 step_s: float = 0.004, until_s: float = math.inf) -> None:
    """Pace several autopilots on one simulated clock at `rate` x the wall clock (a fleet: PX4 SITL instances
    in lockstep under one simulator), until `stop` is set or until_s of sim time.

    [decision] A stalled thread (the GIL, a busy machine) does not catch up in one burst: sim time that ran
    ahead of the messages buffered meanwhile aged the companion's setpoints past COM_OF_LOSS_T within the
    burst (an offboard loss at 4x real time under MAVSDK). Behind by more than MAX_LAG_S, the clock drops the
    difference: the simulation runs slower than asked, never without its inputs."""
    stop = stop or threading.Event()
    wall0 = time.monotonic()
    sim0 = autopilots[0].time_s
    while not stop.is_set() and autopilots[0].time_s < until_s:
        now = autopilots[0].time_s
        target = min(sim0 + rate * (time.monotonic() - wall0), until_s)
        if target - now > MAX_LAG_S:
            sim0 -= target - now - MAX_LAG_S
            target = now + MAX_LAG_S
        steps = int((target - now) / step_s + 1e-9)
        if steps > 0:
            for autopilot in autopilots:
                autopilot.advance(steps * step_s)
        else:
            time.sleep(min(step_s / rate, 0.002))


class _CommandFields:
    """A COMMAND_INT read as a COMMAND_LONG: x, y (degE7 in a global frame) as param5, param6, z as param7."""

    def __init__(self, msg):
        self.command, self.frame = msg.command, msg.frame
        self.param1, self.param2, self.param3, self.param4 = msg.param1, msg.param2, msg.param3, msg.param4
        self.param5, self.param6, self.param7 = msg.x * 1e-7, msg.y * 1e-7, msg.z
        self.target_system, self.target_component = msg.target_system, msg.target_component
