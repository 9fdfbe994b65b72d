"""MCAP telemetry: the same writer, read back with the mcap library's reader."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import pytest
from mcap.reader import make_reader

from firmware_py.runtime.telemetry import (
    FULL_COLUMN_NAMES,
    LOOP_COLUMN_NAMES,
    TelemetryError,
    TelemetryRow,
    TelemetryWriter,
    read_telemetry,
)
from firmware_py.runtime.telemetry_mcap import CHANNELS, FAULT_TOPIC
from firmware_py.safety.supervisor import FaultReason, State

TOPICS = {channel.topic for channel in CHANNELS} | {FAULT_TOPIC}


def row(tick: int, state: State = State.RUNNING, **extra: float) -> TelemetryRow:
    values = dict.fromkeys(LOOP_COLUMN_NAMES, 0.0)
    values.update(t_s=tick * 0.002, state=float(state), x_m=0.01 * tick, tau1_nm=1.5)
    values.update(extra)
    return TelemetryRow(**values)


def read_messages(path: Path) -> dict[str, list[tuple[int, dict]]]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        out: dict[str, list[tuple[int, dict]]] = {}
        for _schema, channel, message in reader.iter_messages():
            out.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    return out


def test_every_tick_is_a_message_on_each_channel(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    ticks = 500
    with TelemetryWriter(
        path, FULL_COLUMN_NAMES, metadata={"config_sha256": "ab12"}, keep_previous=0
    ) as writer:
        assert writer.format == "mcap"
        for tick in range(ticks):
            writer.record(row(tick, omega1_rad_s=2.0 * tick, slip_estimate_m_s=math.nan))
    messages = read_messages(path)
    assert set(messages) == TOPICS
    for channel in CHANNELS:
        assert len(messages[channel.topic]) == ticks, channel.topic
    state = messages["/ssmp/state"]
    assert state[10][1]["state"] == 2 and state[10][1]["state_name"] == "RUNNING"
    assert messages["/ssmp/pose"][100][1]["x_m"] == pytest.approx(1.0)
    assert messages["/ssmp/wheel_velocities"][3][1]["omega1_rad_s"] == 6.0
    assert messages["/ssmp/slip_estimate"][0][1]["slip_estimate_m_s"] is None  # NaN -> null
    times = [log_time for log_time, _ in state]
    assert all(b - a == 2_000_000 for a, b in itertools.pairwise(times))  # 2 ms


def test_schemas_are_json_schema_with_units_and_metadata_is_kept(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with TelemetryWriter(path, metadata={"config_sha256": "ab12"}) as writer:
        writer.record(row(0))
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        pose = schemas["ssmp.Pose"]["properties"]
        assert "[m]" in pose["x_m"]["description"] and "world frame" in pose["x_m"]["description"]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert metadata["ssmp"]["config_sha256"] == "ab12"
    assert metadata["ssmp"]["decimation"] == "1"
    # LOOP columns only: no wheel velocities in the rows, so the channel carries eta only
    assert "omega1_rad_s" not in schemas["ssmp.WheelVelocities"]["properties"]


def test_the_fault_channel_has_one_message_per_state_change(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    states = [State.READY] * 3 + [State.RUNNING] * 5 + [State.FAULT] * 4
    with TelemetryWriter(path, FULL_COLUMN_NAMES) as writer:
        for tick, state in enumerate(states):
            reason = FaultReason.ENCODER_SILENT if state is State.FAULT else FaultReason.NONE
            writer.record(row(tick, state, fault_reason=float(reason)))
    faults = [message for _, message in read_messages(path)[FAULT_TOPIC]]
    assert [f["state_name"] for f in faults] == ["READY", "RUNNING", "FAULT"]
    assert faults[-1]["fault_reason_name"] == "ENCODER_SILENT"


def test_rows_are_matched_by_name_not_position(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    columns = ("x_m", "t_s")  # a different order than TelemetryRow's
    with TelemetryWriter(path, columns) as writer:
        writer.record(row(5))
        writer.record({"t_s": 1.0, "x_m": 2.0, "unused": 3.0})
        writer.record([7.0, 8.0])  # a plain sequence: columns order
    telemetry = read_telemetry(path)
    assert telemetry.column("t_s").tolist() == [0.01, 1.0, 8.0]
    assert telemetry.column("x_m").tolist() == [0.05, 2.0, 7.0]
    with (
        TelemetryWriter(tmp_path / "b.csv", ("t_s", "x_m")) as writer,
        pytest.raises(TelemetryError, match="the row has no column 'x_m'"),
    ):
        writer.record({"t_s": 1.0})


def test_a_named_row_without_a_requested_column_is_an_error(tmp_path: Path) -> None:
    from typing import NamedTuple

    class Short(NamedTuple):
        t_s: float

    with (
        TelemetryWriter(tmp_path / "a.mcap", ("t_s", "x_m")) as writer,
        pytest.raises(TelemetryError, match="Short has no column 'x_m'"),
    ):
        writer.record(Short(0.0))


def test_a_non_number_in_an_mcap_row_is_reported_with_its_column(tmp_path: Path) -> None:
    writer = TelemetryWriter(tmp_path / "a.mcap", ("t_s", "x_m"), poll_interval_s=0.01)
    writer.record([0.0, 1.0])
    writer.record([0.0, "far"])  # type: ignore[list-item]  # the bug under test
    stats = writer.close()
    assert stats.error is not None and "column 'x_m' value 'far' is not a number" in stats.error


def test_an_unwritable_mcap_path_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(TelemetryError, match="cannot open") as info:
        TelemetryWriter(tmp_path / "missing" / "run.mcap")
    assert "\n" not in str(info.value)
