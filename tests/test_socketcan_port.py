"""The SocketCAN raw-socket edge, on a Unix datagram socket pair standing in for a CAN_RAW
socket (this host has no PF_CAN; tests/hil/test_hil_socketcan_port.py runs it on vcan0): the
frames, stamps, waits and errors of python-can's socketcan bus, with one system call per frame."""

from __future__ import annotations

import socket
import struct
import time
import uuid
from collections.abc import Iterator

import can
import pytest

from hal.errors import BusOff, BusSendError, SendBufferFull
from hal.frame_port import ERROR_FLAG, EXTENDED_FLAG, REMOTE_FLAG, MessagePort, bus_port
from hal.socketcan_port import CAN_MTU, SocketcanPort, socketcan_port

CAN_FRAME = struct.Struct("=IB3x8s")
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)


@pytest.fixture
def pair() -> Iterator[tuple[socket.socket, socket.socket]]:
    """(the port's socket, the other end), the port's end stamping what it receives."""
    mine, other = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    mine.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    yield mine, other
    mine.close()
    other.close()


def test_a_frame_comes_in_with_its_can_id_data_and_the_kernel_stamp(
    pair: tuple[socket.socket, socket.socket],
) -> None:
    mine, other = pair
    port = SocketcanPort(mine, where="vcan-test")
    before = time.time()
    other.send(CAN_FRAME.pack(0x123, 3, b"\x01\x02\x03"))
    other.send(CAN_FRAME.pack(EXTENDED_FLAG | 0x1ABCDE, 8, bytes(range(8))))
    other.send(CAN_FRAME.pack(REMOTE_FLAG | 0x22, 4, b"\xff" * 8))
    other.send(CAN_FRAME.pack(ERROR_FLAG | 0x40, 8, b"\x00\x00\x04" + bytes(5)))
    after = time.time()
    assert port.recv(0.0) == (0x123, b"\x01\x02\x03")
    assert before - 1e-3 <= port.timestamp <= after + 1e-3  # the kernel's wall-clock stamp
    assert port.take(10, 0.0) == [(EXTENDED_FLAG | 0x1ABCDE, bytes(range(8)))]
    assert port.recv(0.0) == (REMOTE_FLAG | 0x22, b"")  # a remote frame has no data
    assert port.recv(0.0) == (ERROR_FLAG | 0x40, b"\x00\x00\x04" + bytes(5))
    assert port.recv(0.0) is None and port.take(10, 0.0) == []


def test_recv_waits_up_to_its_timeout_and_returns_a_frame_that_arrives_meanwhile(
    pair: tuple[socket.socket, socket.socket],
) -> None:
    mine, other = pair
    port = SocketcanPort(mine)
    started = time.monotonic()
    assert port.recv(0.05) is None
    assert time.monotonic() - started >= 0.045
    other.send(CAN_FRAME.pack(0x80, 2, b"\x10\x20"))
    assert port.take(1, 0.5) == [(0x80, b"\x10\x20")]


def test_unread_frames_come_back_first_in_order_with_their_stamp(
    pair: tuple[socket.socket, socket.socket],
) -> None:
    mine, other = pair
    port = SocketcanPort(mine)
    other.send(CAN_FRAME.pack(0x10, 1, b"\x01"))
    other.send(CAN_FRAME.pack(0x11, 1, b"\x02"))
    first = port.recv(0.0)
    stamp = port.timestamp
    port.unread([first, (0x0F, b"")])
    assert port.recv(0.0) == first and port.timestamp == stamp
    assert port.recv(0.0) == (0x0F, b"")
    assert port.recv(0.0) == (0x11, b"\x02")


def test_a_sent_frame_is_one_can_frame_on_the_socket(
    pair: tuple[socket.socket, socket.socket],
) -> None:
    mine, other = pair
    SocketcanPort(mine).send((0x181, b"\xaa\xbb"))
    raw = other.recv(64)
    assert len(raw) == CAN_MTU
    assert CAN_FRAME.unpack(raw) == (0x181, 2, b"\xaa\xbb" + bytes(6))
    with pytest.raises(ValueError, match="0x181: 9 data bytes"):
        SocketcanPort(mine).send((0x181, bytes(9)))


def test_a_full_send_queue_is_waited_on_then_reported_as_a_full_buffer(
    pair: tuple[socket.socket, socket.socket],
) -> None:
    mine, _other = pair  # nobody reads the other end: the queue fills
    port = SocketcanPort(mine, where="socketcan channel 'vcan9'", send_timeout_s=0.02)
    with pytest.raises(SendBufferFull) as caught:
        for _ in range(100_000):
            port.send((0x080, bytes(8)))
    assert str(caught.value).startswith(
        "send 0x080 on socketcan channel 'vcan9': transmit queue full: Failed to transmit:"
    )


def test_a_dead_link_fails_sends_and_receives_with_python_cans_errors(
    pair: tuple[socket.socket, socket.socket],
) -> None:
    mine, other = pair
    other.close()  # the peer is gone: sends fail (ECONNREFUSED), not a full queue
    port = SocketcanPort(mine, where="vcan-test")
    with pytest.raises(BusSendError, match=r"^send 0x080 on vcan-test failed: Failed to transmit"):
        port.send((0x080, bytes(8)))
    mine.close()
    with pytest.raises(can.CanOperationError, match="Error receiving"):
        port.recv(0.0)


def test_send_failures_map_like_python_cans_bus_path() -> None:
    from hal.bus import send_failure

    down = can.CanOperationError("Failed to transmit: Network is down", 100)
    assert isinstance(send_failure(down, 0x80, "vcan0"), BusOff)
    full = can.CanOperationError("Failed to transmit: No buffer space available", 105)
    assert isinstance(send_failure(full, 0x80, "vcan0"), SendBufferFull)


def test_only_a_classic_socketcan_bus_gets_the_raw_port_others_keep_python_can() -> None:
    with can.Bus(interface="virtual", channel=f"raw-{uuid.uuid4().hex}") as bus:
        assert socketcan_port(bus, send_timeout_s=0.005) is None
        port = bus_port(bus)
        assert isinstance(port, MessagePort) and port.bus is bus
    with pytest.raises(ValueError, match="send_timeout_s"):
        SocketcanPort(socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM), send_timeout_s=0.0)


def test_the_id_flags_are_socketcans_own_bits() -> None:
    from can.interfaces.socketcan import constants

    assert EXTENDED_FLAG == constants.CAN_EFF_FLAG
    assert REMOTE_FLAG == constants.CAN_RTR_FLAG
    assert ERROR_FLAG == constants.CAN_ERR_FLAG
