"""The ``udp_loopback`` python-can interface (hal/loopback_bus.py): a CAN bus between processes
over unicast UDP on loopback, for hosts without SocketCAN — delivery to every other node and
never back to the sender, kernel receive stamps, filters, nodes that join, leave or crash, a
bounded receive queue and the refusals (``ssmp plant`` over it: tests/test_plant_process.py)."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from hal.bus import recv_queued
from hal.loopback_bus import HOST, NODE_SUFFIX, RELIST_PERIOD_S, LoopbackBus

REPO = Path(__file__).resolve().parents[1]
READY_TIMEOUT_S = 60.0  # Python start-up on a loaded CI machine


@pytest.fixture
def channel(tmp_path: Path) -> Iterator[tuple[Path, list[can.BusABC]]]:
    """A channel directory and a list that the buses opened on it go into (shut down after)."""
    opened: list[can.BusABC] = []
    yield tmp_path / "can0", opened
    for bus in opened:
        bus.shutdown()


def _open(channel: tuple[Path, list[can.BusABC]], **kwargs: object) -> can.BusABC:
    directory, opened = channel
    bus = can.Bus(interface="udp_loopback", channel=str(directory), **kwargs)
    opened.append(bus)
    return bus


def _frame(frame_id: int, data: bytes = b"\x01\x02\x03", **kwargs: object) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, **kwargs)


def test_a_frame_reaches_every_other_node_with_its_id_data_and_a_kernel_stamp(channel) -> None:
    a, b, c = _open(channel), _open(channel), _open(channel)
    assert isinstance(a, LoopbackBus)
    before = time.time()
    a.send(_frame(0x123, b"\xde\xad\xbe\xef"))
    for receiver in (b, c):
        msg = receiver.recv(timeout=1.0)
        assert msg is not None
        assert (msg.arbitration_id, bytes(msg.data), msg.dlc) == (0x123, b"\xde\xad\xbe\xef", 4)
        assert not msg.is_extended_id and not msg.is_remote_frame and not msg.is_error_frame
        assert before <= msg.timestamp <= time.time()  # the kernel's receive time, wall clock
    assert a.recv(timeout=0.0) is None  # never back to its sender


def test_extended_and_remote_frames_keep_their_flags(channel) -> None:
    a, b = _open(channel), _open(channel)
    a.send(can.Message(arbitration_id=0x1ABCDE12, data=b"\x07", is_extended_id=True))
    a.send(can.Message(arbitration_id=0x42, is_extended_id=False, is_remote_frame=True, dlc=2))
    first, second = b.recv(timeout=1.0), b.recv(timeout=1.0)
    assert first is not None and first.is_extended_id and first.arbitration_id == 0x1ABCDE12
    assert second is not None and second.is_remote_frame and second.arbitration_id == 0x42


def test_filters_drop_frames_before_they_are_returned_and_a_drain_reads_past_them(
    channel,
) -> None:
    a = _open(channel)
    b = _open(channel, can_filters=[{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}])
    c = _open(channel, can_filters=[{"can_id": 0x200, "can_mask": 0x700}])  # 0x200..0x2FF
    for frame_id in (0x101, 0x100, 0x2AB, 0x300):
        a.send(_frame(frame_id))
    assert recv_queued(b, timeout=1.0).arbitration_id == 0x100  # 0x101 dropped on the way
    assert recv_queued(b) is None
    assert recv_queued(c, timeout=1.0).arbitration_id == 0x2AB
    assert recv_queued(c) is None


def test_a_node_that_joins_hears_the_next_frame_and_one_that_left_is_skipped(channel) -> None:
    directory, _ = channel
    a, b = _open(channel), _open(channel)
    a.send(_frame(0x10))
    assert b.recv(timeout=1.0) is not None
    late = _open(channel)
    time.sleep(2 * RELIST_PERIOD_S)  # a sender looks for new nodes this often
    a.send(_frame(0x11))
    assert late.recv(timeout=1.0).arbitration_id == 0x11
    assert b.recv(timeout=1.0).arbitration_id == 0x11
    b.shutdown()
    assert sorted(p.name for p in directory.iterdir()) == sorted(
        bus.node_file.name for bus in (a, late)
    )  # a node removes its file when it shuts down
    time.sleep(2 * RELIST_PERIOD_S)
    a.send(_frame(0x12))
    assert late.recv(timeout=1.0).arbitration_id == 0x12
    assert a._peers == ((HOST, late.port),)  # the node that left is no longer sent to


def test_a_lone_sender_finds_the_first_node_that_joins_at_once(channel) -> None:
    a = _open(channel)
    a.send(_frame(0x13))  # nobody there: the frame is lost, as on an empty bus
    b = _open(channel)
    a.send(_frame(0x14))
    assert b.recv(timeout=1.0).arbitration_id == 0x14


def test_the_file_of_a_node_whose_process_died_is_removed_and_skipped(channel) -> None:
    directory, _ = channel
    a, b = _open(channel), _open(channel)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = directory / f"{dead.pid}-9{NODE_SUFFIX}"
    stale.touch()
    time.sleep(2 * RELIST_PERIOD_S)
    a.send(_frame(0x20))
    assert not stale.exists()
    assert b.recv(timeout=1.0).arbitration_id == 0x20


def test_a_receiver_that_never_reads_keeps_a_bounded_queue_of_the_oldest_frames(channel) -> None:
    a, b = _open(channel), _open(channel)
    for index in range(20_000):
        a.send(_frame(0x30, index.to_bytes(4, "little")))
    queued = []
    while (msg := b.recv(timeout=0.0)) is not None:
        queued.append(int.from_bytes(msg.data, "little"))
    assert 100 <= len(queued) < 20_000  # bounded in bytes; more than many SYNCs' answers
    assert queued == list(range(len(queued)))  # the oldest, in order: the newest were lost


def test_what_it_cannot_carry_is_refused_with_a_clear_error(channel, tmp_path: Path) -> None:
    with pytest.raises(can.CanInterfaceNotImplementedError, match="classic CAN only"):
        _open(channel, fd=True)
    with pytest.raises(can.CanInterfaceNotImplementedError, match="receive_own_messages"):
        _open(channel, receive_own_messages=True)
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    with pytest.raises(can.CanInitializationError, match="udp_loopback"):
        can.Bus(interface="udp_loopback", channel=str(blocked / "can0"))
    a = _open(channel)
    with pytest.raises(can.CanOperationError, match="classic CAN"):
        a.send(can.Message(arbitration_id=1, data=bytes(12), is_fd=True))
