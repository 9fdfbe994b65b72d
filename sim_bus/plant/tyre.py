"""Combined-slip tyre/track law at one contact and the wheel's resistive spin torque (SI).

Slip velocities are in the body frame: v_sx = vx - omega*wheel_y - r*wheel_rate (longitudinal,
contact point relative to the rim), v_sy = vy + omega*wheel_x (lateral). The law is a
regularised Coulomb friction on a friction circle:

    s = (kappa_x*v_sx, kappa_y*v_sy)/mu        (dimensionless, load-independent)
    F = -mu*N * tanh(|s|) * s/|s|              (N, body x and y)

so F = -N*(kappa_x*v_sx, kappa_y*v_sy) in the linear (small-slip) region and |F| -> mu*N as
the slip grows, in any combination of longitudinal and lateral slip. tanh(u)/u is evaluated
from its Taylor series near u = 0, so nothing divides by a speed at standstill. The power
F . v_s = -N*(tanh(|s|)/|s|)*(kappa_x*v_sx^2 + kappa_y*v_sy^2) is never positive: the contact
only dissipates. docs/plant-physical.md gives the reasoning and the comparison with other laws.
"""

from __future__ import annotations

import math

from sim_bus.physical_parameters import PhysicalParameters, TyreSurface

SERIES_LIMIT = 1e-3
"""Below this |s| tanh(u)/u uses 1 - u^2/3 + 2u^4/15 (truncation error < 6e-20)."""


def saturation_factor(magnitude_squared: float) -> float:
    """tanh(u)/u for u = sqrt(magnitude_squared) >= 0; 1 at u = 0, smooth and even in u."""
    if magnitude_squared < SERIES_LIMIT * SERIES_LIMIT:
        return 1.0 - magnitude_squared * (1.0 / 3.0 - magnitude_squared * (2.0 / 15.0))
    u = math.sqrt(magnitude_squared)
    return math.tanh(u) / u


def tyre_force(
    longitudinal_slip: float, lateral_slip: float, normal_load: float, surface: TyreSurface
) -> tuple[float, float]:
    """Ground force on the vehicle (Fx, Fy) (N, body frame) at one contact.

    ``longitudinal_slip`` v_sx and ``lateral_slip`` v_sy in m/s, ``normal_load`` N >= 0.
    """
    cx = surface.longitudinal_stiffness / surface.mu
    cy = surface.lateral_stiffness / surface.mu
    sx, sy = cx * longitudinal_slip, cy * lateral_slip
    phi = saturation_factor(sx * sx + sy * sy)
    scale = -surface.mu * normal_load * phi
    return scale * sx, scale * sy


def spin_resistance_torque(
    wheel_rate: float, normal_load: float, wheel_radius: float, physical: PhysicalParameters
) -> float:
    """Rolling resistance plus bearing friction on one wheel (N*m, opposes ``wheel_rate``).

    -(c_rr*N*r + T_b)*tanh(r*w/v_s) - c_b*w, with w the wheel rate in rad/s.
    """
    coulomb = physical.surface.rolling_resistance * normal_load * wheel_radius
    coulomb += physical.bearing_coulomb
    smoothed = math.tanh(wheel_radius * wheel_rate / physical.smoothing_velocity)
    return -(coulomb * smoothed + physical.bearing_viscous * wheel_rate)
