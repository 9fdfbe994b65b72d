"""Wheel-ground resistance at one contact point (body frame, SI units).

The lateral force acts along body y at the contact point; the rolling-resistance torque acts on
the wheel spin. Both oppose motion, so their power F*v and tau*rate is never positive.
"""

from __future__ import annotations

import math

from sim_bus.parameters import SurfaceParameters


def lateral_force(lateral_velocity: float, normal_load: float, surface: SurfaceParameters) -> float:
    """Lateral contact force (N, body y) for a contact-point lateral velocity (m/s).

    F = -(mu*N*tanh(v/v_s) + c_v*v).
    """
    return -(
        surface.lateral_friction_coefficient
        * normal_load
        * math.tanh(lateral_velocity / surface.smoothing_velocity)
        + surface.lateral_viscous * lateral_velocity
    )


def rolling_resistance_torque(
    wheel_rate: float, normal_load: float, wheel_radius: float, surface: SurfaceParameters
) -> float:
    """Rolling-resistance torque (N*m) on a wheel spinning at ``wheel_rate`` (rad/s).

    tau = -c_rr*N*r*tanh(r*rate/v_s).
    """
    return -(
        surface.rolling_resistance
        * normal_load
        * wheel_radius
        * math.tanh(wheel_radius * wheel_rate / surface.smoothing_velocity)
    )
