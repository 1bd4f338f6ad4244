"""Vehicle service: the MAVLink offboard client (DESIGN.md 5) and, by default, the internal autopilot.

Owns the simulated clock: publishes agpf/sim/clock every 20 ms of sim time
(the autopilot's boot time), vehicle/state from LOCAL_POSITION_NED, ATTITUDE and
HEARTBEAT, and flies the latest cmd/setpoint in OFFBOARD after taking off to
the world's altitude; lands when planner_local's fresh setpoints say
GOAL_REACHED (their `mode`: they hold the goal) and the vehicle is within
GOAL_TOLERANCE_M of that setpoint. Setpoints are planner_local's own key
(under --secure nobody else may put it), stream at 50 Hz and pass the guard,
so no single event, forged or lost, decides a landing. It takes off
only when the system can fly it: a fresh setpoint from planner_local, which
streams them only once it is up, warm and has a global path for the current
goal. When the planner's setpoints go
stale (older than 0.3 s of sim time) it brakes and holds where it stopped
(hold.py); a setpoint off the map, too fast or from the future never reaches
the autopilot (guard.py). Each state names when the mission started
(`mission_start_s`, world time 0), so a restarted service knows it too.
`--autopilot udp:HOST:PORT` binds that port and talks to PX4 SITL instead
(PX4's offboard port is 14540).
"""

from __future__ import annotations

import logging
import sys
import threading
import time

import numpy as np

from runtime.service import run_service
from services.vehicle_sim.autopilot import InternalAutopilot
from services.vehicle_sim.guard import is_fresh, setpoint_problem
from services.vehicle_sim.hold import braking_hold
from services.vehicle_sim.offboard import MissionSequencer, OffboardClient
from shared import messages as m
from shared.planning.params import LANDING_GOAL_TOL_M
from shared.types import VehicleState

log = logging.getLogger("agpf.vehicle_sim")
SETPOINT_PERIOD_S = 0.02
STALE_S = 0.3  # ~10 missed setpoints: the vehicle stops within the 0.8 m the last local path was checked for
HOLD_BRAKE_MPS2 = 3.0  # braking deceleration (PX4's MPC_ACC_HOR default)
FAILSAFE_MODES = ("AUTO.LOITER", "AUTO.LAND", "AUTO.RTL", "POSCTL", "ALTCTL")  # the autopilot took over
GOAL_TOLERANCE_M = LANDING_GOAL_TOL_M  # GOAL_REACHED is believed only this close to the goal


def main(ctx) -> int:
    world = ctx.world
    origin = np.array([world.start[0], world.start[1], 0.0])
    spec = ctx.args.autopilot
    if spec == "internal":
        client = OffboardClient(local_port=0, origin_enu=origin)
        autopilot = InternalAutopilot(home_enu=origin, local_port=0, remote_port=client.link.local_port)
        pilot_thread = threading.Thread(target=autopilot.run, kwargs={"rate": ctx.rate, "stop": ctx.stop},
                                        name="autopilot", daemon=True)
        pilot_thread.start()
    else:
        _, host, port = spec.split(":")
        client = OffboardClient(local_port=int(port), origin_enu=origin)
        autopilot = None
    seq = MissionSequencer(altitude_m=world.altitude_m, ready=False)
    clock_pub = ctx.bus.publisher("agpf/sim/clock")
    state_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/vehicle/state"))
    event_pub = ctx.bus.publisher(ctx.key("agpf/{vid}/event"))
    latest: dict = {"sp": None, "sp_stamp": -1.0, "sp_mode": None}
    lock = threading.Lock()

    def on_setpoint(key, msg):
        why = setpoint_problem(msg, ctx.t, world)
        if why:
            ctx.reject(key, why)  # never to the autopilot: the vehicle keeps the last good one, then holds
            return
        with lock:
            latest["sp"], latest["sp_stamp"] = m.setpoint_from_payload(msg), float(msg["stamp"])
            latest["sp_mode"] = msg.get("mode")

    ctx.bus.subscribe(ctx.key("agpf/{vid}/cmd/setpoint"), on_setpoint)
    next_tick = 0.0
    phase = None
    last_mode = None
    own_hold = None
    mission_start = None  # sim time of world time 0
    try:
        while not ctx.stop.is_set():
            client.poll(time.monotonic())
            t = client.time_boot_s
            if client.position is None or t + 1e-9 < next_tick:
                client.link.wait(0.05)  # sleeps until the autopilot's next message
                continue
            next_tick = t + SETPOINT_PERIOD_S
            ctx.t = t
            state = VehicleState(client.position, client.velocity, *client.attitude,
                                 landed=client.landed_state == 1)
            # the state of tick t before the tick itself: one session delivers in order, so whoever acts on
            # tick t (planner_local, sensor_sim) holds the state of t, in the live system and in a replay
            state_pub.put(m.vehicle_state_payload(t, 0, state, client.armed, client.mode or "UNKNOWN",
                                                  mission_start))
            clock_pub.put({"stamp": t, "rate": ctx.rate})
            with lock:
                planner_sp = latest["sp"] if is_fresh(latest["sp_stamp"], t, STALE_S) else None
                planner_mode = latest["sp_mode"]
            if seq.phase == "FLY" and not seq.land_requested and planner_sp is not None \
                    and at_goal(planner_mode, planner_sp.position, client.position):
                seq.land_requested = True
                log.info("t=%.2f planner_local holds the goal and the vehicle is there: landing", t)
            if not seq.ready and planner_sp is not None:  # planner_local streams only with a global path
                seq.ready = True
                log.info("t=%.2f planner_local flies a global path: taking off", t)
            if seq.phase == "FLY" and planner_sp is None:
                was_latched = own_hold is not None
                planner_sp, own_hold = braking_hold(client.position, client.velocity, own_hold, HOLD_BRAKE_MPS2)
                if own_hold is not None and not was_latched:
                    log.warning("t=%.2f no fresh setpoint for %.2f s: holding at %s", t, STALE_S,
                                np.round(own_hold, 2).tolist())
            elif planner_sp is not None:
                own_hold = None
            sp = seq.step(t, client, planner_sp)
            if sp is not None:
                client.send_setpoint(sp, int(t * 1000))
            if seq.phase == "FLY" and client.mode != last_mode and client.mode in FAILSAFE_MODES \
                    and not seq.land_requested:
                log.warning("t=%.2f the autopilot left OFFBOARD for %s", t, client.mode)
                event_pub.put({"stamp": t, "source": "vehicle_sim", "kind": "FAILSAFE",
                               "detail": {"mode": client.mode, "position": client.position.tolist()}})
            last_mode = client.mode
            if seq.phase == "FLY" and mission_start is None:
                mission_start = t  # world time 0: the vehicle at its altitude (DESIGN.md 3)
            if seq.phase != phase:
                event_pub.put({"stamp": t, "source": "vehicle_sim", "kind": "PHASE",
                               "detail": {"phase": seq.phase, "mode": client.mode}})
                if seq.phase == "DONE":
                    event_pub.put({"stamp": t, "source": "vehicle_sim", "kind": "LANDED", "detail": {}})
                phase = seq.phase
    finally:
        ctx.stop.set()
        if autopilot is not None:
            pilot_thread.join(timeout=2.0)
            autopilot.close()
        client.close()
    return 0


def at_goal(setpoint_mode: str | None, setpoint_position, position) -> bool:
    """Whether to land: planner_local's setpoint holds the goal (mode GOAL_REACHED) and the vehicle is there."""
    if setpoint_mode != "GOAL_REACHED" or position is None:
        return False
    return float(np.hypot(*(np.asarray(position[:2], dtype=float) - np.asarray(setpoint_position[:2])))) \
        <= GOAL_TOLERANCE_M


def cli(argv=None) -> int:
    return run_service("vehicle_sim", argv, main, __doc__,
                       lambda p: p.add_argument("--autopilot", default="internal",
                                                help="internal (default) or udp:HOST:PORT for PX4 SITL"))


if __name__ == "__main__":
    sys.exit(cli())
