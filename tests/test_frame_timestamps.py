"""Frame arrival times: kernel receive stamps mapped onto the loop clock (KernelTimestamps).

A real-time loop that reads the bus late gets several frames of one encoder in one pass. Stamped
with the tick's ``now`` they look simultaneous while their node times are 50 ms apart, which the
M/T estimator must treat as a node reset; stamped with their kernel receive times they are what
they are: consecutive readings of a turning wheel.
"""

from __future__ import annotations

import math
from collections import deque

import can
import pytest

from firmware_py.config import load_config
from firmware_py.runtime.firmware import firmware_io
from hal.clock import SimClock
from hal.codec import Codec
from hal.frame_port import MessagePort
from hal.packed import PackedCodec
from hal.timestamps import KernelTimestamps
from tests.bus_doubles import OPEN_TEST_BUSES

CPR = 4096
TIMER_HZ = 1.0e6
FRAME_SPACING_S = 0.05  # node time between the encoder frames (and their kernel stamps)
EDGES_PER_FRAME = 50


class ScriptedBus(can.BusABC):
    """A bus that hands out queued messages (with the timestamps they were given), then None."""

    def __init__(self) -> None:
        super().__init__(channel="scripted")
        self.queue: deque[can.Message] = deque()
        OPEN_TEST_BUSES.append(self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.popleft() if self.queue else None), False


class FakeWall:
    def __init__(self, now: float) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def test_stamp_is_the_kernel_time_on_the_loop_clock() -> None:
    clock = SimClock(10.0)
    stamps = KernelTimestamps(clock.now, wall=FakeWall(1_000.0))
    assert stamps.stamp(999.95, now=10.0) == pytest.approx(9.95)
    assert stamps.stamp(999.5, now=10.0) == pytest.approx(9.5)


def test_a_frame_that_came_in_during_the_collect_wait_keeps_its_later_time() -> None:
    stamps = KernelTimestamps(SimClock(10.0).now, wall=FakeWall(1_000.0))
    assert stamps.stamp(1_000.0015, now=10.0) == pytest.approx(10.0015)


def test_offset_follows_the_wall_clock_after_refresh() -> None:
    clock, wall = SimClock(10.0), FakeWall(1_000.0)
    stamps = KernelTimestamps(clock.now, wall=wall)
    wall.now = 2_000.0  # the wall clock was stepped (NTP)
    assert stamps.stamp(1_999.9, now=10.0) == 10.0  # stale offset: 1000 s in the future
    stamps.refresh()
    assert stamps.stamp(1_999.9, now=10.0) == pytest.approx(9.9)


@pytest.mark.parametrize(
    ("wall_stamp", "why"),
    [
        (998.0, "older than max_age_s (an interface without timestamps, or a clock step)"),
        (1_002.0, "newer than max_age_s (the wall clock was stepped back)"),
        (0.0, "no timestamp at all"),
        (math.nan, "not a number"),
        (math.inf, "infinite"),
    ],
)
def test_implausible_stamps_fall_back_to_now(wall_stamp: float, why: str) -> None:
    stamps = KernelTimestamps(SimClock(10.0).now, wall=FakeWall(1_000.0), max_age_s=1.0)
    assert stamps.stamp(wall_stamp, now=10.0) == 10.0, why


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_max_age_must_be_positive_and_finite(bad: float) -> None:
    with pytest.raises(ValueError, match="max_age_s"):
        KernelTimestamps(SimClock().now, max_age_s=bad)


def _queue_late_encoder_frames(bus: ScriptedBus, codec: Codec, wall_start: float) -> None:
    """Three WheelEncoder1 frames of a wheel turning forward, 50 ms apart in node time and in
    kernel stamps, all waiting in the socket when the loop reads it."""
    for k in range(3):
        msg = codec.encode(
            "WheelEncoder1",
            {
                "NodeReset": 0,
                "EdgeDirection": 1,
                "SensorFault": 0,
                "EdgeCount": 100 + EDGES_PER_FRAME * k,
                "EdgeTime": 1_000_000 + round(FRAME_SPACING_S * TIMER_HZ) * k,
                "SinceEdge": 0,
            },
        )
        msg.timestamp = wall_start + FRAME_SPACING_S * k
        bus.queue.append(msg)


def _late_read(use_kernel_stamps: bool):
    cfg = load_config(
        overrides={"estimator": {"counts_per_rev": CPR, "timer_hz": TIMER_HZ, "stale_after_s": 0.2}}
    )
    bus, codec = ScriptedBus(), Codec.default()
    clock, wall = SimClock(10.0), FakeWall(1_000.12)
    stamps = KernelTimestamps(clock.now, wall=wall) if use_kernel_stamps else None
    io = firmware_io(cfg, MessagePort(bus), PackedCodec.default(), stamps)
    _queue_late_encoder_frames(bus, codec, wall_start=1_000.0)
    assert io.receive(clock.now()) == 3
    reading = io.encoders.readings(clock.now())[0]
    bus.shutdown()
    return reading, io


def test_frames_read_late_in_one_pass_keep_their_arrival_times() -> None:
    reading, io = _late_read(use_kernel_stamps=True)
    sign = io.encoders.config.wheel_signs[0]
    expected = sign * 2.0 * math.pi / CPR * EDGES_PER_FRAME / FRAME_SPACING_S
    assert reading.valid
    assert reading.velocity_rad_s == pytest.approx(expected, rel=1e-6)
    assert reading.age_s == pytest.approx(0.02)  # the last frame arrived 20 ms before the tick
    assert io.encoders.anomalies(1).inconsistent == 0


def test_without_kernel_stamps_the_same_frames_look_like_a_node_reset() -> None:
    reading, io = _late_read(use_kernel_stamps=False)
    assert not reading.valid
    assert io.encoders.anomalies(1).inconsistent >= 1


def _zero_frame(codec: Codec, name: str, wall_stamp: float) -> can.Message:
    spec = codec.catalog.message(name)
    signals = {s.name: 0 for s in spec.signals if s.name not in ("CRC", "AliveCounter")}
    msg = codec.encode(name, signals)
    msg.timestamp = wall_stamp
    return msg


CYCLE = (
    "WheelEncoder1",
    "WheelEncoder2",
    "WheelEncoder3",
    "WheelEncoder4",
    "LocalizationPose",
    "LocalizationTwist",
)


def test_frames_that_arrived_before_the_sync_do_not_complete_the_cycle() -> None:
    """A backlog answering the previous Sync is used but must not end this cycle's wait, or the
    loop runs one period stale for ever (the real-time bug this guards against)."""
    cfg = load_config()
    bus, codec = ScriptedBus(), Codec.default()
    clock, wall = SimClock(10.0), FakeWall(1_000.0)
    io = firmware_io(
        cfg, MessagePort(bus), PackedCodec.default(), KernelTimestamps(clock.now, wall=wall)
    )
    io.begin_cycle(10.0)
    for name in CYCLE:  # queued 1.5 ms before this tick's Sync
        bus.queue.append(_zero_frame(codec, name, 999.9985))
    assert io.receive(10.0) == len(CYCLE)
    assert not io.cycle_complete
    assert io.localization.pose_time == pytest.approx(9.9985)  # but the data was taken
    for name in CYCLE:  # this Sync's answers, 0.3 ms after it
        bus.queue.append(_zero_frame(codec, name, 1_000.0003))
    wall.now = 1_000.0004
    clock.sleep_until(10.0004)
    io.receive(10.0)
    assert io.cycle_complete
    bus.shutdown()


class TickingClock(SimClock):
    """Each reading advances 0.1 ms: a poll loop against it ends, and can be counted."""

    def now(self) -> float:
        self.advance(0.0001)
        return super().now()


class LateBus(ScriptedBus):
    """Empty for the first ``empty_polls`` receives, then the queued frames; records timeouts."""

    def __init__(self, empty_polls: int) -> None:
        super().__init__()
        self.empty_polls = empty_polls
        self.timeouts: list[float | None] = []

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self.timeouts.append(timeout)
        if self.empty_polls > 0:
            self.empty_polls -= 1
            return None, False
        return super()._recv_internal(timeout)


def test_polling_collect_waits_for_the_cycle_without_blocking() -> None:
    cfg = load_config()
    # every reading of this clock costs 0.1 ms, the receive budget's included: give it room
    cfg["safety"]["receive_max_time_s"] = 0.0019
    bus, codec, clock = LateBus(empty_polls=3), Codec.default(), TickingClock(10.0)
    io = firmware_io(cfg, MessagePort(bus), PackedCodec.default())
    io.begin_cycle(10.0)
    for name in CYCLE:
        bus.queue.append(_zero_frame(codec, name, 0.0))
    assert io.receive(10.0, timeout=0.0005, poll_clock=clock) == len(CYCLE)
    assert io.cycle_complete
    assert set(bus.timeouts) == {0.0}  # never blocked in recv
    bus.shutdown()


def test_polling_collect_gives_up_at_the_collect_timeout() -> None:
    cfg = load_config()
    bus, clock = LateBus(empty_polls=10_000), TickingClock(10.0)
    io = firmware_io(cfg, MessagePort(bus), PackedCodec.default())
    io.begin_cycle(10.0)
    assert io.receive(10.0, timeout=0.0005, poll_clock=clock) == 0
    assert not io.cycle_complete
    assert 3 <= len(bus.timeouts) <= 7  # about 0.5 ms of 0.1 ms clock readings
    bus.shutdown()
