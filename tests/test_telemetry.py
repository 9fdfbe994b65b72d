"""Telemetry: round trip of the file, decimation, counted drops, failures, rotation, close."""

from __future__ import annotations

import csv
import logging
import math
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.config import ConfigError, load_config
from firmware_py.runtime.telemetry import (
    FORMAT_LINE,
    LOOP_COLUMN_NAMES,
    LOOP_COLUMNS,
    TelemetryError,
    TelemetryWriter,
    config_digest,
    open_telemetry,
    read_telemetry,
    rotate,
)
from ssmp_config.schema import TelemetrySection

COLUMNS = ("t_s", "x_m", "tau1_nm", "frames_in")
SPEC_COLUMNS = [  # the brief's list, in order
    "t_s",
    "state",
    "x_m",
    "y_m",
    "phi_rad",
    "xd_m",
    "yd_m",
    "phid_rad",
    "ex_m",
    "ey_m",
    "ephi_rad",
    "tau1_nm",
    "tau4_nm",
    "saturated",
    "eta1",
    "eta2",
    "eta3",
    "eta_err_max",
    "slip_estimate_m_s",
    "lateness_s",
    "compute_s",
    "frames_in",
    "frames_out",
    "rejected",
]


class GatedSink:
    """A text sink whose writes wait for ``gate`` once ``blocking`` is set (a stalled disk)."""

    def __init__(self) -> None:
        self.parts: list[str] = []
        self.blocking = False
        self.gate = threading.Event()
        self.entered = threading.Event()
        self.closed = False

    def write(self, text: str) -> int:
        if self.blocking:
            self.entered.set()
            self.gate.wait(10.0)
        self.parts.append(text)
        return len(text)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


class FailingSink(GatedSink):
    def write(self, text: str) -> int:
        if self.blocking:
            raise OSError(28, "No space left on device")
        return super().write(text)


def data_rows(text: str) -> list[list[str]]:
    """What pandas.read_csv(comment='#') sees: the non-comment lines as CSV."""
    return list(csv.reader(line for line in text.splitlines() if not line.startswith("#")))


@pytest.fixture
def path(tmp_path: Path) -> Path:
    return tmp_path / "telemetry.csv"


# -- round trip -----------------------------------------------------------------------------------

finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=25, deadline=None)
@given(rows=st.lists(st.lists(finite_or_not, min_size=4, max_size=4), min_size=0, max_size=40))
def test_values_round_trip_exactly(tmp_path_factory: pytest.TempPathFactory, rows) -> None:
    path = tmp_path_factory.mktemp("rt") / "t.csv"
    with TelemetryWriter(path, COLUMNS, keep_previous=0) as writer:
        for row in rows:
            writer.record(row)
    assert writer.stats().rows_written == len(rows)
    telemetry = read_telemetry(path)
    assert telemetry.columns == COLUMNS
    assert telemetry.data.shape == (len(rows), 4)
    expected = np.array(rows, dtype=float).reshape(len(rows), 4)
    np.testing.assert_array_equal(telemetry.data, expected)  # NaN == NaN here, bit-exact values


def test_file_layout_header_units_and_loop_columns(path: Path) -> None:
    digest = config_digest({"controller": {"rate_hz": 500.0}})
    values = [float(i) + 0.25 for i in range(len(LOOP_COLUMN_NAMES))]
    with TelemetryWriter(path, metadata={"config_sha256": digest, "vehicle": "ssmp-01"}) as writer:
        writer.record(values)
        writer.record(np.array(values) * 2)  # numpy arrays and numpy scalars are fine
    text = path.read_text(encoding="utf-8")
    assert text.splitlines()[0] == FORMAT_LINE
    assert f"# config_sha256: {digest}\n" in text
    assert "# column tau1_nm [N*m]: torque command, wheel 1 (front left)\n" in text
    assert "# column eta1 [rad/s]:" in text
    rows = data_rows(text)
    assert rows[0] == list(LOOP_COLUMN_NAMES) == SPEC_COLUMNS
    assert [float(v) for v in rows[1]] == values
    assert [float(v) for v in rows[2]] == [2 * v for v in values]

    telemetry = read_telemetry(path)
    assert telemetry.metadata["config_sha256"] == digest
    assert telemetry.metadata["vehicle"] == "ssmp-01"
    assert telemetry.metadata["decimation"] == "1"
    assert telemetry.metadata["started_utc"].endswith("Z")
    assert telemetry.units == {name: spec.unit for name, spec in LOOP_COLUMNS.items()}
    np.testing.assert_array_equal(telemetry.column("x_m"), [2.25, 4.5])
    with pytest.raises(TelemetryError, match="no column 'speed'"):
        telemetry.column("speed")


def test_numpy_loads_the_file_with_comments_skipped(path: Path) -> None:
    with TelemetryWriter(path, COLUMNS) as writer:
        for i in range(5):
            writer.record([i * 0.002, 1.5 * i, -2.0, 7])
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    data = np.loadtxt(lines[1:], delimiter=",")
    np.testing.assert_array_equal(data[:, 1], [0.0, 1.5, 3.0, 4.5, 6.0])


# -- decimation, drops, close -----------------------------------------------------------------


def test_decimation_keeps_every_nth_tick_from_the_first(path: Path) -> None:
    with TelemetryWriter(path, ("t_s",), decimation=3) as writer:
        for tick in range(10):
            writer.record([float(tick)])
    stats = writer.close()
    assert (stats.ticks, stats.rows_queued, stats.rows_written, stats.dropped) == (10, 4, 4, 0)
    telemetry = read_telemetry(path)
    assert telemetry.metadata["decimation"] == "3"
    np.testing.assert_array_equal(telemetry.column("t_s"), [0.0, 3.0, 6.0, 9.0])


def test_a_stalled_writer_drops_and_counts_instead_of_blocking(path: Path) -> None:
    sink = GatedSink()
    writer = TelemetryWriter(
        path, ("t_s",), queue_size=8, opener=lambda _p: sink, poll_interval_s=0.01
    )
    sink.blocking = True
    writer.record([0.0])
    assert sink.entered.wait(5.0), "the writer thread never picked up the row"
    # The thread is stuck in write(); the queue is empty and holds 8 more rows.
    for tick in range(1, 14):
        writer.record([float(tick)])
    assert writer.dropped == 5
    sink.blocking = False
    sink.gate.set()
    stats = writer.close()
    assert (stats.ticks, stats.rows_queued, stats.rows_written, stats.dropped) == (14, 9, 9, 5)
    assert stats.error is None
    rows = data_rows("".join(sink.parts))
    assert [float(r[0]) for r in rows[1:]] == [float(t) for t in range(9)]
    assert sink.closed


def test_close_is_idempotent_and_record_after_close_is_an_error(path: Path) -> None:
    writer = TelemetryWriter(path, COLUMNS)
    writer.record([0.0, 1.0, 2.0, 3.0])
    first = writer.close()
    assert writer.close() is first
    assert first.rows_written == 1
    with writer:
        pass  # __exit__ closes again: still fine
    with pytest.raises(TelemetryError, match="record\\(\\) after close\\(\\)"):
        writer.record([0.0, 1.0, 2.0, 3.0])


def test_close_reports_a_writer_that_does_not_finish(path: Path) -> None:
    sink = GatedSink()
    writer = TelemetryWriter(path, ("t_s",), opener=lambda _p: sink, poll_interval_s=0.01)
    sink.blocking = True
    writer.record([1.0])
    assert sink.entered.wait(5.0)
    stats = writer.close(timeout_s=0.05)
    assert stats.error is not None and "did not finish within 0.05 s" in stats.error
    sink.gate.set()


# -- failures -----------------------------------------------------------------------------------


def test_a_write_error_stops_writing_is_logged_and_counts_later_ticks(
    path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    sink = FailingSink()
    writer = TelemetryWriter(path, ("t_s",), opener=lambda _p: sink, poll_interval_s=0.01)
    sink.blocking = True
    with caplog.at_level(logging.ERROR, logger="firmware_py.runtime.telemetry"):
        writer.record([1.0])
        writer.record([2.0])
        stats = writer.close()
    assert stats.error is not None and "No space left on device" in stats.error
    assert stats.rows_written == 0 and stats.dropped == 2
    assert sum("write failed" in r.getMessage() for r in caplog.records) == 1


def test_a_value_that_is_not_a_number_is_reported_with_its_column(path: Path) -> None:
    writer = TelemetryWriter(path, COLUMNS, poll_interval_s=0.01)
    writer.record([0.0, 1.0, 2.0, 3.0])
    writer.record([0.0, None, 2.0, 3.0])  # type: ignore[list-item]  # the bug under test
    stats = writer.close()
    assert stats.error is not None
    assert "column 'x_m' value None is not a number" in stats.error
    assert stats.rows_written + stats.dropped == 2


def test_wrong_number_of_values_is_an_error(path: Path) -> None:
    with (
        TelemetryWriter(path, COLUMNS) as writer,
        pytest.raises(TelemetryError, match="got 3 values for 4 columns"),
    ):
        writer.record([1.0, 2.0, 3.0])


@pytest.mark.parametrize(
    ("columns", "message"),
    [
        ((), "at least one column"),
        (("t_s", "t_s"), "'t_s': appears twice"),
        (("t_s", "speed"), "'speed': no unit known"),
        (("t s",), "'t s': must be an identifier"),
    ],
)
def test_bad_columns_are_refused(path: Path, columns: tuple[str, ...], message: str) -> None:
    with pytest.raises(TelemetryError, match=message):
        TelemetryWriter(path, columns)


def test_units_for_extra_columns(path: Path) -> None:
    with TelemetryWriter(path, ("t_s", "speed"), units={"speed": "m/s"}) as writer:
        writer.record([0.0, 1.0])
    assert read_telemetry(path).units == {"t_s": "s", "speed": "m/s"}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"decimation": 0}, "decimation: must be an integer >= 1, got 0"),
        ({"queue_size": 0}, "queue_size: must be an integer >= 1"),
        ({"metadata": {"Bad Key": 1}}, "metadata key 'Bad Key'"),
        ({"metadata": {"note": "two\nlines"}}, "metadata note: the value must be one line"),
    ],
)
def test_bad_settings_are_refused(path: Path, kwargs: dict, message: str) -> None:
    with pytest.raises(TelemetryError, match=message):
        TelemetryWriter(path, COLUMNS, **kwargs)


def test_an_unwritable_path_is_a_clear_error(tmp_path: Path) -> None:
    missing = tmp_path / "no-such-dir" / "t.csv"
    with pytest.raises(TelemetryError, match=f"telemetry path {missing}: cannot open"):
        TelemetryWriter(missing, COLUMNS)


# -- files: rotation, reading back --------------------------------------------------------------


def test_previous_runs_are_kept_up_to_the_limit(path: Path) -> None:
    for run in range(4):
        with TelemetryWriter(path, ("t_s",), keep_previous=2) as writer:
            writer.record([float(run)])
    assert read_telemetry(path).column("t_s").tolist() == [3.0]
    assert read_telemetry(f"{path}.1").column("t_s").tolist() == [2.0]
    assert read_telemetry(f"{path}.2").column("t_s").tolist() == [1.0]
    assert not Path(f"{path}.3").exists()


def test_rotate_without_keep_overwrites(path: Path) -> None:
    path.write_text("old")
    rotate(path, 0)
    assert path.read_text() == "old"
    with TelemetryWriter(path, ("t_s",), keep_previous=0):
        pass
    assert not Path(f"{path}.1").exists()


def test_a_row_cut_off_by_a_crash_is_skipped(path: Path) -> None:
    with TelemetryWriter(path, COLUMNS) as writer:
        writer.record([0.0, 1.0, 2.0, 3.0])
        writer.record([1.0, 1.0, 2.0, 3.0])
    with path.open("a") as f:
        f.write("2.0,1.0,2")
    telemetry = read_telemetry(path)
    assert telemetry.truncated
    assert telemetry.data.shape == (2, 4)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("t_s\n1.0\n", "line 1: expected '# ssmp telemetry v1'"),
        (f"{FORMAT_LINE}\n# what\n", "line 2: unreadable header"),
        (f"{FORMAT_LINE}\n# decimation: 1\n", "no column-name row"),
        (f"{FORMAT_LINE}\nt_s,x_m\n1.0,2.0\n3.0,abc\n", "bad data row"),
        (f"{FORMAT_LINE}\nt_s,x_m\n1.0,2.0,3.0\n", "3 values per row for 2 columns"),
    ],
)
def test_reading_a_bad_file_names_the_problem(path: Path, text: str, message: str) -> None:
    path.write_text(text)
    with pytest.raises(TelemetryError, match=message):
        read_telemetry(path)


def test_empty_run_reads_as_zero_rows(path: Path) -> None:
    TelemetryWriter(path, COLUMNS).close()
    assert read_telemetry(path).data.shape == (0, 4)


# -- from config, digest, thread policy ---------------------------------------------------------


def test_open_telemetry_from_the_config_section(path: Path) -> None:
    assert open_telemetry(TelemetrySection(path=None, decimation=1)) is None
    writer = open_telemetry(TelemetrySection(path=str(path), decimation=5), COLUMNS)
    assert writer is not None and writer.decimation == 5
    writer.close()
    with pytest.raises(ConfigError, match=r"runtime\.telemetry\.rate: unknown key"):
        load_config(None, {"runtime": {"telemetry": {"path": str(path), "rate": 5}}})


def test_config_digest_is_stable_and_sensitive() -> None:
    a = {"controller": {"k1": 1.0, "kd": [20.0, 20.0]}, "bus": {"channel": "can0"}}
    b = {"bus": {"channel": "can0"}, "controller": {"kd": [20.0, 20.0], "k1": 1.0}}
    assert config_digest(a) == config_digest(b)
    assert len(config_digest(a)) == 64
    assert config_digest(a) != config_digest({**a, "bus": {"channel": "can1"}})


@pytest.fixture
def fifo_main_thread() -> Iterator[None]:
    before_policy = os.sched_getscheduler(0)
    before_param = os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        pytest.skip("SCHED_FIFO not permitted here")
    yield
    os.sched_setscheduler(0, before_policy, before_param)


def test_the_writer_thread_leaves_an_inherited_fifo_policy(
    path: Path, fifo_main_thread: None
) -> None:
    writer = TelemetryWriter(path, COLUMNS)
    try:
        native_id = writer._thread.native_id
        assert native_id is not None
        seen = None
        for _ in range(200):  # the thread lowers its policy as its first action
            seen = os.sched_getscheduler(native_id)
            if seen == os.SCHED_OTHER:
                break
            threading.Event().wait(0.005)
        assert seen == os.SCHED_OTHER
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
    finally:
        writer.close()


def test_close_closes_the_file_it_opened(path: Path) -> None:
    opened: list[TextIO] = []

    def opener(p: Path) -> TextIO:
        f = p.open("w", encoding="utf-8", newline="")
        opened.append(f)
        return f

    with TelemetryWriter(path, COLUMNS, opener=opener) as writer:
        writer.record([math.pi, 0.0, 0.0, 0.0])
    assert opened[0].closed
    assert read_telemetry(path).column("t_s")[0] == math.pi
