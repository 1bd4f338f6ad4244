"""`agpf echo`, `goal`: tools that talk to a running system over Zenoh."""

from __future__ import annotations

import json
import math
import time

from agpf.cli.common import EXIT_FAILED, EXIT_OK, add_connect, emit, log, parse_xy, tool_bus


def cmd_echo(args) -> int:
    """Print each message on KEYEXPR as a JSON line {key, stamp, payload} (stdout), until --count or Ctrl-C."""
    import signal
    import threading

    bus = tool_bus(args.connect, args.zenoh_config)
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
    from shared import messages as m

    goal = parse_xy(args.position, "position").tolist()
    bus = tool_bus(args.connect, args.zenoh_config)
    planned, rejected = None, []

    def on_event(key, msg):
        if msg["kind"] == "GOAL_REJECTED" and msg["detail"].get("goal") == goal:
            rejected.append(msg["detail"].get("why"))

    try:
        bus.subscribe(f"agpf/{args.vid}/event", on_event)
        pub = bus.publisher(f"agpf/{args.vid}/mission/goal")
        end = time.monotonic() + args.timeout
        while planned is None and not rejected and time.monotonic() < end:  # again until planned
            pub.put({"stamp": 0.0, "position": goal})
            time.sleep(0.3)
            for _, data in bus.get(f"agpf/{args.vid}/plan/global", timeout_s=1.0):
                try:
                    path = m.decode("agpf.GlobalPath", data)
                except m.MessageError:
                    continue  # not an answer to take
                if path["goal"] == goal:
                    planned = {k: path[k] for k in ("success", "reason", "length_m")}
    finally:
        bus.close()
    if rejected:
        log.error("planner_global refused %s: %s", goal, rejected[0])
    elif planned is None:
        log.error("no planner_global planned %s within %.0f s (is the system running?)", goal, args.timeout)
    else:
        log.info("planned: %s, %.2f m", planned["reason"], planned["length_m"])
    emit({"goal": goal, "vid": args.vid, "planned": planned, "rejected": rejected[0] if rejected else None})
    return EXIT_OK if planned is not None and planned["success"] else EXIT_FAILED


def register(sub) -> None:
    """Add this group's commands to the `agpf` parser."""
    p = sub.add_parser("echo", help="print the messages of a running system as JSON lines")
    p.add_argument("keyexpr", help="a Zenoh key expression, e.g. 'agpf/**'")
    p.add_argument("--count", type=int, default=0, help="stop after this many messages (default: until Ctrl-C)")
    p.add_argument("--timeout", type=float, default=0.0, help="stop after this many seconds (default: never)")
    add_connect(p)
    p.set_defaults(func=cmd_echo)

    p = sub.add_parser("goal", help="send a goal to a running system")
    p.add_argument("position", help="x,y[,z] in metres (ENU)")
    p.add_argument("--vid", default="uav0")
    add_connect(p)
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the plan (default 10)")
    p.set_defaults(func=cmd_goal)
