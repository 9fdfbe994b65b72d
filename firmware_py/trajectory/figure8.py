"""A smooth figure-eight: the lemniscate of Gerono traced at a uniform phase rate.

With θ = 2π·t/period and A = ``size`` (world frame, about ``centre``)::

    x = cx + A·sin θ,    y = cy + (A/2)·sin 2θ

so the figure spans 2A along x and A along y, crossing itself at the centre with headings ±45°.
The speed is v = A·(2π/period)·sqrt(cos²θ + cos²2θ), which never vanishes: with c = cos²θ the
radicand is 4c² − 3c + 1 ≥ 7/16, so v ≥ (√7/4)·A·2π/period > 0 and the heading is always defined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from firmware_py.trajectory.base import (
    TrajectorySample,
    check_sample_time,
    point_parameter,
    real_parameter,
    sample_from_derivatives,
)


@dataclass(frozen=True, slots=True)
class Figure8:
    """Figure-eight (Gerono lemniscate) with analytic derivatives up to the third.

    ``size`` (m) is the half-extent along world x, ``period`` (s) the time for one full figure,
    ``centre`` (m, world frame) the crossing point. Starts at the centre heading +45°; the right
    lobe (x > cx) is run clockwise, the left one counter-clockwise. Periodic, admissible.
    """

    size: float = 10.0  # m
    period: float = 120.0  # s
    centre: tuple[float, float] = (0.0, 0.0)  # m, world frame

    name: ClassVar[str] = "figure8"

    def __post_init__(self) -> None:
        owner = type(self).__name__
        object.__setattr__(
            self, "size", real_parameter(owner, "size", self.size, unit="m", positive=True)
        )
        object.__setattr__(
            self, "period", real_parameter(owner, "period", self.period, unit="s", positive=True)
        )
        object.__setattr__(self, "centre", point_parameter(owner, "centre", self.centre))

    @property
    def duration_s(self) -> float | None:
        """None: the figure-eight is periodic (period ``period`` s)."""
        return None

    @property
    def min_speed(self) -> float:
        """Lowest forward speed on the path (m/s): (√7/4)·size·2π/period."""
        return math.sqrt(7.0) / 4.0 * self.size * math.tau / self.period

    def admissible(self) -> bool:
        """Always True: smooth curve with speed bounded away from zero."""
        return True

    def sample(self, t: float) -> TrajectorySample:
        """Desired state at ``t`` (s) from the closed-form derivatives of the lemniscate."""
        t = check_sample_time(type(self).__name__, t)
        rate = math.tau / self.period  # rad/s, phase rate of θ
        theta = rate * math.fmod(t, self.period)
        a = self.size
        sin1, cos1 = math.sin(theta), math.cos(theta)
        sin2, cos2 = math.sin(2.0 * theta), math.cos(2.0 * theta)
        position = (self.centre[0] + a * sin1, self.centre[1] + 0.5 * a * sin2)
        velocity = (a * rate * cos1, a * rate * cos2)
        acceleration = (-a * rate**2 * sin1, -2.0 * a * rate**2 * sin2)
        jerk = (-a * rate**3 * cos1, -4.0 * a * rate**3 * cos2)
        return sample_from_derivatives(t, position, velocity, acceleration, jerk)
