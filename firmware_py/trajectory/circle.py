"""A circle at constant speed: the paper's admissible reference (R = 10 m, ω_d = 0.1 rad/s)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from firmware_py.trajectory.base import (
    TrajectorySample,
    check_sample_time,
    direction_parameter,
    new_sample,
    point_parameter,
    real_parameter,
    wrap_angle,
)


@dataclass(frozen=True, slots=True)
class Circle:
    """Uniform motion on a circle, heading on the tangent (world frame).

    The reference point is at polar angle ``θ(t) = start_angle + direction·angular_rate·t`` about
    ``centre``; the heading is ``θ + direction·π/2`` (tangent in the direction of travel),
    ``v = radius·angular_rate`` (m/s), ``omega = direction·angular_rate`` (rad/s), both constant.
    ``direction`` is +1 for counter-clockwise travel, -1 for clockwise. Periodic, admissible.
    """

    radius: float = 10.0  # m
    angular_rate: float = 0.1  # rad/s, > 0 (the sense of travel is `direction`)
    centre: tuple[float, float] = (0.0, 0.0)  # m, world frame
    direction: int = 1  # +1 ccw, -1 cw
    start_angle: float = 0.0  # rad, polar angle of the start point about the centre

    name: ClassVar[str] = "circle"

    def __post_init__(self) -> None:
        owner = type(self).__name__
        radius = real_parameter(owner, "radius", self.radius, unit="m", positive=True)
        rate = real_parameter(owner, "angular_rate", self.angular_rate, unit="rad/s", positive=True)
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "angular_rate", rate)
        object.__setattr__(self, "centre", point_parameter(owner, "centre", self.centre))
        direction = direction_parameter(owner, "direction", self.direction)
        object.__setattr__(self, "direction", direction)
        start = real_parameter(owner, "start_angle", self.start_angle, unit="rad")
        object.__setattr__(self, "start_angle", start)

    @property
    def duration_s(self) -> float | None:
        """None: the circle is periodic (period 2π/angular_rate s)."""
        return None

    @property
    def period_s(self) -> float:
        """Time for one lap (s)."""
        return math.tau / self.angular_rate

    def admissible(self) -> bool:
        """Always True: the heading is continuous and the velocity lies along it."""
        return True

    def sample(self, t: float) -> TrajectorySample:
        """Desired state at ``t`` (s): pose on the circle, constant v and omega."""
        if t.__class__ is not float or not 0.0 <= t < math.inf:  # the per-tick case skips it
            t = check_sample_time(type(self).__name__, t)
        direction, rate = self.direction, self.angular_rate
        yaw_rate = direction * rate
        polar = self.start_angle + math.fmod(yaw_rate * t, math.tau)
        radius, (centre_x, centre_y) = self.radius, self.centre
        return new_sample(  # t, x, y, phi, v, omega, v_dot, omega_dot
            t,
            centre_x + radius * math.cos(polar),
            centre_y + radius * math.sin(polar),
            wrap_angle(polar + direction * math.pi / 2.0),
            radius * rate,
            yaw_rate,
            0.0,
            0.0,
        )
