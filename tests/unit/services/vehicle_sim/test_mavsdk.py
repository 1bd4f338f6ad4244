"""A real MAVLink client flies the internal autopilot the way MAVSDK's examples fly PX4 SITL.

MAVSDK-Python 4.x (the native binding, `mavsdk` in the test extra) connects as a ground station on the port
the autopilot sends to, reads telemetry, sets parameters through the parameter protocol, arms, takes off,
starts offboard right after one position setpoint (PX4's offboardCheck.cpp accepts that), flies position and
velocity setpoints, lands and sees the vehicle disarm. All on 127.0.0.1.
"""

import asyncio
import threading

import numpy as np
import pytest

from services.vehicle_sim.autopilot import InternalAutopilot
from tests.harness import free_udp_port as free_port

mavsdk = pytest.importorskip("mavsdk", minversion="4.0", reason="the test extra installs mavsdk 4.x")

RATE = 2.0  # sim time runs at 2x the wall clock: MAVSDK's own timers stay comfortable, the test stays short


@pytest.fixture
def autopilot():
    port = free_port()
    ap = InternalAutopilot(home_enu=(0.0, 0.0, 0.0), local_port=0, remote_port=port)
    stop = threading.Event()
    thread = threading.Thread(target=ap.run, kwargs={"rate": RATE, "stop": stop}, daemon=True)
    thread.start()
    yield ap, port
    stop.set()
    thread.join(timeout=5)
    ap.close()


async def _until(predicate, timeout_s: float, poll_s: float = 0.1):
    """Await predicate() (an async callable) until it is true; its last value."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while True:
        value = await predicate()
        if value or loop.time() > end:
            return value
        await asyncio.sleep(poll_s)


async def _fly(ap, port) -> dict:
    from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw
    from mavsdk.plugins.telemetry import LandedState

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    out = {}
    try:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(10.0)
        assert system is not None, "no autopilot discovered"
        out["autopilot"] = await system.autopilot_type()
        action, offboard = ActionAsync(system), OffboardAsync(system)
        telemetry, param = TelemetryAsync(system), ParamAsync(system)

        async def ned():
            return (await telemetry.position_velocity_ned()).position

        # parameters: PARAM_SET / PARAM_REQUEST_READ -> PARAM_VALUE, PX4 names, INT32 bytewise
        await action.set_takeoff_altitude(3.0)  # MIS_TAKEOFF_ALT
        out["takeoff_alt"] = await action.get_takeoff_altitude()
        out["land_speed"] = await param.get_param_float("MPC_LAND_SPEED")
        out["sys_id"] = await param.get_param_int("MAV_SYS_ID")
        await param.set_param_float("MPC_XY_VEL_MAX", 8.0)
        # arm, take off to MIS_TAKEOFF_ALT
        await action.arm()
        await action.takeoff()
        out["climbed"] = await _until(lambda: _near_down(ned, -3.0, 0.15), 15.0)
        # offboard as MAVSDK's examples start it: one setpoint, then start()
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
        await offboard.start()
        out["offboard_active"] = await offboard.is_active()
        await offboard.set_position_ned(PositionNedYaw(2.0, 0.0, -3.0, 0.0))
        out["reached_north"] = await _until(lambda: _near_north(ned, 2.0, 0.15), 15.0)
        east0 = (await ned()).east_m
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 0.0))
        await asyncio.sleep(2.0 / RATE)  # 2 s of sim time at 1 m/s east
        out["east_gain_m"] = (await ned()).east_m - east0
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.stop()
        await action.land()

        async def disarmed():
            return not await telemetry.armed()
        out["disarmed"] = await _until(disarmed, 20.0)
        out["landed_state"] = await telemetry.landed_state()
        out["final_down_m"] = (await ned()).down_m
        out["on_ground"] = LandedState.ON_GROUND
        out["px4"] = Autopilot.PX4
    finally:
        sdk.destroy()
    return out


async def _near_down(ned, down_m, tol_m):
    return abs((await ned()).down_m - down_m) < tol_m


async def _near_north(ned, north_m, tol_m):
    return abs((await ned()).north_m - north_m) < tol_m


def test_mavsdk_flies_the_internal_autopilot_like_px4_sitl(autopilot):
    ap, port = autopilot
    out = asyncio.run(_fly(ap, port))
    assert out["autopilot"] == out["px4"]
    assert out["takeoff_alt"] == pytest.approx(3.0) and ap.px4.get("MIS_TAKEOFF_ALT") == 3.0
    assert out["land_speed"] == pytest.approx(0.7) and out["sys_id"] == 1
    assert ap.quad.params.MPC_XY_VEL_MAX == 8.0  # a set parameter changes the model
    assert out["climbed"], "did not climb to MIS_TAKEOFF_ALT"
    assert out["offboard_active"], "offboard.start() right after one setpoint was refused"
    assert out["reached_north"], "did not fly the position setpoint"
    assert 1.2 < out["east_gain_m"] < 2.5  # ~2 m minus the spin-up
    assert out["disarmed"] and out["landed_state"] == out["on_ground"]
    assert abs(out["final_down_m"]) < 0.05
    events = [e for _, e in ap.events]
    assert "mode OFFBOARD" in events and "land detected" in events and events.index("land detected") \
        < events.index("landed: disarmed")
    t = {e: t for t, e in ap.events}
    assert t["landed: disarmed"] - t["mode AUTO.LAND"] >= 3.0 / 0.7  # 3 m at MPC_LAND_SPEED, then 1 s + 2 s
    assert np.isfinite(ap.quad.state.position).all()
