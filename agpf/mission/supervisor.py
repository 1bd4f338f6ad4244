"""`agpf up`: the supervisor. Hosts the Zenoh router, runs every service of compose.yaml as a child process,
flies the mission, stops everything cleanly and prints the result (docs/design.md §2).

Children get a parent-death signal (SIGTERM when the supervisor dies) and
their own log file; their stderr lines are echoed with a `name |` prefix. A
child that dies is restarted with backoff. The result is the mission's outcome
as `agpf sim` computes it (agpf/mission/outcome.py, from the messages the supervisor
hears) plus `services: {name: {pid, restarts}}`.

The mission goal is state, not a one-shot message: the supervisor holds the
current goal (the world's, then the newest any tool puts on mission/goal) and
answers `get agpf/<vid>/mission/goal` with it, so a planner_global that starts
or restarts late asks for it and plans it. `reached_goal` is physical: the
vehicle landed and disarmed within LANDING_GOAL_TOL_M of the current goal; no
event decides it.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import os
import signal
import subprocess
import sys
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from agpf.mission.outcome import FleetOutcome
from runtime.bus import ZenohBus, zenoh_config
from runtime.security import write_configs
from runtime.service import PARENT_ENV
from services.settings import parse_tree
from shared import messages as m
from shared.world.model import World

log = logging.getLogger("agpf.up")
ROOT = Path(__file__).resolve().parents[2]  # the checkout: compose.yaml, out/
SERVICES = ("planner_global", "planner_local", "sensor_sim", "vehicle_sim", "recorder")
PLANNERS = ("planner_global", "planner_local")  # a vehicle's own (its companion computer's); may run elsewhere


def compose_services(path: Path = ROOT / "compose.yaml") -> dict[str, dict]:
    """The services `agpf up` runs: name -> {module, args} from compose.yaml's `x-agpf` entries."""
    doc = yaml.safe_load(path.read_text())
    out = {}
    for name, svc in doc["services"].items():
        ext = svc.get("x-agpf")
        if ext:
            out[name] = {"module": ext["module"], "args": list(ext.get("args", []))}
    return out


def _pdeathsig(sig: int = signal.SIGTERM, niceness: int = 0) -> None:
    """In the child: die with the parent (Linux prctl PR_SET_PDEATHSIG); lower its CPU priority by `niceness`."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, sig)
    except OSError:
        pass
    if niceness:
        os.nice(niceness)


# [decision] The view is niced: on two busy cores the flight's services win the CPU; a view that falls behind drops
# its oldest samples. The recorder is not: niced, it fell behind Zenoh at --rate 5, the router dropped samples
# for it and the recordings lost inputs (their replays failed).
NICE = {"view": 10}


def _death_signal(name: str) -> int:
    """What a child gets when the supervisor dies: the recorder SIGTERM (it closes its file), the others
    SIGKILL (nothing to save).

    [decision] On SIGTERM, and with a watcher thread of their own, services still outlived a killed
    supervisor in about 1 heavy run in 3 (sensor_sim, planner_global: a main thread held in native code
    keeps Python's handler and the watcher from running); the kernel's SIGKILL needs neither."""
    return signal.SIGTERM if name == "recorder" else signal.SIGKILL


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    service: str = ""  # the service it runs (a planner_local worker's name is planner_local-K)
    proc: subprocess.Popen | None = None
    restarts: int = 0
    next_restart: float = 0.0
    pids: list[int] = field(default_factory=list)
    part: int = 0  # the recorder: how many files it has begun

    def __post_init__(self) -> None:
        self.service = self.service or self.name

    def start(self) -> None:
        logf = open(self.log_path, "ab")
        env = {**os.environ, PARENT_ENV: str(os.getpid())}  # the child also watches for this process to go
        self.proc = subprocess.Popen(self.argv, stdout=logf, stderr=subprocess.PIPE, env=env, cwd=ROOT,
                                     preexec_fn=functools.partial(_pdeathsig, _death_signal(self.name),
                                                                  NICE.get(self.name, 0)))
        self.pids.append(self.proc.pid)
        threading.Thread(target=self._echo, args=(self.proc, logf), daemon=True).start()

    def _echo(self, proc, logf) -> None:
        for line in proc.stderr:
            logf.write(line)
            logf.flush()
            sys.stderr.write(f"{self.name:14s}| {line.decode(errors='replace')}")
        logf.close()


class GoalRegistry:
    """The mission's current goal: answers `get` on mission/goal; follows every goal on the map put there (newest
    wins). A goal off the map is no mission goal (planner_global refuses it too): it changes nothing.

    The answer is the goal message itself, with the stamp and seq it was put with (the world's goal: those of
    `announce`, the registry's first put), so a plan made from an answer names a goal that is in the recording
    and replays like one made from a put."""

    def __init__(self, bus, vid: str, goal_xy, world: World | None = None):
        self.key = f"agpf/{vid}/mission/goal"
        self.world = world
        position = goal_xy[:2] if world is None else m.goal_position(goal_xy, world.altitude_m)
        self.goal = {"stamp": 0.0, "seq": 0, "position": [float(v) for v in position]}  # announce's first seq
        self._lock = threading.Lock()
        self._pub = bus.publisher(self.key)
        bus.subscribe(self.key, self._on_goal)
        bus.queryable(self.key, self._answer)

    def _on_goal(self, key, msg) -> None:
        if self.world is not None and not self.world.contains_xy(msg["position"][:2]):
            return
        with self._lock:
            if msg["position"][:2] != self.goal["position"][:2]:
                log.info("new mission goal %s", msg["position"][:2])
            self.goal = {"stamp": float(msg["stamp"]), "seq": int(msg["seq"]),
                         "position": [float(v) for v in msg["position"]]}

    def _answer(self) -> bytes:
        from shared.messages import encode

        with self._lock:
            return encode("agpf.Goal", self.goal)

    @property
    def position(self) -> np.ndarray:
        with self._lock:
            return np.array(self.goal["position"][:2], dtype=float)

    def announce(self) -> None:
        """Put the current goal once, for whoever listens now (late joiners ask with `get`)."""
        with self._lock:
            goal = dict(self.goal)
        self._pub.put(goal)


def local_workers(vids: list[str], workers: int | None) -> list[list[str]]:
    """planner_local's vehicles per worker process: round robin over `workers` (default: one per core, at most
    one per vehicle). [decision] A process plans its vehicles in threads under one GIL, so one worker is at most
    one core; more workers than cores only add processes."""
    n = workers or min(len(vids), os.cpu_count() or 1)
    n = max(1, min(n, len(vids)))
    return [vids[k::n] for k in range(n)]


def run_up(world: World, world_arg: str, rate: float, record: str | None, autopilot: str, timeout_s: float,
           listen: str, vid: str = "uav0", log_dir: Path | None = None, settings: list[str] | None = None,
           secure: bool = False, view_port: int | None = None, workers: int | None = None,
           observers=(), elsewhere: list[str] | None = None, gcs_port: int | None = None) -> dict:
    """Run the mission with every service as its own process; returns the result.

    A fleet world flies every vehicle: one process per service serves them all (`--vid uav0,uav1,...`), but
    planner_local, which plans each vehicle ten times a second, runs as `workers` processes (`local_workers`).

    `view_port`: `agpf view` runs beside the services (a tool, not a service: no health token, not awaited),
    serving the flight live to Foxglove on that port.

    `secure`: every session authenticates with its own fresh password and the router lets each key be put only
    by its owner (runtime/security.py); the configs live in a private temporary directory for the run.

    `observers`: objects whose `subscribe(bus)` listens on the supervisor's session too (agpf bench fleet).

    `gcs_port`: the internal autopilots also serve a ground-station link (PX4 SITL's: 127.0.0.1:18570 + instance,
    sending to 127.0.0.1:gcs_port); a geofence uploaded there binds the planners.

    `elsewhere`: vehicles whose planners (planner_global, planner_local) run on another host, attached to a
    router linked to this one; the supervisor starts none for them and waits for their health tokens as for
    its own. The simulator (vehicle_sim, sensor_sim) and the recorder serve every vehicle here.
    """
    wall0 = time.monotonic()
    tree = parse_tree(settings)
    tree.require_read(SERVICES, "agpf up")  # a setting only agpf sim reads would do nothing here
    vids = world.vids if world.vehicles else [vid]
    log_dir = Path(log_dir or ROOT / "out" / "logs")
    log_dir.mkdir(parents=True, exist_ok=True)
    secrets_dir = configs = None
    if secure:
        secrets_dir = Path(tempfile.mkdtemp(prefix="agpf-secure-"))
        configs = write_configs(secrets_dir, listen)
        log.info("secure: sessions authenticate, keys are owned; tools log in with --zenoh-config %s",
                 configs["tool"])
    router = ZenohBus(zenoh_config("router", listen=[listen], config_file=configs and configs["router"]))
    watcher = ZenohBus(zenoh_config("client", connect=[listen], config_file=configs and configs["supervisor"]))
    mission = FleetOutcome(world, vids)
    # before any service starts: planner_global asks them
    goals = {v: GoalRegistry(watcher, v, mission.goal_of(v), world) for v in vids}
    keys_seen: set[str] = set()
    watcher.subscribe_raw("agpf/**", lambda key, data, encoding: keys_seen.add(key))
    mission.subscribe(watcher)
    for observer in observers:
        observer.subscribe(watcher)
    heard: dict[str, float] = {}  # when each vehicle's latest vehicle/state came (wall clock)
    watcher.subscribe("agpf/*/vehicle/state", lambda key, msg: heard.__setitem__(key.split("/")[1], time.monotonic()))
    watcher.subscribe("agpf/*/event", _log_failsafe)
    children: list[Child] = []
    for name, spec in compose_services().items():
        if name == "recorder" and not record:
            continue
        mine = [v for v in vids if v not in (elsewhere or [])] if name in PLANNERS else vids
        if not mine:
            continue
        groups = local_workers(mine, workers) if name == "planner_local" else [mine]
        for k, group in enumerate(groups):
            argv = [sys.executable, "-m", spec["module"], "--world", world_arg, "--vid", ",".join(group),
                    "--connect", listen, "--rate", str(rate)]
            if configs:
                argv += ["--zenoh-config", str(configs[name])]
            if name == "recorder":
                argv += ["--out", str(Path(record).resolve())]
            if name == "vehicle_sim":
                argv += ["--autopilot", autopilot] + (["--gcs", str(gcs_port)] if gcs_port else [])
            argv += [a for s in tree.read_by(name) for a in ("--set", s)]
            child = f"{name}-{k}" if len(groups) > 1 else name
            children.append(Child(child, argv, log_dir / f"{child}.log", service=name))
    if view_port is not None:
        argv = [sys.executable, "-m", "agpf", "view", "--connect", listen, "--port", str(view_port),
                "--world", world_arg] + (["--all"] if len(vids) > 1 else ["--vid", vid])
        if configs:
            argv += ["--zenoh-config", str(configs["tool"])]
        children.append(Child("view", argv, log_dir / "view.log"))
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    reason = "timeout"
    services_up_s = None
    try:
        # the recorder first, so that it hears everything
        for child in sorted(children, key=lambda c: c.name != "recorder"):
            child.start()
        expected = {f"agpf/{v}/health/{c.service}" for c in children if c.service in SERVICES for v in vids}
        expected |= {f"agpf/{v}/health/{name}" for v in (elsewhere or []) for name in PLANNERS}
        end = time.monotonic() + 60.0
        while not stop.is_set() and time.monotonic() < end:
            if expected <= set(watcher.alive("agpf/*/health/*")):
                break
            time.sleep(0.1)
        else:
            reason = "services did not come up"
        services_up_s = time.monotonic() - wall0
        log.info("services up in %.1f s: %s", services_up_s, ", ".join(c.name for c in children))
        for registry in goals.values():
            registry.announce()
        deadline = time.monotonic() + timeout_s
        while reason == "timeout" and not stop.is_set() and time.monotonic() < deadline:
            ended = mission.ended({v: goals[v].position for v in vids})
            if ended is not None:
                reason = ended
                for v, one in mission.missions.items() if ended == "collision" else ():
                    if one.collided:
                        watcher.publisher(f"agpf/{v}/event").put(
                            {"stamp": one.last_t, "source": "supervisor", "kind": "COLLISION",
                             "detail": {"min_clearance_m": min(one.min_static, one.min_dynamic)}})
                break
            lost = _vehicle_lost(children, heard, vids, autopilot)
            if lost:
                reason = f"vehicle lost: {lost}"
                log.error(reason)
                break
            for child in children:
                if child.proc.poll() is not None and time.monotonic() >= child.next_restart:
                    if child.name == "recorder":  # a new file: what the killed one flushed stays as it is
                        child.part += 1
                        child.argv[child.argv.index("--out") + 1] = str(_part_path(Path(record), child.part))
                    child.restarts += 1
                    child.next_restart = time.monotonic() + min(2.0 ** child.restarts, 10.0)
                    log.warning("%s exited with %s: restart %d", child.name, child.proc.returncode, child.restarts)
                    child.start()
            time.sleep(0.05)
        if stop.is_set():
            reason = "interrupted"
    finally:
        cpu = {c.name: _cpu_seconds(c.proc.pid) for c in children if c.proc and c.proc.poll() is None}
        # the services first, the recorder last: what they sent while stopping is still routed to it, so every
        # input a recorded plan names is in the file too
        _stop([c for c in children if c.name != "recorder"])
        time.sleep(0.2)
        _stop([c for c in children if c.name == "recorder"])
        watcher.close()
        router.close()
        if secrets_dir is not None:
            shutil.rmtree(secrets_dir, ignore_errors=True)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    recorder_parts = next((c.part + 1 for c in children if c.name == "recorder"), 0)
    return {
        **mission.result({v: g.position for v, g in goals.items()}),
        "wall_s": time.monotonic() - wall0, "reason": reason, "rate": rate, "services_up_s": services_up_s,
        "keys_seen": sorted(keys_seen), "record": record,
        "record_parts": [str(_part_path(Path(record), k)) for k in range(recorder_parts)] if record else [],
        "secure": secure, "view_port": view_port,
        "services": {c.name: {"pid": c.pids[-1] if c.pids else None, "restarts": c.restarts,
                              "cpu_s": cpu.get(c.name), "vids": c.argv[c.argv.index("--vid") + 1].split(",")
                              if "--vid" in c.argv else []} for c in children},
    }


def _log_failsafe(key, msg) -> None:
    if msg["kind"] == "FAILSAFE":
        log.warning("t=%.2f the autopilot took over: %s", msg["stamp"], msg["detail"].get("mode"))


VEHICLE_SILENT_S = 5.0


def _stop(children: list[Child], grace_s: float = 5.0) -> None:
    """SIGTERM, then SIGKILL what is still running after grace_s."""
    for child in children:
        if child.proc and child.proc.poll() is None:
            child.proc.terminate()
    grace = time.monotonic() + grace_s
    for child in children:
        if child.proc:
            try:
                child.proc.wait(timeout=max(grace - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                child.proc.kill()
                child.proc.wait()


def _vehicle_lost(children: list[Child], heard: dict[str, float], vids: list[str], autopilot: str) -> str | None:
    """Why a vehicle is gone, if one is: the simulated ones die with vehicle_sim; any falls silent."""
    vehicle = next((c for c in children if c.name == "vehicle_sim"), None)
    if autopilot == "internal" and vehicle is not None and vehicle.proc.poll() is not None:
        return (f"vehicle_sim exited ({vehicle.proc.returncode}); the internal autopilot and its vehicle went "
                "with it, so it is not restarted")
    for v in vids:
        if v in heard and time.monotonic() - heard[v] > VEHICLE_SILENT_S:
            return (f"no vehicle/state for {VEHICLE_SILENT_S:.0f} s" + (f" from {v}" if len(vids) > 1 else "")
                    + " (the MAVLink link or vehicle_sim is down)")
    return None


def _part_path(record: Path, part: int) -> Path:
    """The recording's first file is as asked; a restarted recorder writes F.1.mcap, F.2.mcap, ..."""
    return record if part == 0 else record.with_suffix(f".{part}{record.suffix}")


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of a live process (Linux /proc), None where unavailable."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None
