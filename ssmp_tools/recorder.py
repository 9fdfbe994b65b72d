"""Per-tick record of a simulated run: the firmware's outputs beside the plant's truth.

Columnar: each controlled tick is one row of float64 cells in preallocated chunks of
:data:`CHUNK_ROWS` rows, so a long run costs its 8 bytes per cell and nothing per tick for Python
objects (a list of tuples per quantity cost ~700 B per tick). :meth:`RunRecorder.record` joins
the chunks once, at the end.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware_py.control.samson import Pose, tracking_errors
from firmware_py.control.tracking import ControlOutput
from firmware_py.trajectory import TrajectorySample
from ssmp_tools.metrics import RunRecord

CHUNK_ROWS = 8192  # rows per preallocated chunk (~1.4 MB at the 21 columns of S = 1234)


def _width(extra_dim: int) -> int:
    """Columns of a row with ``extra_dim`` factitious inputs: 12 + k + (k + 2) + 3."""
    return 17 + 2 * extra_dim


class RunRecorder:
    """Collects one row per controlled tick; errors are the TRUE pose against the desired one.

    Row layout (all float64): time (s); true pose x, y (m, world), φ (rad); desired pose; the
    tracking errors (body frame, m, m, rad); torques τ1, τ4 (N·m); the factitious input (width
    m − 2, from the first row); the η error (width m); saturated (0/1); the estimated and the true
    lateral slip (m/s, body frame).
    """

    def __init__(self, chunk_rows: int = CHUNK_ROWS) -> None:
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows: {chunk_rows!r} must be at least 1")
        self._chunk_rows = chunk_rows
        self._chunks: list[np.ndarray] = []
        self._row = chunk_rows  # index into the newest chunk: full, so the first add allocates
        self._count = 0
        self._extra_dim: int | None = None

    def add(self, t: float, truth: Any, desired: TrajectorySample, out: ControlOutput) -> None:
        factitious = out.factitious
        if self._extra_dim is None:
            self._extra_dim = len(factitious)
        elif len(factitious) != self._extra_dim:
            raise ValueError(
                f"factitious: {len(factitious)} values, the first row had {self._extra_dim}"
            )
        if self._row == self._chunk_rows:
            width = _width(self._extra_dim)
            self._chunks.append(np.empty((self._chunk_rows, width), dtype=np.float64))
            self._row = 0
        x, y, phi = truth.x, truth.y, truth.phi
        slip = out.lateral_slip_estimate
        self._chunks[-1][self._row] = (
            t,
            x,
            y,
            phi,
            desired.x,
            desired.y,
            desired.phi,
            *tracking_errors(Pose(x, y, phi), desired),
            *out.torque,
            *factitious,
            *out.eta_error,
            1.0 if out.saturated else 0.0,
            math.nan if slip is None else slip,
            truth.vy,
        )
        self._row += 1
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def _table(self, width: int) -> np.ndarray:
        if not self._chunks:
            return np.empty((0, width), dtype=np.float64)
        full = self._chunks[:-1]
        return np.concatenate([*full, self._chunks[-1][: self._row]])

    def record(self, faults: list[str], extra_dim: int) -> RunRecord:
        """The run as arrays; ``extra_dim`` (m − 2) sizes the empty record of a run without a
        controlled tick and must match the rows'."""
        if self._extra_dim is not None and self._extra_dim != extra_dim:
            raise ValueError(f"extra_dim: {extra_dim}, the rows have {self._extra_dim}")
        k = extra_dim
        table = self._table(_width(k))
        eta = 12 + k  # first η-error column; the m = k + 2 η errors end at eta + k + 2
        tail = eta + k + 2
        return RunRecord(
            time=table[:, 0].copy(),
            pose=table[:, 1:4].copy(),
            desired=table[:, 4:7].copy(),
            errors=table[:, 7:10].copy(),
            torque=table[:, 10:12].copy(),
            factitious=table[:, 12:eta].copy(),
            eta_error=table[:, eta:tail].copy(),
            saturated=table[:, tail] != 0.0,
            lateral_slip_estimate=table[:, tail + 1].copy(),
            lateral_slip_true=table[:, tail + 2].copy(),
            faults=list(faults),
        )
