"""Samson's unicycle tracking law, mapped onto the auxiliary velocities (v = r·η1, ω = r·η2).

Errors are in the body frame of the platform::

    (ex, ey) = R(−φ)·(xd − x, yd − y),   eφ = wrap(φd − φ)
    vr = vd·cos eφ + k1·ex
    ωr = ωd + k2·eφ + k3·vd·ey·sinc(eφ)

With V = ½(ex² + ey²) + eφ²/(2·k3) this gives V̇ = −k1·ex² − (k2/k3)·eφ² for a unicycle (vy = 0).
The time derivatives v̇r, ω̇r are analytic, using the measured body twist (vx, vy, ω): the
dynamic law needs η̇1r, η̇2r and the paper never says how to get them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.trajectory.base import TrajectorySample, wrap_angle


class GainError(ValueError):
    """A controller gain outside its admissible range."""


@dataclass(frozen=True, slots=True)
class SamsonGains:
    k1: float = 1.0  # 1/s, longitudinal error gain
    k2: float = 0.5  # 1/s, heading error gain
    k3: float = 0.5  # 1/m², lateral error gain

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "k3"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise GainError(f"controller.{name} must be a positive number, got {value!r}")


@dataclass(frozen=True, slots=True)
class Pose:
    """World-frame pose: x, y in m, φ in rad."""

    x: float
    y: float
    phi: float


@dataclass(frozen=True, slots=True)
class BodyTwist:
    """Body-frame velocity of the reference point: vx, vy in m/s, ω in rad/s."""

    vx: float
    vy: float
    omega: float


@dataclass(frozen=True, slots=True)
class UnicycleReference:
    """Reference unicycle velocities and their derivatives, with the tracking errors."""

    v: float  # m/s
    omega: float  # rad/s
    v_dot: float  # m/s²
    omega_dot: float  # rad/s²
    ex: float  # m, body frame
    ey: float  # m, body frame
    ephi: float  # rad


SINC_SERIES_BELOW = 1e-4  # |e| (rad) below which sinc and its derivative use their series


def sinc(e: float) -> float:
    """sin(e)/e, continuous at 0."""
    if abs(e) < SINC_SERIES_BELOW:
        return 1.0 - e * e / 6.0
    return math.sin(e) / e


def sinc_derivative(e: float) -> float:
    """d/de sinc(e) = (e·cos e − sin e)/e², continuous at 0."""
    if abs(e) < SINC_SERIES_BELOW:
        return -e / 3.0
    return (e * math.cos(e) - math.sin(e)) / (e * e)


def tracking_errors(pose: Pose, desired: TrajectorySample) -> tuple[float, float, float]:
    """(ex, ey, eφ): position error rotated into the body frame, and the wrapped heading error."""
    c, s = math.cos(pose.phi), math.sin(pose.phi)
    dx, dy = desired.x - pose.x, desired.y - pose.y
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(desired.phi - pose.phi)


def samson_law(
    pose: Pose, twist: BodyTwist, desired: TrajectorySample, gains: SamsonGains
) -> UnicycleReference:
    """Reference (v, ω) and their analytic time derivatives for the current state."""
    ex, ey, ephi = tracking_errors(pose, desired)
    vd, wd = desired.v, desired.omega
    sc = sinc(ephi)
    v = vd * math.cos(ephi) + gains.k1 * ex
    omega = wd + gains.k2 * ephi + gains.k3 * vd * ey * sc
    # Error dynamics in the rotating body frame (vy ≠ 0 when the platform slips laterally).
    ex_dot = twist.omega * ey - twist.vx + vd * math.cos(ephi)
    ey_dot = -twist.omega * ex - twist.vy + vd * math.sin(ephi)
    ephi_dot = wd - twist.omega
    v_dot = desired.v_dot * math.cos(ephi) - vd * math.sin(ephi) * ephi_dot + gains.k1 * ex_dot
    omega_dot = (
        desired.omega_dot
        + gains.k2 * ephi_dot
        + gains.k3
        * (desired.v_dot * ey * sc + vd * ey_dot * sc + vd * ey * sinc_derivative(ephi) * ephi_dot)
    )
    return UnicycleReference(v, omega, v_dot, omega_dot, ex, ey, ephi)


def slip_compensated_law(
    pose: Pose,
    twist: BodyTwist,
    desired: TrajectorySample,
    gains: SamsonGains,
    sideslip: float,
    sideslip_rate: float = 0.0,
) -> UnicycleReference:
    """Samson's law on the velocity direction ψ = φ + β instead of the heading φ.

    β (rad) is the estimated sideslip angle, atan2(vy, vx) of the body velocity, from the
    factitious-force estimate η3r.  A platform that slips laterally moves along ψ, not along φ;
    steering ψ onto the path's tangent removes the steady error plain Samson leaves.  The returned
    v is the body-frame *forward* speed (the velocity magnitude times cos β), ω the yaw rate.
    ``sideslip_rate`` β̇ (rad/s): the course turns at ψ̇ = ω + β̇, so Samson's law runs on the
    course twist with yaw rate ω + β̇ and the yaw-rate reference is the course-rate reference
    minus β̇ (β̇ = 0 recovers the quasi-static law).  Errors are reported in the body frame.
    """
    c, s = math.cos(sideslip), math.sin(sideslip)
    course_pose = Pose(pose.x, pose.y, pose.phi + sideslip)
    course_twist = BodyTwist(
        twist.vx * c + twist.vy * s, -twist.vx * s + twist.vy * c, twist.omega + sideslip_rate
    )
    course = samson_law(course_pose, course_twist, desired, gains)
    ex, ey, ephi = tracking_errors(pose, desired)
    return UnicycleReference(
        course.v * c,
        course.omega - sideslip_rate,
        course.v_dot * c,
        course.omega_dot,
        ex,
        ey,
        ephi,
    )
