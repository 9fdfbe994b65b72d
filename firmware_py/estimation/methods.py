"""The two classic encoder velocity methods, for comparison with M/T. Pure code.

- Pure M (frequency): edges counted over one host sample period,
  ω = (2π / CPR) · Δcount / T_sample. Good at high speed, coarse at low speed (±1 count).
- Pure T (period): time between the two latest edges, ω = ±(2π / CPR) / Δt_edges. Good at low
  speed, coarse at high speed (±1 timer tick over a single edge period).
"""

from __future__ import annotations

import math

from firmware_py.estimation.wrap import signed_delta


class MethodInputError(ValueError):
    """A pure-method input is non-positive or non-finite where it must not be."""


def count_per_window_velocity(delta_count: int, window_s: float, counts_per_rev: int) -> float:
    """Pure M: angular velocity (rad/s) from ``delta_count`` edges in ``window_s`` seconds."""
    if not (math.isfinite(window_s) and window_s > 0.0):
        raise MethodInputError(f"count window must be finite and > 0 s, got {window_s!r}")
    return 2.0 * math.pi / counts_per_rev * delta_count / window_s


def edge_period_velocity(
    period_ticks: int, forward: bool, counts_per_rev: int, timer_hz: float
) -> float:
    """Pure T: angular velocity (rad/s) from the node ticks between the two latest edges."""
    if period_ticks <= 0:
        raise MethodInputError(f"edge period must be > 0 ticks, got {period_ticks!r}")
    speed = 2.0 * math.pi / counts_per_rev * timer_hz / period_ticks
    return speed if forward else -speed


class CountPerWindowEstimator:
    """Pure M over consecutive samples of a wrapping edge counter (host sample times)."""

    def __init__(self, counts_per_rev: int, count_modulus: int = 2**16) -> None:
        self._cpr = counts_per_rev
        self._modulus = count_modulus
        self._last: tuple[int, float] | None = None

    def update(self, edge_count: int, sample_time_s: float) -> float | None:
        """Velocity (rad/s) over the window since the previous sample; None for the first."""
        last = self._last
        self._last = (edge_count, sample_time_s)
        if last is None:
            return None
        delta = signed_delta(edge_count, last[0], self._modulus)
        return count_per_window_velocity(delta, sample_time_s - last[1], self._cpr)
