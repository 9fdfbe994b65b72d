"""The runtime's thread feeds canopen on a real bus once the drives are started: the network's
frames go to ``network.notify`` as the runtime reads, the rest come back to the runtime in order,
and a wait the network's frames interrupt still ends on time."""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator
from typing import Any

import can
import pytest

from hal.drivers.canopen_feed import RuntimeThreadFeed, take_over_feed
from hal.frame_port import MessagePort

TPDO = 0x18B  # a consumed id (TPDO 1 of node 11)
ENCODER = 0x101  # the runtime's


class RecordingNetwork:
    """What take_over_feed and the feed use of ``canopen.Network``."""

    def __init__(self) -> None:
        self.notified: list[tuple[int, bytes, float]] = []
        self.listeners: list[Any] = []
        self.notifier: can.Notifier | None = None

    def notify(self, can_id: int, data: bytes, timestamp: float) -> None:
        self.notified.append((can_id, bytes(data), timestamp))


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    """(the runtime's bus, another node's) on a fresh virtual channel."""
    channel = f"feed-{uuid.uuid4().hex}"
    mine = can.Bus(interface="virtual", channel=channel)
    other = can.Bus(interface="virtual", channel=channel)
    yield mine, other
    mine.shutdown()
    other.shutdown()


def test_the_networks_frames_are_notified_and_the_rest_returned_in_order(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    mine, other = buses
    network = RecordingNetwork()
    feed = RuntimeThreadFeed(MessagePort(mine), network, {TPDO})
    other.send(can.Message(arbitration_id=ENCODER, data=b"\x01", is_extended_id=False))
    other.send(can.Message(arbitration_id=TPDO, data=b"\x27\x06", is_extended_id=False))
    other.send(can.Message(arbitration_id=ENCODER, data=b"\x02", is_extended_id=False))
    assert feed.recv(0.0) == (ENCODER, b"\x01")
    first_stamp = feed.timestamp
    assert feed.take(8, 0.0) == [(ENCODER, b"\x02")]
    assert feed.timestamp >= first_stamp > 0.0
    assert [(i, d) for i, d, _ in network.notified] == [(TPDO, b"\x27\x06")]
    assert feed.notified == 1
    feed.unread([(ENCODER, b"\x02")])
    assert feed.recv(0.0) == (ENCODER, b"\x02") and feed.recv(0.0) is None
    feed.send((0x080, b""))
    assert other.recv(1.0).arbitration_id == 0x080


def test_a_wait_interrupted_by_the_networks_frames_ends_after_its_timeout(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    mine, other = buses
    network = RecordingNetwork()
    feed = RuntimeThreadFeed(MessagePort(mine), network, {TPDO})
    for _ in range(3):
        other.send(can.Message(arbitration_id=TPDO, data=b"\x00", is_extended_id=False))
    started = time.monotonic()
    assert feed.recv(0.1) is None
    waited = time.monotonic() - started
    assert 0.09 <= waited < 0.3, waited
    assert len(network.notified) == 3


def test_take_over_stops_the_notifier_and_hands_its_buffered_frames_to_the_runtime(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    mine, other = buses
    network = RecordingNetwork()
    reader = can.BufferedReader()
    network.listeners.append(reader)
    network.notifier = can.Notifier(mine, network.listeners, 0.02)
    other.send(can.Message(arbitration_id=ENCODER, data=b"\x05", is_extended_id=False))
    other.send(can.Message(arbitration_id=TPDO, data=b"\x06", is_extended_id=False))
    deadline = time.monotonic() + 2.0
    while reader.buffer.qsize() < 2 and time.monotonic() < deadline:
        time.sleep(0.005)
    notifier = network.notifier
    feed = take_over_feed(network, reader, MessagePort(mine), {TPDO})
    assert network.notifier is None and reader not in network.listeners
    assert not any(thread.is_alive() for thread in notifier._readers)  # type: ignore[attr-defined]
    assert feed.recv(0.0) == (ENCODER, b"\x05")  # buffered before: the network had the TPDO
    assert feed.recv(0.0) is None
    other.send(can.Message(arbitration_id=TPDO, data=b"\x07", is_extended_id=False))
    assert feed.recv(0.05) is None
    assert [d for _, d, _ in network.notified] == [b"\x07"]  # read on the runtime's thread


def test_a_malformed_frame_canopen_refuses_is_counted_not_raised(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    import canopen

    mine, other = buses
    network = canopen.Network()
    network.add_node(canopen.RemoteNode(11, canopen.ObjectDictionary()))  # heartbeat 0x70B
    feed = RuntimeThreadFeed(MessagePort(mine), network, {0x70B})
    other.send(can.Message(arbitration_id=0x70B, data=b"", is_extended_id=False))  # no state
    other.send(can.Message(arbitration_id=ENCODER, data=b"\x09", is_extended_id=False))
    assert feed.recv(0.5) == (ENCODER, b"\x09")  # the loop reads on
    assert feed.refused == 1 and feed.last_refusal is not None
    assert feed.last_refusal.startswith("0x70B: ")
    assert feed.notified == 1  # handed over, then refused by canopen
