"""Injected time: the same loop runs against the wall clock on the vehicle and in lockstep in tests.

Both clocks count seconds from an arbitrary origin on a monotonic scale
(:class:`hal.timestamps.KernelTimestamps` maps the kernel's receive stamps of CAN frames onto it).
"""

from __future__ import annotations

import time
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
        if deadline > self._now:  # max(self._now, deadline) without the builtin's call
            self._now = deadline

    def advance(self, seconds: float) -> None:
        """Let time pass inside a tick (e.g. to model compute time in a test)."""
        if seconds < 0.0:
            raise ValueError(f"time cannot go back ({seconds!r} s)")
        self._now += seconds
