"""The raw-socket SocketCAN edge (:class:`hal.socketcan_port.SocketcanPort`) on a real vcan0:
what it sends and receives is what python-can's own socketcan path sends and receives — ids and
their flags, data, kernel stamps, kernel filters, the errors of a link that went down.

A few seconds inside tools/vcan-run. See docs/hil.md.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import can
import pytest

from hal.errors import BusOff
from hal.frame_port import MessagePort, bus_port, frame_of
from hal.socketcan_port import SocketcanPort
from tests.hil.conftest import set_link

pytestmark = pytest.mark.vcan

FRAMES = [
    can.Message(arbitration_id=0x080, data=bytes([1, 2, 3, 4, 5, 6]), is_extended_id=False),
    can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
    can.Message(arbitration_id=0x1ABCDE, data=bytes(range(8)), is_extended_id=True),
    can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
]


@pytest.fixture
def buses(vcan_channel: str) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    """Two python-can socketcan buses on the channel: (the port's, python-can's reference)."""
    mine = can.Bus(interface="socketcan", channel=vcan_channel)
    reference = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        yield mine, reference
    finally:
        mine.shutdown()
        reference.shutdown()


def test_a_classic_socketcan_bus_gets_the_raw_port(buses: tuple[can.BusABC, can.BusABC]) -> None:
    mine, _ = buses
    port = bus_port(mine)
    assert isinstance(port, SocketcanPort) and port.bus is mine
    fd_bus = can.Bus(interface="socketcan", channel=mine.channel, fd=True)
    try:
        assert isinstance(bus_port(fd_bus), MessagePort)  # CAN FD: python-can's path
    finally:
        fd_bus.shutdown()


def test_frames_received_match_python_cans_own_reading(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    mine, reference = buses
    port = bus_port(mine)
    listener = can.Bus(interface="socketcan", channel=mine.channel)  # python-can reads the same
    try:
        before = time.time()
        for msg in FRAMES:
            reference.send(msg)
        for msg in FRAMES:
            got = port.recv(1.0)
            heard = listener.recv(1.0)
            assert heard is not None and got == frame_of(heard), msg
            assert abs(port.timestamp - heard.timestamp) < 1e-6  # the same kernel stamp
            assert before - 1e-3 <= port.timestamp <= time.time() + 1e-3
        assert port.recv(0.05) is None
    finally:
        listener.shutdown()


def test_frames_sent_are_what_python_can_reads(buses: tuple[can.BusABC, can.BusABC]) -> None:
    mine, reference = buses
    port = bus_port(mine)
    sent = [(0x080, bytes([9, 8, 7])), (0x101, bytes(8)), (0x7FF, b"")]
    for frame in sent:
        port.send(frame)
    heard = [reference.recv(1.0) for _ in sent]
    assert [frame_of(msg) for msg in heard if msg is not None] == sent
    assert all(not msg.is_extended_id for msg in heard if msg is not None)
    assert mine.recv(0.05) is None  # own frames are not read back (python-can's default)


def test_kernel_filters_set_by_python_can_hold_on_the_raw_path(vcan_channel: str) -> None:
    filtered = can.Bus(
        interface="socketcan",
        channel=vcan_channel,
        can_filters=[{"can_id": 0x080, "can_mask": 0x7FF, "extended": False}],
    )
    sender = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        port = bus_port(filtered)
        assert isinstance(port, SocketcanPort)
        sender.send(can.Message(arbitration_id=0x081, data=b"\x01", is_extended_id=False))
        sender.send(can.Message(arbitration_id=0x080, data=b"\x02", is_extended_id=False))
        assert port.recv(1.0) == (0x080, b"\x02")
        assert port.recv(0.05) is None
    finally:
        filtered.shutdown()
        sender.shutdown()


@pytest.mark.usefixtures("link_admin")
def test_a_link_that_goes_down_fails_sends_as_bus_off(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    mine, _ = buses
    port = bus_port(mine)
    set_link(mine.channel, up=False)
    try:
        with pytest.raises(BusOff, match=r"send 0x080 on socketcan channel '\w+': controller"):
            port.send((0x080, bytes(8)))
    finally:
        set_link(mine.channel, up=True)
    port.send((0x080, bytes(8)))  # up again: sends go out
