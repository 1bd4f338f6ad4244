"""What every service shell shares: its command line, the bus connection, liveliness, a clean stop.

    python -m services.<name> --world map3 --vid uav0 --connect tcp/127.0.0.1:7447 [--rate R]
                              [--zenoh-config FILE] [--set NAME=VALUE ...]

A service runs until SIGTERM or SIGINT, then undeclares everything and exits
0; it exits 2 with one line on bad input (a bad world, a bad setting). What
it refuses on the bus (schema failures counted by the bus, and what the
service itself refuses through `ctx.reject`) goes out at most once a second
as a REJECTED event with the counts per key.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass

from runtime.bus import DEFAULT_ENDPOINT, ZenohBus, zenoh_config
from shared.errors import InputError
from shared.world.model import World, load_world


@dataclass
class ServiceContext:
    name: str
    world: World
    vid: str
    rate: float
    settings: list[str]
    bus: ZenohBus
    stop: threading.Event
    args: argparse.Namespace

    health: object = None  # the liveliness token, once declared
    t: float = 0.0  # the service's sim time (the latest tick it accepted): the stamp of its own events

    def key(self, template: str) -> str:
        return template.format(vid=self.vid)

    def reject(self, key: str, why: str) -> None:
        """Count a well-formed message the service refuses (out of bounds, from the future, ...)."""
        self.bus.rejected.reject(key, why)

    def serve_node(self, node, lock: threading.Lock, after=None) -> dict:
        """The node on this service's bus (`serve_node` below); a refused input is counted."""
        return serve_node(self.bus, node, self.key, lock, after, self.reject)

    def ready(self) -> None:
        """Declare the health token: the supervisor starts the mission once every service has one."""
        if self.health is None:
            self.health = self.bus.token(self.key(f"agpf/{{vid}}/health/{self.name}"))


def serve_node(bus, node, key, lock, after=None, reject=None) -> dict:
    """Subscribe to what a node declares (its INPUTS) and return a publisher per output it declares.

    `key(template)` makes a concrete key. Each input goes to the node's handler under `lock`. A handler
    returns why it refused the message (a str: it goes to `reject(key, why)`), or the messages it answers
    with (a list of (key template, payload)), or anything else for a message taken. `after(name, msg)`,
    called under the lock for an input the node took, returns more messages to publish (a tick's). The
    service shells and `agpf sim` serve their nodes with this one function."""
    pubs = {template: bus.publisher(key(template)) for template in node.OUTPUTS}

    def handler(name: str, method):
        def on_message(k, msg):
            with lock:
                answer = method(msg)
                refused = isinstance(answer, str)
                out = list(answer) if isinstance(answer, list) else []
                if after is not None and not refused:
                    out += after(name, msg)
            if refused and reject is not None:
                reject(k, answer)
            for template, payload in out:
                pubs[template].put(payload)
        return on_message

    for template, (name, method) in node.INPUTS.items():
        bus.subscribe(key(template), handler(name, getattr(node, method)))
    return pubs


def parser(name: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m services.{name}", description=description)
    p.add_argument("--world", required=True, help="world file path or built-in name")
    p.add_argument("--vid", default="uav0", help="vehicle id in the key expressions (default uav0)")
    p.add_argument("--connect", default=DEFAULT_ENDPOINT, help=f"Zenoh router endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--zenoh-config", help="a Zenoh JSON5 config file; replaces the loopback default")
    p.add_argument("--rate", type=float, default=1.0, help="real-time factor of simulated time (default 1)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a parameter of this service")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def run_service(name: str, argv, main, description: str = "", extra_args=None, ready_in_main: bool = False) -> int:
    """Parse, connect, declare the health token, run `main(ctx)` until stopped, clean up.

    With `ready_in_main`, main declares the token itself (`ctx.ready()`) once it listens and is warm.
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
    ctx = ServiceContext(name, world, args.vid, args.rate, args.set, bus, stop, args)
    reporter = threading.Thread(target=_report_rejections, args=(ctx,), name="rejections", daemon=True)
    try:
        if not ready_in_main:
            ctx.ready()
        reporter.start()
        code = main(ctx) or 0
    except InputError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        stop.set()
        _close_or_exit(bus, code)
    return code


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
