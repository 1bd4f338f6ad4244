"""Fixtures for every test: prepared known maps, the autopilot and a client over UDP; and the `serial` mark."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Tests on the wall clock: real processes, sockets, Zenoh sessions, threads that wait. Their outcome may depend on
# what else the machine runs, so `make test` runs them one at a time after the rest, which it spreads over every
# core (pytest-xdist): that rest flies in simulated time, deterministic whatever the load.
SERIAL = tuple(f"tests/service/test_{name}.py" for name in ("system", "fleet", "view", "faults", "gcs_fence",
                                                            "mavsdk_examples")) + (
    "tests/unit/runtime/test_bus.py", "tests/unit/runtime/test_executor.py", "tests/unit/runtime/test_security.py",
    "tests/unit/services/vehicle_sim/test_mavlink.py", "tests/unit/services/vehicle_sim/test_mavsdk.py",
    "tests/unit/services/vehicle_sim/test_autopilot_global.py", "tests/unit/agpf/test_bench_results.py")


def pytest_collection_modifyitems(config, items):
    for item in items:
        rel = item.path.resolve().relative_to(ROOT).as_posix()
        if rel.startswith(SERIAL) or "link" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.serial)


@pytest.fixture(scope="session")
def known_maps():
    """map1 and map2 prepared once with Table 1's coefficients."""
    from shared.planning.planners import KnownMap
    from shared.world.model import load_world

    return {name: KnownMap.build(load_world(name)) for name in ("map1", "map2")}


@pytest.fixture
def link():
    """The internal autopilot and an offboard client over real UDP on loopback."""
    from services.vehicle_sim.autopilot import InternalAutopilot
    from services.vehicle_sim.offboard import OffboardClient
    from tests.harness import free_udp_port

    client_port = free_udp_port()
    ap = InternalAutopilot(home_enu=(1.0, 2.0, 0.0), local_port=0, remote_port=client_port)
    client = OffboardClient(local_port=client_port, origin_enu=(1.0, 2.0, 0.0))
    yield ap, client
    ap.close()
    client.close()
