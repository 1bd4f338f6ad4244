"""`agpf bench ...`: benchmarks that print figures (a table on stderr, one JSON object on stdout).

`--results DIR` also writes the result, with the table as printed and a stamp (commit, machine, date), to
DIR/<bench>.json and renders DIR/README.md from every result there: `make bench` keeps docs/results/ so.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys
from pathlib import Path

from agpf.cli.common import EXIT_OK, InputError, add_settings_args, emit
from shared.world.generate import SUITES


def cmd_bench(args) -> int:
    from agpf.bench.results import stamp, write_result
    from services.settings import parse_tree

    given = list(args.set)  # as typed (noise=realistic), for the result's file name
    args.set = parse_tree(args.set, args.settings).items()  # bad settings: before any bench starts
    if args.what == "report":
        if not args.results:
            raise InputError("--results", "bench report renders the README of a results directory: give it")
        from agpf.bench.results import render
        emit({"bench": "report", "written": str(render(Path(args.results)))})
        return EXIT_OK
    table = io.StringIO()
    with contextlib.redirect_stderr(_Tee(sys.stderr, table)):
        result = run_bench(args)
    if args.results:
        # the bench's own lines: not the log lines of the services a fleet bench starts (`planner_local-0| ...`)
        lines = [ln for ln in table.getvalue().splitlines() if not re.match(r"^[\w-]+ *\| |^(INFO|DEBUG|WARNING) ", ln)]
        result = {**result, "stamp": stamp(), "table": lines}
        name = args.what if args.what != "scenarios" else f"scenarios-{args.kind or args.suite}"
        if args.what in ("scenarios", "pipeline") and given:  # under other settings: another result
            name += "".join("-" + item.replace("=", "_") for item in given)
        write_result(Path(args.results), name + ("-suite" if args.what == "fleet" and args.suite_fleet else ""),
                     result)
    emit(result)
    return EXIT_OK


class _Tee(io.TextIOBase):
    """stderr as it was, and a copy of what the bench printed (its table)."""

    def __init__(self, *streams):
        self.streams = streams

    def write(self, text):
        for s in self.streams:
            s.write(text)
        return len(text)

    def flush(self):
        for s in self.streams:
            s.flush()


def run_bench(args) -> dict:
    from agpf.bench.core import bench_global, bench_local, bench_pipeline, bench_scenarios, bench_speed

    if args.what == "messages":
        from agpf.bench.messages import bench_messages
        return bench_messages()
    elif args.what == "pipeline":
        from services.settings import parse_tree
        model = parse_tree(args.set).get("lidar").model  # --set lidar.model=vlp16: the cloud too, client only
        if model != "planar":
            return {"bench": "pipeline", model: bench_pipeline(cycles=args.cycles, topology="client", lidar_model=model)}
        results = {t: bench_pipeline(cycles=args.cycles, topology=t) for t in ("client", "peer")}
        return {"bench": "pipeline", **results}
    elif args.what == "global":
        return bench_global(runs=args.runs, seed=args.seed)
    elif args.what == "3d":
        from agpf.bench.volume import bench_3d
        return bench_3d(seed=args.seed)
    elif args.what == "local":
        return bench_local(runs=args.runs, seed=args.seed)
    elif args.what == "view":
        from agpf.bench.view import bench_view
        return bench_view(args.world or "dyn1", args.plot)
    elif args.what == "fleet" and args.suite_fleet:
        from agpf.bench.fleet import bench_fleet_suite
        if args.n < 1:
            raise InputError("--n", f"must be >= 1, got {args.n}")
        worlds = tuple((args.worlds or "swap4,cross8").split(","))
        share = {"both": (True, False), "true": (True,), "false": (False,)}[args.share_states]
        return bench_fleet_suite(worlds, args.n if args.n != 50 else 20, args.seed if args.seed != 7 else 0, share,
                                 args.set)
    elif args.what == "fleet":
        from agpf.bench.fleet import bench_fleet
        try:
            sizes = tuple(int(v) for v in (args.vehicles or "1,4,8,12,16").split(","))
            rates = tuple(float(v) for v in (args.rates or "1").split(","))
        except ValueError:
            raise InputError("--vehicles/--rates", "numbers separated by commas, e.g. --vehicles 2,4,8 --rates 1")
        if not all(1 <= n <= 64 for n in sizes) or not all(r > 0 for r in rates):
            raise InputError("--vehicles/--rates", "fleets of 1-64 vehicles, rates > 0")
        return bench_fleet(sizes, rates)
    elif args.what == "replan":
        from agpf.bench.replan import bench_replan
        return bench_replan(args.seed, args.n if args.n != 50 else 30)
    elif args.what == "perception":
        from agpf.bench.perception import bench_perception
        if args.n < 1:
            raise InputError("--n", f"must be >= 1, got {args.n}")
        return bench_perception(args.n, args.seed, args.set)
    elif args.what == "speed":
        if args.n < 1:
            raise InputError("--n", f"must be >= 1, got {args.n}")
        speeds = tuple(float(v) for v in args.speeds.split(",")) if args.speeds else None
        if speeds is not None and not all(v > 0 for v in speeds):
            raise InputError("--speeds", f"must be positive speeds separated by commas, got {args.speeds!r}")
        return bench_speed(args.n, args.seed, speeds or (1.0, 2.0, 3.0, 5.0), args.set)
    else:
        if args.n < 1:
            raise InputError("--n", f"must be >= 1, got {args.n}")
        return bench_scenarios(args.n, args.seed, args.set, args.kind or args.suite, baseline=not args.no_baseline)


def register(sub) -> None:
    """Add this group's commands to the `agpf` parser."""
    p = sub.add_parser("bench", help="benchmarks that print figures")
    p.add_argument("what", choices=["global", "3d", "local", "scenarios", "speed", "perception", "replan", "pipeline",
                                     "view", "fleet", "messages", "report"],
                   help="global: planning speed; 3d: the 3-D global plan (A* and rollout) on a 100 x 100 x 30 m city at 0.5 and "
                        "0.25 m voxels (time, expansions, memory); local: planner cycle, scan and sim speed; "
                        "scenarios: AGPF vs APF on random closed-loop worlds; "
                        "speed: the random worlds flown at cruise 1, 2, 3 and 5 m/s; "
                        "perception: the tracker against truth, ideal and realistic noise; "
                        "replan: D* Lite against A* from scratch on discovered obstacles; "
                        "pipeline: scan-to-setpoint latency through Zenoh and a planner_local process; "
                        "view: agpf view's CPU and the rates it serves during a mission at rate 1; "
                        "fleet: vehicles flown at once through agpf up against the rate (cycles on time, CPU); "
                        "messages: the encodings a scan, a local plan and a 3-D cloud could travel in; "
                        "report: render --results DIR/README.md from the results written there")
    p.add_argument("--runs", type=int, default=5, help="runs per case (median, min-max)")
    p.add_argument("--seed", type=int, default=7, help="seed of the generated worlds")
    p.add_argument("--n", type=int, default=50, help="scenarios, speed, perception: how many random worlds; "
                                                     "replan: how many replans (default 30)")
    add_settings_args(p)  # scenarios, speed, perception, fleet --fleet-suite: as for `agpf sim`
    p.add_argument("--results", metavar="DIR", help="also write the result, its table and a stamp (commit, machine, "
                   "date) to DIR/<bench>.json, and DIR/README.md from every result there (make bench: docs/results)")
    p.add_argument("--suite", choices=list(SUITES),
                   default="wide",
                   help="scenarios: the widened random suite (default), issue 3's classic one, blocked (the known "
                        "route closed by unknown walls and fences, another open), movers (1-3 moving obstacles "
                        "from every bearing, overtaking, waiting then starting, stopping on the route) or 3d "
                        "(beams, low walls, overhangs, canopies and movers off the scan plane; lidar.model=vlp16 "
                        "unless set), heights (3d's worlds with a ceiling and the goal on a pad 0.5-5 m high) or "
                        "terrain (a height field of hills and ridges, trees, boulders and masts on it, the goal on "
                        "the ground; lidar.model=vlp16 unless set), corridors (movers in a corridor too narrow to "
                        "pass them beside: only over or under; lidar.model=vlp16 unless set)")
    p.add_argument("--kind", choices=list(SUITES),
                   help="scenarios: the same as --suite (--kind blocked)")
    p.add_argument("--no-baseline", action="store_true",
                   help="scenarios: fly AGPF alone, not the APF baseline too (half the time)")
    p.add_argument("--speeds", metavar="V,V,...", help="speed: the cruise speeds (m/s; default 1,2,3,5)")
    p.add_argument("--world", help="view: the world flown (default dyn1)")
    p.add_argument("--plot", help="view: draw what the client received into this PNG")
    p.add_argument("--vehicles", metavar="N,N,...", help="fleet: the fleet sizes (default 1,4,8,12,16)")
    p.add_argument("--fleet-suite", dest="suite_fleet", action="store_true",
                   help="fleet: the seeded suite instead (agpf sim: --n runs per world, default 20, seeds from "
                        "--seed, default 0)")
    p.add_argument("--worlds", metavar="W,W", help="fleet --fleet-suite: the fleet worlds (default swap4,cross8)")
    p.add_argument("--share-states", choices=["both", "true", "false"], default="both",
                   help="fleet --fleet-suite: fly with the others' states shared, LiDAR only, or both (default)")
    p.add_argument("--rates", metavar="R,R,...", help="fleet: the rates (default 1)")
    p.add_argument("--cycles", type=int, default=1000, help="pipeline: measured cycles (default 1000)")
    p.set_defaults(func=cmd_bench)
