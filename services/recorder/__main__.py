"""Recorder service: every agpf/** message to an MCAP file (DESIGN.md section 6), plus Foxglove-ready channels."""

from __future__ import annotations

import logging
import sys
import threading

from services.common import run_service
from services.recorder.mcap_io import Recording

log = logging.getLogger("agpf.recorder")


def main(ctx) -> int:
    rec = Recording(ctx.args.out, foxglove=ctx.args.foxglove)
    lock = threading.Lock()

    def on_raw(key, data, encoding):
        with lock:
            if not rec.finished:
                rec.add(key, data)

    ctx.bus.subscribe_raw("agpf/**", on_raw)
    log.info("recording agpf/** to %s", rec.path)
    while not ctx.stop.wait(0.25):
        with lock:
            rec.maybe_flush()
    with lock:
        rec.finish()
    log.info("%d messages written to %s", rec.count, rec.path)
    return 0


def cli(argv=None) -> int:
    def extra(p):
        p.add_argument("--out", required=True, help="the MCAP file to write")
        p.add_argument("--no-foxglove", dest="foxglove", action="store_false",
                       help="do not add the Foxglove-ready channels (foxglove/...)")

    return run_service("recorder", argv, main, __doc__, extra)


if __name__ == "__main__":
    sys.exit(cli())
