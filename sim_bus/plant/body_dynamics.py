"""Closed-form body-frame reduction of the constrained plant (the integrated fast path).

State (14 floats, one Python list): x, y (m, world), phi (rad, world), th1..th4 (rad), then the
body-frame twist vx, vy (m/s), omega (rad/s) and the wheel rates w1..w4 (rad/s).

With nu = (vx, vy, omega) the chassis equations (the world-frame Lagrangian rotated into the body
frame, see docs/plant-ideal.md) are

    M nu_dot + h(nu) = sum_{i in S} lambda_i g_i + sum_i F_i l_i,
    M = [[mc, 0, -mc dy], [0, mc, mc dx], [-mc dy, mc dx, Icw]],
    h = mc (-omega vy - omega^2 dx, omega vx - omega^2 dy, omega (dx vx + dy vy)),
    g_i = (1, 0, -y_i), l_i = (0, 1, x_i),

the wheels  Iw w_i_dot = tau_i + tau_rr_i - r lambda_i  (lambda_i = 0 for i not in S), and the
stabilised differentiated constraints  r w_i_dot = g_i . nu_dot + k res_i  (res_i = g_i . nu -
r w_i, k the Baumgarte rate). Eliminating lambda gives the constant reduced mass matrix
M_S = M + (Iw/r^2) sum_S g_i g_i^T, inverted once, so one evaluation is a few dozen float ops.
The body-frame residual res_i is linear in the state with constant coefficients, so RK4 keeps
it exactly on its decay law (round-off only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim_bus.parameters import PlantParameters
from sim_bus.plant.constraint_set import parse_constraint_set
from sim_bus.plant.contact import lateral_force, rolling_resistance_torque
from sim_bus.plant.integrate import rk4_stable_step

STATE_SIZE = 14
TWIST = 7
WHEEL_RATE = 10


@dataclass(frozen=True)
class BodyAccelerations:
    """Everything the dynamics produce at one state (SI, body frame).

    twist_rate: (vx_dot, vy_dot, omega_dot); wheel_acceleration: 4 (rad/s^2);
    multipliers: lambda_i (N) for the wheels of S in ascending order (longitudinal ground force,
    body x); lateral_velocity / lateral_force: 4 contacts (m/s, N); rolling_torque: 4 (N*m);
    constraint_residual: res_i (m/s) for the wheels of S.
    """

    twist_rate: tuple[float, float, float]
    wheel_acceleration: tuple[float, float, float, float]
    multipliers: tuple[float, ...]
    lateral_velocity: tuple[float, float, float, float]
    lateral_force: tuple[float, float, float, float]
    rolling_torque: tuple[float, float, float, float]
    constraint_residual: tuple[float, ...]


class BodyFrameDynamics:
    """Evaluates the stabilised constrained dynamics for one parameter set and constraint set."""

    def __init__(
        self, params: PlantParameters, constraint_set: str | Sequence[int], baumgarte: float
    ) -> None:
        self.params = params
        self.constraint_set = parse_constraint_set(constraint_set)
        self.baumgarte = float(baumgarte)
        mc, r, Iw = params.chassis_mass, params.wheel_radius, params.wheel_inertia
        dx, dy = params.com_offset
        self.mass_matrix = np.array(
            [[mc, 0.0, -mc * dy], [0.0, mc, mc * dx], [-mc * dy, mc * dx, params.yaw_inertia]]
        )
        reduced = self.mass_matrix.copy()
        for wheel in self.constraint_set:
            g = np.array([1.0, 0.0, -params.wheel_y[wheel - 1]])
            reduced += (Iw / (r * r)) * np.outer(g, g)
        self.reduced_mass_matrix = reduced
        inverse = np.linalg.inv(reduced)
        self._inverse = tuple(float(value) for value in inverse.ravel())
        self._loads = params.static_normal_loads()
        surface = params.surface
        self._wheel_x = tuple(params.wheel_x)
        self._coulomb = tuple(surface.lateral_friction_coefficient * n for n in self._loads)
        self._rolling = tuple(surface.rolling_resistance * n * r for n in self._loads)
        self._has_rolling = surface.rolling_resistance > 0.0
        self._constrained = tuple(
            (wheel - 1, params.wheel_y[wheel - 1]) for wheel in self.constraint_set
        )
        self._free = tuple(i for i in range(4) if i + 1 not in self.constraint_set)
        inv_vs = 1.0 / surface.smoothing_velocity
        self._chassis_constants = (
            mc,
            dx,
            dy,
            inv_vs,
            surface.lateral_viscous,
            *self._wheel_x,
            *self._coulomb,
        )
        self._wheel_constants = (
            1.0 / r,
            1.0 / Iw,
            Iw * self.baumgarte / (r * r),
            self.baumgarte / r,
            r,
            r * inv_vs,
        )

    def derivative(self, state: Sequence[float], tau1: float, tau4: float) -> list[float]:
        """d(state)/dt (14 floats) for the held torques tau1, tau4 (N*m) on wheels 1 and 4.

        Hot path of the integrator: plain float arithmetic, no allocation beyond the result.
        """
        (mc, dx, dy, inv_vs, cv, x1, x2, x3, x4, c1, c2, c3, c4) = self._chassis_constants
        inv_r, inv_iw, stab, k_over_r, r, r_over_vs = self._wheel_constants
        tanh = math.tanh
        phi, vx, vy, om = state[2], state[7], state[8], state[9]
        rates = state[WHEEL_RATE:STATE_SIZE]
        v1, v2, v3, v4 = vy + om * x1, vy + om * x2, vy + om * x3, vy + om * x4
        f1 = -(c1 * tanh(v1 * inv_vs) + cv * v1)
        f2 = -(c2 * tanh(v2 * inv_vs) + cv * v2)
        f3 = -(c3 * tanh(v3 * inv_vs) + cv * v3)
        f4 = -(c4 * tanh(v4 * inv_vs) + cv * v4)
        if self._has_rolling:
            k1, k2, k3, k4 = self._rolling
            spin = [
                tau1 - k1 * tanh(rates[0] * r_over_vs),
                -k2 * tanh(rates[1] * r_over_vs),
                -k3 * tanh(rates[2] * r_over_vs),
                tau4 - k4 * tanh(rates[3] * r_over_vs),
            ]
        else:
            spin = [tau1, 0.0, 0.0, tau4]
        mc_om = mc * om
        rx = mc_om * (vy + om * dx)
        ry = f1 + f2 + f3 + f4 - mc_om * (vx - om * dy)
        rw = f1 * x1 + f2 * x2 + f3 * x3 + f4 * x4 - mc_om * (dx * vx + dy * vy)
        residuals = []
        for i, yi in self._constrained:
            res = vx - om * yi - r * rates[i]
            drive = spin[i] * inv_r - stab * res
            rx += drive
            rw -= yi * drive
            residuals.append(res)
        m0, m1, m2, m3, m4, m5, m6, m7, m8 = self._inverse
        ax = m0 * rx + m1 * ry + m2 * rw
        ay = m3 * rx + m4 * ry + m5 * rw
        aw = m6 * rx + m7 * ry + m8 * rw
        wheel_acc = [torque * inv_iw for torque in spin]
        for (i, yi), res in zip(self._constrained, residuals, strict=True):
            wheel_acc[i] = (ax - yi * aw) * inv_r + k_over_r * res
        c, s = math.cos(phi), math.sin(phi)
        return [vx * c - vy * s, vx * s + vy * c, om, *rates, ax, ay, aw, *wheel_acc]

    def accelerations(self, state: Sequence[float], tau1: float, tau4: float) -> BodyAccelerations:
        """All force and acceleration quantities at ``state`` with torques tau1, tau4 (N*m).

        Contact forces come from ``contact`` (the reference law); the multipliers from the wheel
        equations lambda_i = (tau_i + tau_rr_i - Iw w_i_dot) / r.
        """
        p = self.params
        r, Iw = p.wheel_radius, p.wheel_inertia
        rate = self.derivative(state, tau1, tau4)
        vx, vy, om = state[TWIST], state[TWIST + 1], state[TWIST + 2]
        rates = state[WHEEL_RATE:STATE_SIZE]
        v_lat = tuple(vy + om * x for x in p.wheel_x)
        f_lat = tuple(
            lateral_force(v, n, p.surface) for v, n in zip(v_lat, self._loads, strict=True)
        )
        t_rr = tuple(
            rolling_resistance_torque(w, n, r, p.surface)
            for w, n in zip(rates, self._loads, strict=True)
        )
        torques = (tau1, 0.0, 0.0, tau4)
        wheel_acc = tuple(rate[WHEEL_RATE:STATE_SIZE])
        multipliers = tuple(
            (torques[i] + t_rr[i] - Iw * wheel_acc[i]) / r for i, _ in self._constrained
        )
        residuals = tuple(vx - om * yi - r * rates[i] for i, yi in self._constrained)
        return BodyAccelerations(
            twist_rate=(rate[TWIST], rate[TWIST + 1], rate[TWIST + 2]),
            wheel_acceleration=wheel_acc,
            multipliers=multipliers,
            lateral_velocity=v_lat,
            lateral_force=f_lat,
            rolling_torque=t_rr,
            constraint_residual=residuals,
        )

    @property
    def normal_loads(self) -> tuple[float, float, float, float]:
        """Static normal loads N_i (N) of wheels 1..4."""
        return self._loads

    def velocity_jacobian_at_rest(self) -> np.ndarray:
        """d(twist_rate, wheel_acceleration)/d(vx, vy, omega, w1..w4) (7x7, 1/s) at rest.

        At rest every tanh has its largest slope (mu N / v_s) and the gyroscopic terms are
        quadratic, so this is the stiffest linearization the plant ever has. Lateral damping
        k_i = mu N_i / v_s + c_v, rolling damping kr_i = c_rr N_i r^2 / v_s (N*m*s/rad):
        M_S nu_dot = -sum_i k_i l_i l_i^T nu - sum_S g_i (kr_i w_i / r + (Iw k / r^2) res_i).
        """
        p = self.params
        r, Iw, k = p.wheel_radius, p.wheel_inertia, self.baumgarte
        vs = p.surface.smoothing_velocity
        lateral = [c / vs + p.surface.lateral_viscous for c in self._coulomb]
        rolling = [c * r / vs for c in self._rolling]
        force = np.zeros((3, 7))  # chassis generalized force per unit velocity
        for i in range(4):
            lever = np.array([0.0, 1.0, p.wheel_x[i]])
            force[:, 0:3] -= lateral[i] * np.outer(lever, lever)
        residual_rows = []
        for i, yi in self._constrained:
            g = np.array([1.0, 0.0, -yi])
            residual = np.zeros(7)
            residual[0:3] = g
            residual[3 + i] = -r
            residual_rows.append((i, g, residual))
            force[:, 3 + i] -= g * rolling[i] / r
            force -= (Iw * k / (r * r)) * np.outer(g, residual)
        jacobian = np.zeros((7, 7))
        jacobian[0:3] = np.linalg.solve(self.reduced_mass_matrix, force)
        for i in self._free:
            jacobian[3 + i, 3 + i] = -rolling[i] / Iw
        for i, g, residual in residual_rows:
            jacobian[3 + i] = (g @ jacobian[0:3] + k * residual) / r
        return jacobian

    def stable_step_limit(self) -> float:
        """Largest RK4 step (s) that is stable for every mode of the at-rest linearization."""
        eigenvalues = np.linalg.eigvals(self.velocity_jacobian_at_rest())
        return min(rk4_stable_step(complex(mu)) for mu in eigenvalues)
