"""Time-stamped waypoints joined by a natural cubic spline per axis (C2 in position).

CSV format (see ``docs/trajectories.md``): a header naming the columns ``t``, ``x``, ``y`` in any
order and optionally ``phi``; one row per waypoint with ``t`` in s (seconds from the start of the
run, >= 0, strictly increasing), ``x``, ``y`` in m (world frame) and ``phi`` in rad. Blank lines
and lines whose first field starts with ``#`` are skipped. At least 3 rows.

The heading is the direction of the spline velocity; ``v``, ``omega``, ``v_dot`` and
``omega_dot`` come from the spline's first three derivatives (the third is piecewise constant
for a cubic, so ``omega_dot`` jumps at the waypoints while ``omega`` stays continuous). The spline
speed is checked exactly (at every critical point of |p'|) to stay above ``min_speed`` so that the
heading is always defined. An optional ``phi`` column is not used for the reference; it is
checked against the spline heading at each waypoint (within ``phi_tolerance``), which catches
files recorded while reversing.

Outside the time span: before the first time the first pose is held, after the last time the
last pose is held (heading: the spline's at that end), both with zero velocity and acceleration.
"""

from __future__ import annotations

import bisect
import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from firmware_py.trajectory.base import (
    TrajectoryError,
    TrajectorySample,
    check_sample_time,
    real_parameter,
    sample_from_derivatives,
    wrap_angle,
)

REQUIRED_COLUMNS: tuple[str, ...] = ("t", "x", "y")
OPTIONAL_COLUMNS: tuple[str, ...] = ("phi",)
MIN_ROWS = 3
DEFAULT_MIN_SPEED = 1e-3  # m/s
DEFAULT_PHI_TOLERANCE = math.pi / 6.0  # rad
#: Largest |t| (s) and |x|, |y| (m) a waypoint may have: far beyond any real path, well inside
#: what the spline's linear solve handles (1e300 overflows it).
MAX_WAYPOINT_MAGNITUDE = 1e7


def natural_cubic_coefficients(times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Natural cubic spline through ``(times[i], values[i, :])`` (zero second derivative at ends).

    ``times`` has shape (n,), strictly increasing, n >= 3; ``values`` shape (n, k) (k axes).
    Returns coefficients of shape (n-1, 4, k): on segment i with τ = t − times[i],
    ``s(τ) = c[i,0] + c[i,1]·τ + c[i,2]·τ² + c[i,3]·τ³``.
    The tridiagonal system for the knot second derivatives is solved by the Thomas algorithm
    (diagonally dominant, so no pivoting is needed).
    """
    h = np.diff(times)
    slopes = np.diff(values, axis=0) / h[:, None]
    n = times.shape[0]
    second = np.zeros_like(values, dtype=float)
    interior = n - 2
    diag = 2.0 * (h[:-1] + h[1:])
    rhs = 6.0 * (slopes[1:] - slopes[:-1])
    # Forward sweep: row j couples M_j (lower h[j]), M_{j+1} (diag), M_{j+2} (upper h[j+1]).
    c_prime = np.zeros(interior)
    d_prime = np.zeros((interior, values.shape[1]))
    c_prime[0] = h[1] / diag[0]
    d_prime[0] = rhs[0] / diag[0]
    for j in range(1, interior):
        denominator = diag[j] - h[j] * c_prime[j - 1]
        c_prime[j] = h[j + 1] / denominator
        d_prime[j] = (rhs[j] - h[j] * d_prime[j - 1]) / denominator
    solution = np.zeros_like(d_prime)
    solution[-1] = d_prime[-1]
    for j in range(interior - 2, -1, -1):
        solution[j] = d_prime[j] - c_prime[j] * solution[j + 1]
    second[1:-1] = solution
    coeffs = np.empty((n - 1, 4, values.shape[1]))
    coeffs[:, 0] = values[:-1]
    coeffs[:, 1] = slopes - h[:, None] * (2.0 * second[:-1] + second[1:]) / 6.0
    coeffs[:, 2] = second[:-1] / 2.0
    coeffs[:, 3] = (second[1:] - second[:-1]) / (6.0 * h[:, None])
    return coeffs


@dataclass(frozen=True, slots=True)
class WaypointTrajectory:
    """Natural-cubic-spline trajectory through time-stamped world-frame waypoints.

    ``times`` (s, >= 0, strictly increasing), ``xs``, ``ys`` (m, world frame), at least 3 each.
    ``min_speed`` (m/s) is the lowest spline speed accepted inside the time span.
    ``source_lines`` (file line of each row) only makes error messages name file lines.
    """

    times: tuple[float, ...]
    xs: tuple[float, ...]
    ys: tuple[float, ...]
    name: str = "waypoints"
    min_speed: float = DEFAULT_MIN_SPEED
    source_lines: tuple[int, ...] | None = field(default=None, compare=False)

    _coeffs: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        owner = type(self).__name__
        min_speed = real_parameter(owner, "min_speed", self.min_speed, unit="m/s", positive=True)
        object.__setattr__(self, "min_speed", min_speed)
        self._check_rows()
        times = np.asarray(self.times, dtype=float)
        values = np.column_stack([np.asarray(self.xs, float), np.asarray(self.ys, float)])
        object.__setattr__(self, "_coeffs", natural_cubic_coefficients(times, values))
        self._check_speed()

    def _where(self, row: int) -> str:
        """``line N`` when built from a file, else ``row i`` (0-based)."""
        if self.source_lines is not None:
            return f"line {self.source_lines[row]}"
        return f"row {row}"

    def _at(self, row: int) -> str:
        """``FILE:N`` (the file line) when built from a file, else ``NAME: row i``."""
        if self.source_lines is not None and self.name.startswith("file:"):
            return f"{self.name.removeprefix('file:')}:{self.source_lines[row]}"
        return f"{self.name}: {self._where(row)}"

    def _check_rows(self) -> None:
        lengths = {len(self.times), len(self.xs), len(self.ys)}
        if len(lengths) != 1:
            raise TrajectoryError(
                f"{self.name}: times, xs, ys must have equal lengths, got "
                f"{len(self.times)}, {len(self.xs)}, {len(self.ys)}"
            )
        count = len(self.times)
        if count < MIN_ROWS:
            raise TrajectoryError(
                f"{self.name}: {count} waypoint rows, at least {MIN_ROWS} are needed"
            )
        if self.source_lines is not None and len(self.source_lines) != count:
            raise TrajectoryError(
                f"{self.name}: source_lines has {len(self.source_lines)} entries for {count} rows"
            )
        for column, values in (("t", self.times), ("x", self.xs), ("y", self.ys)):
            for row, value in enumerate(values):
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise TrajectoryError(
                        f"{self._at(row)}: column '{column}': {value!r} is not a number"
                    )
                if not math.isfinite(value):
                    raise TrajectoryError(
                        f"{self._at(row)}: column '{column}': value {value!r} is not finite"
                    )
                if abs(value) > MAX_WAYPOINT_MAGNITUDE:
                    raise TrajectoryError(
                        f"{self._at(row)}: column '{column}': value {value!r} is beyond "
                        f"±{MAX_WAYPOINT_MAGNITUDE:g} (s or m)"
                    )
        if self.times[0] < 0.0:
            raise TrajectoryError(
                f"{self._at(0)}: column 't': time {self.times[0]!r} s is "
                "negative; times are seconds from the start of the run"
            )
        for row in range(1, count):
            if not self.times[row] > self.times[row - 1]:
                raise TrajectoryError(
                    f"{self._at(row)}: column 't': time {self.times[row]!r} s "
                    f"is not after the previous time {self.times[row - 1]!r} s "
                    f"({self._where(row - 1)}); times must strictly increase"
                )

    def _check_speed(self) -> None:
        """Raise unless the spline speed stays >= min_speed on every segment (exact minimum)."""
        for segment in range(self._coeffs.shape[0]):
            duration = self.times[segment + 1] - self.times[segment]
            b, c, d = self._coeffs[segment, 1], self._coeffs[segment, 2], self._coeffs[segment, 3]
            # d/dτ |p'|² / 2 = p'·p'' : a cubic in τ whose real roots are the critical points.
            critical = np.roots(
                [
                    18.0 * float(d @ d),
                    18.0 * float(c @ d),
                    6.0 * float(b @ d) + 4.0 * float(c @ c),
                    2.0 * float(b @ c),
                ]
            )
            candidates = np.concatenate(
                [[0.0, duration], np.clip(np.real(critical), 0.0, duration)]
            )
            velocity = (
                b[None, :]
                + 2.0 * c[None, :] * candidates[:, None]
                + 3.0 * d[None, :] * candidates[:, None] ** 2
            )
            speeds = np.hypot(velocity[:, 0], velocity[:, 1])
            slowest = int(np.argmin(speeds))
            if speeds[slowest] < self.min_speed:
                when = self.times[segment] + float(candidates[slowest])
                raise TrajectoryError(
                    f"{self._at(segment)}: spline speed falls to {speeds[slowest]:.3g} m/s "
                    f"(< min_speed {self.min_speed:g}) at t = {when:.6g} s between "
                    f"{self._where(segment)} and {self._where(segment + 1)}; the heading is "
                    "undefined there: move or re-time the waypoints so the path keeps moving"
                )

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        *,
        min_speed: float = DEFAULT_MIN_SPEED,
        phi_tolerance: float = DEFAULT_PHI_TOLERANCE,
    ) -> WaypointTrajectory:
        """Load a waypoint CSV (format in the module docstring); ``name`` is ``file:<path>``.

        ``phi_tolerance`` (rad) bounds the disagreement between an optional ``phi`` column and
        the spline heading at each waypoint. Every error names the file, line and column.
        """
        tolerance = real_parameter(
            cls.__name__, "phi_tolerance", phi_tolerance, unit="rad", positive=True
        )
        table = _read_table(Path(path))
        trajectory = cls(
            times=table.columns["t"],
            xs=table.columns["x"],
            ys=table.columns["y"],
            name=f"file:{path}",
            min_speed=min_speed,
            source_lines=table.lines,
        )
        if "phi" in table.columns:
            trajectory._check_headings(table.columns["phi"], tolerance)
        return trajectory

    def _check_headings(self, headings: tuple[float, ...], tolerance: float) -> None:
        for row, (t, phi) in enumerate(zip(self.times, headings, strict=True)):
            spline_phi = self.sample(t).phi
            error = abs(wrap_angle(phi - spline_phi))
            if error > tolerance:
                raise TrajectoryError(
                    f"{self._at(row)}: column 'phi': {phi!r} rad differs from "
                    f"the spline heading {spline_phi:.4g} rad by {error:.3g} rad "
                    f"(> tolerance {tolerance:.3g}); a path driven in reverse cannot be tracked "
                    "with a forward heading"
                )

    @property
    def duration_s(self) -> float | None:
        """The last waypoint time (s); the last pose is held after it."""
        return self.times[-1]

    def admissible(self) -> bool:
        """True: C2 path whose speed was checked to stay above min_speed."""
        return True

    def sample(self, t: float) -> TrajectorySample:
        """Desired state at ``t`` (s); outside the time span the end pose is held at rest."""
        t = check_sample_time(type(self).__name__, t)
        if t < self.times[0]:
            return self._hold(t, 0, 0.0)
        last = len(self.times) - 1
        if t > self.times[last]:
            return self._hold(t, last - 1, self.times[last] - self.times[last - 1])
        segment = min(bisect.bisect_right(self.times, t) - 1, last - 1)
        return self._spline_sample(t, segment, t - self.times[segment])

    def _derivatives(self, segment: int, tau: float) -> tuple[np.ndarray, ...]:
        a, b, c, d = self._coeffs[segment]
        position = a + tau * (b + tau * (c + tau * d))
        velocity = b + tau * (2.0 * c + 3.0 * tau * d)
        acceleration = 2.0 * c + 6.0 * tau * d
        jerk = 6.0 * d
        return position, velocity, acceleration, jerk

    def _spline_sample(self, t: float, segment: int, tau: float) -> TrajectorySample:
        position, velocity, acceleration, jerk = self._derivatives(segment, tau)
        return sample_from_derivatives(
            t,
            (float(position[0]), float(position[1])),
            (float(velocity[0]), float(velocity[1])),
            (float(acceleration[0]), float(acceleration[1])),
            (float(jerk[0]), float(jerk[1])),
        )

    def _hold(self, t: float, segment: int, tau: float) -> TrajectorySample:
        position, velocity, _, _ = self._derivatives(segment, tau)
        return TrajectorySample(
            t=t,
            x=float(position[0]),
            y=float(position[1]),
            phi=wrap_angle(math.atan2(float(velocity[1]), float(velocity[0]))),
            v=0.0,
            omega=0.0,
            v_dot=0.0,
            omega_dot=0.0,
        )


@dataclass(frozen=True, slots=True)
class _Table:
    """Parsed CSV: each column's values and the file line of every row."""

    columns: dict[str, tuple[float, ...]]
    lines: tuple[int, ...]


def _read_table(path: Path) -> _Table:
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            rows = _numbered_rows(handle)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise TrajectoryError(f"{path}: cannot read waypoint file: {exc}") from exc
    if not rows:
        raise TrajectoryError(f"{path}: file is empty; expected a header t,x,y[,phi]")
    header_line, header = rows[0]
    names = [cell.strip().lower() for cell in header]
    allowed = REQUIRED_COLUMNS + OPTIONAL_COLUMNS
    for name in names:
        if name not in allowed:
            raise TrajectoryError(
                f"{path}:{header_line}: unknown column {name!r} in header; "
                f"expected t,x,y and optionally phi"
            )
        if names.count(name) > 1:
            raise TrajectoryError(f"{path}:{header_line}: column {name!r} appears twice")
    for name in REQUIRED_COLUMNS:
        if name not in names:
            raise TrajectoryError(
                f"{path}:{header_line}: header is missing column {name!r} "
                f"(header: {','.join(names)})"
            )
    values: dict[str, list[float]] = {name: [] for name in names}
    lines: list[int] = []
    for line, row in rows[1:]:
        if len(row) != len(names):
            raise TrajectoryError(
                f"{path}:{line}: expected {len(names)} fields ({','.join(names)}), got {len(row)}"
            )
        for name, cell in zip(names, row, strict=True):
            values[name].append(_parse_number(path, line, name, cell))
        lines.append(line)
    if len(lines) < MIN_ROWS:
        raise TrajectoryError(f"{path}: {len(lines)} waypoint rows, at least {MIN_ROWS} are needed")
    return _Table({name: tuple(column) for name, column in values.items()}, tuple(lines))


def _numbered_rows(handle: TextIO) -> list[tuple[int, list[str]]]:
    """Non-blank, non-comment CSV rows with the file line each ends on."""
    reader = csv.reader(handle)
    rows: list[tuple[int, list[str]]] = []
    for row in reader:
        if not row or all(not cell.strip() for cell in row):
            continue
        if row[0].lstrip().startswith("#"):
            continue
        rows.append((reader.line_num, row))
    return rows


def _parse_number(path: Path, line: int, column: str, cell: str) -> float:
    text = cell.strip()
    try:
        value = float(text)
    except ValueError:
        raise TrajectoryError(
            f"{path}:{line}: column {column!r}: {text!r} is not a number"
        ) from None
    if not math.isfinite(value):
        raise TrajectoryError(f"{path}:{line}: column {column!r}: value {text} is not finite")
    return value
