"""config/ssmp.dbc: the frame table, fixed layouts, protocol rules, bus load and the doc."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from hal.busload import (
    bus_load,
    format_markdown,
    load_table,
    max_control_rate_hz,
    nominal_frame_bits,
    worst_case_frame_bits,
    worst_case_stuff_bits,
)
from hal.dbc_markdown import frame_section, frame_table
from hal.drivers.base import DriverFault
from hal.errors import DbcError
from hal.frames import DEFAULT_DBC_PATH, load_catalog

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "can-protocol.md"
DB = cantools.database.load_file(DEFAULT_DBC_PATH, strict=True)
CATALOG = load_catalog(DEFAULT_DBC_PATH)

EXPECTED_FRAMES = {
    0x010: ("EStop", "EStopButton", "EventAndCyclic", 100),
    0x020: ("TorqueCommandL", "Controller", "ControlCycle", 2),
    0x021: ("TorqueCommandR", "Controller", "ControlCycle", 2),
    0x030: ("WheelEncoder1", "EncoderNode1", "OnSync", 2),
    0x031: ("WheelEncoder2", "EncoderNode2", "OnSync", 2),
    0x032: ("WheelEncoder3", "EncoderNode3", "OnSync", 2),
    0x033: ("WheelEncoder4", "EncoderNode4", "OnSync", 2),
    0x040: ("DriverStatusL", "DriverL", "Cyclic", 10),
    0x041: ("DriverStatusR", "DriverR", "Cyclic", 10),
    0x050: ("LocalizationPose", "Localization", "ControlCycle", 2),
    0x051: ("LocalizationTwist", "Localization", "ControlCycle", 2),
    0x060: ("ControllerHeartbeat", "Controller", "Cyclic", 10),
    0x070: ("MotionCommand", "Planner", "Cyclic", 20),
    0x080: ("Sync", "Controller", "ControlCycle", 2),
    0x100: ("OdometryPose", "Controller", "Cyclic", 20),
    0x101: ("OdometryTwist", "Controller", "Cyclic", 20),
}
NODES = {
    "Controller", "EncoderNode1", "EncoderNode2", "EncoderNode3", "EncoderNode4",
    "DriverL", "DriverR", "Localization", "EStopButton", "Planner",
}  # fmt: skip
CANOPEN_RANGES = ((0x081, 0x0FF), (0x181, 0x57F), (0x581, 0x67F), (0x701, 0x77F))


def test_cantools_dump_is_clean() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DEFAULT_DBC_PATH)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    for name, *_ in EXPECTED_FRAMES.values():
        assert f"Name:           {name}" in result.stdout


def test_frame_table_ids_names_senders_and_cycles() -> None:
    assert {n.name for n in DB.nodes} == NODES
    actual = {
        f.frame_id: (f.name, f.senders[0], f.tx_mode, f.cycle_time_ms) for f in CATALOG.frames
    }
    assert actual == EXPECTED_FRAMES
    for frame in CATALOG.frames:
        assert len(frame.senders) == 1
        assert frame.receivers, frame.name
    assert CATALOG.bitrate == 1_000_000


def test_every_frame_is_classical_8_byte_little_endian() -> None:
    for message in DB.messages:
        assert not message.is_extended_frame and message.length == 8
        assert all(s.byte_order == "little_endian" for s in message.signals), message.name


def test_ids_avoid_the_canopen_connection_set_except_sync() -> None:
    for frame_id, (name, *_) in EXPECTED_FRAMES.items():
        in_canopen = any(low <= frame_id <= high for low, high in CANOPEN_RANGES)
        assert not in_canopen, name
    assert DB.get_message_by_name("Sync").frame_id == 0x080  # the CANopen SYNC id


def test_every_message_and_signal_is_commented_and_e2e_protected() -> None:
    for message in DB.messages:
        assert message.comment, message.name
        for signal in message.signals:
            assert signal.comment, f"{message.name}.{signal.name}"
            assert signal.minimum is not None and signal.maximum is not None
        crc = message.get_signal_by_name("CRC")
        counter = message.get_signal_by_name("AliveCounter")
        assert (crc.start, crc.length, crc.is_signed) == (0, 8, False)
        assert (counter.start, counter.length, counter.maximum) == (8, 4, 14)
        assert "Data ID" in crc.comment and "CRC-8/SAE-J1850" in crc.comment
        assert f"0x{message.frame_id:04X}" in crc.comment


def _layout(frame: str) -> dict[str, tuple]:
    message = DB.get_message_by_name(frame)
    return {
        s.name: (s.start, s.length, s.is_signed, s.scale, s.offset, s.unit) for s in message.signals
    }


@pytest.mark.parametrize("wheel", [1, 2, 3, 4])
def test_wheel_encoder_layout_is_the_fixed_one(wheel: int) -> None:
    assert _layout(f"WheelEncoder{wheel}") == {
        "CRC": (0, 8, False, 1, 0, None),
        "AliveCounter": (8, 4, False, 1, 0, None),
        "NodeReset": (12, 1, False, 1, 0, None),
        "EdgeDirection": (13, 1, False, 1, 0, None),
        "SensorFault": (14, 1, False, 1, 0, None),
        "EdgeCount": (16, 16, False, 1, 0, "edges"),
        "EdgeTime": (32, 24, False, 1, 0, "us"),
        "SinceEdge": (56, 8, False, 1, 0, "ms"),
    }
    choices = DB.get_message_by_name(f"WheelEncoder{wheel}").get_signal_by_name("EdgeDirection")
    assert {int(k): str(v) for k, v in choices.choices.items()} == {0: "Backward", 1: "Forward"}


def test_command_status_sync_and_pose_signals() -> None:
    for side in "LR":
        command = _layout(f"TorqueCommand{side}")
        assert command["TorqueSetpoint"] == (16, 16, True, 0.01, 0, "N.m")
        assert command["Enable"][:2] == (12, 1) and command["FaultReset"][:2] == (13, 1)
        status = _layout(f"DriverStatus{side}")
        assert status["MeasuredTorque"] == (24, 16, True, 0.01, 0, "N.m")
        assert status["Temperature"][3:] == (1, -40, "degC")
        assert status["BusVoltage"][5] == "V"
        states = DB.get_message_by_name(f"DriverStatus{side}").get_signal_by_name("State")
        assert {int(k): str(v) for k, v in states.choices.items()} == {
            0: "Disabled", 1: "Enabled", 2: "Fault",
        }  # fmt: skip
    sync = _layout("Sync")
    assert sync["SyncCounter"][1:3] == (8, False)
    assert sync["CyclePeriod"][1:] == (16, False, 1, 0, "us")
    assert sync["ControllerTime"][1:] == (28, False, 1, 0, "us")
    heartbeat = DB.get_message_by_name("ControllerHeartbeat").get_signal_by_name("State")
    assert [str(heartbeat.choices[i]) for i in range(6)] == [
        "Init", "Ready", "Running", "Fault", "EStop", "Safe",
    ]  # fmt: skip
    twist = DB.get_message_by_name("LocalizationTwist").get_signal_by_name("Heading")
    assert twist.scale == 1e-4 and twist.minimum <= -math.pi and twist.maximum >= math.pi
    pose = _layout("LocalizationPose")
    assert pose["PositionX"][1:5] == (24, True, 0.0001, 0)
    assert pose["PositionY"][1:5] == (24, True, 0.0001, 0)


def test_motion_command_and_odometry_signals() -> None:
    command = _layout("MotionCommand")
    assert command["LinearVelocity"] == (16, 16, True, 0.001, 0, "m/s")
    assert command["YawRate"] == (32, 16, True, 0.001, 0, "rad/s")
    mode = DB.get_message_by_name("MotionCommand").get_signal_by_name("Mode")
    assert {int(k): str(v) for k, v in mode.choices.items()} == {0: "Stop", 1: "Velocity"}
    pose = DB.get_message_by_name("OdometryPose")
    localization = DB.get_message_by_name("LocalizationPose")
    for axis in ("PositionX", "PositionY"):  # odometry can carry every pose localization sends
        assert (
            pose.get_signal_by_name(axis).maximum >= localization.get_signal_by_name(axis).maximum
        )
        assert (
            pose.get_signal_by_name(axis).minimum <= localization.get_signal_by_name(axis).minimum
        )
    twist = DB.get_message_by_name("OdometryTwist")
    heading = twist.get_signal_by_name("Heading")
    assert heading.minimum <= -math.pi and heading.maximum >= math.pi
    heartbeat = DB.get_message_by_name("ControllerHeartbeat").get_signal_by_name("State")
    assert twist.get_signal_by_name("State").choices == heartbeat.choices
    assert "geometry_msgs/Twist" in DB.get_message_by_name("MotionCommand").comment


def test_planner_frames_rank_below_the_safety_frames() -> None:
    ids = {name: frame_id for frame_id, (name, *_) in EXPECTED_FRAMES.items()}
    for safety in ("EStop", "TorqueCommandL", "TorqueCommandR", "ControllerHeartbeat"):
        assert ids[safety] < ids["MotionCommand"] < ids["OdometryPose"], safety


def test_driver_fault_bits_match_driver_fault() -> None:
    signals = [s.name for s in DB.get_message_by_name("DriverStatusL").signals]
    fault_bits = [name for name in signals if name.startswith("Fault")]
    expected = [
        "Fault" + "".join(part.capitalize() for part in flag.name.split("_"))
        for flag in DriverFault
        if flag and flag.name and flag is not DriverFault.HEARTBEAT_LOST
    ]
    assert fault_bits == expected


@pytest.mark.parametrize(
    ("replace", "by", "message"),
    [
        (" SG_ TorqueSetpoint : 16|16@1-", " SG_ TorqueSetpoint : 23|16@0-", "little-endian"),
        ("BO_ 32 TorqueCommandL: 8", "BO_ 32 TorqueCommandL: 6", "length 6"),
        (' SG_ CRC : 0|8@1+ (1,0) [0|255] "" DriverL\n', "", "needs signal CRC"),
        (
            ' SG_ CommandTimeout : 32|8@1+ (1,0) [0|255] "ms" DriverL',
            ' SG_ CommandTimeout : 32|8@1+ (1,0) [0|300] "ms" DriverL',
            "CommandTimeout: range",
        ),
        (" 32 ", " 2147483680 ", "not an 11-bit id"),  # every reference to frame 32
    ],
)
def test_catalog_rejects_dbcs_that_break_protocol_rules(
    tmp_path: Path, replace: str, by: str, message: str
) -> None:
    text = DEFAULT_DBC_PATH.read_text(encoding="cp1252")
    assert replace in text
    broken = tmp_path / "broken.dbc"
    count = -1 if replace == " 32 " else 1
    broken.write_text(text.replace(replace, by, count), encoding="cp1252")
    with pytest.raises(DbcError, match=message) as info:
        load_catalog(broken)
    assert "TorqueCommandL" in str(info.value)
    assert "\n" not in str(info.value)


# ------------------------------------------------------------------------------- bus load
def test_frame_bit_counts() -> None:
    assert nominal_frame_bits(8) == 111
    assert worst_case_stuff_bits(8) == 24
    assert worst_case_frame_bits(8) == 135
    assert worst_case_frame_bits(0) == 47 + 8  # 0-byte frame: floor(33 / 4) = 8 stuff bits
    with pytest.raises(ValueError, match=r"0\.\.8 bytes"):
        nominal_frame_bits(9)


def test_bus_load_numbers() -> None:
    rows = {row.control_rate_hz: row for row in load_table()}
    assert set(rows) == {100.0, 500.0, 1000.0}
    for rate, row in rows.items():
        assert row.frames_per_cycle == 9
        assert row.frames_per_s == pytest.approx(9 * rate + 2 * 100 + 100 + 10 + 50 + 2 * 50)
        assert row.nominal_bits_per_s == pytest.approx(row.frames_per_s * 111)
        assert row.worst_bits_per_s == pytest.approx(row.frames_per_s * 135)
    assert rows[500.0].worst_load == pytest.approx(0.6696)
    assert rows[1000.0].nominal_load > 1.0  # does not fit 1 Mbit/s classical CAN
    limit = max_control_rate_hz(CATALOG.frames, 1_000_000)
    assert bus_load(CATALOG.frames, limit, 1_000_000).worst_load == pytest.approx(1.0)
    with pytest.raises(ValueError, match="positive"):
        bus_load(CATALOG.frames, 0.0, 1_000_000)


def test_busload_cli_prints_the_table() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "hal.busload", "250"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr
    assert "| 250 Hz | 9 | 2,710 |" in result.stdout


# ------------------------------------------------------------------------------------ doc
def test_doc_shows_the_reproducible_load_table_and_every_name() -> None:
    doc = DOC.read_text(encoding="utf-8")
    assert format_markdown(load_table()) in doc
    for message in DB.messages:
        assert message.name in doc
        for signal in message.signals:
            assert signal.name in doc, f"{message.name}.{signal.name}"
    for reason in (
        "UNKNOWN_ID",
        "WRONG_DLC",
        "BAD_CRC",
        "REPEATED_COUNTER",
        "SKIPPED_COUNTER",
        "OUT_OF_RANGE",
        "REMOTE_OR_ERROR_FRAME",
    ):
        assert reason in doc
    assert "lateral slip" in doc


def test_doc_frame_tables_are_the_generated_ones() -> None:
    doc = DOC.read_text(encoding="utf-8")
    assert frame_table(CATALOG.frames) in doc
    for name in ("EStop", "ControllerHeartbeat", "MotionCommand", "OdometryPose", "OdometryTwist"):
        assert frame_section(next(f for f in CATALOG.frames if f.name == name)) in doc, name
