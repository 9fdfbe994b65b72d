"""Fuzz of the receive path (issue 12): 10⁶ random frames through the codec's decode and the
dispatch of what it accepts (encoder port, driver status, localisation, E-stop), as the
firmware's receive does it. No exception may escape, and no kind of frame may cost much more
than an ordinary one: the bound per frame is computed from a calibration run of valid traffic
in the same test (a generous multiple), not a fixed wall-clock number.
"""

from __future__ import annotations

import random
import time
from collections import Counter

import can

from firmware_py.estimation import MTParameters
from firmware_py.estimation.encoder_port import EncoderPort, EncoderPortConfig
from hal.codec import Codec, DecodedFrame
from hal.drivers.base import DriverSide
from hal.drivers.native import NativeDriver
from hal.e2e import frame_crc
from hal.packed import PackedCodec

FRAMES = 1_000_000
CHUNK = 10_000
SLOWDOWN_LIMIT = 25.0  # a chunk of fuzz may cost at most this many times calibrated traffic


PACKED = PackedCodec.default()


class _NoPort:
    """The drivers here only parse statuses: they never send."""

    def send(self, frame: object) -> None:
        raise AssertionError("a status parse sent a frame")


STATUS_SINKS = {
    name: (
        NativeDriver(side, _NoPort(), PACKED, torque_limit_nm=10.0).on_status,
        tuple(sig.name for sig in PACKED.frame(name).signals),
    )
    for name, side in (("DriverStatusL", DriverSide.LEFT), ("DriverStatusR", DriverSide.RIGHT))
}


def dispatch(frame: DecodedFrame, port: EncoderPort) -> None:
    """What FirmwareIO does with an accepted frame, minus the bus and the clock."""
    name, s = frame.name, frame.signals
    if name.startswith("WheelEncoder"):
        port.update(frame)
        port.readings(frame.timestamp)
    elif name.startswith("DriverStatus"):
        sink, names = STATUS_SINKS[name]
        sink(frame.timestamp, *(s[n] for n in names))
    elif name == "LocalizationPose":
        float(s["PositionX"]), float(s["PositionY"]), bool(s["PoseValid"])
    elif name == "LocalizationTwist":
        float(s["Heading"]), float(s["VelocityX"]), float(s["VelocityY"]), float(s["YawRate"])
    elif name == "EStop":
        bool(s["Active"])


def random_frames(rng: random.Random, ids: list[int], count: int) -> list[can.Message]:
    messages = []
    for k in range(count):
        kind = rng.random()
        t = k * 1e-5
        if kind < 0.05:
            messages.append(can.Message(is_error_frame=True, timestamp=t))
            continue
        extended = kind < 0.10
        frame_id = rng.getrandbits(29 if extended else 11)
        if kind >= 0.25:
            frame_id = rng.choice(ids)
        length = 8 if rng.random() < 0.8 else rng.randrange(9)
        data = bytearray(rng.randbytes(length))
        if kind >= 0.55 and length == 8 and not extended:
            data[0] = frame_crc(frame_id, bytes(data))  # passes E2E: reaches dispatch
        remote = 0.10 <= kind < 0.15
        messages.append(
            can.Message(
                arbitration_id=frame_id,
                is_extended_id=extended,
                is_remote_frame=remote,
                dlc=length,
                data=None if remote else data,
                timestamp=t,
            )
        )
    return messages


def calibration(codec: Codec, port: EncoderPort, names: list[str]) -> float:
    """Seconds per frame of ordinary, valid traffic."""
    messages = []
    for k in range(2_000):
        name = names[k % len(names)]
        spec = codec.frame(name)
        signals = {}
        for signal in spec.payload_signals:
            sig = spec.signal(signal)
            signals[signal] = sig.minimum if sig.minimum is not None else 0
        messages.append(codec.encode(name, signals))
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for msg in messages:
            frame = codec.decode(msg)
            if frame is not None:
                dispatch(frame, port)
        best = min(best, (time.perf_counter() - start) / len(messages))
    return best


def test_a_million_random_frames_never_raise_and_cost_a_bounded_time_each():
    codec = Codec.default()
    port = EncoderPort(EncoderPortConfig(MTParameters(counts_per_rev=4096)))
    names = [f.name for f in codec.frames]
    per_frame = calibration(
        Codec.default(), EncoderPort(EncoderPortConfig(MTParameters(counts_per_rev=4096))), names
    )
    rng = random.Random(12)
    ids = [f.frame_id for f in codec.frames]
    outcomes: Counter[str] = Counter()
    worst = 0.0
    for _ in range(FRAMES // CHUNK):
        messages = random_frames(rng, ids, CHUNK)
        start = time.perf_counter()
        for msg in messages:
            frame = codec.decode(msg)
            if frame is None:
                continue
            try:
                dispatch(frame, port)
            except ValueError as exc:  # a clear, named error is allowed; anything else is not
                outcomes[type(exc).__name__] += 1
            else:
                outcomes[frame.name] += 1
        worst = max(worst, (time.perf_counter() - start) / CHUNK)
    rejected = sum(codec.rejections.values())
    assert rejected + sum(outcomes.values()) == FRAMES
    assert sum(outcomes[n] for n in names) > 10_000  # the dispatch was really exercised
    assert worst <= SLOWDOWN_LIMIT * per_frame, (worst, per_frame)
