"""``runtime.measurement``: which SYNC's answers a tick controls on, and draining a bus whose
receive filters drop frames (python-can's ``recv(timeout=0)`` stops at the first one)."""

from __future__ import annotations

import socket
from collections import deque

import can
import pytest

from firmware_py.config import ConfigError, load_config
from firmware_py.runtime import loop as loop_module
from firmware_py.runtime.firmware import firmware_io
from hal.bus import MAX_DROPPED_IN_A_ROW, readable_now, recv_queued
from hal.clock import SimClock
from hal.codec import Codec
from hal.frame_port import MessagePort
from hal.packed import PackedCodec
from ssmp_tools.simulation import run_simulation
from tests.bus_doubles import OPEN_TEST_BUSES


class SocketBackedBus(can.BusABC):
    """Hands out queued messages; a socket pair mirrors the queue, so ``fileno()`` is readable
    exactly while messages are queued (as a SocketCAN or UDP socket is)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(channel="socket-backed", **kwargs)
        self.queue: deque[can.Message] = deque()
        self._reader, self._writer = socket.socketpair()
        self._reader.setblocking(False)
        OPEN_TEST_BUSES.append(self)

    def put(self, msg: can.Message) -> None:
        self.queue.append(msg)
        self._writer.send(b"x")

    def fileno(self) -> int:
        return self._reader.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self.queue:
            return None, False
        self._reader.recv(1)
        return self.queue.popleft(), False

    def shutdown(self) -> None:
        self._reader.close()
        self._writer.close()
        super().shutdown()


def _encoder_frame(codec: Codec, wheel: int) -> can.Message:
    return codec.encode(
        f"WheelEncoder{wheel}",
        {
            "NodeReset": 0,
            "EdgeDirection": 1,
            "SensorFault": 0,
            "EdgeCount": 10,
            "EdgeTime": 1000,
            "SinceEdge": 0,
        },
    )


def test_readable_now_follows_the_socket_and_is_false_without_one() -> None:
    bus = SocketBackedBus()
    try:
        assert not readable_now(bus)
        bus.put(can.Message(arbitration_id=0x30, data=bytes(8), is_extended_id=False))
        assert readable_now(bus)
        assert bus.recv(timeout=0) is not None
        assert not readable_now(bus)
    finally:
        bus.shutdown()
    virtual = can.Bus(interface="virtual", channel="readable-now")
    try:
        assert not readable_now(virtual)  # in-process: no file descriptor
    finally:
        virtual.shutdown()


def test_a_drain_reads_past_frames_the_receive_filters_drop() -> None:
    """On udp_multicast every frame the firmware sends comes back to it and is dropped by its
    filters; python-can's recv(timeout=0) then returns None with the plant's frames still
    queued. A drain that stopped there fell behind for good (frames read 27 ms late, then an
    ``encoder_silent`` fault in the 1000 Hz benchmark)."""
    codec = Codec.default()
    own = {"can_id": 0x030, "can_mask": 0x7F0, "extended": False}  # WheelEncoder1..4 only
    bus = SocketBackedBus(can_filters=[own])
    try:
        io = firmware_io(load_config(), MessagePort(bus), PackedCodec.default())
        for wheel in (1, 2):
            bus.put(
                codec.encode(
                    "ControllerHeartbeat",
                    {"State": 1, "FaultReason": 0, "TickCounter": wheel, "MotionState": 0},
                )
            )
            bus.put(_encoder_frame(codec, wheel))
        bus.put(
            codec.encode(
                "ControllerHeartbeat",
                {"State": 1, "FaultReason": 0, "TickCounter": 3, "MotionState": 0},
            )
        )
        bus.put(_encoder_frame(codec, 3))
        assert io.receive(0.0) == 3
        assert [io.codec.accepted[f"WheelEncoder{w}"] for w in (1, 2, 3)] == [1, 1, 1]
        assert not bus.queue
    finally:
        bus.shutdown()


def test_recv_queued_skips_dropped_frames_but_stays_bounded_under_a_flood() -> None:
    """The simulator node drains its backlog with it (its own echoes interleave there)."""
    own = {"can_id": 0x030, "can_mask": 0x7FF, "extended": False}
    bus = SocketBackedBus(can_filters=[own])
    foreign = can.Message(arbitration_id=0x060, data=bytes(8), is_extended_id=False)
    wanted = can.Message(arbitration_id=0x030, data=bytes(8), is_extended_id=False)
    try:
        for _ in range(3):
            bus.put(foreign)
        bus.put(wanted)
        assert recv_queued(bus) is wanted
        assert recv_queued(bus) is None
        for _ in range(MAX_DROPPED_IN_A_ROW + 5):
            bus.put(foreign)
        bus.put(wanted)
        assert recv_queued(bus) is None  # gave up: a flood costs a bounded amount per call
        assert recv_queued(bus) is wanted
    finally:
        bus.shutdown()


class RecordingBus(SocketBackedBus):
    """Records the timeout of every receive."""

    def __init__(self) -> None:
        super().__init__()
        self.timeouts: list[float | None] = []

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self.timeouts.append(timeout)
        return super()._recv_internal(timeout)


def test_idle_receive_dispatches_what_arrives_and_waits_no_longer_than_asked() -> None:
    codec, bus, clock = Codec.default(), RecordingBus(), SimClock(10.0)
    try:
        io = firmware_io(load_config(), MessagePort(bus), PackedCodec.default())
        for wheel in (1, 2, 3):
            bus.put(_encoder_frame(codec, wheel))
        assert io.receive_until(10.0008, clock) == 3
        assert [io.codec.accepted[f"WheelEncoder{w}"] for w in (1, 2, 3)] == [1, 1, 1]
        assert bus.timeouts and max(bus.timeouts) == pytest.approx(0.0008)
        bus.timeouts.clear()
        assert io.receive_until(9.999, clock) == 0  # deadline already passed: no receive at all
        assert bus.timeouts == []
    finally:
        bus.shutdown()


def _accepted_vs_syncs(measurement: str, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Per tick: LocalizationPose frames the firmware has decoded minus SYNCs the simulator
    has answered, after the tick (lockstep, 0.2 s)."""
    cfg = load_config(None, {"sim": {"duration_s": 0.2}, "runtime": {"measurement": measurement}})
    nodes = []
    differences: list[int] = []
    original = loop_module.FirmwareLoop.tick

    def tick(
        self: loop_module.FirmwareLoop, now: float, lateness: float = 0.0
    ) -> loop_module.TickResult:
        result = original(self, now, lateness)
        differences.append(self.io.codec.accepted["LocalizationPose"] - nodes[0].syncs_seen)
        return result

    monkeypatch.setattr(loop_module.FirmwareLoop, "tick", tick)
    outcome = run_simulation(cfg, node_hook=nodes.append)
    assert outcome.report["faults"] == []
    return differences


def test_current_cycle_controls_on_the_answers_to_its_own_sync(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert set(_accepted_vs_syncs("current_cycle", monkeypatch)) == {0}


def test_previous_cycle_controls_on_the_answers_to_the_previous_sync(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert set(_accepted_vs_syncs("previous_cycle", monkeypatch)) == {-1}


@pytest.mark.slow
def test_previous_cycle_tracks_the_circle_in_lockstep() -> None:
    cfg = load_config(
        None, {"sim": {"duration_s": 20.0}, "runtime": {"measurement": "previous_cycle"}}
    )
    report = run_simulation(cfg).report
    assert report["faults"] == []
    assert report["deadline_misses"] == 0
    assert report["final_position_error_m"] < 0.05


def test_an_unknown_measurement_mode_is_one_config_error_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"runtime\.measurement") as info:
        load_config(None, {"runtime": {"measurement": "next_cycle"}})
    assert "\n" not in str(info.value)
