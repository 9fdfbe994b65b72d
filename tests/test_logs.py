"""Structured logging: one line per event, key=value or JSON, journald priority prefixes."""

from __future__ import annotations

import io
import json
import logging
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from firmware_py.runtime.logs import (
    LogConfigError,
    configure_logging,
    format_value,
    log_event,
    parse_level,
    stream_is_journal,
    syslog_priority,
)


@pytest.fixture
def root() -> Iterator[logging.Logger]:
    """The root logger, restored afterwards (pytest's own capture handlers stay)."""
    logger = logging.getLogger()
    handlers, level = list(logger.handlers), logger.level
    yield logger
    for handler in list(logger.handlers):
        if handler not in handlers:
            logger.removeHandler(handler)
    logger.setLevel(level)


def output(stream: io.StringIO) -> list[str]:
    return stream.getvalue().splitlines()


def test_text_line_level_message_and_fields(root: logging.Logger) -> None:
    stream = io.StringIO()
    configure_logging("INFO", stream=stream, env={})
    log = logging.getLogger("ssmp.test")
    log_event(log, "info", "realtime applied", name="mlockall", ok=True, priority=80, period=0.002)
    log.warning("plain %s message", "stdlib")
    assert output(stream) == [
        "INFO realtime applied name=mlockall ok=true priority=80 period=0.002",
        "WARNING plain stdlib message",
    ]


def test_values_that_need_it_are_quoted(root: logging.Logger) -> None:
    stream = io.StringIO()
    configure_logging("DEBUG", stream=stream, env={})
    log_event(
        logging.getLogger("ssmp.test"),
        logging.INFO,
        "fault",
        detail="encoder 2 silent",
        path='a"b',
        eq="x=y",
        empty="",
        none=None,
        nan=float("nan"),
    )
    assert output(stream) == [
        'INFO fault detail="encoder 2 silent" path="a\\"b" eq="x=y" empty="" none=null nan=nan'
    ]


def test_fields_may_be_named_like_the_arguments(root: logging.Logger) -> None:
    stream = io.StringIO()
    configure_logging("INFO", stream=stream, env={})
    log_event(logging.getLogger("ssmp"), "info", "tick", level=3, event="x", logger="y")
    assert output(stream) == ["INFO tick level=3 event=x logger=y"]


def test_a_traceback_stays_on_one_line(root: logging.Logger) -> None:
    stream = io.StringIO()
    configure_logging("INFO", stream=stream, env={})
    try:
        raise RuntimeError("bus off\nsecond line")
    except RuntimeError:
        logging.getLogger("ssmp").exception("loop stopped")
    [line] = output(stream)
    assert line.startswith('ERROR loop stopped exc="Traceback (most recent call last):\\n')
    assert "RuntimeError: bus off\\nsecond line" in line


def test_journal_prefixes_carry_the_syslog_priority(root: logging.Logger) -> None:
    stream = io.StringIO()
    configure_logging("DEBUG", stream=stream, env={"JOURNAL_STREAM": "8:12345"})
    log = logging.getLogger("ssmp.test")
    for level in (logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR, logging.CRITICAL):
        log_event(log, level, "event", n=level)
    assert output(stream) == [
        "<7>DEBUG event n=10",
        "<6>INFO event n=20",
        "<4>WARNING event n=30",
        "<3>ERROR event n=40",
        "<2>CRITICAL event n=50",
    ]


def test_no_prefix_without_journal_stream(root: logging.Logger) -> None:
    stream = io.StringIO()
    configure_logging("INFO", stream=stream, env={"JOURNAL_STREAM": ""})
    logging.getLogger("ssmp").error("x")
    assert output(stream) == ["ERROR x"]


def test_journal_stream_must_name_the_stream_when_it_has_a_descriptor(tmp_path: Path) -> None:
    with (tmp_path / "stderr.log").open("w") as stream:
        info = os.fstat(stream.fileno())
        assert stream_is_journal(stream, {"JOURNAL_STREAM": f"{info.st_dev}:{info.st_ino}"})
        assert not stream_is_journal(stream, {"JOURNAL_STREAM": f"{info.st_dev}:{info.st_ino + 1}"})
    assert stream_is_journal(io.StringIO(), {"JOURNAL_STREAM": "1:2"})
    assert not stream_is_journal(io.StringIO(), {})
    with pytest.raises(LogConfigError, match="JOURNAL_STREAM='journal': expected DEVICE:INODE"):
        stream_is_journal(io.StringIO(), {"JOURNAL_STREAM": "journal"})


def test_journal_can_be_forced(root: logging.Logger) -> None:
    stream = io.StringIO()
    configure_logging("INFO", stream=stream, env={}, journal=True)
    logging.getLogger("ssmp").warning("w")
    assert output(stream) == ["<4>WARNING w"]


def test_json_lines(root: logging.Logger) -> None:
    stream = io.StringIO()
    configure_logging("INFO", stream=stream, json=True, env={"JOURNAL_STREAM": "1:2"})
    log_event(
        logging.getLogger("ssmp.loop"),
        "warning",
        "deadline missed",
        lateness_s=np.float64(0.0031),
        misses=np.int64(2),
        level="shadowed",
        bad=float("inf"),
        cpus=(0, 1),
    )
    [line] = output(stream)
    assert line.startswith("<4>{")
    record = json.loads(line[3:], parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert record["level"] == "WARNING"
    assert record["logger"] == "ssmp.loop"
    assert record["message"] == "deadline missed"
    assert isinstance(record["ts"], float)
    assert record["lateness_s"] == 0.0031 and record["misses"] == 2
    assert record["field.level"] == "shadowed"
    assert record["bad"] == "inf"
    assert record["cpus"] == [0, 1]


def test_level_filters_and_disabled_events_are_skipped(root: logging.Logger) -> None:
    stream = io.StringIO()
    configure_logging("warning", stream=stream, env={})
    log = logging.getLogger("ssmp")
    log_event(log, "info", "hidden")
    log_event(log, "error", "shown")
    assert output(stream) == ["ERROR shown"]


def test_configuring_again_replaces_the_handler(root: logging.Logger) -> None:
    first, second = io.StringIO(), io.StringIO()
    configure_logging("INFO", stream=first, env={})
    configure_logging("INFO", stream=second, env={})
    logging.getLogger("ssmp").info("once")
    assert output(first) == []
    assert output(second) == ["INFO once"]


def test_default_stream_is_stderr_at_call_time(
    root: logging.Logger, capsys: pytest.CaptureFixture[str]
) -> None:
    configure_logging("INFO", env={})
    logging.getLogger("ssmp").info("to stderr")
    assert "INFO to stderr" in capsys.readouterr().err


@pytest.mark.parametrize("bad", ["verbose", "", True, -1, 2.5])
def test_bad_levels_are_refused(bad: object) -> None:
    with pytest.raises(LogConfigError, match="log level"):
        parse_level(bad)  # type: ignore[arg-type]


def test_levels_and_priorities() -> None:
    assert parse_level("debug") == logging.DEBUG
    assert parse_level(15) == 15
    assert [syslog_priority(n) for n in (5, 10, 15, 20, 25, 30, 40, 50, 60)] == [
        7,
        7,
        7,
        6,
        6,
        4,
        3,
        2,
        2,
    ]


def test_format_value() -> None:
    assert format_value(3) == "3"
    assert format_value(0.1) == "0.1"
    assert format_value(False) == "false"
    assert format_value("can0") == "can0"
    assert format_value("tab\there") == '"tab\\there"'
    assert format_value([1, 2]) == '"[1, 2]"'
    assert format_value(np.float32(0.5)) == "0.5"
