"""`agpf sim`, `up`, `autopilot`, `secure-config`: flying a mission, in one process or as the system."""

from __future__ import annotations

import json
import re
from pathlib import Path

from agpf.cli.common import (EXIT_FAILED, EXIT_OK, InputError, add_settings_args, emit, jsonable, log, warn_limits,
                             warn_unseen)
from runtime.bus import DEFAULT_ENDPOINT


def cmd_sim(args) -> int:
    from agpf.mission.simulate import run_sim, warm_up
    from services.settings import parse_tree
    from shared.world.model import load_world

    world = load_world(args.world)
    settings = parse_tree(args.set + ([f"local.planner={args.planner}"] if args.planner else []), args.settings)
    unseen, limited = warn_unseen(world, settings), warn_limits(world)
    warm_up()
    recording = None
    if args.record:
        from runtime.mcap_io import Recording
        recording = Recording(args.record, foxglove=True, world=world.document)
    try:
        run = run_sim(world, None, settings, record=recording)
    finally:  # what was recorded stays readable whatever happened
        if recording is not None:
            recording.finish()
    res = run.result
    if unseen:
        res["unseen_by_lidar"] = unseen
    if limited:
        res["world_limited"] = limited
    if recording is not None:
        res["record"] = str(args.record)
        log.info("%d messages recorded to %s", recording.count, args.record)
    log.info("%s on %s: %s%s; mission %.1f s (%.1f s of sim time with take-off and landing, %.2f s wall, "
             "x%.0f real time); min clearance %s m; modes %s",
             res["planner"], world.name, "reached the goal" if res["reached_goal"] else "did NOT reach the goal",
             ", COLLIDED" if res["collided"] else f" ({res['reason']})" if not res["reached_goal"] else "",
             res["sim_time_s"], res["sim_clock_s"], res["wall_s"], res["sim_clock_s"] / max(res["wall_s"], 1e-9),
             "n/a" if res["min_clearance_m"] is None else f"{res['min_clearance_m']:.2f}", res["modes"])
    log_fleet(res)
    if args.plot:
        from agpf.report.plotting import plot_sim
        plot_sim(world, run, Path(args.plot))
        log.info("plot written to %s", args.plot)
    if args.speed_plot:
        from agpf.report.plotting import plot_speed
        from services.planner_local.envelope import max_open_speed, speed_scaled

        local = settings.local_params()
        P = speed_scaled(local)
        plot_speed(world, run, Path(args.speed_plot), P.near_time_s, P.vehicle_radius_m,
                   max_open_speed(local), local.cruise_mps)
        log.info("speed plot written to %s", args.speed_plot)
    if args.out:
        full = {**res, "trajectory": run.trajectory.tolist(), "mode_changes": run.mode_changes}
        Path(args.out).write_text(json.dumps(full, default=jsonable) + "\n")
        log.info("result written to %s", args.out)
    emit(res)
    return EXIT_OK if res["reached_goal"] and not res["collided"] else EXIT_FAILED


def log_fleet(res: dict) -> None:
    """A fleet's line per vehicle and its closest approach (nothing for a single vehicle)."""
    if "vehicles" not in res:
        return
    for vid, v in res["vehicles"].items():
        log.info("  %s: %s%s, %.1f m in %.1f s, min clearance %s m", vid,
                 "at its goal" if v["reached_goal"] else "NOT at its goal", ", COLLIDED" if v["collided"] else "",
                 v["path_length_m"], v["sim_time_s"],
                 "n/a" if v["min_clearance_m"] is None else f"{v['min_clearance_m']:.2f}")
    sep = res.get("min_separation_m")
    log.info("  closest approach of two vehicles: %s", "n/a" if sep is None else
             f"{sep:.2f} m between their surfaces ({res['closest_approach'][1]} and {res['closest_approach'][2]})")


def cmd_up(args) -> int:
    from agpf.mission.supervisor import run_up
    from services.settings import parse_tree
    from shared.world.model import load_world

    world_arg = args.scenario or args.world
    world = load_world(world_arg)
    if not args.rate > 0:
        raise InputError("--rate", f"must be > 0, got {args.rate}")
    if args.autopilot != "internal" and not re.fullmatch(r"udp:[\w.\-]+:\d+", args.autopilot):
        raise InputError("--autopilot", f"expected internal or udp:HOST:PORT, got {args.autopilot!r}")
    if args.gcs is not None and (args.autopilot != "internal" or not 1 <= args.gcs <= 65535):
        raise InputError("--gcs", "a port 1-65535, with the internal autopilot (PX4 SITL has its own ground-station "
                                  f"link), got {args.gcs} with --autopilot {args.autopilot}")
    if args.view is not None and not 0 <= args.view <= 65535:
        raise InputError("--view", f"must be a port 0-65535, got {args.view}")
    if args.view is not None:
        log.info("the flight is served live to Foxglove at ws://127.0.0.1:%d (Open connection > Foxglove "
                 "WebSocket; layout: config/foxglove/agpf.json)", args.view)
    if args.local_workers is not None and args.local_workers < 1:
        raise InputError("--local-workers", f"must be >= 1, got {args.local_workers}")
    elsewhere = [v.strip() for v in args.elsewhere.split(",")] if args.elsewhere else []
    for v in elsewhere:
        if v not in world.vids or not world.vehicles:
            raise InputError("--elsewhere", f"{v!r} is not a vehicle of world {world.name!r} ({', '.join(world.vids)})")
    settings = parse_tree(args.set, args.settings)
    unseen, limited = warn_unseen(world, settings), warn_limits(world)
    res = run_up(world, world_arg, args.rate, args.record, args.autopilot, args.timeout, args.listen,
                 settings=settings.items(), secure=args.secure, view_port=args.view, workers=args.local_workers,
                 elsewhere=elsewhere, gcs_port=args.gcs)
    log.info("%s: %s; %s, min clearance %s m, %.0f s wall", world.name, res["reason"],
             ("every vehicle reached its goal" if res["reached_goal"] else "NOT every vehicle reached its goal")
             if "vehicles" in res else "reached the goal" if res["reached_goal"] else "did NOT reach the goal",
             "n/a" if res["min_clearance_m"] is None else f"{res['min_clearance_m']:.2f}", res["wall_s"])
    if unseen:
        res["unseen_by_lidar"] = unseen
    if limited:
        res["world_limited"] = limited
    log_fleet(res)
    emit(res)
    return EXIT_OK if res["reached_goal"] and not res["collided"] else EXIT_FAILED


def cmd_autopilot(args) -> int:
    """The internal autopilot alone, with PX4 SITL's port layout, until Ctrl-C."""
    import signal
    import threading

    from services.vehicle_sim.autopilot import InternalAutopilot
    from shared.world.model import load_world

    world = load_world(args.world)
    if not args.rate > 0:
        raise InputError("--rate", f"must be > 0, got {args.rate}")
    home = tuple(float(v) for v in world.boot_position)
    link = None
    if args.gcs_port is not None:  # PX4 SITL's ground-station link beside the offboard one
        from services.vehicle_sim.mavlink_link import LinkSet, UdpMavlink

        link = LinkSet([UdpMavlink(args.listen_port, args.send_port), UdpMavlink(args.gcs_listen_port, args.gcs_port)])
        log.info("ground-station link on udp 127.0.0.1:%d, sending to 127.0.0.1:%d", args.gcs_listen_port,
                 args.gcs_port)
    ap = InternalAutopilot(home_enu=home, local_port=args.listen_port, remote_port=args.send_port, link=link,
                           ground=world.ground_at, geo=world.geo, fence=world.geofence)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    log.info("internal autopilot (PX4-like) on udp 127.0.0.1:%d, sending to 127.0.0.1:%d, x%g real time; "
             "Ctrl-C stops it", ap.link.local_port, args.send_port, args.rate)
    try:
        ap.run(rate=args.rate, stop=stop)
    finally:
        ap.close()
    p = ap.quad.state.position
    lat, lon, alt = ap.geo.to_global(p)
    emit({"sim_time_s": ap.time_s, "events": [[t, e] for t, e in ap.events], "bad_packets": ap.link.bad_packets,
          "position_enu": [round(float(v), 3) for v in p], "global": [round(lat, 7), round(lon, 7), round(alt, 2)],
          "armed": ap.armed, "mode": ".".join(m for m in ap.mode if m)})
    return EXIT_OK


def cmd_px4_home(args) -> int:
    """PX4 SITL's home for a world: its vehicle's start on WGS-84 (the world's `origin`), so that PX4's GPS, home
    and the ground station's geofence sit where the world says."""
    from shared.world.model import load_world

    world = load_world(args.world)
    lat, lon, alt = world.geo.to_global((float(world.start[0]), float(world.start[1]), 0.0))
    env = {"PX4_HOME_LAT": round(lat, 8), "PX4_HOME_LON": round(lon, 8), "PX4_HOME_ALT": round(alt, 3)}
    log.info("before PX4 SITL starts: export %s", " ".join(f"{k}={v}" for k, v in env.items()))
    emit({"world": world.name, "start_enu": [float(v) for v in world.start[:2]], **env})
    return EXIT_OK


def cmd_secure_config(args) -> int:
    """The router's and every user's Zenoh config for a secured deployment, with fresh passwords."""
    from runtime.security import write_configs

    paths = write_configs(args.out, args.listen)
    emit({"out": args.out, "files": {k: str(v) for k, v in paths.items()}})
    return EXIT_OK


def register(sub) -> None:
    """Add this group's commands to the `agpf` parser."""
    p = sub.add_parser("sim", help="fly a world's mission closed-loop in one process (simulated time)")
    p.add_argument("--world", required=True, help="world file path or built-in name (see `agpf scenarios`)")
    p.add_argument("--planner", choices=["agpf", "apf"], help="local planner (default agpf; = local.planner)")
    add_settings_args(p)
    p.add_argument("--out", help="write the result with the trajectory and mode changes to this JSON file")
    p.add_argument("--plot", help="draw the flight (paper Fig. 27-32 style) into this PNG file")
    p.add_argument("--speed-plot", help="draw speed against clearance, with the safety envelope, into this PNG")
    p.add_argument("--record", help="record every message to this MCAP file (the channels of `agpf up --record`)")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("up", help="run the mission with every service as its own process (the supervisor)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--scenario", help="a built-in world (see `agpf scenarios`)")
    g.add_argument("--world", help="a world file")
    p.add_argument("--rate", type=float, default=1.0, help="real-time factor of simulated time (default 1)")
    p.add_argument("--record", help="record every message to this MCAP file")
    p.add_argument("--autopilot", default="internal", help="internal (default) or udp:HOST:PORT (PX4 SITL)")
    p.add_argument("--gcs", type=int, metavar="PORT",
                   help="the internal autopilot's ground-station link, as PX4 SITL's: vehicle i on 127.0.0.1:18570+i "
                        "sends to 127.0.0.1:PORT (QGroundControl: 14550); a geofence uploaded there binds the planners")
    p.add_argument("--timeout", type=float, default=300.0, help="give up after this many wall seconds")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, help=f"the router's endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--view", type=int, nargs="?", const=8765, metavar="PORT",
                   help="serve the flight live to Foxglove (agpf view) on this port (default 8765)")
    p.add_argument("--secure", action="store_true",
                   help="every session logs in (fresh passwords for the run) and each key is put only by its owner")
    p.add_argument("--local-workers", type=int, metavar="N",
                   help="a fleet: planner_local processes, each planning its share of the vehicles (default: one "
                        "per core, at most one per vehicle)")
    p.add_argument("--elsewhere", metavar="VID,VID",
                   help="a fleet: these vehicles' planners run on another host (its router linked to this one): "
                        "none are started here, their health tokens are awaited")
    add_settings_args(p)
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("autopilot", help="run the internal PX4-like autopilot alone (PX4 SITL's UDP ports)")
    p.add_argument("--world", default="map1", help="where home is: the world's start (default map1)")
    p.add_argument("--rate", type=float, default=1.0, help="real-time factor (default 1)")
    p.add_argument("--listen-port", type=int, default=14580, help="UDP port it listens on (PX4 SITL: 14580)")
    p.add_argument("--send-port", type=int, default=14540, help="UDP port it sends to (PX4 SITL: 14540)")
    p.add_argument("--gcs-port", type=int, metavar="PORT",
                   help="also serve a ground-station link sending to this UDP port (QGroundControl: 14550), as PX4 "
                        "SITL does; answers go to the link that asked")
    p.add_argument("--gcs-listen-port", type=int, default=18570,  # = mavlink_link.PX4_GCS_LOCAL_PORT
                   help="UDP port the ground-station link listens on (PX4 SITL: 18570)")
    p.set_defaults(func=cmd_autopilot)

    p = sub.add_parser("px4-home", help="PX4 SITL's PX4_HOME_LAT/LON/ALT for a world (its start on WGS-84)")
    p.add_argument("--world", required=True, help="world file path or built-in name")
    p.set_defaults(func=cmd_px4_home)

    p = sub.add_parser("secure-config", help="write Zenoh configs with logins and key ownership (ACL)")
    p.add_argument("--out", required=True, help="directory to write (made private: mode 0700)")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, help="the router's endpoint, as clients reach it")
    p.set_defaults(func=cmd_secure_config)
