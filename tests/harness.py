"""The one harness for multi-process tests and recorded flights: the CLI (in-process unless it serves), free
loopback ports, `agpf up` missions, `agpf sim` flights recorded to MCAP.

`run_cli` runs `agpf` and returns its exit code, its result (the last stdout line) and its stderr; `up` runs a
mission to its end; `Mission` starts one in the background with a watcher on its router, for tests that act
on it while it flies (kill a service, flood a key) and then read its result.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from runtime.bus import ZenohBus, zenoh_config
from shared.world.model import load_world

ROOT = Path(__file__).resolve().parents[1]
RATE = "5"  # the real-time factor of multi-process missions in the tests


def payload(topic: str, data: bytes):
    """A recorded message in JSON types, whatever its encoding (the bulk types are CDR)."""
    from shared import messages as m

    return m.jsonable(m.read(m.type_of_key(topic), data))


def recorded_sim(world_name: str, path):
    """`agpf sim` on a built-in world, every message recorded to `path` (as `--record`): (SimRun, path)."""
    from agpf.mission.simulate import run_sim
    from runtime.mcap_io import Recording
    from shared.world.model import load_world

    world = load_world(world_name)
    rec = Recording(path, foxglove=True, world=world.document)
    try:
        run = run_sim(world, "agpf", record=rec)
    finally:
        rec.finish()
    return run, path


# commands that neither serve nor wait on signals: run in the test's own process, which saves the second of
# interpreter and import start-up per call (the same parser, handlers, exit codes, stdout and stderr)
IN_PROCESS = frozenset({"sim", "plan", "replay", "export", "inspect", "recover", "report", "settings", "plot",
                        "scenarios"})


def run_cli(*args, cwd=None):
    """Run `agpf`; returns (exit code, last stdout line as JSON, stderr). Serving commands (`up`, `view`,
    `replay --live`, ...) run in a subprocess; the others in-process, as `agpf.cli.main` with stdout, stderr
    and the log captured."""
    args = [str(a) for a in args]
    if cwd is None and args and args[0] in IN_PROCESS and "--live" not in args:
        code, out, err = _run_in_process(args)
    else:
        proc = subprocess.run([sys.executable, "-m", "agpf.cli", *args], capture_output=True, text=True,
                              cwd=cwd, timeout=300)
        code, out, err = proc.returncode, proc.stdout, proc.stderr
    lines = [line for line in out.splitlines() if line.strip()]
    return code, (json.loads(lines[-1]) if lines else None), err


def _run_in_process(args: list[str]) -> tuple[int, str, str]:
    import contextlib
    import io
    import logging

    from agpf.cli import main

    out, err = io.StringIO(), io.StringIO()
    root = logging.getLogger()
    handler = logging.StreamHandler(err)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(args)
            except SystemExit as exc:  # argparse's --help and usage errors
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    finally:
        root.removeHandler(handler)
        root.setLevel(level)
    return int(code or 0), out.getvalue(), err.getvalue()


def free_port() -> int:
    """A free TCP port on loopback (a router's listening port)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    """A free UDP port on loopback (a MAVLink endpoint)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def up(world, tmp_path, record=True, rate=RATE):
    """`agpf up` to the mission's end on a free port: (exit code, result, stderr, port)."""
    port = free_port()
    args = ["up", "--scenario", world, "--rate", rate, "--listen", f"tcp/127.0.0.1:{port}", "--timeout", "150"]
    if record:
        args += ["--record", tmp_path / f"{world}.mcap"]
    code, result, err = run_cli(*args)
    return code, result, err, port


RUNNING: list = []  # the background missions of the running test


def stop_leftover_missions() -> None:
    """Stop what a failed test left flying, as Ctrl-C would."""
    while RUNNING:
        proc = RUNNING.pop()
        if proc.poll() is None:  # a test failed mid-mission: stop it as Ctrl-C would
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc.stdout:
            proc.stdout.close()


class Mission:
    """`agpf up` in a subprocess on a free port, recorded, with a watcher on its router (`watch`: a client
    without a login; a --secure mission refuses one). Its stderr goes to `err_path`."""

    def __init__(self, tmp_path: Path, world: str = "map3", rate: float = 3.0, extra=(), record=True,
                 watch: bool = True):
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.record = tmp_path / f"{world}.mcap" if record else None
        self.world = load_world(world)
        argv = [sys.executable, "-m", "agpf.cli", "up", "--scenario", world, "--rate", str(rate), "--listen",
                self.endpoint, "--timeout", "150", *map(str, extra)]
        if record:
            argv += ["--record", str(self.record)]
        self.err_path = tmp_path / "up.err"
        self.stderr = open(self.err_path, "wb")
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self.stderr, cwd=ROOT)
        RUNNING.append(self.proc)
        self.states: list[dict] = []
        self.events: list[dict] = []
        self.bus = None
        end = time.monotonic() + 30
        while watch and self.bus is None:
            try:
                self.bus = ZenohBus(zenoh_config("client", connect=[self.endpoint]))
            except Exception:
                assert time.monotonic() < end and self.proc.poll() is None, "the router did not come up"
                time.sleep(0.2)
        if watch:
            self.bus.subscribe("agpf/uav0/vehicle/state", lambda k, msg: self.states.append(msg))
            self.bus.subscribe("agpf/uav0/event", lambda k, msg: self.events.append(msg))

    def wait_flying(self, for_s: float = 1.5, timeout_s: float = 90.0) -> dict:
        """Block until the mission has been under way for `for_s` of sim time; the latest state."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.states and self.states[-1].get("mission_start_s") is not None \
                    and self.states[-1]["stamp"] >= self.states[-1]["mission_start_s"] + for_s:
                return self.states[-1]
            assert self.proc.poll() is None, "agpf up ended before the flight"
            time.sleep(0.05)
        raise AssertionError("the vehicle did not start its mission")

    def pid(self, service: str) -> int:
        pids = subprocess.run(["pgrep", "-f", f"services.{service} .*127.0.0.1:{self.port}"], capture_output=True,
                              text=True).stdout.split()
        assert len(pids) == 1, (service, pids)
        return int(pids[0])

    def kill(self, service: str) -> None:
        os.kill(self.pid(service), signal.SIGKILL)

    def result(self, timeout_s: float = 200.0) -> tuple[int, dict]:
        stdout, _ = self.proc.communicate(timeout=timeout_s)
        if self.bus is not None:
            self.bus.close()
        self.stderr.close()
        return self.proc.returncode, json.loads(stdout.decode().strip().splitlines()[-1])


