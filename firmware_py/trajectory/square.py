"""A square path: the paper's inadmissible reference, plus two admissible corner treatments.

Geometry (world frame): the first side starts at ``start`` with heading ``start_heading``; after
each side of length ``side`` the heading turns by ``direction·π/2`` (+1: left turns, the square
is run counter-clockwise; -1: right turns, clockwise). Corner modes:

* ``"jump"`` — the paper's case: constant ``speed`` along each side, the heading constant per
  side and jumping by ±90° at the corners, ``omega = 0`` everywhere. Not admissible for a
  unicycle (the heading is discontinuous). Period ``4·side/speed``.
* ``"stop-and-turn"`` — drive a side at ``speed``, then stop at the corner and turn in place at
  ``turn_rate`` (rad/s) through 90°. Pose and heading are continuous (admissible); v and omega
  switch instantly between their segment values, so ``v_dot``/``omega_dot`` are 0 inside each
  segment and undefined (impulses, not reported) at the switching instants.
  Period ``4·(side/speed + (π/2)/turn_rate)``.
* ``"round"`` — each corner is replaced by a circular fillet of ``corner_radius`` tangent to both
  sides (the path lies inside the square); constant ``speed``. Heading continuous, omega
  switches between 0 and ``direction·speed/corner_radius``. The path starts where the first
  side's straight part begins, ``start + corner_radius·(cos h0, sin h0)``. Period
  ``4·((side − 2·corner_radius) + (π/2)·corner_radius)/speed``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import ClassVar

from firmware_py.trajectory.base import (
    TrajectoryParameterError,
    TrajectorySample,
    check_sample_time,
    direction_parameter,
    point_parameter,
    real_parameter,
    wrap_angle,
)

CORNER_MODES: tuple[str, ...] = ("jump", "stop-and-turn", "round")


@dataclass(frozen=True, slots=True)
class _Segment:
    """One piece of constant v and omega: starts at ``start`` (m) with unwrapped heading
    ``heading`` (rad) at local time 0 and lasts ``duration`` s."""

    start: tuple[float, float]
    heading: float
    speed: float  # m/s
    yaw_rate: float  # rad/s
    duration: float  # s

    def pose(self, tau: float) -> tuple[float, float, float]:
        """World-frame (x, y, unwrapped heading) at local time ``tau`` (s) in the segment."""
        heading = self.heading + self.yaw_rate * tau
        if self.yaw_rate == 0.0 or self.speed == 0.0:
            distance = self.speed * tau
            x = self.start[0] + distance * math.cos(self.heading)
            y = self.start[1] + distance * math.sin(self.heading)
            return x, y, heading
        # Arc of radius speed/yaw_rate (signed): integrate v·(cos, sin) of the heading.
        signed_radius = self.speed / self.yaw_rate
        x = self.start[0] + signed_radius * (math.sin(heading) - math.sin(self.heading))
        y = self.start[1] - signed_radius * (math.cos(heading) - math.cos(self.heading))
        return x, y, heading

    def end(self) -> tuple[float, float, float]:
        """Pose at the end of the segment."""
        return self.pose(self.duration)


@dataclass(frozen=True, slots=True)
class Square:
    """Periodic square path; see the module docstring for the corner modes.

    Parameters: ``side`` (m), ``speed`` (m/s), ``start`` (m, world frame), ``start_heading``
    (rad, heading of the first side), ``direction`` (+1 left turns / -1 right turns),
    ``corner`` (``"jump"``, ``"stop-and-turn"``, ``"round"``), ``turn_rate`` (rad/s, used by
    ``"stop-and-turn"``), ``corner_radius`` (m, used by ``"round"``, at most ``side/2``).
    """

    side: float = 10.0  # m
    speed: float = 1.0  # m/s
    start: tuple[float, float] = (0.0, 0.0)  # m, world frame
    start_heading: float = 0.0  # rad
    direction: int = 1  # +1 ccw (left turns), -1 cw
    corner: str = "jump"
    turn_rate: float = 0.5  # rad/s, stop-and-turn only
    corner_radius: float = 1.0  # m, round only

    name: ClassVar[str] = "square"

    _segments: tuple[_Segment, ...] = field(init=False, repr=False, compare=False)
    _starts: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _period: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        owner = type(self).__name__
        values = {
            "side": real_parameter(owner, "side", self.side, unit="m", positive=True),
            "speed": real_parameter(owner, "speed", self.speed, unit="m/s", positive=True),
            "start": point_parameter(owner, "start", self.start),
            "start_heading": real_parameter(owner, "start_heading", self.start_heading, unit="rad"),
            "direction": direction_parameter(owner, "direction", self.direction),
            "turn_rate": real_parameter(
                owner, "turn_rate", self.turn_rate, unit="rad/s", positive=True
            ),
            "corner_radius": real_parameter(
                owner, "corner_radius", self.corner_radius, unit="m", positive=True
            ),
        }
        if not isinstance(self.corner, str) or self.corner not in CORNER_MODES:
            raise TrajectoryParameterError(
                owner, "corner", f"must be one of {', '.join(CORNER_MODES)}, got {self.corner!r}"
            )
        if self.corner == "round" and values["corner_radius"] > values["side"] / 2.0:
            raise TrajectoryParameterError(
                owner,
                "corner_radius",
                f"must be <= side/2 = {values['side'] / 2.0} m for corner 'round', "
                f"got {self.corner_radius!r}",
            )
        for key, value in values.items():
            object.__setattr__(self, key, value)
        segments = self._build_segments()
        starts: list[float] = []
        elapsed = 0.0
        for segment in segments:
            starts.append(elapsed)
            elapsed += segment.duration
        object.__setattr__(self, "_segments", segments)
        object.__setattr__(self, "_starts", tuple(starts))
        object.__setattr__(self, "_period", elapsed)

    def _build_segments(self) -> tuple[_Segment, ...]:
        """The pieces of one lap, chained so that each starts where the previous one ends."""
        quarter = self.direction * math.pi / 2.0
        heading = self.start_heading
        if self.corner == "round":
            r = self.corner_radius
            point = (self.start[0] + r * math.cos(heading), self.start[1] + r * math.sin(heading))
        else:
            point = self.start
        segments: list[_Segment] = []
        for _ in range(4):
            if self.corner == "round":
                straight = self.side - 2.0 * self.corner_radius
                pieces = [
                    (self.speed, 0.0, straight / self.speed),
                    (
                        self.speed,
                        self.direction * self.speed / self.corner_radius,
                        abs(quarter) * self.corner_radius / self.speed,
                    ),
                ]
            elif self.corner == "stop-and-turn":
                pieces = [
                    (self.speed, 0.0, self.side / self.speed),
                    (0.0, self.direction * self.turn_rate, abs(quarter) / self.turn_rate),
                ]
            else:
                pieces = [(self.speed, 0.0, self.side / self.speed)]
            for speed, yaw_rate, duration in pieces:
                if duration <= 0.0:
                    continue
                segment = _Segment(point, heading, speed, yaw_rate, duration)
                segments.append(segment)
                x, y, heading = segment.end()
                point = (x, y)
            if self.corner == "jump":
                heading += quarter
        return tuple(segments)

    @property
    def duration_s(self) -> float | None:
        """None: the square is periodic (see :attr:`period_s`)."""
        return None

    @property
    def period_s(self) -> float:
        """Time for one lap (s)."""
        return self._period

    def admissible(self) -> bool:
        """False for the ``"jump"`` corners (heading discontinuous), True otherwise."""
        return self.corner != "jump"

    def sample(self, t: float) -> TrajectorySample:
        """Desired state at ``t`` (s); at a switching instant the later segment is reported."""
        t = check_sample_time(type(self).__name__, t)
        tau = math.fmod(t, self._period)
        index = bisect.bisect_right(self._starts, tau) - 1
        segment = self._segments[index]
        x, y, heading = segment.pose(tau - self._starts[index])
        return TrajectorySample(
            t=t,
            x=x,
            y=y,
            phi=wrap_angle(heading),
            v=segment.speed,
            omega=segment.yaw_rate,
            v_dot=0.0,
            omega_dot=0.0,
        )
