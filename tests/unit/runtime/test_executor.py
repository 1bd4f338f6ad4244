"""One schedule rule, two executors: a node's declared triggers run the same in one process and on a bus with a
worker thread (runtime/executor.py, shared/schedule.py)."""

import threading
import time

from runtime.bus import MemoryBus
from runtime.executor import LiveExecutor, SimExecutor
from shared.schedule import Schedule, Trigger

CLOCK, EVENT = "agpf/sim/clock", "agpf/{vid}/event"


class Ticker:
    """A node that says TICK on each clock tick and BEAT once a second of sim time; goals it only counts."""

    INPUTS = {CLOCK: ("clock", "on_clock"), "agpf/{vid}/mission/goal": ("goal", "on_goal")}
    OUTPUTS = (EVENT,)
    TRIGGERS = (Trigger("clock", "tick"), Trigger("clock", "beat", 1.0))
    NEWEST = ("goal",)

    def __init__(self, slow_s: float = 0.0):
        self.goals, self.ticks, self.slow_s = [], [], slow_s

    def on_clock(self, msg):
        return None if msg["stamp"] < 100 else "from the far future"

    def on_goal(self, msg):
        self.goals.append(msg["position"])

    def tick(self, t):
        self.ticks.append(t)
        time.sleep(self.slow_s)
        return [(EVENT, {"stamp": t, "source": "test", "kind": "TICK"})]

    def beat(self, t):
        return [(EVENT, {"stamp": t, "source": "test", "kind": "BEAT"})]


def test_a_periodic_trigger_runs_once_per_period_of_sim_time_and_again_after_a_restart():
    node = Ticker()
    schedule = Schedule(node)
    beats = [t for t in [k / 30 for k in range(100)] + [0.0, 0.5, 1.2]
             if any(p["kind"] == "BEAT" for _, p in schedule.run("clock", t))]
    assert [round(t, 3) for t in beats] == [0.0, 1.0, 2.0, 3.0, 0.0, 1.2]  # 3.3 s of ticks, then a restart
    assert schedule.run("clock", 1.2) == []  # the same stamp again is no new tick
    assert schedule.run("goal", 5.0) == []  # not a trigger input


def test_the_sim_executor_runs_the_triggers_as_each_tick_is_published():
    bus = MemoryBus(keep_log=False)
    node = Ticker()
    SimExecutor(bus).serve(node, lambda t: t.format(vid="uav0"))
    events = []
    bus.subscribe("agpf/uav0/event", lambda k, msg: events.append((msg["stamp"], msg["kind"])))
    clock = bus.publisher(CLOCK)
    for k in range(25):
        clock.put({"stamp": k / 10})
    assert [e for e in events if e[1] == "BEAT"] == [(0.0, "BEAT"), (1.0, "BEAT"), (2.0, "BEAT")]
    assert len([e for e in events if e[1] == "TICK"]) == 25


def _until(condition, timeout_s=20.0):
    end = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < end:
        time.sleep(0.01)
    return condition()


def test_the_live_executor_skips_ticks_of_a_slow_node_and_plans_only_the_newest_goal():
    bus = MemoryBus(keep_log=False)
    node = Ticker(slow_s=0.05)
    stop = threading.Event()
    refused = []
    executor = LiveExecutor(bus, node, lambda t: t.format(vid="uav0"), stop, reject=lambda k, why: refused.append(why))
    executor.start()
    try:
        clock, goal = bus.publisher(CLOCK), bus.publisher("agpf/uav0/mission/goal")
        clock.put({"stamp": 0.0})
        assert _until(lambda: node.ticks == [0.0])
        with executor._wake:  # a burst arrives while the worker is busy: it is handled as one batch
            for k in range(1, 11):
                clock.put({"stamp": k / 10})
            for k in range(5):
                goal.put({"stamp": 0.0, "position": [float(k), 0.0]})
        assert _until(lambda: node.goals)  # the goals came after the ticks: handled after them
        assert node.ticks == [0.0, 1.0]  # ten queued ticks: only the newest ran
        assert node.goals == [[4.0, 0.0]]  # five queued goals: only the newest was taken
        clock.put({"stamp": 1e6})
        assert _until(lambda: refused == ["from the far future"])
        assert node.ticks == [0.0, 1.0]  # a refused tick triggers nothing
    finally:
        stop.set()
        executor.thread.join(timeout=5)


def test_a_node_that_fails_on_one_message_is_counted_and_goes_on():
    """A bug in a handler or a trigger (an exception) must not end the worker: the service would stay up and
    plan nothing more."""
    class Fragile(Ticker):
        def on_goal(self, msg):
            if msg["position"][0] < 0:
                raise ValueError("the truth value of an array is ambiguous")
            super().on_goal(msg)

    bus = MemoryBus(keep_log=False)
    node = Fragile()
    stop = threading.Event()
    refused = []
    executor = LiveExecutor(bus, node, lambda t: t.format(vid="uav0"), stop, reject=lambda k, why: refused.append(why))
    executor.start()
    try:
        goal, clock = bus.publisher("agpf/uav0/mission/goal"), bus.publisher(CLOCK)
        goal.put({"stamp": 0.0, "position": [-1.0, 0.0]})
        assert _until(lambda: refused)
        assert "ValueError" in refused[0]
        goal.put({"stamp": 0.0, "position": [2.0, 0.0]})
        clock.put({"stamp": 0.5})
        assert _until(lambda: node.goals == [[2.0, 0.0]] and node.ticks == [0.5])  # still working
    finally:
        stop.set()
        executor.thread.join(timeout=5)


class Mapper(Ticker):
    """A tick whose map work runs after its messages are out (Trigger.then)."""

    TRIGGERS = (Trigger("clock", "tick", then="map"),)

    def __init__(self, seen):
        super().__init__()
        self.seen = seen  # what a subscriber had received when map() began

    def map(self, t):
        self.seen.append(("map", t, len(self.seen)))
        return [(EVENT, {"stamp": t, "source": "test", "kind": "MAPPED"})]


def _kinds_in_order(make_executor):
    bus = MemoryBus(keep_log=False)
    seen = []
    node = Mapper(seen)
    bus.subscribe("agpf/uav0/event", lambda k, msg: seen.append((msg["kind"], msg["stamp"])))
    stop = threading.Event()
    executor = make_executor(bus, node, stop)
    clock = bus.publisher(CLOCK)
    try:
        for k in range(3):
            clock.put({"stamp": k / 10})
            assert _until(lambda: len(seen) >= 3 * (k + 1))
    finally:
        stop.set()
        if executor is not None:
            executor.thread.join(5)
    return [e[:2] for e in seen]


def test_then_work_runs_after_the_ticks_messages_are_published_in_both_executors():
    key = lambda t: t.format(vid="uav0")  # noqa: E731
    expected = [x for k in range(3) for x in (("TICK", k / 10), ("map", k / 10), ("MAPPED", k / 10))]
    sim = _kinds_in_order(lambda bus, node, stop: SimExecutor(bus).serve(node, key) and None)
    live = _kinds_in_order(lambda bus, node, stop: LiveExecutor(bus, node, key, stop).start())
    assert sim == expected and live == expected


def test_one_worker_serves_every_vehicle_of_a_process_and_a_failing_one_does_not_stop_the_others():
    """A fleet's service runs all its nodes on one thread (runtime.executor.Worker): each vehicle's ticks still
    run, on that thread, and a node whose output cannot be published loses its batch, not the others' service."""
    from runtime.executor import Worker

    class Broken(Ticker):
        def tick(self, t):
            super().tick(t)
            return [(EVENT, {"stamp": -1.0, "source": "test", "kind": "TICK"})]  # refused by the schema

        def beat(self, t):
            return [(EVENT, {"stamp": -1.0, "source": "test", "kind": "BEAT"})]

    bus = MemoryBus(keep_log=False)
    stop = threading.Event()
    worker = Worker(stop, name="test-nodes")
    nodes = {"uav0": Ticker(), "uav1": Broken(), "uav2": Ticker()}
    threads = {}
    for vid, node in nodes.items():
        node.tick = (lambda f: lambda t: threads.setdefault(threading.current_thread().name, 0) or f(t))(node.tick)
        LiveExecutor(bus, node, lambda t, v=vid: t.format(vid=v), stop, own_vid=vid, worker=worker).start()
    events = []
    bus.subscribe("agpf/*/event", lambda k, msg: events.append((k.split("/")[1], msg["kind"])))
    try:
        clock = bus.publisher(CLOCK)
        for k in range(5):
            clock.put({"stamp": k / 10})
            assert _until(lambda: all(len(n.ticks) == k + 1 for n in nodes.values()))
        assert _until(lambda: len(events) == 12)  # 5 TICKs and a BEAT each
        assert sorted({vid for vid, _ in events}) == ["uav0", "uav2"]  # uav1's ticks ran; its messages are refused
        assert list(threads) == ["test-nodes"]  # every node's tick on the one worker thread
    finally:
        stop.set()
        worker.thread.join(5)


def test_the_nodes_of_one_worker_hear_every_other_vehicle_from_one_decoded_copy():
    """A fleet's states reach each node of a process but its own (PEERS), decoded once for all of them."""
    from runtime.executor import Worker
    from tests.samples import SAMPLES

    class Listener(Ticker):
        PEERS = ("agpf/*/vehicle/state", "on_peer")

        def __init__(self):
            super().__init__()
            self.heard = []

        def on_peer(self, vid, msg):
            self.heard.append((vid, msg))

    bus = MemoryBus(keep_log=False)
    stop = threading.Event()
    worker = Worker(stop, name="test-nodes")
    nodes = {vid: Listener() for vid in ("uav0", "uav1")}
    for vid, node in nodes.items():
        LiveExecutor(bus, node, lambda t, v=vid: t.format(vid=v), stop, own_vid=vid, peers=True, worker=worker).start()
    try:
        for vid in ("uav0", "uav1", "uav2"):
            bus.publisher(f"agpf/{vid}/vehicle/state").put({**SAMPLES["agpf.VehicleState"], "stamp": 1.0})
        bus.publisher(CLOCK).put({"stamp": 1.0})
        assert _until(lambda: all(len(n.ticks) == 1 for n in nodes.values()))
        assert [vid for vid, _ in nodes["uav0"].heard] == ["uav1", "uav2"]
        assert [vid for vid, _ in nodes["uav1"].heard] == ["uav0", "uav2"]
        assert nodes["uav0"].heard[1][1] is nodes["uav1"].heard[1][1]  # uav2's state: one copy for both
    finally:
        stop.set()
        worker.thread.join(5)
