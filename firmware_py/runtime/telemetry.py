"""Per-tick telemetry, written to a CSV or MCAP file by a background thread, off the loop's path.

The format follows the path: ``.mcap`` writes MCAP (JSON-schema channels, see
:mod:`firmware_py.runtime.telemetry_mcap`), anything else the CSV format below. Rows are matched
to columns by name: pass a :class:`TelemetryRow` (or a mapping) to :meth:`TelemetryWriter.record`;
a plain sequence is taken in ``columns`` order.

:meth:`TelemetryWriter.record` is O(1) and never blocks: it appends the tick's values to a bounded
``collections.deque``; when the writer thread falls behind and the queue is full, the tick is
dropped and counted.  The thread wakes every ``poll_interval_s``, formats the queued rows in small
chunks (sleeping ``yield_s`` between chunks so the loop thread can take the GIL) and flushes.

File format ``ssmp telemetry v1`` (see docs/deploy.md): comment lines starting with ``#`` (the
format line, ``key: value`` metadata, one ``# column NAME [UNIT]: meaning`` line per column), then
a CSV header row with the column names, then one row per recorded tick.  Every value is written
as the shortest round-trip repr of a float (``nan``/``inf`` as such), so
``pandas.read_csv(path, comment="#")`` and :func:`read_telemetry` load it exactly.

A write error (disk full, a value that is not a number) stops the writing, is logged once and
reported in :meth:`TelemetryWriter.stats` and by :meth:`TelemetryWriter.close`; the loop is never
interrupted by it.  Ticks recorded after that are counted as dropped.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import threading
import time
from collections import deque, namedtuple
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol, TextIO

import numpy as np

from firmware_py.safety.supervisor import State
from ssmp_config.schema import Settings, TelemetrySection, to_document

log = logging.getLogger(__name__)

FORMAT_LINE = "# ssmp telemetry v1"
DEFAULT_QUEUE_SIZE = 4096  # rows: 8 s at 500 Hz before the first drop
MCAP_CHUNK_DIVISOR = 4  # an MCAP writer formats chunk_rows / 4 rows between yields
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_META_KEY = re.compile(r"[a-z][a-z0-9_]*\Z")


class TelemetryError(ValueError):
    """Bad telemetry set-up or file (the message names the column, key, path or value)."""


@dataclass(frozen=True, slots=True)
class ColumnSpec:
    unit: str
    meaning: str


# The columns the control loop records, in order; units SI, frames as stated.
LOOP_COLUMNS: dict[str, ColumnSpec] = {
    "t_s": ColumnSpec("s", "loop clock at the start of the tick"),
    "state": ColumnSpec(
        "code", "supervisor state (" + ", ".join(f"{s.value} {s.name}" for s in State) + ")"
    ),
    "x_m": ColumnSpec("m", "estimated x of the platform reference point, world frame"),
    "y_m": ColumnSpec("m", "estimated y, world frame"),
    "phi_rad": ColumnSpec("rad", "estimated heading, world frame"),
    "xd_m": ColumnSpec("m", "desired x, world frame"),
    "yd_m": ColumnSpec("m", "desired y, world frame"),
    "phid_rad": ColumnSpec("rad", "desired heading, world frame"),
    "ex_m": ColumnSpec("m", "pose error along the body x axis (forward)"),
    "ey_m": ColumnSpec("m", "pose error along the body y axis (left)"),
    "ephi_rad": ColumnSpec("rad", "heading error, wrapped to (-pi, pi]"),
    "tau1_nm": ColumnSpec("N*m", "torque command, wheel 1 (front left)"),
    "tau4_nm": ColumnSpec("N*m", "torque command, wheel 4 (front right)"),
    "saturated": ColumnSpec("flag", "1 if a torque command was clipped to the limit"),
    "eta1": ColumnSpec("rad/s", "auxiliary velocity eta1 = v / r (body frame)"),
    "eta2": ColumnSpec("rad/s", "auxiliary velocity eta2 = omega / r"),
    "eta3": ColumnSpec("rad/s", "auxiliary velocity eta3, lateral slip / r (body frame)"),
    "eta_err_max": ColumnSpec("rad/s", "max |eta - eta_r| over the components"),
    "slip_estimate_m_s": ColumnSpec("m/s", "lateral slip estimate r * eta3_r, body frame"),
    "lateness_s": ColumnSpec("s", "tick start after its deadline"),
    "compute_s": ColumnSpec("s", "time from tick start to commands sent"),
    "frames_in": ColumnSpec("count", "CAN frames received in this tick"),
    "frames_out": ColumnSpec("count", "CAN frames sent in this tick"),
    "rejected": ColumnSpec("count", "frames rejected by E2E checks in this tick"),
}
LOOP_COLUMN_NAMES: tuple[str, ...] = tuple(LOOP_COLUMNS)

# Further columns the writer knows (units, meanings); a loop that fills them asks for them with
# ``columns=FULL_COLUMN_NAMES``.
EXTRA_COLUMNS: dict[str, ColumnSpec] = {
    "fault_reason": ColumnSpec("code", "supervisor fault reason (ControllerHeartbeat table)"),
    "vd_m_s": ColumnSpec("m/s", "desired forward speed v_d (body frame)"),
    "omegad_rad_s": ColumnSpec("rad/s", "desired yaw rate omega_d"),
    "omega1_rad_s": ColumnSpec("rad/s", "estimated angular velocity, wheel 1 (front left)"),
    "omega2_rad_s": ColumnSpec("rad/s", "estimated angular velocity, wheel 2 (rear left)"),
    "omega3_rad_s": ColumnSpec("rad/s", "estimated angular velocity, wheel 3 (rear right)"),
    "omega4_rad_s": ColumnSpec("rad/s", "estimated angular velocity, wheel 4 (front right)"),
    "command_state": ColumnSpec("code", "command reference: 0 holding, 1 following, 2 stopping"),
    "command_clipped": ColumnSpec("flag", "1 if the latest motion command was clipped"),
    "path_speed_ratio": ColumnSpec("ratio", "governor's path-speed ratio s-dot (1: on the clock)"),
}
KNOWN_COLUMNS: dict[str, ColumnSpec] = {**LOOP_COLUMNS, **EXTRA_COLUMNS}
_NAN = float("nan")


TelemetryRow = namedtuple("TelemetryRow", KNOWN_COLUMNS, defaults=(_NAN,) * len(EXTRA_COLUMNS))
TelemetryRow.__doc__ = """One tick, every known column by name, in :data:`KNOWN_COLUMNS` order (SI
units as stated there). Build it with keywords; the extra columns default to NaN (not measured)."""

FULL_COLUMN_NAMES: tuple[str, ...] = TelemetryRow._fields


def config_digest(cfg: Settings | Mapping[str, Any]) -> str:
    """SHA-256 (hex) of a resolved config (the typed settings or their document), canonical
    JSON: equal configs give equal digests, and settings the digest of their document."""
    document = to_document(cfg) if isinstance(cfg, Settings) else cfg
    text = json.dumps(document, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def rotate(path: Path, keep: int) -> None:
    """Shift ``path`` to ``path.1``, ``path.1`` to ``path.2``, ...; at most ``keep`` old runs."""
    if keep < 1 or not path.exists():
        return
    try:
        oldest = path.with_name(f"{path.name}.{keep}")
        if oldest.exists():
            oldest.unlink()
        for index in range(keep - 1, 0, -1):
            older = path.with_name(f"{path.name}.{index}")
            if older.exists():
                os.replace(older, path.with_name(f"{path.name}.{index + 1}"))
        os.replace(path, path.with_name(f"{path.name}.1"))
    except OSError as exc:
        raise TelemetryError(f"telemetry path {path}: cannot rotate: {exc.strerror}") from None


def _open_text(path: Path) -> TextIO:
    return path.open("w", encoding="utf-8", newline="")


def _check_columns(columns: Sequence[str], units: Mapping[str, str]) -> tuple[str, ...]:
    names = tuple(columns)
    if not names:
        raise TelemetryError("telemetry columns: at least one column is needed")
    for name in names:
        if not isinstance(name, str) or not _NAME.match(name):
            raise TelemetryError(f"telemetry column {name!r}: must be an identifier")
        if names.count(name) > 1:
            raise TelemetryError(f"telemetry column {name!r}: appears twice")
        if name not in units:
            raise TelemetryError(
                f"telemetry column {name!r}: no unit known; pass units={{{name!r}: ...}}"
            )
    return names


def _header(
    columns: Sequence[str],
    specs: Mapping[str, ColumnSpec],
    decimation: int,
    started: datetime,
    metadata: Mapping[str, Any],
) -> str:
    lines = [
        FORMAT_LINE,
        f"# started_utc: {started.astimezone(UTC).strftime('%Y-%m-%dT%H:%M:%S.%fZ')}",
        f"# decimation: {decimation}",
    ]
    for key, value in metadata.items():
        text = str(value)
        if not isinstance(key, str) or not _META_KEY.match(key) or key == "column":
            raise TelemetryError(
                f"telemetry metadata key {key!r}: must be lower-case letters, digits, '_'"
            )
        if "\n" in text or "\r" in text:
            raise TelemetryError(f"telemetry metadata {key}: the value must be one line")
        lines.append(f"# {key}: {text}")
    for name in columns:
        spec = specs[name]
        meaning = f": {spec.meaning}" if spec.meaning else ""
        lines.append(f"# column {name} [{spec.unit}]{meaning}")
    lines.append(",".join(columns))
    return "\n".join(lines) + "\n"


class _Sink(Protocol):
    """Where the writer thread puts rows: the CSV text file or the MCAP file (``McapSink``)."""

    def write_rows(self, rows: Sequence[tuple[Any, ...]]) -> None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


class _CsvSink:
    """Rows as CSV lines (shortest round-trip repr of each float) on a text stream."""

    def __init__(self, stream: TextIO, width: int) -> None:
        self.stream = stream
        self._row_format = ",".join(["%r"] * width) + "\n"

    def write_rows(self, rows: Sequence[tuple[Any, ...]]) -> None:
        row_format = self._row_format
        self.stream.write("".join([row_format % tuple(map(float, row)) for row in rows]))

    def flush(self) -> None:
        self.stream.flush()

    def close(self) -> None:
        self.stream.close()


def _first_non_number(
    columns: Sequence[str], rows: Sequence[tuple[Any, ...]], first_row: int
) -> str | None:
    """``row N: column 'NAME' value V is not a number`` for the first such value, else None."""
    for number, row in enumerate(rows, first_row):
        for name, value in zip(columns, row, strict=True):
            try:
                float(value)
            except (TypeError, ValueError):
                return f"row {number}: column {name!r} value {value!r} is not a number"
    return None


@dataclass(frozen=True, slots=True)
class TelemetryStats:
    """Counts since the writer was opened; ``error`` is the first write failure, if any."""

    ticks: int
    rows_queued: int
    rows_written: int
    dropped: int
    error: str | None


class TelemetryWriter:
    """Writes ``columns`` per recorded tick to ``path`` from a background thread.

    ``decimation`` N keeps ticks 0, N, 2N, ...; ``queue_size`` bounds the rows waiting for the
    thread; ``metadata`` adds ``# key: value`` header lines (e.g. ``config_sha256``); ``units``
    gives units for columns outside :data:`LOOP_COLUMNS` (or overrides them); ``keep_previous``
    old files are kept as ``path.1`` ... (0: overwrite).  ``opener`` opens the text sink.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        columns: Sequence[str] = LOOP_COLUMN_NAMES,
        *,
        decimation: int = 1,
        queue_size: int = DEFAULT_QUEUE_SIZE,
        metadata: Mapping[str, Any] | None = None,
        units: Mapping[str, str] | None = None,
        keep_previous: int = 5,
        opener: Callable[[Path], TextIO] = _open_text,
        poll_interval_s: float = 0.05,
        chunk_rows: int = 16,
        yield_s: float = 0.0001,
    ) -> None:
        for name, value in (
            ("decimation", decimation),
            ("queue_size", queue_size),
            ("chunk_rows", chunk_rows),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise TelemetryError(f"telemetry {name}: must be an integer >= 1, got {value!r}")
        if not poll_interval_s > 0:
            raise TelemetryError(f"telemetry poll_interval_s: must be > 0, got {poll_interval_s!r}")
        if not yield_s >= 0:
            raise TelemetryError(f"telemetry yield_s: must be >= 0, got {yield_s!r}")
        specs = dict(KNOWN_COLUMNS)
        for name, unit in (units or {}).items():
            known = specs.get(name)
            specs[name] = ColumnSpec(unit, known.meaning if known else "")
        self.columns = _check_columns(columns, specs)
        self.path = Path(path)
        self.decimation = decimation
        self._width = len(self.columns)
        self._capacity = queue_size
        self._poll_interval_s = poll_interval_s
        self._chunk_rows = chunk_rows
        self._yield_s = yield_s
        self._picks: dict[type, tuple[int, ...]] = {}
        started = datetime.now(UTC)
        header = _header(self.columns, specs, decimation, started, metadata or {})
        self.format = "mcap" if self.path.suffix.lower() == ".mcap" else "csv"

        rotate(self.path, keep_previous)
        self._sink: _Sink = self._open_sink(opener, header, specs, started, metadata or {})
        if self.format == "mcap":  # ~60 us per MCAP row against ~10 for CSV: shorter GIL holds
            self._chunk_rows = max(1, chunk_rows // MCAP_CHUNK_DIVISOR)

        self._queue: deque[tuple[Any, ...]] = deque()
        self._ticks = 0
        self._skip = 1
        self._rows_queued = 0
        self._rows_written = 0
        self._dropped_queue_full = 0  # written by the loop thread only
        self._lost_on_failure = 0  # written by the writer thread only
        self._error: str | None = None
        self._closed = False
        self._stats: TelemetryStats | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ssmp-telemetry", daemon=True)
        self._thread.start()

    def _open_sink(
        self,
        opener: Callable[[Path], TextIO],
        header: str,
        specs: Mapping[str, ColumnSpec],
        started: datetime,
        metadata: Mapping[str, Any],
    ) -> _Sink:
        try:
            if self.format == "mcap":
                from firmware_py.runtime.telemetry_mcap import McapSink

                fields = {"decimation": str(self.decimation)}
                fields["started_utc"] = started.strftime("%Y-%m-%dT%H:%M:%S.%fZ")
                fields.update({str(k): str(v) for k, v in metadata.items()})
                sink = McapSink(self.path, self.columns, specs, started=started, header=fields)
                sink.flush()
                return sink
            stream = opener(self.path)
        except OSError as exc:
            raise TelemetryError(
                f"telemetry path {self.path}: cannot open: {exc.strerror or exc}"
            ) from None
        try:
            stream.write(header)
            stream.flush()
        except OSError as exc:
            stream.close()
            raise TelemetryError(
                f"telemetry path {self.path}: cannot write: {exc.strerror or exc}"
            ) from None
        return _CsvSink(stream, len(self.columns))

    # -- the loop's side ---------------------------------------------------------------------
    def record(self, tick_values: TelemetryRow | Mapping[str, float] | Sequence[float]) -> None:
        """Queue one tick; O(1), never blocks.

        ``tick_values`` is matched to ``columns`` by name when it is a :class:`TelemetryRow`
        (any NamedTuple) or a mapping; a plain sequence is taken in ``columns`` order. Raises
        :class:`TelemetryError` naming a missing column, for a wrong number of values, or after
        :meth:`close`.
        """
        if self._closed:
            raise TelemetryError(f"telemetry {self.path}: record() after close()")
        self._ticks += 1
        self._skip -= 1
        if self._skip > 0:
            return
        self._skip = self.decimation
        row = self._by_name(tick_values)
        if self._error is not None or len(self._queue) >= self._capacity:
            self._dropped_queue_full += 1
            return
        self._queue.append(row)
        self._rows_queued += 1

    def _by_name(
        self, tick_values: TelemetryRow | Mapping[str, float] | Sequence[float]
    ) -> tuple[Any, ...]:
        row_type = type(tick_values)
        pick = self._picks.get(row_type)
        if pick is not None:  # a NamedTuple type seen before: its column positions are known
            return tuple([tick_values[i] for i in pick])  # type: ignore[index]
        fields = getattr(row_type, "_fields", None)
        if isinstance(fields, tuple):
            missing = [name for name in self.columns if name not in fields]
            if missing:
                raise TelemetryError(
                    f"telemetry {self.path}: {row_type.__name__} has no column {missing[0]!r}"
                )
            self._picks[row_type] = tuple(fields.index(name) for name in self.columns)
            return self._by_name(tick_values)
        if isinstance(tick_values, Mapping):
            try:
                return tuple([tick_values[name] for name in self.columns])
            except KeyError as exc:
                raise TelemetryError(
                    f"telemetry {self.path}: the row has no column {exc.args[0]!r}"
                ) from None
        if len(tick_values) != self._width:
            raise TelemetryError(
                f"telemetry {self.path}: got {len(tick_values)} values for {self._width} columns"
            )
        return tuple(tick_values)

    @property
    def dropped(self) -> int:
        """Recorded ticks (after decimation) that were not written: queue full or writer failed."""
        return self._dropped_queue_full + self._lost_on_failure

    def stats(self) -> TelemetryStats:
        return TelemetryStats(
            self._ticks, self._rows_queued, self._rows_written, self.dropped, self._error
        )

    # -- the writer thread ---------------------------------------------------------------------
    def _run(self) -> None:
        _leave_realtime_policy()
        while True:
            stopping = self._stop.wait(self._poll_interval_s)
            self._drain()
            if stopping:
                return

    def _drain(self) -> None:
        queue = self._queue
        wrote = False
        while queue and self._error is None:
            rows = []
            for _ in range(self._chunk_rows):
                try:
                    rows.append(queue.popleft())
                except IndexError:
                    break
            try:
                self._sink.write_rows(rows)
            except Exception as exc:  # the thread must not die silently: report and stop
                bad = _first_non_number(self.columns, rows, self._rows_written + 1)
                self._fail(bad or str(exc), len(rows))
                return
            self._rows_written += len(rows)
            wrote = True
            if self._yield_s:
                time.sleep(self._yield_s)
        if wrote:
            try:
                self._sink.flush()
            except Exception as exc:
                self._fail(str(exc), 0)

    def _fail(self, why: str, lost_rows: int) -> None:
        self._error = f"telemetry {self.path}: write failed: {why}"
        lost = lost_rows + len(self._queue)
        self._queue.clear()
        self._lost_on_failure += lost
        log.error("%s; further ticks are dropped", self._error)

    # -- shutdown --------------------------------------------------------------------------------
    def close(self, timeout_s: float = 5.0) -> TelemetryStats:
        """Write what is queued, stop the thread and close the file; idempotent.

        Call it once the loop has stopped recording (from any thread).

        Returns the final counts; a failure (also a thread that did not finish within
        ``timeout_s``) is in ``error`` rather than raised, so shutdown always completes.
        """
        if self._stats is not None:
            return self._stats
        self._closed = True
        self._stop.set()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            if self._error is None:
                self._error = f"telemetry {self.path}: writer did not finish within {timeout_s:g} s"
            log.error("%s", self._error)
        else:
            try:
                self._sink.close()
            except Exception as exc:  # OSError, or the MCAP library failing to finish
                if self._error is None:
                    why = getattr(exc, "strerror", None) or exc
                    self._error = f"telemetry {self.path}: close failed: {why}"
                log.error("%s", self._error)
        self._stats = self.stats()
        return self._stats

    def __enter__(self) -> TelemetryWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def open_telemetry(
    section: TelemetrySection,
    columns: Sequence[str] = LOOP_COLUMN_NAMES,
    *,
    metadata: Mapping[str, Any] | None = None,
) -> TelemetryWriter | None:
    """A writer for the typed ``runtime.telemetry`` section, or None when ``path`` is null."""
    if section.path is None:
        return None
    return TelemetryWriter(section.path, columns, decimation=section.decimation, metadata=metadata)


def _leave_realtime_policy() -> None:
    """Threads inherit the loop's SCHED_FIFO: the writer returns itself to SCHED_OTHER."""
    try:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError as exc:
        log.warning("telemetry writer could not leave the real-time policy: %s", exc)


# -- reading it back ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Telemetry:
    """A telemetry file: metadata lines, column names and units, data (rows × columns)."""

    metadata: dict[str, str]
    columns: tuple[str, ...]
    units: dict[str, str]
    data: np.ndarray
    truncated: bool = False  # the last row was cut off (process killed mid-write) and skipped

    def column(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise TelemetryError(f"telemetry has no column {name!r}") from None


_COLUMN_LINE = re.compile(r"# column (\S+) \[([^\]]*)\](?:: .*)?\Z")


def read_telemetry(path: str | os.PathLike[str]) -> Telemetry:
    """Load a ``ssmp telemetry v1`` file; raises :class:`TelemetryError` naming path and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TelemetryError(f"telemetry {path}: cannot read: {exc.strerror}") from None
    lines = text.splitlines()
    if not lines or lines[0] != FORMAT_LINE:
        raise TelemetryError(f"telemetry {path}: line 1: expected {FORMAT_LINE!r}")
    metadata: dict[str, str] = {}
    units: dict[str, str] = {}
    index = 1
    while index < len(lines) and lines[index].startswith("#"):
        line = lines[index]
        column = _COLUMN_LINE.match(line)
        if column:
            units[column.group(1)] = column.group(2)
        elif ": " in line:
            key, value = line[2:].split(": ", 1)
            metadata[key] = value
        else:
            raise TelemetryError(f"telemetry {path}: line {index + 1}: unreadable header {line!r}")
        index += 1
    if index >= len(lines):
        raise TelemetryError(f"telemetry {path}: no column-name row after the header")
    columns = tuple(lines[index].split(","))
    rows = lines[index + 1 :]
    truncated = bool(rows) and not text.endswith("\n")
    if truncated:
        rows = rows[:-1]
    try:
        data = np.loadtxt(rows, delimiter=",", ndmin=2, dtype=float) if rows else None
    except ValueError as exc:
        raise TelemetryError(f"telemetry {path}: bad data row: {exc}") from None
    if data is None:
        data = np.empty((0, len(columns)))
    if data.shape[1] != len(columns):
        raise TelemetryError(
            f"telemetry {path}: {data.shape[1]} values per row for {len(columns)} columns"
        )
    return Telemetry(metadata, columns, units, data, truncated)
