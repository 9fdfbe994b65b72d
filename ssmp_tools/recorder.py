"""Per-tick record of a simulated run: the firmware's outputs beside the plant's truth.

Columnar: each controlled tick is one row of float64 cells in preallocated chunks of
:data:`CHUNK_ROWS` rows, so a long run costs its 8 bytes per cell (128 B per tick at S = 1234)
and nothing per tick for Python objects (a list of tuples per quantity cost ~700 B per tick).
A row is packed straight into its chunk's bytes by one precompiled ``struct`` (native float64,
the layout numpy reads the chunk with): a third of the cost of assigning a tuple to a numpy
row. :meth:`RunRecorder.record` joins the chunks once, at the end, one field at a time.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_py.control.samson import Pose, tracking_errors
from firmware_py.control.tracking import ControlOutput
from firmware_py.trajectory import TrajectorySample
from ssmp_tools.metrics import WHEEL_SLIP_SPEED_FLOOR, RunRecord

_ndarray, _float64 = np.ndarray, np.dtype(np.float64)
CHUNK_ROWS = 8192  # rows per preallocated chunk (~1.0 MB at the 16 columns of S = 1234)


def _floats(values: Any) -> list[float]:
    """The elements of a vector (array, tuple or list) as Python floats: numpy's own
    ``tolist`` instead of one numpy scalar object per element (a 1-D float array, what the
    controllers give, straight away)."""
    if values.__class__ is _ndarray and values.ndim == 1 and values.dtype is _float64:
        return values.tolist()
    return np.asarray(values, dtype=np.float64).ravel().tolist()


def _width(extra_dim: int) -> int:
    """Columns of a row with ``extra_dim`` factitious inputs: 9 + k + (k + 2) + 5."""
    return 16 + 2 * extra_dim


class RunRecorder:
    """Collects one row per controlled tick; errors are the TRUE pose against the desired one.

    Row layout (all float64): time (s); true pose x, y (m, world), φ (rad); desired pose;
    torques τ1, τ4 (N·m); the factitious input (width m − 2, from the first row); the η error
    (width m); saturated (0/1); the estimated and the true lateral slip (m/s, body frame); the
    reference's path time s (s; the governor's re-timed clock); the largest slip ratio of the
    driven wheels 1 and 4 from the plant's truth (NaN without ``wheel_radius`` or that truth).
    The tracking errors (body frame) are computed from the two poses when the record is made.

    ``wheel_radius`` (m): needed for the driven wheels' slip ratio (contact speed = longitudinal
    slip + r·θ̇).
    """

    def __init__(self, wheel_radius: float | None = None, chunk_rows: int = CHUNK_ROWS) -> None:
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows: {chunk_rows!r} must be at least 1")
        self._wheel_radius = wheel_radius
        self._chunk_rows = chunk_rows
        self._chunks: list[np.ndarray] = []  # float64 views of the chunks' bytes
        self._chunk = bytearray()  # the newest chunk's bytes
        self._offset = 0  # bytes of it used: full, so the first add allocates
        self._count = 0
        self._extra_dim: int | None = None
        self._row_bytes = 0  # 8 B per cell, once the width is known (the first row)
        self._pack_into = struct.Struct("=0d").pack_into  # the row's packer, likewise

    def add(self, t: float, truth: Any, desired: TrajectorySample, out: ControlOutput) -> None:
        factitious = _floats(out.factitious)
        if self._extra_dim is None:
            self._extra_dim = len(factitious)
            self._row_bytes = 8 * _width(self._extra_dim)
            self._pack_into = struct.Struct(f"={_width(self._extra_dim)}d").pack_into
        elif len(factitious) != self._extra_dim:
            raise ValueError(
                f"factitious: {len(factitious)} values, the first row had {self._extra_dim}"
            )
        offset, chunk = self._offset, self._chunk
        if offset == len(chunk):
            chunk = self._chunk = bytearray(self._row_bytes * self._chunk_rows)
            self._chunks.append(
                np.frombuffer(chunk, dtype=np.float64).reshape(self._chunk_rows, -1)
            )
            offset = 0
        slip = out.lateral_slip_estimate
        self._pack_into(
            chunk,
            offset,
            t,
            truth.x,
            truth.y,
            truth.phi,
            desired.x,
            desired.y,
            desired.phi,
            *_floats(out.torque),
            *factitious,
            *_floats(out.eta_error),
            1.0 if out.saturated else 0.0,
            math.nan if slip is None else slip,
            truth.vy,
            desired.t,
            self._wheel_slip(truth) if self._wheel_radius is not None else math.nan,
        )
        self._offset = offset + self._row_bytes
        self._count += 1

    def _wheel_slip(self, truth: Any) -> float:
        """Largest |r·θ̇ − v_c| / max(|v_c|, 0.1 m/s) of the driven wheels 1 and 4 (plant truth;
        :func:`ssmp_tools.metrics.wheel_slip_ratio` on two floats); NaN if not known."""
        slip = getattr(truth, "longitudinal_slip", None)
        radius = self._wheel_radius
        if radius is None or slip is None:
            return math.nan
        rates, floor = truth.wheel_rate, WHEEL_SLIP_SPEED_FLOOR
        s1, s4 = slip[0], slip[3]
        c1, c4 = abs(s1 + radius * rates[0]), abs(s4 + radius * rates[3])  # |v_c|, m/s
        first = abs(s1) / (floor if floor > c1 else c1)  # max(|v_c|, floor), NaN included
        second = abs(s4) / (floor if floor > c4 else c4)
        worst = first if first > 0.0 else 0.0  # max(max(0.0, first), second), NaN included
        return second if second > worst else worst

    def __len__(self) -> int:
        return self._count

    def _columns(self, start: int, stop: int) -> np.ndarray:
        """Columns ``start:stop`` of every row, as one new array (one field at a time keeps the
        peak memory at the chunks plus one field)."""
        if not self._chunks:
            return np.empty((0, stop - start), dtype=np.float64)
        parts = [chunk[:, start:stop] for chunk in self._chunks[:-1]]
        rows = self._offset // self._row_bytes
        parts.append(self._chunks[-1][:rows, start:stop])
        return np.concatenate(parts)

    def record(self, faults: list[str], extra_dim: int) -> RunRecord:
        """The run as arrays; ``extra_dim`` (m − 2) sizes the empty record of a run without a
        controlled tick and must match the rows'."""
        if self._extra_dim is not None and self._extra_dim != extra_dim:
            raise ValueError(f"extra_dim: {extra_dim}, the rows have {self._extra_dim}")
        k = extra_dim
        eta = 9 + k  # first η-error column; the m = k + 2 η errors end at eta + k + 2
        tail = eta + k + 2
        pose = self._columns(1, 4)
        desired = self._columns(4, 7)
        errors = np.array(
            [
                tracking_errors(Pose(x, y, phi), _Desired(dx, dy, dphi))
                for (x, y, phi), (dx, dy, dphi) in zip(pose.tolist(), desired.tolist(), strict=True)
            ],
            dtype=np.float64,
        ).reshape(len(pose), 3)
        return RunRecord(
            time=self._columns(0, 1)[:, 0],
            pose=pose,
            desired=desired,
            errors=errors,
            torque=self._columns(7, 9),
            factitious=self._columns(9, eta),
            eta_error=self._columns(eta, tail),
            saturated=self._columns(tail, tail + 1)[:, 0] != 0.0,
            lateral_slip_estimate=self._columns(tail + 1, tail + 2)[:, 0],
            lateral_slip_true=self._columns(tail + 2, tail + 3)[:, 0],
            faults=list(faults),
            path_time=self._columns(tail + 3, tail + 4)[:, 0],
            wheel_slip=self._columns(tail + 4, tail + 5)[:, 0],
        )


@dataclass(frozen=True, slots=True)
class _Desired:
    """The desired pose as :func:`tracking_errors` reads it (m, m, rad; world frame)."""

    x: float
    y: float
    phi: float
