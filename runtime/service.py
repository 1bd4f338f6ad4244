"""What every service shell shares: its command line, the bus connection, liveliness, a clean stop.

    python -m services.<name> --world map3 --vid uav0 --connect tcp/127.0.0.1:7447 [--rate R]
                              [--zenoh-config FILE] [--set NAME=VALUE ...]

`--vid uav0,uav1,...` (a fleet world's vehicles, or `all`): one process serves each of them on one Zenoh
session. A service's `main(ctx)` runs once per vehicle, in a thread of its own, with that vehicle's context
(`ctx.vid`, `ctx.world` = the world as that vehicle sees it), and the nodes it runs (`ctx.run_node`) all share
the process's one worker thread (runtime.executor.Worker); a service that serves its vehicles together
(vehicle_sim: one clock) says so with `fleet_main` and gets every vehicle in `ctx.vids`.

A service runs until SIGTERM or SIGINT, then undeclares everything and exits
0; it exits 2 with one line on bad input (a bad world, a bad setting). What
it refuses on the bus (schema failures counted by the bus, and what the
service itself refuses through `ctx.reject`) goes out at most once a second
as a REJECTED event with the counts per key.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass

from runtime.bus import DEFAULT_ENDPOINT, ZenohBus, zenoh_config
from runtime.executor import LiveExecutor, SimExecutor, Worker
from shared.errors import InputError
from shared.world.model import World, load_world


@dataclass
class ServiceContext:
    name: str
    world: World
    vid: str
    rate: float
    settings: object  # its settings (services.settings.Settings), when the service reads any
    bus: ZenohBus
    stop: threading.Event
    args: argparse.Namespace

    health: object = None  # the liveliness tokens, once declared
    t: float = 0.0  # the service's sim time (the latest tick it accepted): the stamp of its own events
    vids: list[str] = None  # every vehicle this process serves (vid is the first)
    worker: Worker = None  # the thread that runs every node of this process (run_node)

    def key(self, template: str) -> str:
        return template.format(vid=self.vid)

    def for_vehicle(self, vid: str) -> "ServiceContext":
        """This process's context for one of its vehicles (same bus, same stop)."""
        return dataclasses.replace(self, vid=vid, vids=[vid], world=self.world.for_vehicle(vid), health=None)

    @property
    def instance(self) -> int:
        """The vehicle's index in its world (PX4 multi-vehicle SITL: MAV_SYS_ID = instance + 1)."""
        return self.world.vids.index(self.vid) if self.vid in self.world.vids else 0

    def reject(self, key: str, why: str) -> None:
        """Count a well-formed message the service refuses (out of bounds, from the future, ...)."""
        self.bus.rejected.reject(key, why)

    def run_node(self, node, peers: bool = False, lock=None, on_output=None):
        """Run the node on this service's bus (runtime.executor.LiveExecutor): its declared inputs, triggers and
        outputs; `peers`: hear the other vehicles of a fleet (the node's PEERS); refused inputs are counted, and
        each trigger's stamp becomes the service's sim time."""
        return LiveExecutor(self.bus, node, self.key, self.stop, self.reject, self.vid, peers, lock, on_output,
                            on_tick=lambda t: setattr(self, "t", t), worker=self.worker).start()

    def wait(self) -> None:
        """Until the service is stopped. With a timeout: SIGTERM may land on a Zenoh thread, and a wait without
        one would never see the handler run (it kept an orphan alive once)."""
        while not self.stop.wait(0.25):
            pass

    def serve_node(self, node, lock: threading.Lock) -> dict:
        """The node's inputs handled as they come, on Zenoh's callback threads under `lock` (vehicle_sim: its node
        only takes messages; its tick is the autopilot's); returns its publishers. A refused input is counted."""
        return SimExecutor(self.bus, lock).serve(node, self.key, reject=self.reject)

    def ready(self) -> None:
        """Declare the health token of each vehicle served: the supervisor starts the mission once every service
        has one for every vehicle."""
        if self.health is None:
            self.health = [self.bus.token(f"agpf/{vid}/health/{self.name}") for vid in (self.vids or [self.vid])]


def parser(name: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m services.{name}", description=description)
    p.add_argument("--world", required=True, help="world file path or built-in name")
    p.add_argument("--vid", default="uav0", help="vehicle id in the key expressions (default uav0); a comma-separated "
                   "list, or all (a fleet world's vehicles), serves each from this one process")
    p.add_argument("--connect", default=DEFAULT_ENDPOINT, help=f"Zenoh router endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--zenoh-config", help="a Zenoh JSON5 config file; replaces the loopback default")
    p.add_argument("--rate", type=float, default=1.0, help="real-time factor of simulated time (default 1)")
    p.add_argument("--set", action="append", default=[], metavar="COMPONENT.NAME=VALUE",
                   help="a setting this service reads (`agpf settings`); AGPF_SET in the environment may hold more, "
                        "space-separated, for every service (each takes the ones it reads)")
    p.add_argument("--settings", metavar="FILE.toml", help="a settings file (one table per component)")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def parse_vids(text: str, world: World) -> list[str]:
    """`--vid`: one id, a comma-separated list, or `all`; a fleet world's must be its vehicles. Raises InputError."""
    vids = world.vids if text == "all" else [v.strip() for v in text.split(",")]
    for vid in vids:
        if not VID_RE.fullmatch(vid) or vid == "sim":
            raise InputError("--vid", f"{vid!r} is not a vehicle id (letters, digits, _ and -, at most 32)")
        if world.vehicles and vid not in world.vids:
            raise InputError("--vid", f"{vid!r} is not a vehicle of world {world.name!r} ({', '.join(world.vids)})")
    if len(set(vids)) != len(vids):
        raise InputError("--vid", f"a vehicle is named twice in {text!r}")
    if len(vids) > 1 and not world.vehicles:
        raise InputError("--vid", f"world {world.name!r} has one vehicle; a world with `vehicles` has more")
    return vids


def run_service(name: str, argv, main, description: str = "", extra_args=None, fleet_main: bool = False,
                settings_of=None) -> int:
    """Parse, connect, run `main(ctx)` until stopped, clean up.

    `settings_of(name, args)`: the service's settings (services.settings.service_settings), read before the bus
    connects so that a bad one exits 2 at once; `ctx.settings` holds them.

    main declares the health tokens itself (`ctx.ready()`) once it listens (its subscriptions and queryables
    declared) and is warm: the supervisor starts the mission on them, and a token declared before lost what was
    put in between (a goal put to planner_global then was never planned). Several
    vehicles (`--vid a,b`): main runs once per vehicle, each in a thread (module docstring), unless `fleet_main`.
    """
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format=f"%(levelname)s {name}: %(message)s")
    p = parser(name, description)
    if extra_args:
        extra_args(p)
    args = p.parse_args(argv)
    if args.verbose:
        logging.getLogger().setLevel(logging.DEBUG)
    if not args.rate > 0:
        print(f"{name}: error: --rate must be > 0", file=sys.stderr)
        return 2
    try:
        world = load_world(args.world)
        vids = parse_vids(args.vid, world)
        settings = settings_of(name, args) if settings_of else None
    except InputError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    parent = os.environ.get(PARENT_ENV)
    if parent and parent.isdigit():  # before the session opens: opening waits up to 10 s for the router
        threading.Thread(target=_exit_with_parent, args=(stop, int(parent)), name="parent", daemon=True).start()
    conf = zenoh_config("client", connect=[args.connect], config_file=args.zenoh_config)
    bus = ZenohBus(conf)
    ctx = ServiceContext(name, world.for_vehicle(vids[0]), vids[0], args.rate, settings, bus, stop, args, vids=vids,
                         worker=Worker(stop, name=f"{name}-nodes"))
    reporter = threading.Thread(target=_report_rejections, args=(ctx,), name="rejections", daemon=True)
    try:
        if fleet_main or len(vids) == 1:
            reporter.start()
            code = main(ctx) or 0
        else:
            reporter.start()
            code = _per_vehicle(ctx, vids, main)
    except InputError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        stop.set()
        _close_or_exit(bus, code)
    return code


def _per_vehicle(ctx: ServiceContext, vids: list[str], main) -> int:
    """main(ctx of each vehicle), each in a thread; the first to fail stops them all and gives the exit code."""
    failure: list[BaseException] = []

    def serve(vctx):
        try:
            main(vctx)
        except BaseException as exc:  # noqa: BLE001 - said below, once every vehicle's thread has stopped
            failure.append(exc)
            ctx.stop.set()

    vctxs = [ctx.for_vehicle(vid) for vid in vids]
    threads = [threading.Thread(target=serve, args=(v,), name=f"vehicle-{v.vid}", daemon=True) for v in vctxs]
    for th in threads:
        th.start()
    while not ctx.stop.wait(0.25) and all(th.is_alive() for th in threads):
        ctx.t = max(v.t for v in vctxs)  # the process's sim time: the stamp of its REJECTED events
    ctx.stop.set()
    for th in threads:
        th.join(timeout=5.0)
    if failure:
        raise failure[0]
    return 0


VID_RE = re.compile(r"[A-Za-z0-9_-]{1,32}")
CLOSE_WAIT_S = 2.0
PARENT_ENV = "AGPF_PARENT_PID"  # set by the supervisor: the service ends when that process is gone
PARENT_GONE_GRACE_S = 3.0


def _exit_with_parent(stop: threading.Event, parent_pid: int, poll_s: float = 0.25) -> None:
    """End the service when its supervisor is gone, even if the main thread is stuck in a native call.

    The supervisor's death signal (PR_SET_PDEATHSIG: SIGTERM) sets `stop` only when the main thread next runs
    Python; in about 1 heavy run in 5 a service outlived its killed supervisor by more than 5 s
    (tests/service/test_faults.py; the cause is not found, a main thread held in native code is one way).
    Reparenting is seen here, in a thread of its own: stop, then exit after PARENT_GONE_GRACE_S if the clean
    stop has not ended the process by then."""
    while not stop.wait(poll_s):
        if os.getppid() != parent_pid:
            try:
                logging.getLogger("agpf.service").warning("the supervisor (pid %d) is gone: stopping", parent_pid)
                stop.set()
                time.sleep(PARENT_GONE_GRACE_S)
                _flush_stderr()
            finally:  # whatever the logging or the flush did (the supervisor's end of the stderr pipe is gone)
                os._exit(0)


def _flush_stderr() -> None:
    """Flush stderr, whose reader may be gone: a BrokenPipeError here ended the thread that was to exit the
    process, and the service outlived its killed supervisor."""
    with contextlib.suppress(OSError, ValueError):
        sys.stderr.flush()


def _close_or_exit(bus, code: int) -> None:
    """Close the bus; a close that hangs (a router killed under it: Zenoh may wait for it) ends the process
    anyway after CLOSE_WAIT_S, so a stopped service never outlives its supervisor."""
    closer = threading.Thread(target=bus.close, name="bus-close", daemon=True)
    closer.start()
    closer.join(CLOSE_WAIT_S)
    if closer.is_alive():
        logging.getLogger("agpf.service").warning("the bus did not close within %.0f s: exiting", CLOSE_WAIT_S)
        _flush_stderr()
        os._exit(code)


def _report_rejections(ctx: ServiceContext, period_s: float = 1.0) -> None:
    """A REJECTED event whenever the counts grew: {counts: total per key, new: since the last one, why}."""
    pub = ctx.bus.publisher(ctx.key("agpf/{vid}/event"))
    reported: dict[str, int] = {}
    while not ctx.stop.wait(period_s):
        counts, why = ctx.bus.rejected.snapshot()
        new = {k: n - reported.get(k, 0) for k, n in counts.items() if n > reported.get(k, 0)}
        if not new:
            continue
        try:
            pub.put({"stamp": ctx.t, "source": ctx.name, "kind": "REJECTED",
                     "detail": {"counts": counts, "new": new, "why": {k: why.get(k, "") for k in new}}})
        except Exception:  # the bus is closing
            return
        reported = counts
