"""The message bus the services talk over: Zenoh on loopback by default, or in memory for tests.

    bus = ZenohBus(zenoh_config("client", connect=["tcp/127.0.0.1:7447"]))
    pub = bus.publisher("agpf/uav0/sensor/scan")      # type from shared.messages.KEYS
    pub.put({"stamp": t, ...})                         # seq added, validated, CDR or JSON by its type
    bus.subscribe("agpf/uav0/**", lambda key, msg: ...)  # decoded and validated; bad ones dropped
    bus.token("agpf/uav0/health/planner_local")        # liveliness: who is up

Network rule (docs/design.md §4): every session built by `zenoh_config`
disables multicast scouting and uses only the endpoints given (tcp/127.0.0.1 by
default). Shared memory is off: payloads are small (a scan in CDR is 1.5 kB),
and a killed process would leave segments behind in /dev/shm. Each sample
carries its encoding (`application/cdr;agpf.Scan`, `application/json;agpf.LocalPlan`). A bad message is counted per key,
logged once per key, and never reaches the handler or stops the service.
"""

from __future__ import annotations

import json
import logging
import math
import re
import threading
from collections import Counter, deque
from pathlib import Path
from typing import Callable

import msgspec

from shared.messages import MessageError, decode, encode_parsed, encoding_of, is_cdr, json_bytes, type_of_key

log = logging.getLogger("agpf.bus")

Handler = Callable[[str, dict], None]
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


# Zenoh drops a message that cannot enter a link's queue within this long (its default: 1 ms). On two busy cores
# a recorder or planner stalls longer than that now and then, and lost a message; 50 ms keeps latency bounded
# under congestion and drops only for a link that is really stuck.
WAIT_BEFORE_DROP_KEY = "transport/link/tx/queue/congestion_control/drop/wait_before_drop"
WAIT_BEFORE_DROP_US = 50_000


def zenoh_config(mode: str = "client", listen=(), connect=(), config_file: str | Path | None = None):
    """A zenoh.Config obeying the network rule; a user's config file (JSON5) overrides it."""
    import zenoh

    if config_file is not None:
        return zenoh.Config.from_file(str(config_file))
    if mode not in ("client", "peer", "router"):
        raise ValueError(f"zenoh mode must be client, peer or router, got {mode!r}")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("transport/shared_memory/enabled", "false")
    conf.insert_json5(WAIT_BEFORE_DROP_KEY, str(WAIT_BEFORE_DROP_US))
    if mode == "client":
        conf.insert_json5("connect/timeout_ms", "10000")  # wait up to 10 s for the router to come up
    return conf


class _Rejections:
    """Counts bad messages per key and logs the first of each key."""

    def __init__(self):
        self.counts: Counter[str] = Counter()
        self.why: dict[str, str] = {}  # the latest reason per key
        self._lock = threading.Lock()

    def reject(self, key: str, why: str) -> None:
        with self._lock:
            self.counts[key] += 1
            self.why[key] = why[:200]
            first = self.counts[key] == 1
        if first:
            log.warning("dropped a bad message on %s (further ones on this key are only counted): %s", key, why)

    def snapshot(self) -> tuple[dict[str, int], dict[str, str]]:
        with self._lock:
            return dict(self.counts), dict(self.why)


class Publisher:
    """Publishes one key's messages: adds `seq`, validates, serialises. Thread-safe: messages leave in the order
    of their seq (two threads of planner_global put the same key; a later seq could overtake an earlier one,
    which a replay would take for a restart of the service). A payload is not changed after it is put (its
    receivers share what it parses to): a republish that holds the last payload's very values with a new stamp
    costs its header only."""

    HEADER = ("stamp", "seq")

    def __init__(self, send: Callable[[bytes, dict], None], key: str, name: str):
        self.key, self.name, self._send = key, name, send
        self.seq = 0
        self._lock = threading.Lock()
        self._last: tuple | None = None  # (payload, parsed, JSON body or None) of the last message
        self._json = encoding_of(name) == "json"  # a republish shortcut for JSON only (CDR costs microseconds)

    def put(self, payload: dict) -> None:
        with self._lock:
            repeat = self._repeat(payload)
            if repeat is not None:
                data, parsed = repeat
            else:
                data, parsed = encode_parsed(self.name, {**payload, "seq": self.seq})
                self._last = (payload, parsed, None)
            self.seq += 1
            self._send(data, parsed)

    def _repeated(self, payload: dict) -> bool:
        """Whether the payload holds the very objects of the last one but for its header (a republish)."""
        last = self._last
        if last is None or not self._json or payload.keys() != last[0].keys():
            return False
        return all(payload[k] is last[0][k] for k in payload if k not in self.HEADER)

    def _repeat(self, payload: dict):
        """A republish (planner_global's plan every second: 46 kB of JSON, 2.4 ms to encode and check) as the
        last message's checked body with a new stamp and seq, or None. The bytes are the JSON a full encode
        writes (stamp and seq first)."""
        stamp = payload.get("stamp")
        if not self._repeated(payload) or type(stamp) not in (int, float) or not (0 <= stamp < math.inf):
            return None
        old, parsed, body = self._last
        if body is None:
            body = json_bytes({k: v for k, v in parsed.items() if k not in self.HEADER})
            self._last = (old, parsed, body)
        head = json_bytes({"stamp": stamp, "seq": self.seq})
        data = head[:-1] + (b"," + body[1:] if body != b"{}" else b"}")
        return data, {**parsed, "stamp": stamp, "seq": self.seq}


class _Republished:
    """The last message of each key, so that the same bytes heard again in this process (a second subscriber of
    the key: agpf up's outcome and a watcher) are not decoded twice, and so that a large JSON message republished
    with a new header only (planner_global's route once a second: the same body after a new stamp and seq,
    `Publisher._repeat`) is taken without parsing and checking 65 kB again (1.6 ms; agpf up hears 16 a second
    from a 16-vehicle fleet). Of a republish only the new header is parsed and checked (stamp a number >= 0, seq
    an integer >= 0); a body that differs by one byte is decoded in full. Receivers share the values, read-only,
    as the in-memory bus's receivers share a message."""

    MIN_BYTES = 8192  # smaller messages: only the same bytes again are known
    HEAD = re.compile(rb'\{"stamp":(-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?),"seq":(0|[1-9][0-9]*),')

    def __init__(self):
        self._last: dict[str, tuple[bytes, dict, int | None]] = {}  # key -> (bytes, message, where the body begins)

    def _head(self, data: bytes):
        if len(data) < self.MIN_BYTES:
            return None
        head = self.HEAD.match(data)
        if head is None:
            return None
        try:
            stamp = _NUMBER.decode(head.group(1))
        except msgspec.DecodeError:  # 1e999
            return None
        return (head.end(), stamp, int(head.group(2))) if 0 <= stamp < math.inf else None

    def get(self, key: str, data: bytes) -> dict | None:
        """The message, if these bytes are the last of this key or republish it with a valid header; else None."""
        last = self._last.get(key)
        if last is None:
            return None
        if last[0] == data:
            return last[1]
        if last[2] is None or len(data) < self.MIN_BYTES:
            return None
        head = self._head(data)
        if head is None or memoryview(data)[head[0]:] != memoryview(last[0])[last[2]:]:
            return None
        return {**last[1], "stamp": head[1], "seq": head[2]}

    def keep(self, key: str, data: bytes, msg: dict) -> None:
        """Remember a message decoded in full (a large one's body, when its bytes begin with the header it was
        parsed to have)."""
        head = self._head(data)
        body = head[0] if head is not None and msg.get("stamp") == head[1] and msg.get("seq") == head[2] else None
        self._last[key] = (bytes(data), msg, body)


_NUMBER = msgspec.json.Decoder()  # a JSON number as the full parse reads it (12 an int, 12.0 a float)


class _BusBase:
    def __init__(self):
        self.rejected = _Rejections()
        self.closing = False
        self._republished = _Republished()

    def _decode(self, key: str, data: bytes, name: str | None) -> dict | None:
        """The valid message, or None after counting the rejection."""
        name = name or type_of_key(key)
        if name is None:
            self.rejected.reject(key, "no message type for this key")
            return None
        msg = self._republished.get(key, data)
        if msg is not None:
            return msg
        try:
            msg = decode(name, data)
        except MessageError as exc:
            self.rejected.reject(key, str(exc))
            return None
        self._republished.keep(key, data, msg)
        return msg

    def _deliver(self, key: str, data: bytes, handler: Handler, name: str | None) -> None:
        if self.closing:
            return  # a sample that raced the shutdown
        msg = self._decode(key, data, name)
        if msg is None:
            return
        try:
            handler(key, msg)
        except Exception:  # a handler's bug must not kill the transport's thread
            if not self.closing:
                log.exception("handler for %s failed", key)

    def publisher(self, key: str, name: str | None = None) -> Publisher:
        name = name or type_of_key(key)
        if name is None:
            raise MessageError(f"no message type for key {key!r}")
        return Publisher(lambda data, parsed: self._put(key, name, data, parsed), key, name)


class Latest:
    """The newest `capacity` samples of a key expression, decoded and validated when drained.

    Older samples are dropped as newer ones arrive, so a reader that takes what is there never falls behind:
    in Zenoh's ring channel (no Python runs per sample, a flood costs the receiver nothing), or with `dedupe`
    in a Python ring that also drops payloads seen lately (one short call per sample).
    """

    def __init__(self, bus: "_BusBase", name: str | None, pull: Callable[[], list[tuple[str, bytes]]]):
        self._bus, self._name, self._pull = bus, name, pull

    def drain(self) -> list[tuple[str, dict]]:
        """(key, message) of what arrived since the last drain (at most `capacity`), oldest first."""
        out = []
        for key, data in self._pull():
            msg = self._bus._decode(key, data, self._name)
            if msg is not None:
                out.append((key, msg))
        return out


class _DedupeRing:
    """The newest `capacity` distinct payloads; one equal to any of the last `memory` seen is dropped."""

    def __init__(self, capacity: int, memory: int = 64):
        self.ring: deque = deque(maxlen=capacity)
        self.seen: deque = deque(maxlen=memory)
        self.seen_set: set = set()
        self.lock = threading.Lock()

    def add(self, key: str, data: bytes) -> None:
        if not self.seen.maxlen:  # memory 0: a plain ring
            with self.lock:
                self.ring.append((key, data))
            return
        h = hash(data)
        with self.lock:
            if h in self.seen_set:
                return
            if len(self.seen) == self.seen.maxlen:
                self.seen_set.discard(self.seen[0])
            self.seen.append(h)
            self.seen_set.add(h)
            self.ring.append((key, data))

    def pull(self) -> list[tuple[str, bytes]]:
        with self.lock:
            out = list(self.ring)
            self.ring.clear()
        return out


class ZenohBus(_BusBase):
    """The bus over a Zenoh session."""

    def __init__(self, config):
        import zenoh

        super().__init__()
        self._zenoh = zenoh
        self.session = zenoh.open(config)
        self._publishers: dict[str, object] = {}
        self._keep: list = []

    def _put(self, key: str, name: str, data: bytes, parsed: dict) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            base = self._zenoh.Encoding.APPLICATION_CDR if encoding_of(name) == "cdr" \
                else self._zenoh.Encoding.APPLICATION_JSON
            enc = base.with_schema(name)
            pub = self._publishers[key] = self.session.declare_publisher(key, encoding=enc)
        pub.put(data)

    def put_raw(self, key: str, data: bytes) -> None:
        """Publish bytes as they are (tests and replay; receivers validate)."""
        self.session.put(key, data)

    def subscribe(self, key_expr: str, handler: Handler, name: str | None = None) -> None:
        def on_sample(sample):
            self._deliver(str(sample.key_expr), sample.payload.to_bytes(), handler, name)
        self._keep.append(self.session.declare_subscriber(key_expr, on_sample))

    def subscribe_latest(self, key_expr: str, capacity: int = 8, name: str | None = None,
                         dedupe: bool = False) -> Latest:
        """A bounded ring of the newest samples. `dedupe`: a payload seen lately is dropped on arrival, so
        that a publisher repeating an old message cannot push a new one out (costs a Python call per sample)."""
        if dedupe:
            ring = _DedupeRing(capacity)
            self._keep.append(self.session.declare_subscriber(
                key_expr, lambda sample: ring.add(str(sample.key_expr), sample.payload.to_bytes())))
            return Latest(self, name, ring.pull)
        sub = self.session.declare_subscriber(key_expr, self._zenoh.handlers.RingChannel(capacity))
        self._keep.append(sub)

        def pull() -> list[tuple[str, bytes]]:
            out = []
            while (sample := sub.try_recv()) is not None:
                out.append((str(sample.key_expr), sample.payload.to_bytes()))
            return out
        return Latest(self, name, pull)

    def subscribe_raw(self, key_expr: str, handler: Callable[[str, bytes, str], None]) -> None:
        """Every sample as bytes with its encoding (the recorder)."""
        def on_sample(sample):
            try:
                handler(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding))
            except Exception:
                log.exception("raw handler for %s failed", sample.key_expr)
        self._keep.append(self.session.declare_subscriber(key_expr, on_sample))

    def queryable(self, key: str, latest: Callable[[], bytes | None]) -> None:
        """Answer `get(key)` with `latest()` (nothing while it returns None)."""
        def on_query(query):
            data = latest()
            if data is not None:
                query.reply(key, data, encoding=self._zenoh.Encoding.APPLICATION_CDR if is_cdr(data)
                            else self._zenoh.Encoding.APPLICATION_JSON)
        self._keep.append(self.session.declare_queryable(key, on_query))

    def get(self, key: str, timeout_s: float = 1.0) -> list[tuple[str, bytes]]:
        """(key, payload) of every reply to a query."""
        replies = self.session.get(key, timeout=timeout_s)
        return [(str(r.ok.key_expr), r.ok.payload.to_bytes()) for r in replies if r.ok is not None]

    def token(self, key: str):
        tok = self.session.liveliness().declare_token(key)
        self._keep.append(tok)
        return tok

    def alive(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens matching key_expr."""
        replies = self.session.liveliness().get(key_expr, timeout=timeout_s)
        return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)

    def close(self) -> None:
        self.closing = True
        for obj in self._keep:
            try:
                obj.undeclare()
            except Exception:  # already gone with the session
                pass
        self._keep.clear()
        self.session.close()


def wire_encoding(data: bytes, name: str | None) -> str:
    """The encoding string Zenoh gives a sample of these bytes (`application/cdr;agpf.Scan`)."""
    return f"application/{'cdr' if is_cdr(data) else 'json'};{name}"


def key_matches(key_expr: str, key: str) -> bool:
    """Whether a concrete key matches a key expression (`*` = one chunk, `**` = any number of chunks)."""
    def match(e: list[str], k: list[str]) -> bool:
        if not e:
            return not k
        if e[0] == "**":
            return any(match(e[1:], k[i:]) for i in range(len(k) + 1))
        return bool(k) and (e[0] == "*" or e[0] == k[0]) and match(e[1:], k[1:])
    return match(key_expr.split("/"), key.split("/"))


class MemoryBus(_BusBase):
    """An in-process bus with Zenoh's key-expression matching (`*` one chunk, `**` any), synchronous: a put
    reaches every matching subscriber before it returns, in the order they subscribed.

    A message from one of this bus's publishers was validated when it was encoded: its receivers share the
    message as parsed from its bytes (read-only, as ROS 2's intra-process messages are); bytes from `put_raw`
    are parsed and validated for each receiver as from any network. `keep_log` keeps every (key, bytes) put,
    for tests that look at the traffic."""

    def __init__(self, keep_log: bool = True):
        super().__init__()
        self._subs: list[tuple[str, Handler, str | None]] = []
        self._raw: list[tuple[str, Callable]] = []
        self.tokens: set[str] = set()
        self.log: list[tuple[str, bytes]] | None = [] if keep_log else None
        self.handler_errors = 0  # handlers that raised (a bug: logged, and the others still served)
        self._queryables: list[tuple[str, Callable[[], bytes | None]]] = []
        self._routes: dict[str, tuple[list, list]] = {}  # key -> its subscribers, raw subscribers

    def _route(self, key: str) -> tuple[list, list]:
        route = self._routes.get(key)
        if route is None:
            route = self._routes[key] = ([s for s in self._subs if key_matches(s[0], key)],
                                         [r for r in self._raw if key_matches(r[0], key)])
        return route

    def _put(self, key: str, name: str, data: bytes, parsed: dict) -> None:
        if self.log is not None:
            self.log.append((key, data))
        subs, raw = self._route(key)
        for _, handler, _want in subs:
            if self.closing:
                return
            try:
                handler(key, parsed)
            except Exception:  # as on Zenoh: a handler's bug does not stop the others
                self.handler_errors += 1  # ... and is counted: agpf sim's result, the benches and tests read it
                log.exception("handler for %s failed", key)
        for _, handler in raw:
            handler(key, data, wire_encoding(data, name))

    def put_raw(self, key: str, data: bytes, name: str | None = None) -> None:
        if self.log is not None:
            self.log.append((key, data))
        subs, raw = self._route(key)
        for _, handler, want in subs:
            self._deliver(key, data, handler, want)
        for _, handler in raw:
            handler(key, data, wire_encoding(data, name or type_of_key(key)))

    def subscribe(self, key_expr: str, handler: Handler, name: str | None = None) -> None:
        self._subs.append((key_expr, handler, name))
        self._routes.clear()

    def subscribe_raw(self, key_expr: str, handler) -> None:
        self._raw.append((key_expr, handler))
        self._routes.clear()

    def subscribe_latest(self, key_expr: str, capacity: int = 8, name: str | None = None,
                         dedupe: bool = False) -> Latest:
        ring = _DedupeRing(capacity, memory=64 if dedupe else 0)
        self.subscribe_raw(key_expr, lambda key, data, enc: ring.add(key, data))
        return Latest(self, name, ring.pull)

    def queryable(self, key: str, latest: Callable[[], bytes | None]) -> None:
        self._queryables.append((key, latest))

    def get(self, key: str, timeout_s: float = 0.0) -> list[tuple[str, bytes]]:
        replies = ((k, latest()) for k, latest in self._queryables if key_matches(key, k))
        return [(k, data) for k, data in replies if data is not None]

    def token(self, key: str):
        self.tokens.add(key)
        return key

    def alive(self, key_expr: str, timeout_s: float = 0.0) -> list[str]:
        return sorted(k for k in self.tokens if key_matches(key_expr, k))

    def close(self) -> None:
        self._subs.clear()
        self._raw.clear()
        self._routes.clear()
