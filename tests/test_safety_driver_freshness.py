"""Issue 12 item 7 (flaky start-up): a DriverStatus read later in the tick than the tick's start
is stamped after ``now``; it is fresh, so enabling the drive at ``now`` works. Before, only 10 ms
ahead was allowed and a slow collect made ``enable`` fail with "no fresh status". Written
against the adapter alone (hal), so it also runs on the code before issue 12."""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import pytest

from hal.bus import open_bus
from hal.drivers.base import DriverError, DriverSide
from hal.drivers.native import NativeDriver
from hal.frame_port import MessagePort
from hal.packed import PackedCodec
from tests.test_native_driver import LIMIT_NM, FakeDrive, Host, exchange

TICK_START_S = 1.0
LATE_READ_S = 0.03  # the status came in 30 ms into the tick (a slow collect in a loaded guest)
OTHER_CLOCK_S = 0.5  # a stamp this far ahead is on another clock


@pytest.fixture
def drive_rig() -> Iterator[tuple[Host, FakeDrive]]:
    channel = f"ssmp-item7-{uuid.uuid4().hex}"
    config = {"interface": "virtual", "channel": channel, "bitrate": 1_000_000}
    with open_bus(config) as host_bus, open_bus(config) as drive_bus:
        port, codec = MessagePort(host_bus), PackedCodec.default()
        driver = NativeDriver(DriverSide.LEFT, port, codec, torque_limit_nm=LIMIT_NM)
        yield Host(port, codec, driver), FakeDrive(drive_bus)


def test_item7_a_status_read_later_in_the_tick_is_fresh_enough_to_enable(
    drive_rig: tuple[Host, FakeDrive],
) -> None:
    host, drive = drive_rig
    exchange(host, drive, now=TICK_START_S + LATE_READ_S)
    assert host.driver.is_fresh(TICK_START_S)
    host.driver.enable(TICK_START_S)  # before issue 12: DriverError "no fresh status"
    drive.poll()
    assert drive.commands[-1]["Enable"] == 1


def test_item7_a_status_far_ahead_of_the_tick_is_still_not_fresh(
    drive_rig: tuple[Host, FakeDrive],
) -> None:
    host, drive = drive_rig
    exchange(host, drive, now=TICK_START_S + OTHER_CLOCK_S)
    assert not host.driver.is_fresh(TICK_START_S)
    with pytest.raises(DriverError, match="no fresh status"):
        host.driver.enable(TICK_START_S)
