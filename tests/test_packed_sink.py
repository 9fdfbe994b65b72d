"""The sink form of a frame's generated decoder (`PackedCodec.sink_decoder`) against the tuple
form (`PackedCodec.decoder`), the codec's source of truth: same values, same verdicts, same
statistics, on valid, random and malformed frames of every DBC frame."""

from __future__ import annotations

import random
from typing import Any

import pytest

from hal.errors import EncodeError
from hal.packed import PackedCodec


def _frames(codec: PackedCodec, rng: random.Random, count: int) -> list[tuple[int, Any]]:
    """Valid frames of every DBC frame (from a second codec's encoders, so counters run on),
    mixed with repeats, flipped bits, random payloads, wrong lengths and non-bytes."""
    sender = PackedCodec.default()
    frames: list[tuple[int, Any]] = []
    specs = codec.frames
    for _ in range(count):
        spec = rng.choice(specs)
        values = []
        for name in spec.payload_signals:
            signal = spec.signal(name)
            raw = rng.randint(*signal.raw_range)
            values.append(raw * signal.scale + signal.offset)
        frame_id, data = sender.encoder(spec.name)(*values)
        kind = rng.random()
        if kind < 0.1:
            frames.append((frame_id, data))  # sent twice: a repeated counter
        elif kind < 0.2:
            bit = rng.randrange(64)
            data = bytes(b ^ (1 << bit % 8) if i == bit // 8 else b for i, b in enumerate(data))
        elif kind < 0.25:
            data = rng.randbytes(8)
        elif kind < 0.3:
            data = data[: rng.randrange(8)] if rng.random() < 0.5 else data + b"\0"
        elif kind < 0.32:
            data = None  # not bytes at all
        frames.append((frame_id, data))
    return frames


def _statistics(codec: PackedCodec) -> tuple[object, ...]:
    return (
        dict(codec.rejections),
        dict(codec.rejections_by_frame),
        dict(codec.accepted),
        dict(codec.lost_frames),
        dict(codec.lost_before),
    )


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_sink_decoder_gives_what_the_tuple_decoder_gives(seed: int) -> None:
    rng = random.Random(seed)
    reference, sinking = PackedCodec.default(), PackedCodec.default()
    frames = _frames(reference, rng, 3000)
    received: list[tuple[float, tuple[Any, ...]]] = []

    def sink(now: float, *values: Any) -> None:
        received.append((now, values))

    into = {spec.frame_id: sinking.sink_decoder(spec.frame_id, sink) for spec in sinking.frames}
    accepted = 0
    for index, (frame_id, data) in enumerate(frames):
        now = index * 0.002
        try:
            expected: Any = reference.decoder(frame_id)(data)
        except Exception as exc:  # not bytes: both refuse it the same way
            with pytest.raises(type(exc)):
                into[frame_id](data, now)
        else:
            got = into[frame_id](data, now)
            if expected is None:
                assert got is None
            else:
                accepted += 1
                assert got is True
                assert received[-1] == (now, expected)
        assert len(received) == accepted
        assert _statistics(sinking) == _statistics(reference)
    assert accepted > 1000  # most frames are good ones
    assert sum(reference.rejections.values()) > 300  # and the malformed ones were refused


def test_the_two_forms_share_one_alive_counter_and_one_count() -> None:
    sender, receiver = PackedCodec.default(), PackedCodec.default()
    frame_id, data = sender.encoder("WheelEncoder2")(0, 1, 0, 42, 1000, 7)
    seen: list[tuple[Any, ...]] = []
    into = receiver.sink_decoder(frame_id, lambda now, *values: seen.append(values))
    assert receiver.decoder(frame_id)(data) is not None
    assert into(data, 0.0) is None  # the same counter again: refused as repeated
    _, following = sender.encoder("WheelEncoder2")(0, 1, 0, 43, 2000, 0)
    into(following, 0.002)
    assert [values[5] for values in seen] == [43]
    assert receiver.accepted["WheelEncoder2"] == 2
    receiver.reset_receive_counters("WheelEncoder2")
    into(following, 0.004)  # after the reset the counter starts again: accepted
    assert receiver.accepted["WheelEncoder2"] == 3


def test_a_sink_decoder_of_an_unknown_id_is_refused_by_name() -> None:
    with pytest.raises(EncodeError, match="0x7FF"):
        PackedCodec.default().sink_decoder(0x7FF, print)


def test_a_sink_must_name_its_parameters_after_the_frames_signals() -> None:
    codec = PackedCodec.default()
    pose = codec.frame("LocalizationPose").frame_id

    def swapped(now, crc, alive_counter, pose_valid, pose_reset, position_y, position_x):
        return None

    with pytest.raises(EncodeError, match=r"position_y, position_x.*position_x, position_y"):
        codec.sink_decoder(pose, swapped)

    class Consumer:
        def on_pose(self, now, crc, alive_counter, pose_valid, pose_reset, position_x, position_y):
            self.seen = (now, position_x, position_y, pose_valid)

    consumer = Consumer()
    into = codec.sink_decoder(pose, consumer.on_pose)  # a bound method: self is not a signal
    sender = PackedCodec.default()
    assert into(sender.encoder("LocalizationPose")(1, 0, 1.5, -2.25)[1], 0.5) is True
    assert consumer.seen == (0.5, 1.5, -2.25, 1)
