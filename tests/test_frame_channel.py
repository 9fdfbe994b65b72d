"""The compact-frame lockstep channel against the python-can lockstep bus with filters."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.errors import BusSendError
from hal.lockstep_bus import EndpointShut, FrameChannel

IDS = (0x10, 0x20, 0x21, 0x30, 0x31, 0x80)


def next_passing(bus: can.BusABC) -> can.Message | None:
    """The next queued frame the bus's filters pass (python-can's ``recv(0)`` gives up at the
    first frame its filters drop, with more behind it; a drain reads on)."""
    while bus._queue:  # the LockstepBus queue: in-process, nothing arrives while we read
        msg = bus.recv(0.0)
        if msg is not None:
            return msg
    return None


@settings(max_examples=100, deadline=None)
@given(
    id_sets=st.lists(
        st.none() | st.frozensets(st.sampled_from(IDS), min_size=1), min_size=2, max_size=4
    ),
    traffic=st.lists(
        st.tuples(
            st.integers(0, 3),
            st.sampled_from(IDS),
            st.binary(min_size=8, max_size=8),
            st.booleans(),
        ),
        max_size=40,
    ),
)
def test_delivers_what_the_python_can_lockstep_bus_with_filters_delivers(
    id_sets: list, traffic: list
) -> None:
    """Random sends and receives on both: every endpoint gets the same frames in the same order
    as a drained python-can bus."""
    channel = FrameChannel()
    name = f"eq-{id(channel)}"
    endpoints = [channel.connect(ids) for ids in id_sets]
    buses = [
        can.Bus(
            interface="lockstep",
            channel=name,
            can_filters=None
            if ids is None
            else [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(ids)],
        )
        for ids in id_sets
    ]
    try:
        for who, frame_id, data, receive in traffic:
            who %= len(endpoints)
            if receive:
                msg = next_passing(buses[who])
                got = endpoints[who].recv()
                expected = None if msg is None else (msg.arbitration_id, bytes(msg.data))
                assert got == expected
            else:
                endpoints[who].send((frame_id, data))
                buses[who].send(
                    can.Message(arbitration_id=frame_id, is_extended_id=False, data=data)
                )
        for endpoint, bus in zip(endpoints, buses, strict=True):
            rest = []
            while (msg := next_passing(bus)) is not None:
                rest.append((msg.arbitration_id, bytes(msg.data)))
            assert endpoint.pending == len(rest)
            assert endpoint.drain() == rest
    finally:
        for bus in buses:
            bus.shutdown()


def test_own_frames_only_on_request_and_filters_can_change() -> None:
    channel = FrameChannel("t")
    echo = channel.connect(receive_own=True)
    quiet = channel.connect({0x20})
    echo.send((0x20, bytes(8)))
    echo.send((0x21, bytes(8)))
    assert echo.drain() == [(0x20, bytes(8)), (0x21, bytes(8))]
    assert quiet.drain() == [(0x20, bytes(8))]
    quiet.set_receive_ids(None)
    echo.send((0x21, b"\x01" * 8))
    assert quiet.recv() == (0x21, b"\x01" * 8)
    assert quiet.recv() is None
    assert quiet.receive_ids is None


def test_shut_endpoints_leave_the_channel_and_refuse_io() -> None:
    channel = FrameChannel("t")
    with channel.connect() as first:
        second = channel.connect()
        assert channel.endpoints == (first, second)
    assert channel.endpoints == (second,)
    with pytest.raises(can.CanOperationError, match="lockstep channel t: endpoint is shut down"):
        first.send((0x20, bytes(8)))
    with pytest.raises(can.CanOperationError):
        first.recv()
    first.shutdown()  # idempotent


@pytest.mark.parametrize("bad", [[0x800], [-1], [True], ["0x20"]])
def test_bad_receive_ids_name_the_value(bad: list) -> None:
    with pytest.raises(ValueError, match=r"receive_ids: .* not an 11-bit CAN id"):
        FrameChannel().connect(bad)


def test_lockstep_bus_filters_at_send_so_recv_zero_never_stops_early() -> None:
    """A frame the receiver's filters drop is never queued: ``recv(0)`` returns the passing
    frame behind it at once, and exact, masked and extended filters follow python-can's rule."""
    name = f"filters-{id(object())}"
    exact = can.Bus(
        interface="lockstep",
        channel=name,
        can_filters=[{"can_id": 0x20, "can_mask": 0x7FF, "extended": False}],
    )
    masked = can.Bus(
        interface="lockstep", channel=name, can_filters=[{"can_id": 0x30, "can_mask": 0x7F0}]
    )
    handled: list[int] = []
    answering = can.Bus(
        interface="lockstep",
        channel=name,
        can_filters=[{"can_id": 0x10, "can_mask": 0x7FF, "extended": False}],
    )
    answering.answer_with(lambda msg: handled.append(msg.arbitration_id))
    sender = can.Bus(interface="lockstep", channel=name)
    try:
        for frame_id in (0x10, 0x31, 0x20, 0x3F, 0x80):
            sender.send(can.Message(arbitration_id=frame_id, is_extended_id=False, data=b"\0"))
        sender.send(can.Message(arbitration_id=0x20, is_extended_id=True, data=b"\0"))
        first = exact.recv(0.0)
        assert first is not None and first.arbitration_id == 0x20
        assert exact.recv(0.0) is None
        assert [m.arbitration_id for m in iter(lambda: masked.recv(0.0), None)] == [0x31, 0x3F]
        assert handled == [0x10]
    finally:
        for bus in (exact, masked, answering, sender):
            bus.shutdown()


def test_routes_follow_every_change_of_the_channel() -> None:
    """A sender's route of an id is built once and rebuilt after any change: an endpoint
    joining or leaving, new receive ids, an answer handler set or cleared, receive_own set."""
    channel = FrameChannel("routes")
    sender, first = channel.connect(), channel.connect({0x20})
    frame = (0x20, bytes(8))
    sender.send(frame)  # the route of 0x20: first's queue
    assert first.drain() == [frame]
    late = channel.connect()
    sender.send(frame)
    assert first.drain() == [frame] and late.drain() == [frame]
    first.set_receive_ids({0x21})
    sender.send(frame)
    assert first.pending == 0 and late.drain() == [frame]
    answered: list[tuple[int, bytes]] = []
    late.answer_with(answered.append)
    sender.send(frame)
    assert answered == [frame] and late.pending == 0
    late.answer_with(None)
    sender.receive_own = True
    sender.send(frame)
    assert late.drain() == [frame] and sender.drain() == [frame] and answered == [frame]
    late.shutdown()
    sender.send(frame)
    assert sender.drain() == [frame] and late.pending == 0


def test_a_shut_endpoint_refuses_sends_as_a_bus_send_error_too() -> None:
    channel = FrameChannel("shut")
    endpoint = channel.connect()
    endpoint.send((0x20, bytes(8)))  # a route exists before the shutdown
    endpoint.shutdown()
    with pytest.raises(EndpointShut, match="send 0x020 on lockstep channel shut") as caught:
        endpoint.send((0x20, bytes(8)))
    assert isinstance(caught.value, can.CanOperationError)
    assert isinstance(caught.value, BusSendError)
