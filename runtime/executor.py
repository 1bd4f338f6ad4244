"""Executors: what runs a node. A node only declares; the executor owns time (docs/design.md §8).

A node (services/*/node.py) declares
- `INPUTS`: key template -> (input name, handler); a handler takes one message and returns why it refused it (a
  str), messages it answers with (a list of (key template, payload)), or anything else for a message taken;
- `TRIGGERS`: `Trigger(on, method, period_s, then)`: when input `on` arrives with stamp t, `method(t)` runs (at most
  once per `period_s` of sim time; 0: every time) and returns the messages to publish; `then(t)`, when named, runs
  once those are published and returns more (work off the path from input to output);
- `BATCHED` (optional): {input name: ring size}: inputs a live executor keeps in a bounded ring (the oldest go)
  and hands to the node only at its next trigger, so that a flood cannot queue up work;
- `NEWEST` (optional): inputs of which a live executor handles only the newest message waiting (a flood of goals
  costs one plan);
- `PEERS` (optional, fleets): (key expression of every vehicle's key, handler(vid, msg)): the other vehicles'
  messages, kept in a ring and handed over at the trigger;
- `OUTPUTS`: the key templates it publishes.

Two executors run the same declarations:
- `SimExecutor`: one process, the in-memory bus, simulated time. Each message is handled when it is published
  and the triggers it is due for run at once: deterministic (`agpf sim`).
- `LiveExecutor`: Zenoh. Callbacks only queue; a worker thread handles each node's queue in order of arrival,
  the batched inputs and peers at each trigger, then the triggers (the service shells). Every node of a process
  shares one `Worker` (rclpy's single-threaded executor with several nodes): its Python holds the GIL anyway, and
  a thread per vehicle only added switches between them.
`agpf replay` feeds a node the inputs each recorded output names, through the same handlers.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections import deque

from shared.fleet import vid_of
from shared.schedule import Schedule

log = logging.getLogger("agpf.executor")


def _answer(method, msg):
    """(why it was refused or None, the messages it answers with) of one handler call."""
    answer = method(msg)
    if isinstance(answer, str):
        return answer, []
    return None, list(answer) if isinstance(answer, list) else []


def _publishers(bus, node, key) -> dict:
    return {template: bus.publisher(key(template)) for template in node.OUTPUTS}


class SimExecutor:
    """Each input handled on the thread that delivers it, its due triggers at once: on the in-memory bus that is as
    it is published (agpf sim, deterministic). vehicle_sim serves its node so on Zenoh too, under `lock`."""

    def __init__(self, bus, lock=None):
        self.bus = bus
        self.lock = lock or contextlib.nullcontext()

    def serve(self, node, key, own_vid: str | None = None, peers: bool = False, reject=None) -> dict:
        """Subscribe the node's inputs (and, `peers`, the other vehicles' keys); returns its publishers."""
        pubs = _publishers(self.bus, node, key)
        schedule = Schedule(node)

        def handler(name, method):
            def on_message(k, msg):
                with self.lock:
                    why, out = _answer(method, msg)
                    if why is None and schedule.is_tick(name):
                        out += schedule.run(name, msg["stamp"])
                if why is not None:
                    if reject is not None:
                        reject(k, why)
                    return
                for template, payload in out:
                    pubs[template].put(payload)
                with self.lock:
                    later = schedule.run_then()
                for template, payload in later:
                    pubs[template].put(payload)
            return on_message

        for template, (name, method) in node.INPUTS.items():
            self.bus.subscribe(key(template), handler(name, getattr(node, method)))
        if peers and getattr(node, "PEERS", None):
            expr, method = node.PEERS
            feed = getattr(node, method)
            self.bus.subscribe(expr, lambda k, msg: feed(vid_of(k), msg) if vid_of(k) != own_vid else None)
        return pubs


class LiveExecutor:
    """A node on Zenoh: callbacks queue, one worker thread handles the queue, the batched inputs and the
    triggers, in that order, under the node's lock (`lock`, which the shell may share with its other threads)."""

    QUEUED = 256  # unbatched messages waiting for the worker (a flood: the oldest go, and are counted)

    def __init__(self, bus, node, key, stop: threading.Event, reject=None, own_vid: str | None = None,
                 peers: bool = False, lock=None, on_output=None, on_tick=None, worker: "Worker | None" = None):
        """`on_output(template, payload)`: called for each message published (a log line); `on_tick(t)`: after a
        trigger input of stamp t was taken (the shell's sim time); `worker`: the thread that serves it, shared with
        the process's other nodes (None: a worker of its own)."""
        self.bus, self.node, self.key, self.stop = bus, node, key, stop
        self.reject = reject or (lambda k, why: None)
        self.lock = lock or threading.Lock()
        self.on_output, self.on_tick = on_output, on_tick
        self.schedule = Schedule(node)
        self.pubs = _publishers(bus, node, key)
        batched = getattr(node, "BATCHED", {})
        self.newest = set(getattr(node, "NEWEST", ()))
        self.handlers = {name: getattr(node, method) for _, (name, method) in node.INPUTS.items()}
        keys = {name: key(template) for template, (name, _) in node.INPUTS.items()}
        self.rings = {name: bus.subscribe_latest(keys[name], size, dedupe=True) for name, size in batched.items()}
        self.worker = worker or Worker(stop, name=f"node-{type(node).__name__}")
        self.peers = None
        if peers and getattr(node, "PEERS", None):
            expr, method = node.PEERS
            feed = self.worker.peer_feed(bus, expr)
            self.peers = (feed, feed.reader(), getattr(node, method), own_vid)
        self._queue: deque = deque(maxlen=self.QUEUED)
        self._wake = self.worker.wake
        for name, k in keys.items():
            if name not in self.rings:
                bus.subscribe(k, self._enqueue(name))

    def start(self) -> "LiveExecutor":
        self.worker.serve(self)
        return self

    @property
    def thread(self) -> threading.Thread:
        return self.worker.thread

    def _enqueue(self, name):
        def on_message(k, msg):
            with self._wake:
                if len(self._queue) == self._queue.maxlen:
                    self.reject(k, "the node's queue is full: the oldest message went")
                self._queue.append((name, k, msg))
                self._wake.notify()
        return on_message

    def inject(self, name: str, key: str, msg: dict) -> None:
        """Hand the node a message that did not come by subscription (an answer to a query)."""
        self._enqueue(name)(key, msg)

    def publish(self, out) -> None:
        for template, payload in out:
            self.pubs[template].put(payload)
            if self.on_output is not None:
                self.on_output(template, payload)

    def _take(self) -> list:
        """The messages waiting (the worker holds `_wake`)."""
        items = list(self._queue)
        self._queue.clear()
        return items

    def _handle(self, items: list) -> None:
        """One batch of this node's messages, in order of arrival."""
        newest = {name: i for i, (name, _, _) in enumerate(items) if name in self.newest}
        items = [item for i, item in enumerate(items) if item[0] not in self.newest or newest[item[0]] == i]
        # every message is handled, but only the newest of the trigger inputs triggers: a slow node skips ticks,
        # it never queues them up
        last = {name: i for i, (name, _, _) in enumerate(items) if self.schedule.is_tick(name)}
        for i, (name, k, msg) in enumerate(items):
            tick = last.get(name) == i
            try:
                with self.lock:
                    why, out = _answer(self.handlers[name], msg)
                    if why is None and tick:
                        out += self._batched()
                        out += self.schedule.run(name, msg["stamp"])
            except Exception as exc:  # a node's bug on one message: counted and logged, the node lives on
                log.exception("%s: handling %s failed", type(self.node).__name__, k)
                self.reject(k, f"the node failed on it: {type(exc).__name__}: {str(exc)[:120]}")
                continue
            if why is not None:
                self.reject(k, why)
                continue
            if tick and self.on_tick is not None:
                self.on_tick(msg["stamp"])
            self.publish(out)
            if tick:
                self._then()

    def _then(self) -> None:
        """The triggers' `then` work, after their messages went out (a failure: logged, the node lives on)."""
        try:
            with self.lock:
                out = self.schedule.run_then()
        except Exception:
            log.exception("%s: the work after a tick failed", type(self.node).__name__)
            return
        self.publish(out)

    def _batched(self) -> list:
        """The batched inputs and the peers that came since the last trigger, handed to the node."""
        out = []
        for name, ring in self.rings.items():
            for k, msg in ring.drain():
                why, answer = _answer(self.handlers[name], msg)
                if why is not None:
                    self.reject(k, why)
                out += answer
        if self.peers is not None:
            feed, waiting, handle, own = self.peers
            feed.pull()
            while waiting:
                k, msg = waiting.popleft()
                if vid_of(k) != own:
                    handle(vid_of(k), msg)
        return out


class PeerFeed:
    """A fleet's key expression (every vehicle's state or truth) for the nodes of one worker: one subscription,
    each sample decoded and checked once and handed to every node that reads it (read-only, as the in-memory bus
    shares a message), each node's newest `capacity` kept until it takes them.

    [decision] Each node had its own ring and decoded every sample itself: N vehicles in a process decoded N x N
    states (sensor_sim at 16 vehicles: 7,700 vehicle states a second, most of its CPU)."""

    def __init__(self, bus, expr: str, capacity: int = 256):
        self.ring = bus.subscribe_latest(expr, capacity=capacity)
        self.capacity = capacity
        self.readers: list[deque] = []

    def reader(self) -> deque:
        waiting: deque = deque(maxlen=self.capacity)
        self.readers.append(waiting)
        return waiting

    def pull(self) -> None:
        """What arrived since the last pull (by any node), to every reader."""
        for item in self.ring.drain():
            for waiting in self.readers:
                waiting.append(item)


class Worker:
    """The thread that serves one or more LiveExecutors: it waits for any of their queues, then handles each
    node's batch in turn. It ends when `stop` is set."""

    def __init__(self, stop: threading.Event, name: str = "node-worker"):
        self.stop = stop
        self.wake = threading.Condition()
        self.executors: list[LiveExecutor] = []
        self.feeds: dict[tuple[int, str], PeerFeed] = {}
        self.thread = threading.Thread(target=self._work, name=name, daemon=True)

    def peer_feed(self, bus, expr: str) -> PeerFeed:
        """The feed of `expr` this worker's nodes share (made by the first that asks)."""
        with self.wake:
            feed = self.feeds.get((id(bus), expr))
            if feed is None:
                feed = self.feeds[(id(bus), expr)] = PeerFeed(bus, expr)
            return feed

    def serve(self, executor: LiveExecutor) -> None:
        with self.wake:
            self.executors.append(executor)
            if self.thread.ident is None:
                self.thread.start()
            self.wake.notify()

    def _waiting(self) -> bool:
        return self.stop.is_set() or any(e._queue for e in self.executors)

    def _work(self) -> None:
        while not self.stop.is_set():
            with self.wake:
                self.wake.wait_for(self._waiting, timeout=0.2)
                batches = [(e, e._take()) for e in self.executors if e._queue]
            for executor, items in batches:
                if executor.stop.is_set():
                    continue
                try:
                    executor._handle(items)
                except Exception:  # a publish that failed: this node's batch is lost, the other nodes are served
                    log.exception("%s: a batch failed", type(executor.node).__name__)
