"""The packed codec against the reference Codec (compiled and cantools paths): same bytes, same
values, same rejections, on random in-range frames, random payloads and edge cases."""

from __future__ import annotations

import re
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hal.codec import Codec, RejectReason
from hal.e2e import classify_counter, frame_crc
from hal.errors import EncodeError
from hal.frames import FrameSpec, SignalSpec
from hal.packed import PackedCodec, cell_layout, from_message, to_message
from hal.packed_source import NO_COUNTER, _physical_table, counter_gaps, frame_sources

FRAMES: tuple[FrameSpec, ...] = Codec.default().frames
HYPOTHESIS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def physical(signal: SignalSpec, raw: int) -> int | float:
    return raw if signal.is_identity else raw * signal.scale + signal.offset


@st.composite
def frame_and_values(draw: st.DrawFn) -> tuple[FrameSpec, list[int | float]]:
    """A frame and payload values: mostly on the grid in range, sometimes off grid or outside."""
    frame = draw(st.sampled_from(FRAMES))
    values: list[int | float] = []
    for signal in frame.signals:
        if signal.name in frame.payload_signals:
            low, high = signal.raw_range
            kind = draw(st.sampled_from(["grid", "grid", "grid", "float", "wide"]))
            if kind == "grid":
                values.append(physical(signal, draw(st.integers(low, high))))
            elif kind == "float":
                values.append(
                    draw(st.floats(float(signal.minimum), float(signal.maximum), width=64))
                )
            else:
                span = (signal.maximum - signal.minimum) or 1
                values.append(
                    draw(
                        st.floats(signal.minimum - span, signal.maximum + span, width=64)
                        | st.integers(low - 3, high + 3)
                    )
                )
    return frame, values


def reference_encode(codec: Codec, frame: FrameSpec, values: list) -> bytes | str:
    try:
        return bytes(
            codec.encode(frame.name, dict(zip(frame.payload_signals, values, strict=True))).data
        )
    except EncodeError as exc:
        return str(exc)


def packed_encode(codec: PackedCodec, frame: FrameSpec, values: list) -> bytes | str:
    try:
        frame_id, data = codec.encode(frame.name, values)
    except EncodeError as exc:
        return str(exc)
    assert frame_id == frame.frame_id
    return data


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: f.name)
def test_cells_are_small_struct_integers_that_split_a_signal_only_where_they_must(
    frame: FrameSpec,
) -> None:
    cells = cell_layout(frame)
    assert [first for first, _ in cells] == sorted(first for first, _ in cells)
    assert sum(size for _, size in cells) == 8
    assert all(size in (1, 2, 4) for _, size in cells)  # never a 64-bit word
    boundaries = {first * 8 for first, _ in cells[1:]}
    crossing = [
        s for s in frame.signals if any(s.start < b < s.start + s.length for b in boundaries)
    ]
    # only the frames with 24-bit signals side by side (no split keeps every signal whole)
    assert bool(crossing) == (frame.name.startswith(("Localization", "Odometry")))


@pytest.mark.parametrize("precompiled", [True, False], ids=["compiled", "cantools"])
@HYPOTHESIS
@given(cases=st.lists(frame_and_values(), min_size=1, max_size=6))
def test_encode_matches_the_reference_codec(precompiled: bool, cases: list) -> None:
    reference, packed = Codec.default(precompiled=precompiled), PackedCodec.default()
    for frame, values in cases:
        expected = reference_encode(reference, frame, values)
        got = packed_encode(packed, frame, values)
        if precompiled or isinstance(expected, bytes):
            assert got == expected
        else:  # cantools words its errors its own way: the same values must fail
            assert isinstance(got, str)


@HYPOTHESIS
@given(cases=st.lists(frame_and_values(), min_size=1, max_size=6))
def test_decode_of_encoded_frames_matches_the_reference_codec(cases: list) -> None:
    sender = Codec.default()
    reference, packed = Codec.default(), PackedCodec.default()
    for frame, values in cases:
        try:
            msg = sender.encode(frame.name, dict(zip(frame.payload_signals, values, strict=True)))
        except EncodeError:
            continue
        expected = reference.decode(msg)
        assert expected is not None
        got = packed.decode(frame.frame_id, bytes(msg.data))
        assert got == tuple(expected.signals[s.name] for s in frame.signals)
        assert [type(v) for v in got] == [type(expected.signals[s.name]) for s in frame.signals]
        assert packed.lost_before[frame.frame_id] == expected.lost_before


@HYPOTHESIS
@given(
    frames=st.lists(
        st.tuples(
            st.sampled_from([f.frame_id for f in FRAMES] + [0x7FF, 0x123]),
            st.binary(min_size=0, max_size=9),
            st.booleans(),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_random_payloads_are_accepted_and_rejected_like_the_reference(frames: list) -> None:
    """Random bytes (CRC fixed up or not, any counter, any length): same verdicts, values,
    counters, statistics."""
    reference, packed = Codec.default(), PackedCodec.default()
    for frame_id, payload, fix_crc in frames:
        data = bytearray(payload)
        if fix_crc and len(data) == 8:
            data[0] = frame_crc(frame_id, data)
        msg = can.Message(arbitration_id=frame_id, is_extended_id=False, data=data)
        expected = reference.decode(msg)
        got = packed.decode(frame_id, bytes(data))
        if expected is None:
            assert got is None
        else:
            spec = reference.frame_by_id(frame_id)
            assert got == tuple(expected.signals[s.name] for s in spec.signals)
    assert packed.rejections == reference.rejections
    assert packed.rejections_by_frame == reference.rejections_by_frame
    assert packed.accepted == reference.accepted
    assert packed.lost_frames == reference.lost_frames


def test_alive_counter_advances_and_wraps_like_the_reference() -> None:
    reference, packed = Codec.default(), PackedCodec.default()
    values = [1, 0, 12.34, 50]
    named = dict(zip(FRAMES[1].payload_signals, values, strict=True))
    for _ in range(40):
        assert packed.encode("TorqueCommandL", values)[1] == bytes(
            reference.encode("TorqueCommandL", named).data
        )


def test_bad_input_names_the_frame() -> None:
    packed = PackedCodec.default()
    with pytest.raises(EncodeError, match="unknown frame 'Nope'"):
        packed.encoder("Nope")
    with pytest.raises(EncodeError, match="TorqueCommandL: 2 values given"):
        packed.encode("TorqueCommandL", [1, 0])
    with pytest.raises(EncodeError, match=r"TorqueCommandL.TorqueSetpoint = 400.0 out of range"):
        packed.encode("TorqueCommandL", [1, 0, 400.0, 50])
    with pytest.raises(EncodeError, match="not a number"):
        packed.encode("TorqueCommandL", [1, 0, "x", 50])


def test_malformed_and_unknown_frames_are_counted_not_raised() -> None:
    packed = PackedCodec.default()
    assert packed.decode(0x20, None) is None  # type: ignore[arg-type]
    assert packed.decode(0x555, bytes(8)) is None
    assert packed.rejections == {RejectReason.MALFORMED: 1, RejectReason.UNKNOWN_ID: 1}


def test_reset_receive_counters_accepts_a_repeated_counter_again() -> None:
    sender, receiver = PackedCodec.default(), PackedCodec.default()
    frame = sender.encode("TorqueCommandL", [1, 0, 1.0, 50])
    assert receiver.decode(*frame) is not None
    assert receiver.decode(*frame) is None
    receiver.reset_receive_counters("TorqueCommandL")
    assert receiver.decode(*frame) is not None
    assert receiver.rejections == {RejectReason.REPEATED_COUNTER: 1}


def test_message_edge_round_trip() -> None:
    frame = PackedCodec.default().encode("TorqueCommandL", [1, 0, -2.5, 20])
    msg = to_message(frame, timestamp=1.5)
    assert (msg.arbitration_id, bytes(msg.data), msg.timestamp) == (*frame, 1.5)
    assert Codec.default().decode(msg) is not None
    assert from_message(msg) == frame
    assert from_message(can.Message(arbitration_id=0x20, is_extended_id=True)) is None


def test_receive_ids_match_the_can_filters() -> None:
    reference, packed = Codec.default(), PackedCodec.default()
    for nodes in ((), ("Controller",), ("EncoderNode1", "DriverL")):
        assert packed.receive_ids(nodes) == {f["can_id"] for f in reference.can_filters(nodes)}
    with pytest.raises(ValueError, match="Bogus"):
        packed.receive_ids(["Bogus"])


def test_signal_positions_index_the_decoded_tuple() -> None:
    sender, receiver = PackedCodec.default(), PackedCodec.default()
    positions = receiver.signal_positions("WheelEncoder2")
    assert list(positions) == [s.name for s in receiver.frame("WheelEncoder2").signals]
    frame = sender.encoder("WheelEncoder2")(0, 1, 0, 1234, 99999, 3)
    values = receiver.decode(*frame)
    assert values is not None
    assert values[positions["EdgeCount"]] == 1234
    assert values[positions["EdgeTime"]] == 99999
    assert values[positions["AliveCounter"]] == 0
    with pytest.raises(EncodeError, match="unknown frame"):
        receiver.signal_positions("Nope")


def _conversions(signal: SignalSpec, value: int | float) -> list[object]:
    """``value`` as every kind of argument a caller might pass: numpy scalars, fractions,
    decimals, bools, strings, None, non-finite floats, the other plain type."""
    other: object = float(value) if isinstance(value, int) else round(value / signal.scale)
    kinds: list[object] = [
        np.float64(value),
        np.float32(value),
        np.int64(round(value)),
        np.int8(1),
        Fraction(value),
        Decimal(str(value)),
        bool(value),
        str(value),
        None,
        [value],
        float("nan"),
        float("inf"),
        other,
        -1,
        1.5,
    ]
    return kinds


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: f.name)
def test_any_argument_type_gives_the_reference_frame_or_error(frame: FrameSpec) -> None:
    """The fast encoders check no types: every other kind of value must still give the bytes
    or the error of the reference codec, and leave the alive counters in step."""
    reference, packed = Codec.default(), PackedCodec.default()
    payload = [s for s in frame.signals if s.name in frame.payload_signals]
    base = [physical(s, s.raw_range[0] + (s.raw_range[1] - s.raw_range[0]) // 3) for s in payload]
    for index, signal in enumerate(payload):
        for kind in _conversions(signal, base[index]):
            values = [*base[:index], kind, *base[index + 1 :]]
            expected = reference_encode(reference, frame, values)
            assert packed_encode(packed, frame, values) == expected, (signal.name, kind)


def test_codecs_share_the_compiled_code_and_keep_their_own_state() -> None:
    first, second = PackedCodec.default(), PackedCodec.default()
    assert first.encoder("Sync").__code__ is second.encoder("Sync").__code__
    assert first.decoder(0x80).__code__ is second.decoder(0x80).__code__
    values = [123, 4, 2000]
    frames = [first.encode("Sync", values) for _ in range(3)]
    assert second.encode("Sync", values) == frames[0]  # its own counter starts at 0
    receiver, other = PackedCodec.default(), PackedCodec.default()
    assert receiver.decode(*frames[0]) is not None
    assert receiver.decode(*frames[0]) is None  # repeated for this receiver
    assert other.decode(*frames[0]) is not None  # a first frame for the other one
    assert receiver.accepted == {"Sync": 1} and other.accepted == {"Sync": 1}
    receiver.reset_statistics()
    assert receiver.accepted == {} and receiver.rejections == {}
    assert other.accepted == {"Sync": 1}


@pytest.mark.parametrize("max_lost", range(14))
def test_counter_gaps_tabulate_classify_counter(max_lost: int) -> None:
    gaps = counter_gaps(max_lost)
    for last in range(NO_COUNTER + 1):
        for counter in range(16):
            if counter > 14:
                assert gaps[last][counter] == -1
                continue
            check = classify_counter(counter, None if last == NO_COUNTER else last, max_lost)
            assert gaps[last][counter] == (check.lost if check.status.accepted else -1)


def test_the_documented_generated_functions_are_what_the_codec_compiles() -> None:
    """docs/can-protocol.md shows TorqueCommandL's generated functions: the page must match."""
    page = (Path(__file__).resolve().parents[1] / "docs" / "can-protocol.md").read_text()
    blocks = re.findall(r"```text\n(.*?)```", page, flags=re.S)
    sources = frame_sources(Codec.default().frame("TorqueCommandL"))
    for name in ("encode", "decode"):
        assert sources[name] + "\n" in blocks, f"docs/can-protocol.md: {name} is not current"


@pytest.mark.parametrize(
    "geometry",
    [
        (12, True, 0.002, 0, -2048, 2047),
        (14, True, 0.0004, 0, -7854, 7854),
        (8, False, 1, -40, 0, 255),
        (6, True, 0.5, 3.0, -20, 10),
        (6, True, 0.5, 0, 2, 10),
        (6, False, 0.5, 0, 5, 40),
    ],
)
def test_physical_tables_hold_cantools_values_for_every_bit_pattern(geometry: tuple) -> None:
    length, signed, scale, offset, raw_low, raw_high = geometry
    table = _physical_table(*geometry)
    assert len(table) == 1 << length
    for bits, entry in enumerate(table):
        raw = bits - (1 << length) if signed and bits >= 1 << (length - 1) else bits
        expected = raw * scale + offset if offset else raw * scale
        if raw_low <= raw <= raw_high:
            assert entry == expected and type(entry) is type(expected)
        else:
            assert entry is None
