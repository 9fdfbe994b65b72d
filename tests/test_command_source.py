"""sim_bus.command_source: timed (t, v, omega) rows -> MotionCommand frames, then silence."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from hal.codec import Codec
from sim_bus.command_source import (
    CommandFileError,
    CommandRow,
    CommandSchedule,
    read_command_csv,
)

ROWS = (CommandRow(0.0, 0.5, 0.0), CommandRow(1.0, 0.5, 0.2), CommandRow(2.0, 0.0, 0.0))


def run(schedule: CommandSchedule, until: float, step: float = 0.002) -> list[tuple[float, dict]]:
    sent = []
    for k in range(round(until / step) + 1):
        t = k * step
        sent.extend((t, signals) for signals in schedule.due(t))
    return sent


def test_sends_at_the_rate_holding_each_row_and_stops_after_the_last() -> None:
    schedule = CommandSchedule(ROWS, rate_hz=50.0)
    sent = run(schedule, until=4.0)
    assert len(sent) == 101  # t = 0, 0.02, ..., 2.0
    times = [t for t, _ in sent]
    assert times[0] == 0.0 and times[-1] == pytest.approx(2.0)
    assert all(0.0198 < b - a < 0.0202 for a, b in itertools.pairwise(times))
    by_time = dict(sent)
    assert by_time[0.5] == {"Mode": 1, "LinearVelocity": 0.5, "YawRate": 0.0}
    assert by_time[times[60]]["YawRate"] == 0.2  # t = 1.2 s: the second row holds
    assert sent[-1][1]["LinearVelocity"] == 0.0
    assert schedule.finished and schedule.due(10.0) == []


def test_a_late_call_gets_every_missed_frame_in_order() -> None:
    schedule = CommandSchedule(ROWS, rate_hz=10.0)
    frames = schedule.due(1.05)
    assert len(frames) == 11 and frames[-1]["YawRate"] == 0.2 and frames[0]["YawRate"] == 0.0
    with pytest.raises(CommandFileError, match="goes back"):
        schedule.due(1.0)


def test_frames_encode_with_the_codec() -> None:
    codec = Codec.default()
    schedule = CommandSchedule(ROWS)
    messages = [codec.encode("MotionCommand", s) for s in schedule.due(0.1)]
    decoded = [Codec.default().decode(m) for m in messages]
    assert all(d is not None and d.name == "MotionCommand" for d in decoded)
    assert decoded[-1].signals["LinearVelocity"] == 0.5  # type: ignore[union-attr]
    assert [d.signals["AliveCounter"] for d in decoded] == list(range(len(decoded)))  # type: ignore[union-attr]


def test_reads_a_command_file(tmp_path: Path) -> None:
    path = tmp_path / "drive.csv"
    path.write_text("# drive, turn, stop\nt,v,omega\n0,0.5,0\n\n3.0, 0.5, 0.3\n6,0,0\n", "utf-8")
    assert read_command_csv(path) == (
        CommandRow(0.0, 0.5, 0.0),
        CommandRow(3.0, 0.5, 0.3),
        CommandRow(6.0, 0.0, 0.0),
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty"),
        ("time,v,omega\n0,0,0\n", "line 1: header must be t,v,omega"),
        ("t,v,omega\n", "no command rows"),
        ("t,v,omega\n0,0\n", "line 2: expected 3 values, got 2"),
        ("t,v,omega\n0,fast,0\n", "line 2: '0,fast,0' has no number"),
        ("t,v,omega\n0,0,0\n0,1,0\n", r"line 3: t = 0.0 s is not after 0.0 s"),
        ("t,v,omega\n-1,0,0\n", "line 2: t = -1.0 s is negative"),
        ("t,v,omega\n0,5.0,0\n", r"line 2: v = 5.0 is outside the MotionCommand range"),
        ("t,v,omega\n0,0,nan\n", "line 2: omega = nan is not finite"),
    ],
)
def test_bad_command_files_are_one_line_naming_the_line(
    tmp_path: Path, text: str, message: str
) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(CommandFileError, match=message) as info:
        read_command_csv(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_bad_rate_and_missing_file() -> None:
    with pytest.raises(CommandFileError, match="rate_hz must be > 0"):
        CommandSchedule(ROWS, rate_hz=0)
    with pytest.raises(CommandFileError, match="cannot read"):
        read_command_csv("/nonexistent/commands.csv")
