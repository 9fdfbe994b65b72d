"""Injected time: the same loop runs against the wall clock on the vehicle and in lockstep in tests.

Both clocks count seconds from an arbitrary origin on a monotonic scale. :class:`KernelTimestamps`
maps the kernel's receive stamps of CAN frames onto that scale.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Current time, s."""
        ...

    def sleep_until(self, deadline: float) -> None:
        """Return at ``deadline`` (s) or, if it has passed, at once."""
        ...


class RealClock:
    """``time.monotonic`` with absolute-deadline sleeps: coarse sleep, then a short spin.

    Sleeping to an absolute deadline (not for a duration) keeps the period from drifting; the
    final ``spin_s`` is busy-waited because the OS wakes a sleeper late by up to ~100 µs.
    """

    def __init__(self, spin_s: float = 0.0002) -> None:
        if spin_s < 0.0:
            raise ValueError(f"spin_s must be >= 0, got {spin_s!r}")
        self.spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline: float) -> None:
        remaining = deadline - time.monotonic()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.monotonic() < deadline:
            time.sleep(0)  # spin, but let other threads (an in-process plant) take the GIL


class SimClock:
    """Lockstep time: ``sleep_until`` jumps to the deadline, so a run is as fast as the CPU."""

    def __init__(self, start: float = 0.0) -> None:
        self._now = start

    def now(self) -> float:
        return self._now

    def sleep_until(self, deadline: float) -> None:
        self._now = max(self._now, deadline)

    def advance(self, seconds: float) -> None:
        """Let time pass inside a tick (e.g. to model compute time in a test)."""
        if seconds < 0.0:
            raise ValueError(f"time cannot go back ({seconds!r} s)")
        self._now += seconds


class KernelTimestamps:
    """Receive times of frames from their kernel timestamps, on the loop clock's scale.

    SocketCAN stamps every frame when it is queued on the socket (``SO_TIMESTAMP``, wall-clock
    seconds since the epoch, python-can's ``msg.timestamp``; python-can's virtual bus stamps it
    at send, on the same scale). A loop that reads the bus late, or several frames at once, still
    learns when each frame arrived: ``clock time = msg.timestamp + (clock.now() - wall())``, the
    offset taken by :meth:`refresh` (once per receive pass). A frame that came in during the
    collect wait is stamped after the tick's ``now`` (ages clamp it to 0); a stamp more than
    ``max_age_s`` before or after ``now`` (a wall-clock step, or an interface without
    timestamps) or not finite is replaced by ``now``.
    """

    def __init__(
        self, clock: Clock, wall: Callable[[], float] = time.time, max_age_s: float = 1.0
    ) -> None:
        if not (math.isfinite(max_age_s) and max_age_s > 0.0):
            raise ValueError(f"max_age_s must be > 0 s, got {max_age_s!r}")
        self._clock = clock
        self._wall = wall
        self.max_age_s = max_age_s
        self._offset = clock.now() - wall()

    def refresh(self) -> None:
        """Re-read the offset between the loop clock and the wall clock (s)."""
        self._offset = self._clock.now() - self._wall()

    def stamp(self, msg_timestamp: float, now: float) -> float:
        """The loop-clock time (s) a frame stamped ``msg_timestamp`` (wall s) arrived."""
        at = msg_timestamp + self._offset
        if not abs(at - now) <= self.max_age_s:  # also catches NaN
            return now
        return at
