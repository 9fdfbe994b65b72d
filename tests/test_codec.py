"""E2E helpers (CRC, alive counter) and the DBC codec: round trips, path equivalence, rejections."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hal.codec import DEFAULT_DBC_PATH, Codec, DecodedFrame, RejectReason
from hal.e2e import (
    CRC8_CHECK,
    CounterStatus,
    classify_counter,
    crc8_sae_j1850,
    data_id_seed,
    frame_crc,
    next_alive_counter,
    payload_crc,
)
from hal.errors import DbcError, EncodeError
from hal.frames import FrameSpec, SignalSpec

CATALOG_CODEC = Codec.default()
FRAMES: tuple[FrameSpec, ...] = CATALOG_CODEC.frames
FRAME_NAMES = [f.name for f in FRAMES]
HYPOTHESIS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

TORQUE_CMD = {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": 12.34, "CommandTimeout": 50}


def codec_pair(precompiled: bool = True) -> tuple[Codec, Codec]:
    return Codec.default(precompiled=precompiled), Codec.default(precompiled=precompiled)


def physical(signal: SignalSpec, raw: int) -> int | float:
    return raw if signal.is_identity else raw * signal.scale + signal.offset


@st.composite
def frame_and_values(draw: st.DrawFn) -> tuple[FrameSpec, dict[str, int | float]]:
    """A frame and in-range values on the signal grid, drawn from the DBC ranges."""
    frame = draw(st.sampled_from(FRAMES))
    values = {}
    for signal in frame.signals:
        if signal.name in frame.payload_signals:
            low, high = signal.raw_range
            values[signal.name] = physical(signal, draw(st.integers(low, high)))
    return frame, values


def crafted(frame_id: int, payload: bytes, *, fix_crc: bool = True) -> can.Message:
    """A raw frame; with ``fix_crc`` byte 0 is replaced by the correct E2E CRC."""
    data = bytearray(payload)
    if fix_crc and len(data) == 8:
        data[0] = frame_crc(frame_id, data)
    return can.Message(arbitration_id=frame_id, is_extended_id=False, data=data)


# ---------------------------------------------------------------------------------------- E2E
def _crc8_bitwise(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_crc8_sae_j1850_check_value() -> None:
    assert crc8_sae_j1850(b"123456789") == CRC8_CHECK == 0x4B


@given(st.binary(min_size=0, max_size=32))
@settings(max_examples=100)
def test_crc8_table_matches_bitwise_definition(data: bytes) -> None:
    assert crc8_sae_j1850(data) == _crc8_bitwise(data)


@given(st.integers(0, 0x7FF), st.binary(min_size=8, max_size=8))
@settings(max_examples=100)
def test_frame_crc_covers_data_id_and_bytes_1_to_7(frame_id: int, payload: bytes) -> None:
    expected = _crc8_bitwise(frame_id.to_bytes(2, "little") + payload[1:])
    assert frame_crc(frame_id, payload) == expected
    assert payload_crc(data_id_seed(frame_id), payload) == expected
    assert frame_crc(frame_id, bytes([payload[0] ^ 0xFF]) + payload[1:]) == expected  # byte 0


def test_frame_crc_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="0x800"):
        data_id_seed(0x800)
    with pytest.raises(ValueError, match="7 bytes"):
        frame_crc(0x20, bytes(7))


def test_alive_counter_wraps_14_to_0_and_never_15() -> None:
    assert next_alive_counter(13) == 14
    assert next_alive_counter(14) == 0
    with pytest.raises(ValueError, match="15"):
        next_alive_counter(15)
    tx = Codec.default()
    counters = [tx.encode("TorqueCommandL", TORQUE_CMD).data[1] & 0x0F for _ in range(32)]
    assert counters == [i % 15 for i in range(32)]


@pytest.mark.parametrize(
    ("received", "last", "max_lost", "status", "lost"),
    [
        (3, None, 2, CounterStatus.INITIAL, 0),
        (4, 3, 2, CounterStatus.OK, 0),
        (0, 14, 2, CounterStatus.OK, 0),  # wrap
        (5, 3, 2, CounterStatus.OK_LOST, 1),
        (1, 13, 2, CounterStatus.OK_LOST, 2),  # 14, 0 lost across the wrap
        (2, 13, 2, CounterStatus.SKIPPED, 3),
        (3, 3, 2, CounterStatus.REPEATED, 0),
        (5, 3, 0, CounterStatus.SKIPPED, 1),
        (2, 3, 13, CounterStatus.OK_LOST, 13),
    ],
)
def test_classify_counter(
    received: int, last: int | None, max_lost: int, status: CounterStatus, lost: int
) -> None:
    check = classify_counter(received, last, max_lost)
    assert (check.status, check.lost) == (status, lost)
    assert check.status.accepted == (
        status in {CounterStatus.INITIAL, CounterStatus.OK, CounterStatus.OK_LOST}
    )


def test_classify_counter_rejects_invalid_values() -> None:
    with pytest.raises(ValueError, match="15"):
        classify_counter(15, 3)
    with pytest.raises(ValueError, match="last alive counter"):
        classify_counter(3, 15)
    with pytest.raises(ValueError, match="max_lost"):
        classify_counter(3, 2, max_lost=14)


# ------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("precompiled", [True, False])
@pytest.mark.parametrize("name", FRAME_NAMES)
def test_every_frame_round_trips(name: str, precompiled: bool) -> None:
    tx, rx = codec_pair(precompiled)
    frame = tx.frame(name)
    for fraction in (0.0, 0.37, 1.0):  # min, interior, max of every signal
        values = {}
        for signal in frame.signals:
            if signal.name in frame.payload_signals:
                low, high = signal.raw_range
                values[signal.name] = physical(signal, low + round((high - low) * fraction))
        msg = tx.encode(name, values)
        assert (msg.arbitration_id, msg.dlc, msg.is_extended_id) == (frame.frame_id, 8, False)
        decoded = rx.decode(msg)
        assert decoded is not None, rx.rejections
        assert decoded.name == name and decoded.frame_id == frame.frame_id
        payload = {k: v for k, v in decoded.signals.items() if k in values}
        assert payload == values
        assert decoded.signals["CRC"] == msg.data[0]
    assert rx.accepted[name] == 3


@given(frame_and_values())
@HYPOTHESIS
def test_precompiled_and_cantools_paths_are_identical(case: tuple) -> None:
    frame, values = case
    fast_tx, fast_rx = codec_pair(True)
    ref_tx, ref_rx = codec_pair(False)
    fast_msg = fast_tx.encode(frame.name, values)
    ref_msg = ref_tx.encode(frame.name, values)
    assert fast_msg.data == ref_msg.data
    fast = fast_rx.decode(ref_msg)
    ref = ref_rx.decode(fast_msg)
    assert fast is not None and ref is not None
    assert fast.signals == ref.signals
    assert {k: type(v) for k, v in fast.signals.items()} == {
        k: type(v) for k, v in ref.signals.items()
    }
    assert {k: fast.signals[k] for k in values} == values


@given(st.sampled_from(FRAMES), st.data())
@HYPOTHESIS
def test_paths_agree_on_off_grid_floats(frame: FrameSpec, data: st.DataObject) -> None:
    """Arbitrary floats within [min, max] round the same way on both paths."""
    values = {}
    for signal in frame.signals:
        if signal.name in frame.payload_signals:
            values[signal.name] = data.draw(
                st.floats(float(signal.minimum), float(signal.maximum), allow_nan=False)
            )
    assert Codec.default().encode(frame.name, values).data == (
        Codec.default(precompiled=False).encode(frame.name, values).data
    )


@given(
    st.sampled_from(FRAMES),
    st.binary(min_size=8, max_size=8),
    st.integers(0, 15),
)
@HYPOTHESIS
def test_paths_agree_on_random_payloads_with_valid_crc(
    frame: FrameSpec, payload: bytes, counter: int
) -> None:
    """Random bit patterns (out-of-range values, reserved enum codes) get the same verdict."""
    data = bytearray(payload)
    data[1] = (data[1] & 0xF0) | counter
    msg = crafted(frame.frame_id, bytes(data))
    fast, ref = Codec.default(), Codec.default(precompiled=False)
    fast_result, ref_result = fast.decode(msg), ref.decode(msg)
    assert fast.rejections == ref.rejections
    assert (fast_result is None) == (ref_result is None)
    if fast_result is not None and ref_result is not None:
        assert fast_result.signals == ref_result.signals


def test_integer_signals_decode_as_int_and_scaled_as_float() -> None:
    tx, rx = codec_pair()
    decoded = rx.decode(
        tx.encode(
            "WheelEncoder1",
            {
                "NodeReset": 1,
                "EdgeDirection": 0,
                "SensorFault": 0,
                "EdgeCount": 65535,
                "EdgeTime": 16_777_215,
                "SinceEdge": 255,
            },
        )
    )
    assert decoded is not None
    assert all(type(v) is int for v in decoded.signals.values())
    assert decoded.signals["EdgeTime"] == 16_777_215
    status = rx.decode(tx.encode("TorqueCommandL", TORQUE_CMD))
    assert status is not None
    assert type(status.signals["TorqueSetpoint"]) is float
    assert status.signals["TorqueSetpoint"] == 12.34


def test_signed_and_offset_signals() -> None:
    tx, rx = codec_pair()
    twist = {"Heading": -math.pi, "VelocityX": -4.096, "VelocityY": 1.023, "YawRate": -0.5}
    decoded = rx.decode(tx.encode("LocalizationTwist", twist))
    assert decoded is not None
    assert decoded.signals["Heading"] == pytest.approx(-math.pi, abs=5e-5)
    assert decoded.signals["VelocityX"] == pytest.approx(-4.096)
    assert decoded.signals["YawRate"] == pytest.approx(-0.5)
    status = {
        "State": 2, "FaultCommandTimeout": 0, "FaultOverTemperature": 1, "FaultOverCurrent": 0,
        "FaultUnderVoltage": 0, "FaultOverVoltage": 0, "FaultCommandRejected": 0,
        "FaultInternal": 0, "MeasuredTorque": -327.68, "Temperature": -40, "BusVoltage": 48.25,
    }  # fmt: skip
    decoded = rx.decode(tx.encode("DriverStatusL", status))
    assert decoded is not None
    assert decoded.signals["Temperature"] == -40 and type(decoded.signals["Temperature"]) is int
    assert decoded.signals["MeasuredTorque"] == pytest.approx(-327.68)
    assert decoded.signals["BusVoltage"] == pytest.approx(48.25)


def test_numpy_and_bool_values_are_accepted() -> None:
    tx, rx = codec_pair()
    msg = tx.encode(
        "TorqueCommandL",
        {
            "Enable": True,
            "FaultReset": np.int64(0),
            "TorqueSetpoint": np.float64(-1.5),
            "CommandTimeout": np.uint8(20),
        },
    )
    decoded = rx.decode(msg)
    assert decoded is not None
    assert decoded.signals["Enable"] == 1 and decoded.signals["CommandTimeout"] == 20
    assert decoded.signals["TorqueSetpoint"] == -1.5


def test_decoded_frame_is_frozen_and_carries_timestamps() -> None:
    tx, rx = codec_pair()
    msg = tx.encode("TorqueCommandL", TORQUE_CMD)
    msg.timestamp = 123.25
    decoded = rx.decode(msg)
    assert isinstance(decoded, DecodedFrame) and decoded.timestamp == 123.25
    with pytest.raises(AttributeError):  # immutable
        decoded.name = "x"  # type: ignore[misc]
    again = rx.decode(tx.encode("TorqueCommandL", TORQUE_CMD), received_at=7.5)
    assert again is not None and again.timestamp == 7.5


# ----------------------------------------------------------------------------- encode errors
@pytest.mark.parametrize("precompiled", [True, False])
def test_out_of_range_torque_is_refused_not_clipped(precompiled: bool) -> None:
    tx = Codec.default(precompiled=precompiled)
    with pytest.raises(EncodeError, match=r"TorqueCommandL.*TorqueSetpoint.*300\.5"):
        tx.encode("TorqueCommandL", {**TORQUE_CMD, "TorqueSetpoint": 300.5})
    with pytest.raises(EncodeError, match=r"TorqueCommandL.*TorqueSetpoint.*-301"):
        tx.encode("TorqueCommandL", {**TORQUE_CMD, "TorqueSetpoint": -301})
    with pytest.raises(EncodeError, match=r"TorqueCommandL.*CommandTimeout.*256"):
        tx.encode("TorqueCommandL", {**TORQUE_CMD, "CommandTimeout": 256})


@pytest.mark.parametrize("precompiled", [True, False])
@pytest.mark.parametrize(
    ("signals", "message"),
    [
        ({**TORQUE_CMD, "TorqueSetpoint": math.nan}, r"TorqueSetpoint = nan"),
        ({**TORQUE_CMD, "TorqueSetpoint": math.inf}, r"TorqueSetpoint = inf"),
        ({**TORQUE_CMD, "TorqueSetpoint": "3"}, r"TorqueSetpoint = '3': not a number"),
        ({k: v for k, v in TORQUE_CMD.items() if k != "Enable"}, r"missing signal\(s\) Enable"),
        ({**TORQUE_CMD, "Speed": 1}, r"unknown signal\(s\) Speed"),
        ({**TORQUE_CMD, "AliveCounter": 3}, r"AliveCounter are set by the codec"),
        (
            {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": 1.0, "Torque": 1.0},
            r"unknown signal\(s\) Torque",
        ),
    ],
)
def test_encode_errors_name_frame_and_signal(
    precompiled: bool, signals: dict, message: str
) -> None:
    tx = Codec.default(precompiled=precompiled)
    with pytest.raises(EncodeError, match=message) as info:
        tx.encode("TorqueCommandL", signals)
    assert "TorqueCommandL" in str(info.value)
    assert "\n" not in str(info.value)


def test_encode_unknown_frame_and_non_mapping() -> None:
    with pytest.raises(EncodeError, match="'Nope'"):
        Codec.default().encode("Nope", {})
    with pytest.raises(EncodeError, match="signals must map signal names to numbers, got int"):
        Codec.default().encode("Sync", 3)  # type: ignore[arg-type]
    with pytest.raises(EncodeError, match="got list"):
        Codec.default().encode("Sync", [1, 2, 3])  # type: ignore[arg-type]


def test_failed_encode_does_not_advance_the_counter() -> None:
    tx = Codec.default()
    with pytest.raises(EncodeError):
        tx.encode("TorqueCommandL", {**TORQUE_CMD, "TorqueSetpoint": 999})
    first = tx.encode("TorqueCommandL", TORQUE_CMD)
    assert first.data[1] & 0x0F == 0


# ----------------------------------------------------------------------------- rejections
def _reject_case(codec: Codec, msg: object, reason: RejectReason, frame: str) -> None:
    before = codec.rejections[reason]
    assert codec.decode(msg) is None  # type: ignore[arg-type]
    assert codec.rejections[reason] == before + 1
    assert codec.rejections_by_frame[(frame, reason)] >= 1


@pytest.mark.parametrize("precompiled", [True, False])
def test_each_rejection_reason_is_counted(precompiled: bool) -> None:
    tx, rx = codec_pair(precompiled)
    good = tx.encode("TorqueCommandL", TORQUE_CMD)

    remote = can.Message(arbitration_id=0x20, is_extended_id=False, is_remote_frame=True, dlc=8)
    _reject_case(rx, remote, RejectReason.REMOTE_OR_ERROR_FRAME, "0x020")
    error = can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8))
    _reject_case(rx, error, RejectReason.REMOTE_OR_ERROR_FRAME, "0x040")

    _reject_case(rx, crafted(0x123, bytes(8)), RejectReason.UNKNOWN_ID, "0x123")
    extended = can.Message(arbitration_id=0x20, is_extended_id=True, data=good.data)
    _reject_case(rx, extended, RejectReason.UNKNOWN_ID, "0x020")

    short = can.Message(arbitration_id=0x20, is_extended_id=False, data=good.data[:7])
    _reject_case(rx, short, RejectReason.WRONG_DLC, "TorqueCommandL")

    corrupted = bytearray(good.data)
    corrupted[3] ^= 0x01
    bad_crc = can.Message(arbitration_id=0x20, is_extended_id=False, data=corrupted)
    _reject_case(rx, bad_crc, RejectReason.BAD_CRC, "TorqueCommandL")
    wrong_id = can.Message(arbitration_id=0x21, is_extended_id=False, data=good.data)
    _reject_case(rx, wrong_id, RejectReason.BAD_CRC, "TorqueCommandR")  # Data ID differs

    assert rx.decode(good) is not None
    _reject_case(rx, good, RejectReason.REPEATED_COUNTER, "TorqueCommandL")

    for _ in range(3):
        tx.encode("TorqueCommandL", TORQUE_CMD)  # lost on the way
    _reject_case(
        rx, tx.encode("TorqueCommandL", TORQUE_CMD), RejectReason.SKIPPED_COUNTER, "TorqueCommandL"
    )
    resynchronised = rx.decode(tx.encode("TorqueCommandL", TORQUE_CMD))
    assert resynchronised is not None and resynchronised.lost_before == 0

    raw_310_nm = bytearray(8)
    raw_310_nm[2:4] = (31000).to_bytes(2, "little", signed=True)
    _reject_case(rx, crafted(0x21, bytes(raw_310_nm)), RejectReason.OUT_OF_RANGE, "TorqueCommandR")
    status = bytearray(8)
    status[1] = 0x30  # State = 3 (reserved), counter 0
    _reject_case(rx, crafted(0x40, bytes(status)), RejectReason.OUT_OF_RANGE, "DriverStatusL")
    counter_15 = bytearray(8)
    counter_15[1] = 0x0F
    _reject_case(rx, crafted(0x80, bytes(counter_15)), RejectReason.OUT_OF_RANGE, "Sync")

    _reject_case(rx, object(), RejectReason.MALFORMED, "?")
    assert set(rx.rejections) == set(RejectReason)
    assert rx.accepted["TorqueCommandL"] == 2


def test_lost_frames_within_tolerance_are_accepted_and_counted() -> None:
    tx, rx = codec_pair()
    assert rx.decode(tx.encode("TorqueCommandL", TORQUE_CMD)) is not None
    tx.encode("TorqueCommandL", TORQUE_CMD)
    tx.encode("TorqueCommandL", TORQUE_CMD)
    decoded = rx.decode(tx.encode("TorqueCommandL", TORQUE_CMD))
    assert decoded is not None and decoded.lost_before == 2
    assert rx.lost_frames["TorqueCommandL"] == 2
    strict = Codec.default(max_lost_frames=0)
    sender = Codec.default()
    assert (
        strict.decode(
            sender.encode("Sync", {"ControllerTime": 0, "SyncCounter": 0, "CyclePeriod": 2000})
        )
        is not None
    )
    sender.encode("Sync", {"ControllerTime": 0, "SyncCounter": 1, "CyclePeriod": 2000})
    assert (
        strict.decode(
            sender.encode("Sync", {"ControllerTime": 0, "SyncCounter": 2, "CyclePeriod": 2000})
        )
        is None
    )
    assert strict.rejections[RejectReason.SKIPPED_COUNTER] == 1


def test_decode_matches_classify_counter_for_every_counter_pair() -> None:
    for last in range(15):
        for received in range(15):
            rx = Codec.default()
            tx = Codec.default()
            frames = [tx.encode("TorqueCommandL", TORQUE_CMD) for _ in range(30)]
            assert rx.decode(frames[last]) is not None
            target = next(f for f in frames[last + 1 :] if f.data[1] & 0x0F == received)
            result = rx.decode(target)
            expected = classify_counter(received, last)
            assert (result is not None) == expected.status.accepted
            if result is not None:
                assert result.lost_before == expected.lost


def test_reset_receive_counters_accepts_a_restarted_sender() -> None:
    tx, rx = codec_pair()
    for _ in range(6):
        assert rx.decode(tx.encode("TorqueCommandL", TORQUE_CMD)) is not None
    restarted = Codec.default()  # counter back at 0: a jump of 10
    rx.reset_receive_counters("TorqueCommandL")
    assert rx.decode(restarted.encode("TorqueCommandL", TORQUE_CMD)) is not None
    rx.reset_receive_counters()
    assert rx.decode(restarted.encode("TorqueCommandL", TORQUE_CMD)) is not None
    rx.reset_statistics()
    assert not rx.accepted and not rx.rejections


@given(
    arbitration_id=st.integers(0, 0x1FFFFFFF),
    extended=st.booleans(),
    remote=st.booleans(),
    error=st.booleans(),
    data=st.binary(min_size=0, max_size=8),
)
@settings(max_examples=300, deadline=None)
def test_no_exception_escapes_decode(
    arbitration_id: int, extended: bool, remote: bool, error: bool, data: bytes
) -> None:
    if not extended:
        arbitration_id &= 0x7FF
    msg = can.Message(
        arbitration_id=arbitration_id,
        is_extended_id=extended,
        is_remote_frame=remote,
        is_error_frame=error,
        data=data,
    )
    for precompiled in (True, False):
        codec = Codec.default(precompiled=precompiled)
        result = codec.decode(msg)
        assert result is None or isinstance(result, DecodedFrame)
        assert sum(codec.rejections.values()) + sum(codec.accepted.values()) == 1


@pytest.mark.parametrize("bad", [None, "frame", 42, can.Message(data=None)])
def test_decode_survives_garbage_objects(bad: object) -> None:
    codec = Codec.default()
    assert codec.decode(bad) is None  # type: ignore[arg-type]
    assert sum(codec.rejections.values()) == 1


# ------------------------------------------------------------------------------- catalogue
def test_catalogue_helpers() -> None:
    codec = Codec.default()
    assert codec.signal("WheelEncoder3", "EdgeTime").raw_modulus == 2**24
    assert codec.signal("Sync", "ControllerTime").raw_modulus == 2**28
    assert codec.choice_value("DriverStatusR", "State", "Fault") == 2
    assert codec.choice_value("ControllerHeartbeat", "State", "Safe") == 5
    with pytest.raises(EncodeError, match="Disabled"):
        codec.choice_value("DriverStatusR", "State", "Broken")
    assert codec.frame_by_id(0x80).name == "Sync"
    with pytest.raises(EncodeError, match="0x7FF"):
        codec.frame_by_id(0x7FF)
    with pytest.raises(EncodeError, match="Bogus"):
        codec.signal("Sync", "Bogus")
    filters = codec.can_filters()
    assert {f["can_id"] for f in filters} == {f.frame_id for f in FRAMES}
    assert all(f["can_mask"] == 0x7FF and f["extended"] is False for f in filters)


def test_default_dbc_path_and_load_errors(tmp_path) -> None:
    assert DEFAULT_DBC_PATH.name == "ssmp.dbc" and DEFAULT_DBC_PATH.is_file()
    with pytest.raises(DbcError, match="not found"):
        Codec.from_dbc(tmp_path / "missing.dbc")
    broken = tmp_path / "broken.dbc"
    broken.write_text("BO_ nonsense\n")
    with pytest.raises(DbcError, match=r"broken\.dbc"):
        Codec.from_dbc(broken)
    with pytest.raises(ValueError, match="max_lost"):
        Codec.default(max_lost_frames=20)
