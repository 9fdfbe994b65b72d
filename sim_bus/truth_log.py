"""The simulator's ground-truth log: one row per Sync, kept in memory, writable to CSV.

Columns (SI; world frame for the pose, body frame for velocities and forces; wheels 1..4 =
front-left, rear-left, rear-right, front-right)::

    time_s                      simulated time of the Sync (s)
    sync_counter                SyncCounter of that Sync (0..255)
    x_m, y_m, phi_rad           world pose of the reference point (phi unwrapped)
    vx_m_s, vy_m_s, omega_rad_s body twist (vy: lateral slip of the reference point)
    theta{i}_rad                wheel angles
    w{i}_rad_s                  wheel rates
    slip{i}_m_s                 longitudinal slip velocity: contact speed − r·w (m/s)
    slip_ratio{i}               −slip / max(|r·w|, |contact speed|, 0.05 m/s)
    lateral_velocity{i}_m_s     lateral velocity of the contact point
    lateral_force{i}_n          lateral ground force on the wheel (N)
    tau1_nm, tau4_nm            torques the drivers applied over the step ending at time_s
    driver_l_state, driver_r_state   0 disabled, 1 enabled, 2 fault (after the Sync)
    driver_l_faults, driver_r_faults bit mask, bit 0 = FaultCommandTimeout ... bit 6 =
                                FaultInternal (the DriverStatus order)

The CSV has one header line with these names and writes every number with 17 significant
digits, so a re-read reproduces the floats exactly.

Rows are kept in fixed chunks of :data:`CHUNK_ROWS`: recording a row never copies the earlier
ones (a doubling array stalled a real-time plant for 23 ms when it grew past 32 768 rows, long
enough to fault the firmware). With ``max_rows`` only (at least) the most recent rows are kept,
whole chunks being dropped from the front; :attr:`TruthLog.dropped_rows` counts them.

Streaming: after :meth:`TruthLog.stream_to` every row also goes to a CSV file, a chunk at a time
as it fills, and memory holds only a bounded tail (``tail_rows``, default
:data:`STREAM_TAIL_ROWS`), so a long run no longer grows by a row per Sync. :meth:`TruthLog.close`
(or ``write_csv`` of the same path) writes the last partial chunk. The file is byte-identical to
what ``write_csv`` writes for a log that kept every row.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Protocol, TextIO

import numpy as np
from numpy.typing import NDArray

SLIP_RATIO_FLOOR_M_S = 0.05
_WHEELS = (1, 2, 3, 4)
COLUMNS: tuple[str, ...] = (
    "time_s",
    "sync_counter",
    "x_m",
    "y_m",
    "phi_rad",
    "vx_m_s",
    "vy_m_s",
    "omega_rad_s",
    *(f"theta{i}_rad" for i in _WHEELS),
    *(f"w{i}_rad_s" for i in _WHEELS),
    *(f"slip{i}_m_s" for i in _WHEELS),
    *(f"slip_ratio{i}" for i in _WHEELS),
    *(f"lateral_velocity{i}_m_s" for i in _WHEELS),
    *(f"lateral_force{i}_n" for i in _WHEELS),
    "tau1_nm",
    "tau4_nm",
    "driver_l_state",
    "driver_r_state",
    "driver_l_faults",
    "driver_r_faults",
)
_INDEX = {name: index for index, name in enumerate(COLUMNS)}
CHUNK_ROWS = 1024  # 36 columns x 8 B: 295 kB per chunk
STREAM_TAIL_ROWS = 4096  # rows kept in memory while streaming (at least; ~1.2 MB)
_ROW = struct.Struct(f"={len(COLUMNS)}d")  # one row, packed straight into its chunk's buffer
_ROW_SIZE = _ROW.size
_pack_row = _ROW.pack_into
_CSV_HEADER = ",".join(COLUMNS)
_CSV_FORMAT = "%.17g"


class TruthSample(Protocol):
    """What the log reads from a plant's truth (``PlantTruth`` of either plant)."""

    x: float
    y: float
    phi: float
    vx: float
    vy: float
    omega: float
    wheel_angle: tuple[float, float, float, float]
    wheel_rate: tuple[float, float, float, float]
    longitudinal_slip: tuple[float, float, float, float]
    lateral_velocity: tuple[float, float, float, float]
    lateral_force: tuple[float, float, float, float]


def slip_ratio(slip_m_s: float, wheel_rate_rad_s: float, wheel_radius_m: float) -> float:
    """Longitudinal slip ratio (r·w − v)/max(|r·w|, |v|, 0.05 m/s), v the contact speed."""
    surface = wheel_radius_m * wheel_rate_rad_s
    contact = slip_m_s + surface
    return -slip_m_s / max(abs(surface), abs(contact), SLIP_RATIO_FLOOR_M_S)


class TruthLog:
    """Rows of :data:`COLUMNS`, one per Sync. ``wheel_radius_m`` (m) is used for slip ratios;
    ``max_rows`` (None: all) bounds how many recent rows are kept (see the module doc)."""

    columns = COLUMNS

    def __init__(self, wheel_radius_m: float, max_rows: int | None = None) -> None:
        if not (isinstance(wheel_radius_m, int | float) and math.isfinite(wheel_radius_m)):
            raise ValueError(f"wheel_radius_m: must be a finite number, got {wheel_radius_m!r}")
        if wheel_radius_m <= 0:
            raise ValueError(f"wheel_radius_m: must be > 0 m, got {wheel_radius_m!r}")
        self.wheel_radius_m = float(wheel_radius_m)
        self._chunks: list[NDArray[np.float64]] = []
        self._count = 0  # rows held
        self._fill = CHUNK_ROWS  # rows used in the last chunk
        self._chunk: NDArray[np.float64] = np.empty((0, len(COLUMNS)))  # the last chunk
        self.dropped_rows = 0
        self.max_rows: int | None = None
        self.limit(max_rows)
        self._stream: TextIO | None = None
        self._stream_path: Path | None = None
        self._unwritten = 0  # most recent held rows not yet streamed

    @property
    def streaming_path(self) -> Path | None:
        """The CSV rows stream to (None when not streaming, or after :meth:`close`)."""
        return self._stream_path if self._stream is not None else None

    def stream_to(self, path: str | Path, tail_rows: int = STREAM_TAIL_ROWS) -> Path:
        """Stream every row, held ones first, to the CSV ``path`` (parents created) from now on,
        keeping at least the ``tail_rows`` most recent rows in memory; returns the path.

        ``OSError`` if the file cannot be opened; ``ValueError`` if already streaming or
        ``tail_rows`` is not a positive integer.
        """
        if self._stream is not None:
            raise ValueError(f"truth log already streams to {self._stream_path}")
        self.limit(tail_rows)
        target = Path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        self._stream = target.open("w", encoding="utf-8", newline="\n")
        self._stream_path = target
        self._stream.write(_CSV_HEADER + "\n")
        self._unwritten = self._count
        self.flush()
        return target

    def flush(self) -> None:
        """Write the rows not yet streamed and flush the file (no-op when not streaming)."""
        if self._stream is None:
            return
        if self._unwritten:
            np.savetxt(
                self._stream, self._rows()[-self._unwritten :], delimiter=",", fmt=_CSV_FORMAT
            )
            self._unwritten = 0
        self._stream.flush()

    def close(self) -> None:
        """Finish streaming: write what is left and close the file (idempotent)."""
        if self._stream is None:
            return
        try:
            self.flush()
        finally:
            self._stream.close()
            self._stream = None

    def limit(self, max_rows: int | None) -> None:
        """Keep at least the ``max_rows`` most recent rows from now on (None: keep every row)."""
        if max_rows is not None and (
            isinstance(max_rows, bool) or not isinstance(max_rows, int) or max_rows < 1
        ):
            raise ValueError(f"max_rows: must be a positive integer or None, got {max_rows!r}")
        self.max_rows = max_rows

    def __len__(self) -> int:
        return self._count

    def _rows(self) -> NDArray[np.float64]:
        """Every held row, oldest first (a new array)."""
        if not self._chunks:
            return np.empty((0, len(COLUMNS)))
        return np.concatenate(self._chunks)[: self._count]

    def record(
        self,
        time_s: float,
        sync_counter: int,
        truth: TruthSample,
        torques_nm: tuple[float, float],
        driver_states: tuple[int, int],
        driver_faults: tuple[int, int],
    ) -> None:
        """Append the row of one Sync."""
        fill = self._fill
        if fill == CHUNK_ROWS:
            fill = self._start_chunk()
        radius = self.wheel_radius_m
        s1, s2, s3, s4 = truth.longitudinal_slip
        w1, w2, w3, w4 = truth.wheel_rate
        # slip_ratio() of each wheel, written out: the same operations, and max(|v|, |s+v|,
        # floor) as the comparisons max() makes (a later value wins only if greater)
        v1, v2, v3, v4 = radius * w1, radius * w2, radius * w3, radius * w4
        floor = SLIP_RATIO_FLOOR_M_S
        d1, e1 = abs(v1), abs(s1 + v1)
        if e1 > d1:
            d1 = e1
        if floor > d1:
            d1 = floor
        d2, e2 = abs(v2), abs(s2 + v2)
        if e2 > d2:
            d2 = e2
        if floor > d2:
            d2 = floor
        d3, e3 = abs(v3), abs(s3 + v3)
        if e3 > d3:
            d3 = e3
        if floor > d3:
            d3 = floor
        d4, e4 = abs(v4), abs(s4 + v4)
        if e4 > d4:
            d4 = e4
        if floor > d4:
            d4 = floor
        _pack_row(
            self._chunk,
            fill * _ROW_SIZE,
            time_s,
            sync_counter,
            truth.x,
            truth.y,
            truth.phi,
            truth.vx,
            truth.vy,
            truth.omega,
            *truth.wheel_angle,
            w1,
            w2,
            w3,
            w4,
            s1,
            s2,
            s3,
            s4,
            -s1 / d1,
            -s2 / d2,
            -s3 / d3,
            -s4 / d4,
            *truth.lateral_velocity,
            *truth.lateral_force,
            *torques_nm,
            *driver_states,
            *driver_faults,
        )
        self._fill = fill + 1
        self._count += 1
        if self._stream is not None:
            self._unwritten += 1
            if fill + 1 == CHUNK_ROWS:  # a full chunk goes out before it can be dropped
                self._write_last_chunk()

    def _start_chunk(self) -> int:
        """Open a new last chunk (dropping whole old ones beyond ``max_rows``); returns 0, its
        fill."""
        self._chunk = np.empty((CHUNK_ROWS, len(COLUMNS)))
        self._chunks.append(self._chunk)
        self._fill = 0
        if self.max_rows is not None:
            while self._count - CHUNK_ROWS >= self.max_rows:
                self._chunks.pop(0)
                self._count -= CHUNK_ROWS
                self.dropped_rows += CHUNK_ROWS
        return 0

    def _write_last_chunk(self) -> None:
        """Stream the unwritten rows, all in the last (full) chunk; no concatenation."""
        assert self._stream is not None
        np.savetxt(
            self._stream, self._chunks[-1][-self._unwritten :], delimiter=",", fmt=_CSV_FORMAT
        )
        self._unwritten = 0

    def as_array(self) -> NDArray[np.float64]:
        """All held rows, shape (len, len(COLUMNS)), a copy."""
        return self._rows()

    def column(self, name: str) -> NDArray[np.float64]:
        """One column by name (see :data:`COLUMNS`), a copy."""
        index = _INDEX.get(name)
        if index is None:
            raise KeyError(f"truth log has no column {name!r} (columns: {', '.join(COLUMNS)})")
        if not self._chunks:
            return np.empty(0)
        return np.concatenate([chunk[:, index] for chunk in self._chunks])[: self._count]

    def write_csv(self, path: str | Path) -> Path:
        """Write the header and every held row to ``path`` (parents created); returns the path.

        If the log streams to ``path`` this finishes the stream instead (:meth:`close`), so the
        file holds every row, also those no longer in memory.
        """
        target = Path(path)
        stream_path = self.streaming_path
        if stream_path is not None and target.resolve() == stream_path.resolve():
            self.close()
            return target
        target.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(
            target,
            self._rows(),
            delimiter=",",
            header=_CSV_HEADER,
            comments="",
            fmt=_CSV_FORMAT,
        )
        return target
