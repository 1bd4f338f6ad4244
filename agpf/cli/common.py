"""What every `agpf` command shares: exit codes, the one-line JSON result, argument helpers, a tool's bus."""

from __future__ import annotations

import argparse
import json
import logging
import math
from pathlib import Path

import numpy as np

from runtime.bus import DEFAULT_ENDPOINT
from shared.errors import InputError
from shared.messages import json_default

log = logging.getLogger("agpf")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class UsageError(Exception):
    """Bad command-line usage (exit 2)."""


class Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors become one JSON line and exit 2 as well
        raise UsageError(message)


def emit(result: dict) -> None:
    """Print the result as one JSON line on stdout."""
    print(json.dumps(result, allow_nan=False, default=jsonable), flush=True)


jsonable = json_default  # numpy values in a result: the messages' own rule


def warn_limits(world) -> list[str]:
    """Warn (before a flight) of what of the world file is flown otherwise than it asks (World.limits)."""
    for why in world.limits:
        log.warning("%s: %s", world.name, why)
    return list(world.limits)


def warn_unseen(world, settings) -> list[str]:
    """Warn (before a flight) of the unknown obstacles the LiDAR cannot see: the planar LiDAR's reach into the flight
    band without crossing the scan plane (docs/algorithm.md §3.1); a 3-D LiDAR's, in 3-D flight, stay out of its
    vertical field of view until the route runs into them (§5.2). Returns their ids."""
    from shared.world.model import FLIGHT_BAND_M

    lidar = settings.get("lidar")
    if lidar.model != "planar":
        thin = world.thinner_than(lidar.min_obstacle_m)
        if thin:
            log.warning("%s of %s %s thinner than the %g m the safety envelope counts on seeing in the flight "
                        "band (lidar.min_obstacle_m): its speed in the open is set for thicker obstacles; set "
                        "lidar.min_obstacle_m lower", ", ".join(thin), world.name, "is" if len(thin) == 1 else "are",
                        lidar.min_obstacle_m)
        return _out_of_view(world, settings, lidar) if settings.get("global")[2].flies_volume(world) else []
    unseen = world.off_plane()
    if settings.get("global")[2].flies_volume(world):  # the plane of the scan moves with the vehicle
        hidden = [o.id for o in world.obstacles if not o.known]
        if hidden:
            log.warning("a 3-D flight with the planar LiDAR: it sees only its plane at the vehicle's height, so "
                        "%s of %s %s seen only where that plane cuts %s; a 3-D LiDAR sees above and below "
                        "(--set lidar.model=vlp16)", ", ".join(hidden), world.name,
                        "is" if len(hidden) == 1 else "are", "it" if len(hidden) == 1 else "them")
        return unseen
    if unseen:
        log.warning("the planar LiDAR cannot see %s of %s: %s into the flight band (altitude %g m +- %g m) "
                    "without crossing the scan plane; a 3-D LiDAR sees %s (--set lidar.model=vlp16)",
                    ", ".join(unseen), world.name, "it reaches" if len(unseen) == 1 else "they reach",
                    world.altitude_m, FLIGHT_BAND_M, "it" if len(unseen) == 1 else "them")
    return unseen


def _out_of_view(world, settings, lidar) -> list[str]:
    """Warn of `out_of_view`'s obstacles; returns their ids."""
    from shared.world.sight import out_of_view

    hidden = out_of_view(world, settings)
    sensor = lidar.spinning
    if hidden:
        log.warning("the %s sees %g..%g deg up and down: the first route in %s runs into %s, which stays out of that "
                    "view from everywhere the route goes before it, so the planners learn of %s too late (it climbs "
                    "or sinks onto %s); a LiDAR with a wider vertical view sees %s (--set lidar.model=mid360)",
                    lidar.model, min(sensor.elevations_deg), max(sensor.elevations_deg), world.name,
                    ", ".join(hidden), *(["it"] * 3 if len(hidden) == 1 else ["them"] * 3))
    return hidden


def finite_or_none(value: float):
    return value if value is not None and math.isfinite(value) else None


def parse_xy(text: str, name: str) -> np.ndarray:
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(name, f"expected x,y in metres, got {text!r}") from None
    if len(parts) not in (2, 3) or not all(math.isfinite(v) for v in parts):
        raise InputError(name, f"expected x,y in metres, got {text!r}")
    return np.array(parts[:2])


def add_settings_args(p) -> None:
    """`--set` and `--settings`: the one settings tree (`agpf settings` prints it)."""
    p.add_argument("--set", action="append", default=[], metavar="COMPONENT.NAME=VALUE",
                   help="a setting of the tree, e.g. local.K_V=0.5, local.plan_rate_hz=2, quad.MPC_XY_P=0.95, "
                        "noise=realistic (`agpf settings` lists them)")
    p.add_argument("--settings", metavar="FILE.toml", help="a settings file: one TOML table per component "
                   "([local] K_V = 0.5); --set items win")


def recording_arg(text: str) -> Path:
    from runtime.mcap_io import is_mcap

    path = Path(text)
    if not path.is_file():
        raise InputError("recording", f"{text!r} is not a file")
    if not is_mcap(path):
        raise InputError("recording", f"{text!r} is not an MCAP file (no MCAP magic at its start)")
    return path


def tool_bus(endpoint: str, config_file: str | None = None):
    from runtime.bus import ZenohBus, zenoh_config

    if config_file and not Path(config_file).is_file():
        raise InputError("--zenoh-config", f"{config_file!r} is not a file")
    try:
        return ZenohBus(zenoh_config("client", connect=[endpoint], config_file=config_file))
    except Exception as exc:  # zenoh.ZError: nobody listens there, or the router refused the login
        where = config_file or endpoint
        raise InputError("--connect", f"no Zenoh router answers (or it refused the login) at {where} "
                                      f"({str(exc).split('!')[0]})") from None


def add_connect(p, purpose: str = "") -> None:
    """--connect and --zenoh-config, as every tool that joins a running system takes them."""
    p.add_argument("--connect", default=DEFAULT_ENDPOINT, help=f"{purpose}the router (default {DEFAULT_ENDPOINT})")
    p.add_argument("--zenoh-config", help=f"{purpose}a Zenoh JSON5 config instead of --connect "
                                          "(e.g. the tool login of agpf up --secure)")
