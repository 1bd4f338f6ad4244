import pytest

from tests.harness import stop_leftover_missions


@pytest.fixture(autouse=True)
def _stop_leftover_missions():
    yield
    stop_leftover_missions()
