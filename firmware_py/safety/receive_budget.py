"""The receive budget of one tick: how many frames, and how much time, its drain may take (pure).

Why: a drain that reads "until the socket is empty" never ends under a flood, so the tick never
sends its Sync and torque commands and the last command stands. With a budget the drain stops
after ``max_frames`` frames or ``max_time_s`` seconds, whichever comes first; the tick then goes
on with what it has (Sync and commands stay on time; the frames left wait for the next tick).
A tick whose budget ran out is *exhausted*; :class:`FloodMonitor` counts exhausted ticks in a
row, and the supervisor ends RUNNING with ``ReceiveFlood`` (zero torque) once that count
reaches ``safety.flood_ticks``.

Default frame budget, derived so that a legitimate bus can never exhaust it in one period: the
shortest classical CAN 2.0A frame (DLC 0, no data, no stuff bit) is

    SOF 1 + identifier 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + CRC 15 + CRC delimiter 1
    + ACK slot and delimiter 2 + EOF 7 + intermission 3 = 47 bits,

and stuffing only lengthens a frame (longest 8-byte frame: 111 bits + 24 stuff bits), so a
1 Mbit/s bus carries at most 10⁶ / 47 ≈ 21 277 frames/s; error frames superpose a frame
already started and are not shorter in bus time per received frame. One period of
``1 / rate_hz`` therefore holds at most ``ceil(bitrate / 47 · period)`` frames: 43 at 500 Hz,
426 at 50 Hz. Default time budget: a quarter of the period, which leaves the rest for the
estimator, the control law and the sends. Times are seconds on the loop clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MIN_FRAME_BITS = 47  # shortest classical CAN 2.0A frame on the wire, intermission included
DEFAULT_TIME_FRACTION = 0.25  # of the control period, when no time budget is configured


class ReceiveBudgetError(ValueError):
    """An unusable budget setting; the message names it."""


def max_frames_per_second(bitrate: int) -> float:
    """The most classical CAN frames a bus at ``bitrate`` bit/s can deliver in one second."""
    if isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0:
        raise ReceiveBudgetError(f"bus.bitrate: must be a positive integer, got {bitrate!r}")
    return bitrate / MIN_FRAME_BITS


@dataclass(frozen=True, slots=True)
class ReceiveBudget:
    """At most ``max_frames`` frames and ``max_time_s`` seconds of draining per tick."""

    max_frames: int
    max_time_s: float

    def __post_init__(self) -> None:
        frames = self.max_frames
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
            raise ReceiveBudgetError(f"safety.receive_max_frames: must be >= 1, got {frames!r}")
        if not (math.isfinite(self.max_time_s) and self.max_time_s > 0):
            raise ReceiveBudgetError(
                f"safety.receive_max_time_s: must be > 0 s, got {self.max_time_s!r}"
            )

    @classmethod
    def for_bus(
        cls,
        period_s: float,
        bitrate: int,
        max_frames: int | None = None,
        max_time_s: float | None = None,
    ) -> ReceiveBudget:
        """The budget of a ``period_s`` tick on a ``bitrate`` bus; None takes the default."""
        if not (math.isfinite(period_s) and period_s > 0):
            raise ReceiveBudgetError(f"control period: must be > 0 s, got {period_s!r}")
        if max_frames is None:
            max_frames = math.ceil(max_frames_per_second(bitrate) * period_s)
        if max_time_s is None:
            max_time_s = DEFAULT_TIME_FRACTION * period_s
        return cls(max_frames=max_frames, max_time_s=max_time_s)


@dataclass
class FloodMonitor:
    """Exhausted ticks in a row (a tick that did not exhaust its budget starts again at 0)."""

    consecutive: int = 0

    def record(self, exhausted: bool) -> int:
        """Note one tick; returns the count in a row (``Health.flood_ticks``)."""
        self.consecutive = self.consecutive + 1 if exhausted else 0
        return self.consecutive
