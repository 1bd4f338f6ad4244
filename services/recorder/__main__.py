"""Recorder service: every agpf/** message to an MCAP file (docs/design.md §6), plus Foxglove-ready channels.

Zenoh's callback only stamps each message with its receive time and queues it
(a few microseconds: a burst is never dropped by the transport for a slow
subscriber); a writer thread encodes and writes. The queue holds at most
`--queue` messages; beyond that the newest are dropped and counted (logged,
and in the REJECTED event of this service), so memory stays bounded under a
flood. A chunk is closed at least every second: a SIGKILL loses at most that.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections import deque

from runtime.service import run_service
from runtime.mcap_io import Recording
from shared.world.model import world_document

log = logging.getLogger("agpf.recorder")


def main(ctx) -> int:
    rec = Recording(ctx.args.out, foxglove=ctx.args.foxglove, world=world_document(ctx.args.world),
                    foxglove_encoding=ctx.args.foxglove_encoding)
    queue: deque = deque()
    ready = threading.Condition()
    limit = ctx.args.queue

    def on_raw(key, data, encoding):
        item = (key, data, time.time_ns())
        with ready:
            if len(queue) >= limit:
                ctx.reject("recorder/queue", f"more than {limit} messages waiting: dropped")
                return
            queue.append(item)
            ready.notify()

    ctx.bus.subscribe_raw("agpf/**", on_raw)
    ctx.ready()  # subscribed: the mission (which starts once every service is ready) is recorded from its start
    log.info("recording agpf/** to %s", rec.path)
    while True:
        with ready:
            ready.wait_for(lambda: queue or ctx.stop.is_set(), timeout=0.25)
            batch = list(queue)
            queue.clear()
        for key, data, log_ns in batch:
            rec.add(key, data, log_time_ns=log_ns)
        rec.maybe_flush()
        if ctx.stop.is_set() and not batch:
            break
    rec.finish()
    dropped = ctx.bus.rejected.counts.get("recorder/queue", 0)
    log.info("%d messages written to %s%s", rec.count, rec.path, f" ({dropped} dropped: queue full)" if dropped else "")
    return 0


def cli(argv=None) -> int:
    def extra(p):
        p.add_argument("--out", required=True, help="the MCAP file to write")
        p.add_argument("--no-foxglove", dest="foxglove", action="store_false",
                       help="do not add the Foxglove-ready channels (foxglove/...)")
        p.add_argument("--foxglove-encoding", choices=["protobuf", "json"], default="protobuf",
                       help="Foxglove's geometry types (transforms, scan, scene, paths) in protobuf (default: "
                            "Foxglove and Rerun show them) or in JSON")
        p.add_argument("--queue", type=int, default=200_000,
                       help="messages that may wait for the writer (default 200000, ~0.5 GB of scans at most)")

    return run_service("recorder", argv, main, __doc__, extra, fleet_main=True)  # agpf/**: every vehicle at once


if __name__ == "__main__":
    sys.exit(cli())
