"""The `agpf` command line (DESIGN.md section 2).

Every command prints one JSON object on stdout as its last line; logs go to
stderr. Exit 0 = success, 1 = ran but the plan failed, 2 = bad input.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from shared.errors import InputError
from shared.params import PlannerParams
from shared.planners import ALGOS

log = logging.getLogger("agpf")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class UsageError(Exception):
    """Bad command-line usage (exit 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors become one JSON line and exit 2 as well
        raise UsageError(message)


def emit(result: dict) -> None:
    """Print the result as one JSON line on stdout."""
    print(json.dumps(result, allow_nan=False, default=_jsonable), flush=True)


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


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


# ---------------------------------------------------------------- commands


def cmd_plan(args) -> int:
    from shared.geometry import Clearance
    from shared.metrics import path_metrics
    from shared.planners import KnownMap, plan, warm_up
    from shared.world import load_world

    world = load_world(args.world)
    params = PlannerParams().with_settings(args.set or [])
    start = parse_xy(args.start, "--start") if args.start else world.start[:2]
    goal = parse_xy(args.goal, "--goal") if args.goal else world.goal[:2]
    warm_up()
    t0 = time.perf_counter()
    known = KnownMap.build(world, params)
    t1 = time.perf_counter()
    result = plan(args.algo, known, start, goal, params)
    t2 = time.perf_counter()
    metrics = path_metrics(result.path, Clearance(world.known_static), world.altitude_m)
    out = {"algo": result.algo, "success": result.success, "reason": result.reason,
           "length_m": result.length_m, "plan_time_s": t2 - t1, "map_time_s": t1 - t0,
           "n_waypoints": int(len(result.path)),
           "metrics": {k: finite_or_none(v) for k, v in metrics.as_dict().items()}}
    log.info("%s on %s: %s, %.3f m in %.2f ms (map prepared in %.2f ms)", result.algo, world.name, result.reason,
             result.length_m, 1e3 * (t2 - t1), 1e3 * (t1 - t0))
    if args.plot:
        from agpf.plotting import plot_plan
        plot_plan(known, result, Path(args.plot))
        log.info("plot written to %s", args.plot)
    if args.out:
        Path(args.out).write_text(json.dumps({**out, "waypoints": result.path.tolist()}, indent=1) + "\n")
        log.info("result written to %s", args.out)
    emit(out)
    return EXIT_OK if result.success else EXIT_FAILED


def cmd_scenarios(args) -> int:
    from shared.world import builtin_world_names, load_world

    items = []
    for name in builtin_world_names():
        w = load_world(name)
        items.append({"name": name, "description": w.description, "obstacles": len(w.obstacles),
                      "unknown": sum(not o.known for o in w.obstacles),
                      "moving": sum(o.is_moving for o in w.obstacles)})
        print(f"{name:8s} {w.description}", file=sys.stderr)
    emit({"scenarios": items})
    return EXIT_OK


def cmd_report(args) -> int:
    from agpf.report import write_report

    summary = write_report(Path(args.out), runs=args.runs)
    emit(summary)
    return EXIT_OK if summary["paper_outcomes_reproduced"] else EXIT_FAILED


def cmd_sim(args) -> int:
    from agpf.simulate import Settings, run_sim, warm_up
    from shared.world import load_world

    world = load_world(args.world)
    settings = Settings.from_list(args.set)
    warm_up()
    run = run_sim(world, args.planner, settings)
    res = run.result
    log.info("%s on %s: %s%s in %.1f s sim (%.2f s wall, x%.0f real time); min clearance %s m; modes %s",
             args.planner, world.name, "reached the goal" if res["reached_goal"] else "did NOT reach the goal",
             ", COLLIDED" if res["collided"] else "", res["sim_time_s"], res["wall_s"],
             res["sim_time_s"] / max(res["wall_s"], 1e-9),
             "n/a" if res["min_clearance_m"] is None else f"{res['min_clearance_m']:.2f}", res["modes"])
    if args.plot:
        from agpf.plotting import plot_sim
        plot_sim(world, run, Path(args.plot))
        log.info("plot written to %s", args.plot)
    if args.out:
        full = {**res, "trajectory": run.trajectory.tolist(), "mode_changes": run.mode_changes}
        Path(args.out).write_text(json.dumps(full, default=_jsonable) + "\n")
        log.info("result written to %s", args.out)
    emit(res)
    return EXIT_OK if res["reached_goal"] and not res["collided"] else EXIT_FAILED


def cmd_up(args) -> int:
    from agpf.supervisor import run_up
    from shared.world import load_world

    world_arg = args.scenario or args.world
    world = load_world(world_arg)
    if not args.rate > 0:
        raise InputError("--rate", f"must be > 0, got {args.rate}")
    if args.autopilot != "internal" and not re.fullmatch(r"udp:[\w.\-]+:\d+", args.autopilot):
        raise InputError("--autopilot", f"expected internal or udp:HOST:PORT, got {args.autopilot!r}")
    res = run_up(world, world_arg, args.rate, args.record, args.autopilot, args.timeout, args.listen,
                 settings=args.set, secure=args.secure)
    log.info("%s: %s; %s, min clearance %s m, %.0f s wall", world.name, res["reason"],
             "reached the goal" if res["reached_goal"] else "did NOT reach the goal",
             "n/a" if res["min_clearance_m"] is None else f"{res['min_clearance_m']:.2f}", res["wall_s"])
    emit(res)
    return EXIT_OK if res["reached_goal"] and not res["collided"] else EXIT_FAILED


def cmd_warm(args) -> int:
    """Compile every numba kernel into numba's disk cache (make setup runs it): no JIT on a first mission."""
    from agpf.warm import warm

    log.info("compiling the numba kernels into their on-disk cache (once per change of the code) ...")
    res = warm()
    if res["ok"]:
        log.info("%d kernels compiled and cached in %.1f s", res["kernels"], res["seconds"])
    else:
        log.error("kernels no warm-up reaches: %s; not in the cache: %s", res["not_compiled"], res["not_cached"])
    emit(res)
    return EXIT_OK if res["ok"] else EXIT_FAILED


def cmd_autopilot(args) -> int:
    """The internal autopilot alone, with PX4 SITL's port layout, until Ctrl-C."""
    import signal
    import threading

    from services.vehicle_sim.autopilot import InternalAutopilot
    from shared.world import load_world

    world = load_world(args.world)
    if not args.rate > 0:
        raise InputError("--rate", f"must be > 0, got {args.rate}")
    home = (float(world.start[0]), float(world.start[1]), 0.0)
    ap = InternalAutopilot(home_enu=home, local_port=args.listen_port, remote_port=args.send_port)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    log.info("internal autopilot (PX4-like) on udp 127.0.0.1:%d, sending to 127.0.0.1:%d, x%g real time; "
             "Ctrl-C stops it", ap.link.local_port, args.send_port, args.rate)
    try:
        ap.run(rate=args.rate, stop=stop)
    finally:
        ap.close()
    emit({"sim_time_s": ap.time_s, "events": [[t, e] for t, e in ap.events], "bad_packets": ap.link.bad_packets})
    return EXIT_OK


def _recording_arg(text: str) -> Path:
    from services.recorder.mcap_io import is_mcap

    path = Path(text)
    if not path.is_file():
        raise InputError("recording", f"{text!r} is not a file")
    if not is_mcap(path):
        raise InputError("recording", f"{text!r} is not an MCAP file (no MCAP magic at its start)")
    return path


def cmd_plot(args) -> int:
    from agpf.plotting import plot_recording

    path = _recording_arg(args.recording)
    try:
        summary = plot_recording(path, Path(args.out))
    except ValueError as exc:
        raise InputError("recording", str(exc)) from None
    log.info("plot written to %s", args.out)
    emit({**summary, "plot": args.out})
    return EXIT_OK


def _tool_bus(endpoint: str, config_file: str | None = None):
    from shared.bus import ZenohBus, zenoh_config

    if config_file and not Path(config_file).is_file():
        raise InputError("--zenoh-config", f"{config_file!r} is not a file")
    try:
        return ZenohBus(zenoh_config("client", connect=[endpoint], config_file=config_file))
    except Exception as exc:  # zenoh.ZError: nobody listens there, or the router refused the login
        where = config_file or endpoint
        raise InputError("--connect", f"no Zenoh router answers (or it refused the login) at {where} "
                                      f"({str(exc).split('!')[0]})") from None


def cmd_echo(args) -> int:
    """Print each message on KEYEXPR as a JSON line {key, stamp, payload} (stdout), until --count or Ctrl-C."""
    import signal
    import threading

    bus = _tool_bus(args.connect, args.zenoh_config)
    done = threading.Event()
    count = {"n": 0}
    lock = threading.Lock()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())

    def on_raw(key, data, encoding):
        try:
            payload = json.loads(data)
        except ValueError:
            payload = {"undecodable": data[:200].decode(errors="replace")}
        with lock:
            if done.is_set():
                return
            stamp = payload.get("stamp") if isinstance(payload, dict) else None
            print(json.dumps({"key": key, "stamp": stamp, "payload": payload}), flush=True)
            count["n"] += 1
            if args.count and count["n"] >= args.count:
                done.set()

    bus.subscribe_raw(args.keyexpr, on_raw)
    end = time.monotonic() + args.timeout if args.timeout > 0 else math.inf
    while not done.wait(min(0.25, max(end - time.monotonic(), 0.0))) and time.monotonic() < end:
        pass  # short waits: a signal that lands on a Zenoh thread is still seen here
    done.set()
    bus.close()
    emit({"messages": count["n"], "keyexpr": args.keyexpr})
    return EXIT_OK


def cmd_goal(args) -> int:
    """Send a goal to a running system (agpf/<vid>/mission/goal) until planner_global has planned it."""
    import time as _time

    from shared import messages as m

    xy = parse_xy(args.position, "position")
    bus = _tool_bus(args.connect, args.zenoh_config)
    planned, rejected = None, []
    try:
        bus.subscribe(f"agpf/{args.vid}/event", lambda key, msg: rejected.append(msg["detail"]) if
                      msg["kind"] == "GOAL_REJECTED" and msg["detail"].get("goal") == xy.tolist() else None)
        pub = bus.publisher(f"agpf/{args.vid}/mission/goal")
        end = _time.monotonic() + args.timeout
        while planned is None and not rejected and _time.monotonic() < end:  # again until planned
            pub.put({"stamp": 0.0, "position": xy.tolist()})
            _time.sleep(0.3)
            for _, data in bus.get(f"agpf/{args.vid}/plan/global", timeout_s=1.0):
                path = m.decode("agpf.GlobalPath", data)
                if path["goal"] == xy.tolist():
                    planned = {k: path[k] for k in ("success", "reason", "length_m")}
    finally:
        bus.close()
    if rejected:
        log.error("planner_global refused %s: %s", xy.tolist(), rejected[0].get("why"))
    elif planned is None:
        log.error("no planner_global planned %s within %.0f s (is the system running?)", xy.tolist(), args.timeout)
    else:
        log.info("planned: %s, %.2f m", planned["reason"], planned["length_m"])
    emit({"goal": xy.tolist(), "vid": args.vid, "planned": planned,
          "rejected": rejected[0].get("why") if rejected else None})
    return EXIT_OK if planned is not None and planned["success"] else EXIT_FAILED


def cmd_inspect(args) -> int:
    """Topics, counts, rates, duration and schema names of an MCAP recording (cut-short files too)."""
    from services.recorder.mcap_io import read_messages

    path = _recording_arg(args.recording)
    topics: dict[str, dict] = {}
    try:
        for topic, log_ns, pub_ns, data, schema in read_messages(path):
            t = topics.setdefault(topic, {"count": 0, "schema": schema, "first_s": pub_ns / 1e9, "last_s": pub_ns / 1e9})
            t["count"] += 1
            t["first_s"] = min(t["first_s"], pub_ns / 1e9)
            t["last_s"] = max(t["last_s"], pub_ns / 1e9)
    except Exception as exc:  # not an MCAP file at all
        raise InputError("recording", f"{args.recording!r} is not a readable MCAP file: {exc}") from None
    if not topics:
        raise InputError("recording", f"{args.recording!r} holds no complete message")
    sim = [t for name, t in topics.items() if name.startswith("agpf/")] or list(topics.values())
    start = min(t["first_s"] for t in sim)  # sim time: Foxglove channels are stamped with receive time
    end = max(t["last_s"] for t in sim)
    for name, t in sorted(topics.items()):
        span = t["last_s"] - t["first_s"]
        t["rate_hz"] = (t["count"] - 1) / span if span > 0 else None
        rate = f"{t['rate_hz']:7.1f} Hz" if t["rate_hz"] else "      – Hz"
        print(f"{name:32s} {t['count']:7d} msgs {rate}  {t['schema']}", file=sys.stderr)
    print(f"{sum(t['count'] for t in topics.values())} messages, {len(topics)} topics, "
          f"{end - start:.1f} s of sim time", file=sys.stderr)
    emit({"recording": str(path), "duration_s": end - start, "messages": sum(t["count"] for t in topics.values()),
          "topics": topics})
    return EXIT_OK


def cmd_replay(args) -> int:
    """Offline --check of one service against a recording, or --live republishing onto Zenoh."""
    from agpf import replay as rp

    if args.check and args.live:
        raise InputError("usage", "--check replays offline, --live onto Zenoh: one or the other")
    messages = rp.load_recording(args.recording)
    if args.live:
        return _replay_live(args, messages)
    result = rp.replay_service(messages, args.service, args.set or [])
    summary = {"recording": args.recording, **result.summary()}
    _print_replay(summary)
    if args.out:
        from services.recorder.mcap_io import read_world

        summary["written"] = rp.write_replayed(messages, result, args.out, world=read_world(args.recording))
        summary["out"] = args.out
        log.info("replayed outputs written to %s (%d messages)", args.out, summary["written"])
    emit(summary)
    return EXIT_OK if summary["identical"] or not args.check else EXIT_FAILED


def _print_replay(s: dict) -> None:
    err = sys.stderr
    print(f"{s['service']}: {s['instances']} instance(s), {s['inputs_replayed']} input messages replayed, "
          f"{s['outputs_compared']} outputs compared, {s['outputs_differing']} differ"
          + (f" (settings changed: {' '.join(s['overrides'])})" if s["overrides"] else ""), file=err)
    for k, c in s["by_key"].items():
        print(f"  {k:14s} {c['compared']:6d} compared {c['differing']:6d} differ", file=err)
    if s["identical"]:
        print("identical to the recording", file=err)
        return
    d = s["first_divergence"]
    print(f"first divergence at t = {d['stamp']:.3f} s on {d['key']} (seq {d['seq']}), field {d['field']}:\n"
          f"  recorded {json.dumps(d['recorded'])}\n  replayed {json.dumps(d['replayed'])}", file=err)
    e = s["effect"]
    if e["mode_spans"]:
        print("  from_s    to_s  cycles  recorded mode    replayed mode", file=err)
        for span in e["mode_spans"][:20]:
            print(f"  {span['from_s']:6.2f}  {span['to_s']:6.2f}  {span['cycles']:6d}  {span['recorded']:15s}  "
                  f"{span['replayed']}", file=err)
        if len(e["mode_spans"]) > 20:
            print(f"  … {len(e['mode_spans']) - 20} more spans", file=err)
    print(f"largest path deviation {e['largest_path_deviation_m']:.3f} m"
          + (f" at t = {e['at_s']:.2f} s" if e["at_s"] is not None else "")
          + f"; largest setpoint deviation {e['largest_setpoint_deviation_m']:.3f} m", file=err)


def _replay_live(args, messages) -> int:
    import signal
    import threading

    from agpf import replay as rp

    if not args.rate > 0:
        raise InputError("--rate", f"must be > 0, got {args.rate}")
    bus = _tool_bus(args.connect, args.zenoh_config)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())

    def progress(n, total, t_s):
        log.info("replayed %d/%d messages (%.1f s of the recording)", n, total, t_s)

    try:
        time.sleep(0.3)  # let the session join the router before the first put
        keys = list(args.keys or [])
        if args.inputs_of:
            keys += rp.INPUTS_OF[args.inputs_of]
        sent = rp.replay_live(messages, bus, args.rate, keys or ["agpf/**"], progress, stop)
        time.sleep(0.2)
    finally:
        bus.close()
    emit({"recording": args.recording, "published": sent, "keys": keys or ["agpf/**"], "rate": args.rate,
          "interrupted": stop.is_set()})
    return EXIT_OK


def cmd_export(args) -> int:
    """A copy of a recording: up to sim time --until, with (--foxglove) or without the Foxglove channels."""
    from services.recorder.mcap_io import Recording, read_messages, read_world

    path = _recording_arg(args.recording)
    if Path(args.out).resolve() == path.resolve():
        raise InputError("--out", "must differ from the recording")
    until_ns = math.inf if args.until is None else args.until * 1e9
    rec = Recording(args.out, chunk_size=4 << 20, foxglove=args.foxglove, world=read_world(path))  # a file, not a live stream: big chunks compress best
    try:
        for topic, log_ns, pub_ns, data, _schema in read_messages(path):
            if topic.startswith("agpf/") and pub_ns <= until_ns:
                rec.add(topic, data, log_time_ns=log_ns)
    finally:
        rec.finish()
    if rec.count == 0:
        raise InputError("recording", f"{args.recording!r} holds no agpf message")
    emit({"recording": args.recording, "out": args.out, "messages": rec.count, "foxglove_messages": rec.derived})
    return EXIT_OK


def cmd_recover(args) -> int:
    """Salvage a recording whose recorder was killed: every complete message into a finished file."""
    from services.recorder.mcap_io import is_complete, recover

    path = _recording_arg(args.recording)
    out = Path(args.out) if args.out else path.with_suffix(".recovered.mcap")
    if out.resolve() == path.resolve():
        raise InputError("--out", "must differ from the recording")
    complete = is_complete(path)
    summary = recover(path, out)
    if summary["messages"] == 0:
        out.unlink(missing_ok=True)
        raise InputError("recording", f"{args.recording!r} holds no complete message")
    log.info("%s: %d messages recovered into %s (%s)", path, summary["messages"], out,
             "the file was complete" if complete else "the file was cut short")
    emit({"recording": str(path), "out": str(out), "was_complete": complete, **summary})
    return EXIT_OK


def cmd_secure_config(args) -> int:
    """The router's and every user's Zenoh config for a secured deployment, with fresh passwords."""
    from shared.security import write_configs

    paths = write_configs(args.out, args.listen)
    emit({"out": args.out, "files": {k: str(v) for k, v in paths.items()}})
    return EXIT_OK


def cmd_bench(args) -> int:
    from agpf.bench import bench_global, bench_local, bench_pipeline, bench_scenarios

    if args.what == "pipeline":
        results = {t: bench_pipeline(cycles=args.cycles, topology=t) for t in ("client", "peer")}
        emit({"bench": "pipeline", **results})
    elif args.what == "global":
        emit(bench_global(runs=args.runs, seed=args.seed))
    elif args.what == "local":
        emit(bench_local(runs=args.runs, seed=args.seed))
    else:
        if args.n < 1:
            raise InputError("--n", f"must be >= 1, got {args.n}")
        emit(bench_scenarios(args.n, args.seed, args.set))
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="agpf", description="A-Star-Guided Potential Field planning for UAVs.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logs on stderr")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("plan", help="plan a global path on a world")
    p.add_argument("--world", required=True, help="world file path or built-in name (see `agpf scenarios`)")
    p.add_argument("--algo", required=True, choices=ALGOS)
    p.add_argument("--start", help="x,y (m); default: the world's start")
    p.add_argument("--goal", help="x,y (m); default: the world's goal")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a coefficient, e.g. K_A=20")
    p.add_argument("--out", help="write the result with its waypoints to this JSON file")
    p.add_argument("--plot", help="draw the plan over the map into this PNG file")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("scenarios", help="list the built-in worlds")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("warm", help="compile every numba kernel into its disk cache (make setup does it)")
    p.set_defaults(func=cmd_warm)

    p = sub.add_parser("report", help="reproduce the paper's Fig. 21-23 and Table 2")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--runs", type=int, default=5, help="timing runs per planner and map (median)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("sim", help="fly a world's mission closed-loop in one process (simulated time)")
    p.add_argument("--world", required=True, help="world file path or built-in name (see `agpf scenarios`)")
    p.add_argument("--planner", default="agpf", choices=["agpf", "apf"], help="local planner (default agpf)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="local-planner coefficient (e.g. K_V=0.5), or sim./quad./lidar./global. prefixed "
                        "(e.g. sim.plan_rate_hz=2, quad.MPC_XY_P=0.95)")
    p.add_argument("--out", help="write the result with the trajectory and mode changes to this JSON file")
    p.add_argument("--plot", help="draw the flight (paper Fig. 27-32 style) into this PNG file")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("up", help="run the mission with every service as its own process (the supervisor)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--scenario", help="a built-in world (see `agpf scenarios`)")
    g.add_argument("--world", help="a world file")
    p.add_argument("--rate", type=float, default=1.0, help="real-time factor of simulated time (default 1)")
    p.add_argument("--record", help="record every message to this MCAP file")
    p.add_argument("--autopilot", default="internal", help="internal (default) or udp:HOST:PORT (PX4 SITL)")
    p.add_argument("--timeout", type=float, default=300.0, help="give up after this many wall seconds")
    p.add_argument("--listen", default="tcp/127.0.0.1:7447", help="the router's endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--secure", action="store_true",
                   help="every session logs in (fresh passwords for the run) and each key is put only by its owner")
    p.add_argument("--set", action="append", metavar="SERVICE.NAME=VALUE",
                   help="a service's parameter, e.g. planner_local.plan_rate_hz=2")
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("autopilot", help="run the internal PX4-like autopilot alone (PX4 SITL's UDP ports)")
    p.add_argument("--world", default="map1", help="where home is: the world's start (default map1)")
    p.add_argument("--rate", type=float, default=1.0, help="real-time factor (default 1)")
    p.add_argument("--listen-port", type=int, default=14580, help="UDP port it listens on (PX4 SITL: 14580)")
    p.add_argument("--send-port", type=int, default=14540, help="UDP port it sends to (PX4 SITL: 14540)")
    p.set_defaults(func=cmd_autopilot)

    p = sub.add_parser("plot", help="draw a recorded flight (an MCAP file of agpf up --record)")
    p.add_argument("recording")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("echo", help="print the messages of a running system as JSON lines")
    p.add_argument("keyexpr", help="a Zenoh key expression, e.g. 'agpf/**'")
    p.add_argument("--count", type=int, default=0, help="stop after this many messages (default: until Ctrl-C)")
    p.add_argument("--timeout", type=float, default=0.0, help="stop after this many seconds (default: never)")
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the router (default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", help="a Zenoh JSON5 config (e.g. the tool login of agpf up --secure)")
    p.set_defaults(func=cmd_echo)

    p = sub.add_parser("goal", help="send a goal to a running system")
    p.add_argument("position", help="x,y[,z] in metres (ENU)")
    p.add_argument("--vid", default="uav0")
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the router (default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", help="a Zenoh JSON5 config (e.g. the tool login of agpf up --secure)")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the plan (default 10)")
    p.set_defaults(func=cmd_goal)

    p = sub.add_parser("inspect", help="topics, counts, rates, duration and schemas of an MCAP recording")
    p.add_argument("recording")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("replay", help="replay a recording into a planner offline (compare outputs) or onto "
                                      "Zenoh (--live)")
    p.add_argument("recording")
    p.add_argument("--check", action="store_true",
                   help="exit 1 on any difference between replayed and recorded outputs (without it: a report, "
                        "exit 0)")
    p.add_argument("--service", default="planner_local", help="--check: planner_local (default) or planner_global")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="--check: change a parameter and report what it changes")
    p.add_argument("--out", help="--check: write the replayed outputs with the recorded inputs to this MCAP file")
    p.add_argument("--live", action="store_true", help="republish the recording onto Zenoh at recorded timing")
    p.add_argument("--rate", type=float, default=1.0, help="--live: speed factor (default 1)")
    p.add_argument("--keys", action="append", metavar="KEYEXPR",
                   help="--live: republish the keys matching this expression (repeatable; default agpf/**)")
    p.add_argument("--inputs-of", choices=["planner_local", "planner_global"],
                   help="--live: republish exactly what this service subscribes to (to drive a running one)")
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="--live: the router (default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", help="--live: a Zenoh JSON5 config instead of --connect")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("export", help="copy a recording: with or without the Foxglove channels, cut to a time")
    p.add_argument("recording")
    p.add_argument("--foxglove", action="store_true", help="add the foxglove/... channels (default: leave them out)")
    p.add_argument("--until", type=float, help="keep the messages stamped up to this sim time (s)")
    p.add_argument("--out", required=True, help="the MCAP file to write")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("recover", help="salvage a recording cut short (recorder killed): a finished copy")
    p.add_argument("recording")
    p.add_argument("--out", help="the MCAP file to write (default: RECORDING.recovered.mcap)")
    p.set_defaults(func=cmd_recover)

    p = sub.add_parser("secure-config", help="write Zenoh configs with logins and key ownership (ACL)")
    p.add_argument("--out", required=True, help="directory to write (made private: mode 0700)")
    p.add_argument("--listen", default="tcp/127.0.0.1:7447", help="the router's endpoint, as clients reach it")
    p.set_defaults(func=cmd_secure_config)

    p = sub.add_parser("bench", help="benchmarks that print figures")
    p.add_argument("what", choices=["global", "local", "scenarios", "pipeline"],
                   help="global: planning speed; local: planner cycle, scan and sim speed; "
                        "scenarios: AGPF vs APF on random closed-loop worlds; "
                        "pipeline: scan-to-setpoint latency through Zenoh and a planner_local process")
    p.add_argument("--runs", type=int, default=5, help="runs per case (median, min-max)")
    p.add_argument("--seed", type=int, default=7, help="seed of the generated worlds")
    p.add_argument("--n", type=int, default=50, help="scenarios: how many random worlds")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="scenarios: settings as for `agpf sim`")
    p.add_argument("--cycles", type=int, default=1000, help="pipeline: measured cycles (default 1000)")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    try:
        args = build_parser().parse_args(argv)
        if args.verbose:
            logging.getLogger().setLevel(logging.DEBUG)
        return args.func(args)
    except (UsageError, InputError) as exc:
        field = getattr(exc, "field", "usage")
        print(f"agpf: error: {exc}", file=sys.stderr)
        emit({"error": str(exc), "field": field})
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
