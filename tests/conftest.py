"""Test-session settings: hypothesis runs derandomized in CI so a green main stays green; the
``udp_multicast_bus`` fixture for tests that need two processes on one bus without SocketCAN."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator

import can
import pytest
from hypothesis import settings

from tests.bus_doubles import OPEN_TEST_BUSES

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
    settings.load_profile("ci")


@pytest.fixture
def udp_multicast_bus() -> Iterator[Callable[[str, int], can.BusABC]]:
    """Open python-can ``udp_multicast`` buses (group, port), shut down after the test; skips
    the test where multicast cannot be opened (no multicast route on the host)."""
    opened: list[can.BusABC] = []

    def open_bus(group: str, port: int) -> can.BusABC:
        try:
            bus = can.Bus(interface="udp_multicast", channel=group, port=port, fd=False)
        except (can.CanInitializationError, OSError) as exc:
            pytest.skip(f"udp_multicast unavailable here: {exc}")
        opened.append(bus)
        return bus

    yield open_bus
    for bus in opened:
        bus.shutdown()


@pytest.fixture(autouse=True)
def _shut_down_bus_doubles() -> Iterator[None]:
    """Shut down the bus doubles a test built (``tests/bus_doubles.py``) once it is over."""
    yield
    while OPEN_TEST_BUSES:
        bus = OPEN_TEST_BUSES.pop()
        bus.shutdown()
