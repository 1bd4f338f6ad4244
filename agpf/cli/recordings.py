"""`agpf plot`, `inspect`, `replay`, `export`, `recover`: what is done with an MCAP recording."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from agpf.cli.live import add_view_args
from agpf.cli.common import EXIT_FAILED, EXIT_OK, InputError, add_connect, add_settings_args, emit, log, recording_arg, tool_bus


def cmd_plot(args) -> int:
    from agpf.report.plotting import plot_recording

    path = recording_arg(args.recording)
    try:
        summary = plot_recording(path, Path(args.out))
    except ValueError as exc:
        raise InputError("recording", str(exc)) from None
    log.info("plot written to %s", args.out)
    emit({**summary, "plot": args.out})
    return EXIT_OK


def cmd_inspect(args) -> int:
    """Topics, counts, rates, duration and schema names of an MCAP recording (cut-short files too)."""
    from runtime.mcap_io import statistics

    path = recording_arg(args.recording)
    try:
        stats = statistics(path)
    except ValueError as exc:
        raise InputError("recording", f"{args.recording!r} {exc}") from None
    for name, t in sorted(stats["topics"].items()):
        rate = f"{t['rate_hz']:7.1f} Hz" if t["rate_hz"] else "      – Hz"
        print(f"{name:32s} {t['count']:7d} msgs {rate}  {t['schema']}", file=sys.stderr)
    print(f"{stats['messages']} messages, {len(stats['topics'])} topics, {stats['duration_s']:.1f} s of sim time",
          file=sys.stderr)
    emit({"recording": str(path), **stats})
    return EXIT_OK


def cmd_replay(args) -> int:
    """Offline --check of one service against a recording, or --live republishing onto Zenoh."""
    from agpf.mission import replay as rp
    from services.settings import parse_tree

    overrides = parse_tree(args.set, args.settings).items()
    if sum(map(bool, (args.check, args.live, args.view))) > 1:
        raise InputError("usage", "--check replays offline, --live onto Zenoh, --view to Foxglove: one of them")
    messages = rp.load_recording(args.recording)
    if args.view:
        return _replay_view(args, messages)
    if args.live:
        return _replay_live(args, messages)
    vids = [args.vid] if args.vid else rp.vids_of(messages)
    if len(vids) > 1:  # a fleet: every vehicle's planner, one after the other
        if args.out:
            raise InputError("--out", "writes one vehicle's replay: give --vid")
        return _replay_fleet(args, messages, vids, overrides)
    result = rp.replay_service(messages, args.service, overrides, vid=vids[0] if vids else None)
    summary = {"recording": args.recording, **result.summary()}
    print(rp.format_report(summary), file=sys.stderr)
    if args.out:
        from runtime.mcap_io import read_world

        summary["written"] = rp.write_replayed(messages, result, args.out, world=read_world(args.recording))
        summary["out"] = args.out
        log.info("replayed outputs written to %s (%d messages)", args.out, summary["written"])
    emit(summary)
    return EXIT_OK if summary["identical"] or not args.check else EXIT_FAILED


def _replay_fleet(args, messages, vids, overrides: list[str]) -> int:
    """--check of a fleet's recording: each vehicle's planner replayed against its own recorded outputs."""
    from agpf.mission import replay as rp

    per = {}
    for vid in vids:
        result = rp.replay_service(messages, args.service, overrides, vid=vid)
        per[vid] = result.summary()
        print(f"{vid}: " + rp.format_report(per[vid]), file=sys.stderr)
    identical = all(s["identical"] for s in per.values())
    print(f"{sum(s['identical'] for s in per.values())} of {len(per)} vehicles replay identically", file=sys.stderr)
    emit({"recording": args.recording, "service": args.service, "vehicles": per, "identical": identical})
    return EXIT_OK if identical or not args.check else EXIT_FAILED


def _replay_live(args, messages) -> int:
    import signal
    import threading

    from agpf.mission import replay as rp

    if not args.rate > 0:
        raise InputError("--rate", f"must be > 0, got {args.rate}")
    bus = tool_bus(args.connect, args.zenoh_config)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())

    def progress(n, total, t_s):
        log.info("replayed %d/%d messages (%.1f s of the recording)", n, total, t_s)

    try:
        time.sleep(0.3)  # let the session join the router before the first put
        keys = list(args.keys or [])
        if args.inputs_of:
            keys += rp.inputs_of(args.inputs_of)
        sent = rp.replay_live(messages, bus, args.rate, keys or ["agpf/**"], progress, stop)
        time.sleep(0.2)
    finally:
        bus.close()
    emit({"recording": args.recording, "published": sent, "keys": keys or ["agpf/**"], "rate": args.rate,
          "interrupted": stop.is_set()})
    return EXIT_OK


def _replay_view(args, messages) -> int:
    """The recording served to Foxglove at its recorded timing, under the app's playback controls."""
    import signal
    import threading

    from agpf.cli.live import _check_view_args, announce_view, view_server
    from agpf.view.server import Playback
    from runtime.mcap_io import read_world

    if not args.rate > 0:
        raise InputError("--rate", f"must be > 0, got {args.rate}")
    _check_view_args(args)
    try:
        player = Playback([(r.key, r.log_ns, r.data) for r in messages], rate=args.rate, loop=args.loop)
    except ValueError as exc:
        raise InputError("recording", f"{args.recording!r}: {exc}") from None
    view = view_server(args, world=read_world(args.recording), vid=None, playback_range=player.time_range,
                       listener=player)
    player.declare(view)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    announce_view(view.port, args.host, f"{args.recording} ({(player.end_ns - player.start_ns) / 1e9:.1f} s, "
                                        f"{len(messages)} messages, at {args.rate:g} x)")
    if args.wait_client > 0:  # the app connects first, then the flight plays from its start
        end = time.monotonic() + args.wait_client
        while not player.subscribed.wait(0.1) and time.monotonic() < end and not stop.is_set():
            pass
        time.sleep(0.5)  # the app subscribes to its channels in a burst
        player.restart()
    t0 = time.monotonic()
    try:
        served = player.run(view, stop, report=lambda line: log.info("view: %s", line))
        played_s = time.monotonic() - t0
        time.sleep(0.3)  # the last frames leave before the server stops
    finally:
        view.close()
    emit({"recording": args.recording, "served": served, "messages": len(messages), "rate": args.rate,
          "start_ns": player.start_ns, "end_ns": player.end_ns, "wall_s": played_s,
          "port": view.port, "interrupted": stop.is_set()})
    return EXIT_OK


def cmd_export(args) -> int:
    """A copy of a recording: up to sim time --until, with (--foxglove) or without the Foxglove channels."""
    from runtime.mcap_io import Recording, read_messages, read_world

    path = recording_arg(args.recording)
    if Path(args.out).resolve() == path.resolve():
        raise InputError("--out", "must differ from the recording")
    until_ns = math.inf if args.until is None else args.until * 1e9
    rec = Recording(args.out, chunk_size=4 << 20, foxglove=args.foxglove, world=read_world(path),
                    foxglove_encoding=args.foxglove_encoding)  # a file, not a live stream: big chunks compress best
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
    from runtime.mcap_io import is_complete, recover

    path = recording_arg(args.recording)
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


def register(sub) -> None:
    """Add this group's commands to the `agpf` parser."""
    p = sub.add_parser("plot", help="draw a recorded flight (an MCAP file of agpf up --record)")
    p.add_argument("recording")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.set_defaults(func=cmd_plot)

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
    p.add_argument("--vid", help="--check: the vehicle whose planner is replayed (default: every vehicle planned "
                                 "in the recording, one after the other)")
    add_settings_args(p)  # --check: change a setting of the replayed service and report what it changes
    p.add_argument("--out", help="--check: write the replayed outputs with the recorded inputs to this MCAP file")
    p.add_argument("--live", action="store_true", help="republish the recording onto Zenoh at the flight's timing (its stamps)")
    p.add_argument("--rate", type=float, default=1.0, help="--live, --view: speed factor (default 1)")
    p.add_argument("--view", action="store_true",
                   help="serve the recording to Foxglove (WebSocket) at its recorded timing, with playback controls")
    p.add_argument("--loop", action="store_true", help="--view: start over at the end (until Ctrl-C)")
    p.add_argument("--wait-client", type=float, default=0.0, metavar="S",
                   help="--view: wait up to S seconds for the app to connect before playing (default: play at once)")
    p.add_argument("--keys", action="append", metavar="KEYEXPR",
                   help="--live: republish the keys matching this expression (repeatable; default agpf/**)")
    p.add_argument("--inputs-of", choices=["planner_local", "planner_global"],
                   help="--live: republish exactly what this service subscribes to (to drive a running one)")
    add_connect(p, "--live: ")
    add_view_args(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("export", help="copy a recording: with or without the Foxglove channels, cut to a time")
    p.add_argument("recording")
    p.add_argument("--foxglove", action="store_true", help="add the foxglove/... channels (default: leave them out)")
    p.add_argument("--foxglove-encoding", choices=["protobuf", "json"], default="protobuf",
                   help="--foxglove: Foxglove's geometry types in protobuf (default: Foxglove and Rerun show them) "
                        "or in JSON")
    p.add_argument("--until", type=float, help="keep the messages stamped up to this sim time (s)")
    p.add_argument("--out", required=True, help="the MCAP file to write")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("recover", help="salvage a recording cut short (recorder killed): a finished copy")
    p.add_argument("recording")
    p.add_argument("--out", help="the MCAP file to write (default: RECORDING.recovered.mcap)")
    p.set_defaults(func=cmd_recover)
