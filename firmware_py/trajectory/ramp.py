"""A smooth start from standstill for any trajectory (time warping).

A desired path that starts at full speed at t = 0 asks a platform at rest for an infinite
acceleration.  :class:`RampedStart` traverses the same path with a progress variable s(t) whose
rate ṡ rises from 0 to 1 over ``ramp_s`` seconds along the quintic smoothstep
(ṡ = 10u³ − 15u⁴ + 6u⁵, u = t/ramp_s), so the desired velocity and acceleration are continuous;
after the ramp the path runs ``ramp_s/2`` seconds behind the original.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.trajectory.base import (
    Trajectory,
    TrajectoryParameterError,
    TrajectorySample,
    check_sample_time,
    new_sample,
    real_parameter,
)


@dataclass(frozen=True)
class RampedStart:
    base: Trajectory
    ramp_s: float

    def __post_init__(self) -> None:
        ramp = real_parameter("RampedStart", "ramp_s", self.ramp_s, unit="s", positive=True)
        object.__setattr__(self, "ramp_s", ramp)
        if not isinstance(self.base, RampedStart) and not hasattr(self.base, "sample"):
            raise TrajectoryParameterError("RampedStart", "base", "must be a trajectory")

    @property
    def name(self) -> str:
        return self.base.name

    @property
    def duration_s(self) -> float | None:
        base = self.base.duration_s
        return None if base is None else base + 0.5 * self.ramp_s

    def admissible(self) -> bool:
        return self.base.admissible()

    def progress(self, t: float) -> tuple[float, float, float]:
        """(s, ṡ, s̈) at time t: path time reached, its rate and its acceleration."""
        ramp = self.ramp_s
        if t >= ramp:
            return t - 0.5 * ramp, 1.0, 0.0
        u = t / ramp
        u2, u3 = u * u, u * u * u
        rate = u3 * (10.0 - 15.0 * u + 6.0 * u2)
        accel = 30.0 * u2 * (1.0 - 2.0 * u + u2) / ramp
        s = ramp * u2 * u2 * (2.5 - 3.0 * u + u2)
        return s, rate, accel

    def sample(self, t: float) -> TrajectorySample:
        if t.__class__ is not float or not 0.0 <= t < math.inf:  # the per-tick case skips it
            t = check_sample_time("RampedStart", t)
        s, rate, accel = self.progress(t)
        b = self.base.sample(s)
        v, omega = b.v, b.omega
        return new_sample(  # t, x, y, phi, v, omega, v_dot, omega_dot
            t,
            b.x,
            b.y,
            b.phi,
            v * rate,
            omega * rate,
            b.v_dot * rate * rate + v * accel,
            b.omega_dot * rate * rate + omega * accel,
        )
