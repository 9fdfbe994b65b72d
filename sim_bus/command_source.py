"""A timed motion-command source for the simulator (``ssmp sim --commands F.csv``).

A command file is a CSV with the header ``t,v,omega`` — time (s, from the start of the run,
strictly increasing, >= 0), forward speed (m/s, body frame, geometry_msgs/Twist ``linear.x``)
and yaw rate (rad/s, counter-clockwise positive, ``angular.z``) — one row per change; ``#``
lines and blank lines are ignored. The command of a row holds until the next row (zero-order
hold).

:class:`CommandSchedule` turns the rows into MotionCommand frames the way a teleop node sends
them: one frame every ``1/rate_hz`` seconds from the first row's time up to and including the
last row's time, then nothing — so the firmware's command timeout, not the file, ends the
motion. It is pure: the caller asks :meth:`CommandSchedule.due` with the simulation time (for
instance on every Sync) and encodes the signals it returns with the codec
(``codec.encode("MotionCommand", signals)``), which adds the CRC and the alive counter.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from hal.frames import default_catalog

FRAME = "MotionCommand"
MODE_VELOCITY = 1
DEFAULT_RATE_HZ = 50.0
HEADER = ("t", "v", "omega")


class CommandFileError(ValueError):
    """A bad command file or schedule parameter; one line naming the file, line and value."""


@dataclass(frozen=True)
class CommandRow:
    """From ``t`` (s) on, command forward speed ``v`` (m/s) and yaw rate ``omega`` (rad/s)."""

    t: float
    v: float
    omega: float


def _limits() -> Mapping[str, tuple[float, float]]:
    frame = next(f for f in default_catalog().frames if f.name == FRAME)
    return {
        "v": (frame.signal("LinearVelocity").minimum, frame.signal("LinearVelocity").maximum),
        "omega": (frame.signal("YawRate").minimum, frame.signal("YawRate").maximum),
    }


def check_rows(
    rows: Iterable[CommandRow], where: str = "commands", lines: Sequence[int] | None = None
) -> tuple[CommandRow, ...]:
    """Validate rows (finite, times >= 0 and strictly increasing, within the DBC's ranges).

    Errors name ``where`` and the row (``row N``, or ``line N`` of the file when ``lines`` gives
    each row's line number).
    """
    limits = _limits()
    checked: list[CommandRow] = []
    for index, row in enumerate(rows):
        number = f"line {lines[index]}" if lines is not None else f"row {index + 1}"
        for key in HEADER:
            value = getattr(row, key)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CommandFileError(f"{where}: {number}: {key} = {value!r} is no number")
            if not math.isfinite(value):
                raise CommandFileError(f"{where}: {number}: {key} = {value!r} is not finite")
        if row.t < 0.0:
            raise CommandFileError(f"{where}: {number}: t = {row.t!r} s is negative")
        if checked and row.t <= checked[-1].t:
            raise CommandFileError(
                f"{where}: {number}: t = {row.t!r} s is not after {checked[-1].t!r} s"
            )
        for key, (low, high) in limits.items():
            value = getattr(row, key)
            if not low <= value <= high:
                raise CommandFileError(
                    f"{where}: {number}: {key} = {value!r} is outside the {FRAME} range "
                    f"[{low}, {high}]"
                )
        checked.append(CommandRow(float(row.t), float(row.v), float(row.omega)))
    if not checked:
        raise CommandFileError(f"{where}: no command rows")
    return tuple(checked)


def read_command_csv(path: str | Path) -> tuple[CommandRow, ...]:
    """Read and validate a ``t,v,omega`` command file; :class:`CommandFileError` names the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CommandFileError(f"{path}: cannot read: {exc.strerror}") from None
    lines = [
        (number, line)
        for number, line in enumerate(text.splitlines(), 1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise CommandFileError(f"{path}: empty, expected the header t,v,omega")
    header_number, header = lines[0]
    names = tuple(cell.strip() for cell in next(csv.reader([header])))
    if names != HEADER:
        raise CommandFileError(f"{path}: line {header_number}: header must be t,v,omega")
    rows: list[CommandRow] = []
    row_lines: list[int] = []
    for number, line in lines[1:]:
        cells = [cell.strip() for cell in next(csv.reader([line]))]
        if len(cells) != 3:
            raise CommandFileError(f"{path}: line {number}: expected 3 values, got {len(cells)}")
        try:
            t, v, omega = (float(cell) for cell in cells)
        except ValueError:
            raise CommandFileError(
                f"{path}: line {number}: {line.strip()!r} has no number"
            ) from None
        rows.append(CommandRow(t, v, omega))
        row_lines.append(number)
    return check_rows(rows, str(path), row_lines)


class CommandSchedule:
    """When to send which MotionCommand: every ``1/rate_hz`` s from the first row to the last.

    ``due(t)`` (``t`` in s, non-decreasing) returns the signals of each frame whose send time
    has come since the previous call, oldest first.
    """

    def __init__(self, rows: Iterable[CommandRow], rate_hz: float = DEFAULT_RATE_HZ) -> None:
        self.rows = check_rows(rows)
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float) or not rate_hz > 0:
            raise CommandFileError(f"commands: rate_hz must be > 0, got {rate_hz!r}")
        self.period_s = 1.0 / float(rate_hz)
        self._count = math.floor((self.rows[-1].t - self.rows[0].t) / self.period_s + 1e-9) + 1
        self._next = 0  # index of the next send instant
        self._row = 0
        self._last_t = -math.inf

    @property
    def end_s(self) -> float:
        """Time of the last frame (s): the last row's time, or just before it on the grid."""
        return self.rows[0].t + (self._count - 1) * self.period_s

    @property
    def sent(self) -> int:
        return self._next

    @property
    def finished(self) -> bool:
        """True once the last frame was handed out: the command stream has stopped."""
        return self._next >= self._count

    def command_at(self, t: float) -> CommandRow | None:
        """The row in force at ``t`` (s); None before the first row."""
        if t < self.rows[0].t:
            return None
        while self._row + 1 < len(self.rows) and self.rows[self._row + 1].t <= t:
            self._row += 1
        return self.rows[self._row]

    def due(self, t: float) -> list[dict[str, float]]:
        """MotionCommand signals of the frames due by ``t`` (s), one per send instant."""
        if not math.isfinite(t) or t < self._last_t:
            raise CommandFileError(f"commands: time {t!r} s goes back from {self._last_t!r} s")
        self._last_t = t
        frames: list[dict[str, float]] = []
        while self._next < self._count:
            send_at = self.rows[0].t + self._next * self.period_s
            if send_at > t + 1e-12:
                break
            row = self.command_at(send_at) or self.rows[0]  # send_at >= the first row's time
            frames.append({"Mode": MODE_VELOCITY, "LinearVelocity": row.v, "YawRate": row.omega})
            self._next += 1
        return frames
