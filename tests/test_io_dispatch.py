"""FirmwareIO's dispatch table on compact frames over a FrameChannel: every frame kind reaches
what consumes it, rejections and second senders are counted, subscribers get signals by name."""

from __future__ import annotations

import math

import pytest

from firmware_py.config import load_config
from firmware_py.runtime.firmware import firmware_io
from firmware_py.runtime.io import FirmwareIO
from hal.clock import SimClock
from hal.codec import DecodedFrame
from hal.drivers.base import DriverSide, DriverState
from hal.frame_port import ERROR_FLAG, EXTENDED_FLAG, REMOTE_FLAG, ChannelPort
from hal.lockstep_bus import FrameChannel, FrameEndpoint
from hal.packed import PackedCodec

STATUS = {
    "State": 1,
    "FaultCommandTimeout": 0,
    "FaultOverTemperature": 0,
    "FaultOverCurrent": 0,
    "FaultUnderVoltage": 0,
    "FaultOverVoltage": 0,
    "FaultCommandRejected": 0,
    "FaultInternal": 0,
    "MeasuredTorque": -1.25,
    "Temperature": 41,
    "BusVoltage": 48.0,
}


@pytest.fixture
def rig() -> tuple[FirmwareIO, FrameEndpoint, PackedCodec]:
    channel = FrameChannel("dispatch")
    io = firmware_io(load_config(), ChannelPort(channel.connect()), PackedCodec.default())
    return io, channel.connect(), PackedCodec.default()


def _encoder(codec: PackedCodec, wheel: int, count: int) -> tuple[int, bytes]:
    signals = {
        "NodeReset": 0,
        "EdgeDirection": 1,
        "SensorFault": 0,
        "EdgeCount": count,
        "EdgeTime": 1000 * count,
        "SinceEdge": 0,
    }
    return codec.encode_signals(f"WheelEncoder{wheel}", signals)


def test_encoders_and_localisation_complete_the_cycle(rig) -> None:
    io, bus, codec = rig
    io.begin_cycle(1.0)
    for wheel in (1, 2, 3, 4):
        bus.send(_encoder(codec, wheel, 10))
    pose = {"PoseValid": 1, "PoseReset": 0, "PositionX": 1.5, "PositionY": -2.25}
    twist = {"Heading": 0.5, "VelocityX": 0.25, "VelocityY": -0.125, "YawRate": 0.5}
    bus.send(codec.encode_signals("LocalizationPose", pose))
    assert io.receive(1.0) == 5 and not io.cycle_complete
    bus.send(codec.encode_signals("LocalizationTwist", twist))
    assert io.receive(1.001) == 1 and io.cycle_complete
    loc = io.localization
    assert (loc.x, loc.y, loc.pose_valid, loc.pose_time) == (1.5, -2.25, True, 1.0)
    assert (loc.phi, loc.vx, loc.vy, loc.omega, loc.twist_time) == (0.5, 0.25, -0.125, 0.5, 1.001)
    assert io.last_encoder_time == 1.0 and io.frames_in == 6
    for wheel in (1, 2, 3, 4):
        bus.send(_encoder(codec, wheel, 12))  # two counts per ms later: a velocity
    io.receive(1.002)
    readings = io.encoders.readings(1.002)
    assert all(math.isfinite(r.velocity_rad_s) and r.velocity_rad_s != 0.0 for r in readings)
    assert io.codec.accepted["WheelEncoder3"] == 2


def test_estop_and_driver_status_reach_their_consumers(rig) -> None:
    io, bus, codec = rig
    bus.send(codec.encode_signals("EStop", {"Active": 1, "Source": 2}))
    bus.send(codec.encode_signals("DriverStatusL", STATUS))
    bus.send(codec.encode_signals("DriverStatusR", {**STATUS, "State": 2, "FaultInternal": 1}))
    assert io.receive(2.0) == 3
    assert io.estop_active and io.estop_time == 2.0
    left = io.drivers[DriverSide.LEFT].status(2.0)
    right = io.drivers[DriverSide.RIGHT].status(2.0)
    assert left is not None and left.state is DriverState.ENABLED
    assert (left.measured_torque_nm, left.temperature_c, left.bus_voltage_v) == (-1.25, 41.0, 48.0)
    assert right is not None and right.state is DriverState.FAULT
    health = io.health(2.0, misses=0, non_finite=False)
    assert health.driver_fault == (False, True) and health.driver_enabled == (True, False)


def test_a_subscriber_gets_the_signals_by_name(rig) -> None:
    io, bus, codec = rig
    got: list[tuple[DecodedFrame, float]] = []
    io.subscribe("MotionCommand", lambda frame, now: got.append((frame, now)))
    for taken in ("WheelEncoder1", "EStop", "DriverStatusL"):  # the IO's, the drive's own
        with pytest.raises(ValueError, match=f"{taken} is handled by the IO"):
            io.subscribe(taken, lambda frame, now: None)
    command = {"Mode": 1, "LinearVelocity": 0.5, "YawRate": -0.25}
    bus.send(codec.encode_signals("MotionCommand", command))
    io.receive(3.0)
    [(frame, now)] = got
    assert now == 3.0 and frame.name == "MotionCommand" and frame.timestamp == 3.0
    assert {k: frame.signals[k] for k in command} == command
    assert frame.signals["AliveCounter"] == 0 and frame.lost_before == 0


def test_rejections_and_a_second_sender_are_counted(rig) -> None:
    io, bus, codec = rig
    corrupt = bytearray(codec.encode_signals("EStop", {"Active": 1, "Source": 0})[1])
    corrupt[0] ^= 0xFF
    bus.send((0x010, bytes(corrupt)))
    bus.send((0x7F0, bytes(8)))  # not a DBC id
    bus.send((EXTENDED_FLAG | 0x010, bytes(8)))
    bus.send((REMOTE_FLAG | 0x020, b""))  # a remote request on the daemon's own id
    bus.send((ERROR_FLAG | 0x040, bytes(8)))  # bus-off error frame
    bus.send(
        codec.encode_signals("Sync", {"ControllerTime": 0, "SyncCounter": 0, "CyclePeriod": 2000})
    )
    assert io.receive(4.0) == 6
    assert not io.estop_active
    assert io.codec.rejections == {
        "BAD_CRC": 1,
        "UNKNOWN_ID": 2,
        "REMOTE_OR_ERROR_FRAME": 2,
    }
    health = io.health(4.0, 0, False)
    assert health.rejected_frames == 5
    assert health.foreign_frames == 2 and health.foreign_frame == "Sync (0x080)"
    assert io.codec.accepted["Sync"] == 1 and io.frames_in == 1


def test_commands_go_out_as_packed_frames_on_the_port(rig) -> None:
    io, bus, codec = rig
    bus.send(codec.encode_signals("DriverStatusL", {**STATUS, "State": 0}))
    bus.send(codec.encode_signals("DriverStatusR", {**STATUS, "State": 0}))
    io.receive(5.0)
    io.command(None, 5.0, enable=True)
    io.send_frame("Sync", {"ControllerTime": 5, "SyncCounter": 1, "CyclePeriod": 2000})
    receiver = PackedCodec.default()
    sent = [(frame[0], receiver.decode(*frame)) for frame in bus.drain()]
    assert [frame_id for frame_id, _ in sent] == [0x020, 0x021, 0x080]
    enable = receiver.signal_positions("TorqueCommandL")["Enable"]
    assert all(values is not None for _, values in sent)
    assert sent[0][1][enable] == 1 and sent[1][1][enable] == 1  # type: ignore[index]
    assert io.frames_out == 3


def test_a_drain_takes_the_frame_budget_and_leaves_the_rest_of_a_flood_queued() -> None:
    channel = FrameChannel("flood")
    own = channel.connect()
    io = firmware_io(load_config(), ChannelPort(own), PackedCodec.default())
    bus = channel.connect()
    budget = io.safety.budget  # type: ignore[union-attr]
    flood = budget.max_frames + 7
    for _ in range(flood):
        bus.send((0x7F0, bytes(8)))  # not a DBC id: each one rejected
    assert io.receive(0.0) == budget.max_frames
    assert own.pending == 7 and io.health(0.0, 0, False).flood_ticks == 1
    assert io.receive(0.002) == 7 and io.health(0.002, 0, False).flood_ticks == 0
    assert io.health(0.002, 0, False).rejected_frames == flood


def test_the_time_budget_stops_a_drain_between_two_queued_frames() -> None:
    channel = FrameChannel("slow")
    clock = SimClock(1.0)
    codec = PackedCodec.default()
    own = channel.connect()
    io = firmware_io(load_config(), ChannelPort(own), codec, clock=clock)
    budget = io.safety.budget  # type: ignore[union-attr]
    handled: list[int] = []

    def slow(frame: DecodedFrame, now: float) -> None:
        handled.append(round(frame.signals["LinearVelocity"] * 1000))
        clock.advance(budget.max_time_s / 2.5)  # the third frame ends the time budget

    io.subscribe("MotionCommand", slow)
    bus, sender = channel.connect(), PackedCodec.default()
    for k in range(5):
        command = {"Mode": 0, "LinearVelocity": k / 1000, "YawRate": 0.0}
        bus.send(sender.encode_signals("MotionCommand", command))
    assert io.receive(1.0) == 3 and handled == [0, 1, 2]
    assert own.pending == 2  # in their order, for the next tick; out of time: no flood
    assert io.health(clock.now(), 0, False).flood_ticks == 0
    assert io.receive(clock.now()) == 2 and handled == [0, 1, 2, 3, 4]


def test_frames_behind_one_whose_handler_raised_stay_queued() -> None:
    channel = FrameChannel("raising")
    own, codec = channel.connect(), PackedCodec.default()
    io = firmware_io(load_config(), ChannelPort(own), PackedCodec.default())
    bus = channel.connect()

    def broken(frame: DecodedFrame, now: float) -> None:
        raise RuntimeError("subscriber failed")

    io.subscribe("MotionCommand", broken)
    command = {"Mode": 0, "LinearVelocity": 0.0, "YawRate": 0.0}
    bus.send(codec.encode_signals("MotionCommand", command))
    bus.send(_encoder(codec, 1, 10))
    with pytest.raises(RuntimeError, match="subscriber failed"):
        io.receive(1.0)
    assert own.pending == 1 and io.receive(1.0) == 1 and io.last_encoder_time == 1.0


def test_a_payload_tuple_in_dbc_order_sends_the_frame_the_signal_names_send(rig) -> None:
    """send_frame takes the loop's Sync and heartbeat as tuples in the DBC's payload order:
    the same frame as by name (E2E counter and CRC included), and a tuple of the wrong length
    is refused before anything goes out."""
    io, bus, by_name = rig
    for counter in range(3):
        io.send_frame("ControllerHeartbeat", (2, 0, counter, 1))
        expected = by_name.encode_signals(
            "ControllerHeartbeat",
            {"State": 2, "FaultReason": 0, "TickCounter": counter, "MotionState": 1},
        )
        assert bus.drain() == [expected]
    with pytest.raises(TypeError):
        io.send_frame("Sync", (5, 1))
    assert bus.drain() == [] and io.frames_out == 3
