"""Frame arrival times from the kernel's receive stamps, on a monotonic clock of the caller's.

Used by the firmware (FirmwareIO, on the loop clock) and by the simulator node in real time, so
both judge ages and timeouts by when a frame arrived, not by when it was read.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

OFFSET_READ_WINDOW_S = 100e-6
"""Largest spread (s) of the two target-clock readings around a wall-clock reading for which
:meth:`KernelTimestamps.refresh` trusts the offset it measures."""
INITIAL_OFFSET_TRIES = 5  # readings at construction until one is within the window


class KernelTimestamps:
    """Receive times of frames from their kernel timestamps, on the scale of the clock ``now``
    (the firmware loop's clock, or the simulator node's ``time.monotonic``).

    SocketCAN stamps every frame when it is queued on the socket (``SO_TIMESTAMP``, wall-clock
    seconds since the epoch, python-can's ``msg.timestamp``; python-can's virtual bus stamps it
    at send, on the same scale). A loop that reads the bus late, or several frames at once, still
    learns when each frame arrived: ``clock time = msg.timestamp + (now() - wall())``, the
    offset taken by :meth:`refresh` (once per receive pass). A frame that came in during the
    collect wait is stamped after the tick's ``now`` (ages clamp it to 0); a stamp more than
    ``max_age_s`` before or after ``now`` (a wall-clock step, or an interface without
    timestamps) or not finite is replaced by ``now``.
    """

    def __init__(
        self,
        now: Callable[[], float],
        wall: Callable[[], float] = time.time,
        max_age_s: float = 1.0,
    ) -> None:
        if not (math.isfinite(max_age_s) and max_age_s > 0.0):
            raise ValueError(f"max_age_s must be > 0 s, got {max_age_s!r}")
        self._now = now
        self._wall = wall
        self.max_age_s = max_age_s
        self._offset, self._spread = self._measure()
        for _ in range(INITIAL_OFFSET_TRIES - 1):
            if self._spread <= OFFSET_READ_WINDOW_S:
                break
            self.refresh()

    def _measure(self) -> tuple[float, float]:
        """One offset reading (s) and its uncertainty: the spread of now read around wall."""
        before = self._now()
        wall = self._wall()
        after = self._now()
        return 0.5 * (before + after) - wall, after - before

    def refresh(self) -> None:
        """Re-read the offset between the target clock and the wall clock (s).

        The two clocks cannot be read at one instant: read now, wall, now, and take the offset
        when the two readings of now lie within :data:`OFFSET_READ_WINDOW_S`, or closer than
        those of the offset held (a thread preempted between them would skew every stamp of the
        pass); else keep the offset held."""
        offset, spread = self._measure()
        if spread <= OFFSET_READ_WINDOW_S or spread <= self._spread:
            self._offset, self._spread = offset, spread

    def stamp(self, msg_timestamp: float, now: float) -> float:
        """The loop-clock time (s) a frame stamped ``msg_timestamp`` (wall s) arrived."""
        at = msg_timestamp + self._offset
        if not abs(at - now) <= self.max_age_s:  # also catches NaN
            return now
        return at
