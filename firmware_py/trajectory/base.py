"""Common types of the desired trajectories: the sample, the protocol, errors and helpers.

A trajectory gives, at any time ``t`` (s, t >= 0, measured from the start of the run), the desired
world-frame pose (x, y in m; heading φ in rad, counter-clockwise from the world x axis) and the
unicycle velocities the kinematic (Samson) law tracks: forward speed ``v`` (m/s, along the
heading) and yaw rate ``omega`` (rad/s), with their time derivatives.

Everything here is pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from firmware_py.slot_constructor import slot_constructor

TWO_PI: float = 2.0 * math.pi


class TrajectoryError(ValueError):
    """Invalid trajectory parameter, waypoint file or sample time (one-line message naming it)."""


class TrajectoryParameterError(TrajectoryError):
    """A constructor parameter is invalid.

    ``owner`` is the class name (``"Circle"``), ``key`` the parameter name (``"radius"``) and
    ``problem`` the rest of the sentence (``"must be > 0 (m), got -1.0"``), so that the config
    factory can restate the error under its own key path (``trajectory.circle.radius ...``).
    """

    def __init__(self, owner: str, key: str, problem: str) -> None:
        self.owner = owner
        self.key = key
        self.problem = problem
        super().__init__(f"{owner}.{key} {problem}")


@dataclass(frozen=True, slots=True)
class TrajectorySample:
    """The desired state at one instant.

    Pose in the world frame; ``v`` and ``omega`` are the unicycle inputs (forward speed along the
    heading, yaw rate), so the desired world-frame velocity is ``v·(cos φ, sin φ)``.
    """

    t: float  # s
    x: float  # m, world frame
    y: float  # m, world frame
    phi: float  # rad, world-frame heading, wrapped to (-pi, pi]
    v: float  # m/s, forward speed along the heading (unicycle v_d)
    omega: float  # rad/s, yaw rate (unicycle omega_d)
    v_dot: float  # m/s^2
    omega_dot: float  # rad/s^2


new_sample = slot_constructor(TrajectorySample)
"""Builds a :class:`TrajectorySample` (the same fields, by position or name) without the frozen
dataclass's per-field ``object.__setattr__``: for the samplers on the per-tick path."""


@runtime_checkable
class Trajectory(Protocol):
    """What the kinematic controller needs from a desired trajectory."""

    @property
    def name(self) -> str:
        """Short identifier used in logs and reports (``"circle"``, ``"file:path.csv"``)."""
        ...

    @property
    def duration_s(self) -> float | None:
        """Length of the trajectory (s); None when it is defined for all t >= 0 (periodic)."""
        ...

    def sample(self, t: float) -> TrajectorySample:
        """The desired state at time ``t`` (s, finite, >= 0)."""
        ...

    def admissible(self) -> bool:
        """True when a unicycle can follow it exactly (continuous heading); False otherwise."""
        ...


def wrap_angle(angle: float) -> float:
    """Wrap an angle (rad) to (-pi, pi]; exact (IEEE remainder), raises on a non-finite angle."""
    if not math.isfinite(angle):
        raise TrajectoryError(f"angle must be finite to wrap, got {angle!r}")
    wrapped = math.remainder(angle, TWO_PI)
    if wrapped <= -math.pi:
        wrapped += TWO_PI
    return wrapped


def check_sample_time(owner: str, t: float) -> float:
    """Return ``t`` as a float, or raise TrajectoryError if it is not a finite time >= 0 s."""
    if t.__class__ is float and 0.0 <= t < math.inf:  # the per-tick case (NaN fails it)
        return t
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) or t < 0.0:
        raise TrajectoryError(f"{owner}.sample: t must be a finite time >= 0 s, got {t!r}")
    return float(t)


def real_parameter(
    owner: str,
    key: str,
    value: object,
    *,
    unit: str,
    positive: bool = False,
) -> float:
    """Validate one real-valued parameter and return it as a float.

    Rejects bools, non-numbers and non-finite values; with ``positive`` also values <= 0.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TrajectoryParameterError(owner, key, f"must be a number ({unit}), got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise TrajectoryParameterError(owner, key, f"must be finite ({unit}), got {value!r}")
    if positive and number <= 0.0:
        raise TrajectoryParameterError(owner, key, f"must be > 0 ({unit}), got {value!r}")
    return number


def point_parameter(owner: str, key: str, value: object) -> tuple[float, float]:
    """Validate a world-frame point (x, y) in m given as any 2-sequence; return a float tuple."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence) or len(value) != 2:
        raise TrajectoryParameterError(
            owner, key, f"must be a point [x, y] (m, world frame), got {value!r}"
        )
    x = real_parameter(owner, f"{key}[0]", value[0], unit="m")
    y = real_parameter(owner, f"{key}[1]", value[1], unit="m")
    return (x, y)


def direction_parameter(owner: str, key: str, value: object) -> int:
    """Validate a turning direction: +1 counter-clockwise (left turns), -1 clockwise."""
    if isinstance(value, bool) or not isinstance(value, int | float) or value not in (1, -1):
        raise TrajectoryParameterError(
            owner, key, f"must be +1 (counter-clockwise) or -1 (clockwise), got {value!r}"
        )
    return int(value)


def sample_from_derivatives(
    t: float,
    position: tuple[float, float],
    velocity: tuple[float, float],
    acceleration: tuple[float, float],
    jerk: tuple[float, float],
) -> TrajectorySample:
    """Unicycle sample of a planar curve p(t) from its world-frame derivatives.

    With p' = (x', y') (m/s), p'' (m/s²), p''' (m/s³) and the cross product N = x'y'' − y'x'':
    φ = atan2(y', x'), v = |p'|, v̇ = p'·p''/v, ω = N/v², and, since N' = x'y''' − y'x''',
    ω̇ = N'/v² − 2·N·(p'·p'')/v⁴. The caller guarantees v > 0.
    """
    dx, dy = velocity
    ddx, ddy = acceleration
    dddx, dddy = jerk
    speed_sq = dx * dx + dy * dy
    speed = math.sqrt(speed_sq)
    along = dx * ddx + dy * ddy
    cross = dx * ddy - dy * ddx
    cross_dot = dx * dddy - dy * dddx
    return TrajectorySample(
        t=t,
        x=position[0],
        y=position[1],
        phi=wrap_angle(math.atan2(dy, dx)),
        v=speed,
        omega=cross / speed_sq,
        v_dot=along / speed,
        omega_dot=cross_dot / speed_sq - 2.0 * cross * along / (speed_sq * speed_sq),
    )
