"""Parameters of the M/T wheel-velocity estimator, validated on construction.

Units: seconds, hertz, rad/s. ``counts_per_rev`` counts quadrature *edges* (4 per encoder line)
per wheel revolution, gear ratio included, so one edge step is ``2·pi / counts_per_rev`` rad of
wheel angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


class EstimatorParameterError(ValueError):
    """An estimator parameter is missing, unknown, of the wrong type or out of range."""


def _require_int(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise EstimatorParameterError(f"estimator.{name} must be an integer, got {value!r}")
    if value < minimum:
        raise EstimatorParameterError(f"estimator.{name} must be >= {minimum}, got {value}")


def _require_positive_float(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise EstimatorParameterError(f"estimator.{name} must be a number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise EstimatorParameterError(f"estimator.{name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True)
class MTParameters:
    """Everything the M/T estimator needs to know about the encoder and the frame timing.

    - ``counts_per_rev``: quadrature edges per wheel revolution (e.g. 4 x 1024 lines x gear).
    - ``timer_hz``: tick rate of the node timer that latches edge times (Hz).
    - ``count_modulus`` / ``time_modulus``: the wrap of ``EdgeCount`` (2^16) and of ``EdgeTime``
      in timer ticks (2^24).
    - ``max_edge_age_s``: with no edge for this long (s) the velocity is reported as 0 (bounded).
    - ``stale_after_s``: host-side freshness; a gap between frames longer than this (s)
      re-initialises the velocity window, and a reading this old is invalid.
    - ``max_speed_rad_s``: speeds above this (rad/s) are physically impossible for the wheel; a
      window implying one is treated as a node reset.
    - ``clock_tolerance_s``: how far (s) the host receive time of a frame may be off its node
      sampling instant (receive jitter plus batching); it must exceed one frame period's
      jitter. Used to check node time spans against host time and to unwrap huge spans.
    """

    counts_per_rev: int
    timer_hz: float = 1.0e6
    count_modulus: int = 2**16
    time_modulus: int = 2**24
    max_edge_age_s: float = 0.5
    stale_after_s: float = 0.02
    max_speed_rad_s: float = 1000.0
    clock_tolerance_s: float = 0.02

    def __post_init__(self) -> None:
        _require_int("counts_per_rev", self.counts_per_rev, 1)
        _require_int("count_modulus", self.count_modulus, 4)
        _require_int("time_modulus", self.time_modulus, 4)
        for name in ("timer_hz", "max_edge_age_s", "stale_after_s", "max_speed_rad_s"):
            _require_positive_float(name, getattr(self, name))
        _require_positive_float("clock_tolerance_s", self.clock_tolerance_s)

    @property
    def step_rad(self) -> float:
        """Wheel angle of one quadrature edge step (rad)."""
        return 2.0 * math.pi / self.counts_per_rev

    @property
    def time_wrap_s(self) -> float:
        """Node time after which ``EdgeTime`` wraps (s): 16.777216 s for 2^24 ticks at 1 MHz."""
        return self.time_modulus / self.timer_hz
