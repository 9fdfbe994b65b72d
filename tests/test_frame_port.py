"""The frame port: compact frames over a python-can virtual bus (the real-bus edge) and over the
in-process FrameChannel, with the same kinds, errors and timestamps."""

from __future__ import annotations

import uuid

import can
import pytest

from hal.errors import BusSendError, SendBufferFull
from hal.frame_port import (
    ERROR_FLAG,
    EXTENDED_FLAG,
    REMOTE_FLAG,
    ChannelPort,
    MessagePort,
    frame_of,
)
from hal.lockstep_bus import FrameChannel
from hal.packed import PackedCodec, to_message
from tests.test_native_driver import RefusingBus


def _sync(codec: PackedCodec, counter: int = 0) -> tuple[int, bytes]:
    return codec.encode("Sync", [0, counter, 2000])  # ControllerTime, SyncCounter, CyclePeriod


def test_message_port_moves_frames_over_a_virtual_bus_with_their_stamps() -> None:
    channel = f"port-{uuid.uuid4().hex}"
    codec = PackedCodec.default()
    with (
        can.Bus(interface="virtual", channel=channel) as a,
        can.Bus(interface="virtual", channel=channel) as b,
    ):
        sender, receiver = MessagePort(a), MessagePort(b)
        frame = _sync(codec)
        sender.send(frame)
        got = receiver.recv(0.5)
        assert got == frame and isinstance(got[1], bytes)
        assert receiver.timestamp > 0.0  # python-can's receive stamp (wall clock)
        assert receiver.recv(0.0) is None
        assert receiver.bus is b


def test_message_port_marks_extended_remote_and_error_frames_in_the_id() -> None:
    assert frame_of(can.Message(arbitration_id=0x10, data=bytes(8), is_extended_id=False)) == (
        0x10,
        bytes(8),
    )
    extended = frame_of(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=True))
    assert extended == (EXTENDED_FLAG | 0x10, b"\x01")
    remote = frame_of(can.Message(arbitration_id=0x20, is_remote_frame=True, is_extended_id=False))
    assert remote[0] == REMOTE_FLAG | 0x20
    error = frame_of(can.Message(arbitration_id=0x40, is_error_frame=True, is_extended_id=False))
    assert error[0] == ERROR_FLAG | 0x40
    # no DBC id matches a flagged one: the codec counts them
    codec = PackedCodec.default()
    assert codec.decode(*extended) is None and codec.decode(*remote) is None
    assert codec.decode(*error) is None
    assert codec.rejections == {"UNKNOWN_ID": 1, "REMOTE_OR_ERROR_FRAME": 2}


def test_message_port_maps_send_errors_and_checks_its_timeout() -> None:
    port = MessagePort(RefusingBus())
    with pytest.raises(SendBufferFull, match=r"send 0x080 on refusing0: transmit queue full"):
        port.send(_sync(PackedCodec.default()))
    with pytest.raises(ValueError, match="send_timeout_s"):
        MessagePort(RefusingBus(), send_timeout_s=0.0)


def test_channel_port_moves_the_tuples_themselves_and_refuses_once_shut() -> None:
    frames = FrameChannel("port-test")
    a, b = ChannelPort(frames.connect()), ChannelPort(frames.connect({0x080}))
    frame = _sync(PackedCodec.default())
    a.send(frame)
    a.send((0x002, bytes(8)))  # not in b's ids: never queued there
    got = b.recv(0.0)
    assert got is frame and b.recv(0.0) is None
    assert b.timestamp == 0.0 and b.bus is None
    a.endpoint.shutdown()
    with pytest.raises(BusSendError, match="lockstep channel port-test"):
        a.send(frame)


def test_an_answering_endpoint_handles_each_frame_inside_the_send() -> None:
    frames = FrameChannel()
    firmware, node, other = frames.connect(), frames.connect(), frames.connect()
    seen: list[tuple[int, bytes]] = []

    def answer(frame: tuple[int, bytes]) -> None:
        assert other.pending == len(seen) + 1  # the queuing peers have it already
        seen.append(frame)
        node.send((0x005, bytes(8)))  # its answer is waiting when the sender reads

    node.answer_with(answer)
    firmware.send((0x001, bytes(8)))
    assert seen == [(0x001, bytes(8))] and node.pending == 0
    assert firmware.recv() == (0x005, bytes(8))
    node.answer_with(None)
    firmware.send((0x001, bytes(8)))
    assert node.recv() == (0x001, bytes(8))


def test_to_message_and_frame_of_round_trip() -> None:
    frame = _sync(PackedCodec.default(), counter=3)
    msg = to_message(frame, timestamp=1.5)
    assert frame_of(msg) == frame and msg.timestamp == 1.5 and not msg.is_extended_id


def test_take_reads_every_queued_frame_at_once_and_unread_puts_the_rest_back_in_order() -> None:
    frames = FrameChannel("take-test")
    a, b = ChannelPort(frames.connect()), ChannelPort(frames.connect())
    sent = [(0x100 + k, bytes((k,))) for k in range(5)]
    for frame in sent:
        a.send(frame)
    assert b.take(3, 0.0) == sent[:3]  # at most the limit
    taken = b.take(10, 0.0)
    assert taken == sent[3:] and b.take(10, 0.0) == []
    b.unread(taken)
    a.send((0x200, b""))
    assert b.recv(0.0) == sent[3] and b.take(10, 0.0) == [sent[4], (0x200, b"")]
    b.endpoint.shutdown()
    with pytest.raises(can.CanOperationError):
        b.take(1, 0.0)


def test_a_message_port_takes_one_frame_at_a_time_with_its_own_stamp() -> None:
    channel = f"port-{uuid.uuid4().hex}"
    codec = PackedCodec.default()
    with (
        can.Bus(interface="virtual", channel=channel) as a,
        can.Bus(interface="virtual", channel=channel) as b,
    ):
        sender, receiver = MessagePort(a), MessagePort(b)
        first, second = _sync(codec, 1), _sync(codec, 2)
        sender.send(first)
        sender.send(second)
        assert receiver.take(10, 0.5) == [first]
        stamp = receiver.timestamp
        receiver.unread([first])
        receiver.timestamp = 0.0
        assert receiver.take(10, 0.5) == [first] and receiver.timestamp == stamp
        assert receiver.take(10, 0.5) == [second]
        assert receiver.take(10, 0.0) == []
