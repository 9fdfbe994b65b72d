"""Wheel–ground resistance D: lateral friction at every contact and optional rolling resistance.

Everything here is expressed in *body quasi-coordinates* ν = (vx, vy, ω, θ̇1, θ̇2, θ̇3, θ̇4): vx, vy
the body-frame velocity (m/s) of the reference point, ω the yaw rate (rad/s), θ̇i the wheel spin
rates (rad/s).  The matching generalized resistance (the D of ``Q q̈ + C q̇ + D = Aᵀλ + B u``) is
``D = T(φ) D_body`` with ``T = blockdiag(R(φ), 1, I4)`` (see :mod:`firmware_py.model.generalized`).
D opposes motion: it is the negative of the power-conjugate contact force.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from firmware_py.model.parameters import PlatformParameters

Vector = NDArray[np.float64]


class GroundResistance:
    """Precomputed contact geometry and loads for fast evaluation of D in body coordinates."""

    def __init__(self, params: PlatformParameters) -> None:
        ground = params.ground
        self._wheel_x = np.asarray(params.wheel_x, dtype=float)
        self._loads = np.asarray(params.normal_loads(), dtype=float)
        self._mu_n = ground.lateral_friction_coefficient * self._loads  # N
        self._c_v = ground.lateral_viscous  # N·s/m per contact
        self._inv_vs = 1.0 / ground.smoothing_velocity  # s/m
        self._rolling = ground.rolling_resistance * self._loads * params.wheel_radius  # N·m
        self._r = params.wheel_radius
        self._active = not ground.is_frictionless

    @property
    def normal_loads(self) -> Vector:
        """N1..N4 in N."""
        return self._loads.copy()

    def lateral_velocities(self, vy: float, omega: float) -> Vector:
        """Body-frame lateral velocity (m/s) of each contact point: vy + ω·x_i."""
        return vy + omega * self._wheel_x

    def lateral_forces(self, vy: float, omega: float) -> Vector:
        """Lateral contact forces (N, body y) the ground exerts on each wheel."""
        v_lat = self.lateral_velocities(vy, omega)
        return -(self._mu_n * np.tanh(v_lat * self._inv_vs) + self._c_v * v_lat)

    def body_resistance(self, nu: Vector) -> Vector:
        """D in body quasi-coordinates: (Fx, Fy, τz) opposing chassis motion and 4 wheel torques.

        Units: N, N, N·m, N·m.  ``nu`` = (vx, vy, ω, θ̇1..θ̇4).
        """
        out = np.zeros(7)
        if not self._active:
            return out
        resist = -self.lateral_forces(nu[1], nu[2])
        out[1] = resist.sum()
        out[2] = float(resist @ self._wheel_x)
        if self._rolling.any():
            out[3:7] = self._rolling * np.tanh(self._r * nu[3:7] * self._inv_vs)
        return out

    def reduced(self, g_body: Vector) -> ReducedResistance:
        """The same law evaluated directly on auxiliary velocities η (ν = G_body η)."""
        return ReducedResistance(self, g_body)

    def dissipated_power(self, nu: Vector) -> float:
        """Power (W) the contacts take out of the platform at body velocity ``nu``; always ≥ 0."""
        return float(self.body_resistance(nu) @ nu)


class ReducedResistance:
    """D*(η) = G_bodyᵀ D_body(G_body η), with the contact maps folded into constant matrices.

    The hot path of the controller: two small matrix products and one tanh.
    """

    def __init__(self, ground: GroundResistance, g_body: Vector) -> None:
        # Lateral contact velocities v_lat = L η (L: 4×m) and their generalized direction Lᵀ.
        self._lateral = g_body[1, :][None, :] + ground._wheel_x[:, None] * g_body[2, :][None, :]
        self._lateral_t = self._lateral.T.copy()
        self._spin = g_body[3:7, :]
        self._spin_t = self._spin.T.copy()
        self._mu_n = ground._mu_n
        self._c_v = ground._c_v
        self._inv_vs = ground._inv_vs
        self._rolling = ground._rolling
        self._load_arm = ground._loads * ground._r  # N·m per unit c_rr
        self._r = ground._r
        self._has_rolling = bool(ground._rolling.any())
        self._active = ground._active
        self._zero = np.zeros(g_body.shape[1])

    def __call__(self, eta: Vector) -> Vector:
        if not self._active:
            return self._zero.copy()
        v_lat = self._lateral @ eta
        out = self._lateral_t @ (self._mu_n * np.tanh(v_lat * self._inv_vs) + self._c_v * v_lat)
        if self._has_rolling:
            spin = self._spin @ eta
            out += self._spin_t @ (self._rolling * np.tanh(self._r * self._inv_vs * spin))
        return out

    def regressor(self, eta: Vector) -> Vector:
        """Y (m×2) with D*(η) = Y·(1, c_rr) for this model's lateral law and rolling shape.

        Column 0: the lateral resistance of the model (μ, c_v, v_s as configured), so a scale
        θ_lat on it is a scale on the whole lateral law; column 1: the rolling resistance per
        unit coefficient c_rr (N·m).  Used by the online ground estimation.
        """
        y = np.zeros((eta.shape[0], 2))
        if self._mu_n.any() or self._c_v:
            v_lat = self._lateral @ eta
            y[:, 0] = self._lateral_t @ (
                self._mu_n * np.tanh(v_lat * self._inv_vs) + self._c_v * v_lat
            )
        spin = self._spin @ eta
        y[:, 1] = self._spin_t @ (self._load_arm * np.tanh(self._r * self._inv_vs * spin))
        return y
