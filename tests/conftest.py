"""Fixtures for every test: prepared known maps, the autopilot and a client over UDP."""

import pytest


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
