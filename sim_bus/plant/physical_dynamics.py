"""Equations of motion of the physical plant: a free planar body on four slipping tyres.

State (one Python list of floats): x, y (m, world), phi (rad, world), th1..th4 (rad), the body
twist vx, vy (m/s), omega (rad/s), the wheel rates w1..w4 (rad/s) and, when load transfer is on
(com_height > 0), the filtered CoM acceleration afx, afy (m/s^2, body frame).

No kinematic constraint: with nu = (vx, vy, omega), g_i = (1, 0, -y_i), l_i = (0, 1, x_i),

    M nu_dot + h(nu) = sum_i (Fx_i g_i + Fy_i l_i),
    Iw w_i_dot = tau_i - r Fx_i + tau_res_i,
    afx_dot, afy_dot = (sum_i (Fx_i, Fy_i) / mc - (afx, afy)) / tau_N,

with M, h(nu) the rigid-body terms of the ideal plant (CoM offset d, yaw inertia about (x, y)),
(Fx_i, Fy_i) from ``tyre`` at the slip velocities v_sx = g_i . nu - r w_i, v_sy = l_i . nu,
tau_res_i the rolling resistance + bearing friction and tau_i the applied motor torque (wheels
1 and 4; 0 on 2 and 3). Normal loads are the bilinear split of mc*g at the effective CoM
d - h*(afx, afy)/g (d itself when h = 0), clamped to the wheel support.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from sim_bus.parameters import PlantParameters
from sim_bus.physical_parameters import PhysicalParameters
from sim_bus.plant.integrate import rk4_stable_step
from sim_bus.plant.tyre import SERIES_LIMIT, spin_resistance_torque, tyre_force

BASE_STATE_SIZE = 14
LOAD_TRANSFER_STATE_SIZE = 16
TWIST = 7
WHEEL_RATE = 10
FILTERED_ACCELERATION = 14

_SERIES_LIMIT_SQUARED = SERIES_LIMIT * SERIES_LIMIT


@dataclass(frozen=True)
class ContactState:
    """Per-wheel contact quantities at one state (SI, body frame, wheels 1..4).

    longitudinal_slip v_sx and lateral_velocity v_sy (m/s); longitudinal_force Fx and
    lateral_force Fy (N, ground on vehicle); normal_load (N); resistance_torque (N*m, rolling
    resistance + bearing friction on the wheel spin).
    """

    longitudinal_slip: tuple[float, float, float, float]
    lateral_velocity: tuple[float, float, float, float]
    longitudinal_force: tuple[float, float, float, float]
    lateral_force: tuple[float, float, float, float]
    normal_load: tuple[float, float, float, float]
    resistance_torque: tuple[float, float, float, float]


def _four(values: Iterable[float]) -> tuple[float, float, float, float]:
    """Exactly four floats as a tuple (one per wheel)."""
    first, second, third, fourth = values
    return (float(first), float(second), float(third), float(fourth))


def bilinear_loads(
    params: PlantParameters, com_x: float, com_y: float
) -> tuple[float, float, float, float]:
    """Normal loads (N) of wheels 1..4 for mc*g with its centre at body (com_x, com_y) (m).

    The same split as ``PlantParameters.static_normal_loads`` (front share f, left share l),
    with f and l clamped to [0, 1]: a CoM beyond the support lifts wheels instead of giving a
    negative load (tipping itself is not modelled).
    """
    rear, front = min(params.wheel_x), max(params.wheel_x)
    front_share = min(1.0, max(0.0, (com_x - rear) / (front - rear)))
    left_share = min(1.0, max(0.0, (com_y + params.half_width) / (2.0 * params.half_width)))
    weight = params.chassis_mass * params.gravity
    return (
        weight * front_share * left_share,
        weight * (1.0 - front_share) * left_share,
        weight * (1.0 - front_share) * (1.0 - left_share),
        weight * front_share * (1.0 - left_share),
    )


class PhysicalDynamics:
    """Evaluates the unconstrained plant's state derivative for one parameter pair."""

    def __init__(self, params: PlantParameters, physical: PhysicalParameters) -> None:
        self.params = params
        self.physical = physical
        mc, r = params.chassis_mass, params.wheel_radius
        dx, dy = params.com_offset
        self.mass_matrix = np.array(
            [[mc, 0.0, -mc * dy], [0.0, mc, mc * dx], [-mc * dy, mc * dx, params.yaw_inertia]]
        )
        self._inverse = tuple(float(v) for v in np.linalg.inv(self.mass_matrix).ravel())
        self.load_transfer = physical.com_height > 0.0
        self.state_size = LOAD_TRANSFER_STATE_SIZE if self.load_transfer else BASE_STATE_SIZE
        self.static_loads = params.static_normal_loads()
        surface = physical.surface
        self._kx, self._ky = surface.longitudinal_stiffness, surface.lateral_stiffness
        self._cx2 = (self._kx / surface.mu) ** 2
        self._cy2 = (self._ky / surface.mu) ** 2
        self._rolling_per_load = surface.rolling_resistance * r
        self._static_spin_coulomb = tuple(
            self._rolling_per_load * n + physical.bearing_coulomb for n in self.static_loads
        )
        self._r_over_vs = r / physical.smoothing_velocity
        self._shift_per_acceleration = physical.com_height / params.gravity
        self._inv_tau_n = 1.0 / physical.load_transfer_time_constant_s
        self._geometry = tuple(zip(params.wheel_y, params.wheel_x, strict=True))
        self._hot_constants = (
            mc,
            r,
            1.0 / params.wheel_inertia,
            dx,
            dy,
            self._kx,
            self._ky,
            self._cx2,
            self._cy2,
            physical.bearing_viscous,
            self._r_over_vs,
        )

    # -- loads -----------------------------------------------------------------------------

    def normal_loads(self, state: Sequence[float]) -> tuple[float, float, float, float]:
        """Normal loads N_i (N) at ``state``: static, or shifted by the filtered acceleration."""
        if not self.load_transfer:
            return self.static_loads
        dx, dy = self.params.com_offset
        shift = self._shift_per_acceleration
        return bilinear_loads(
            self.params,
            dx - shift * state[FILTERED_ACCELERATION],
            dy - shift * state[FILTERED_ACCELERATION + 1],
        )

    # -- hot path --------------------------------------------------------------------------

    def derivative(self, state: Sequence[float], tau1: float, tau4: float) -> list[float]:
        """d(state)/dt for the applied torques tau1, tau4 (N*m) on wheels 1 and 4.

        Plain float arithmetic (the integrator calls this four times per substep).
        """
        (mc, r, inv_iw, dx, dy, kx, ky, cx2, cy2, viscous, r_over_vs) = self._hot_constants
        tanh, sqrt = math.tanh, math.sqrt
        phi, vx, vy, om = state[2], state[7], state[8], state[9]
        rates = state[WHEEL_RATE:BASE_STATE_SIZE]
        if self.load_transfer:
            loads = self.normal_loads(state)
            base, bearing = self._rolling_per_load, self.physical.bearing_coulomb
            coulombs: Sequence[float] = [base * n + bearing for n in loads]
        else:
            loads = self.static_loads
            coulombs = self._static_spin_coulomb
        fx_total = fy_total = moment = 0.0
        wheel_acc = []
        for (yi, xi), n, coulomb, w in zip(self._geometry, loads, coulombs, rates, strict=True):
            sx = vx - om * yi - r * w
            sy = vy + om * xi
            m2 = cx2 * sx * sx + cy2 * sy * sy
            if m2 < _SERIES_LIMIT_SQUARED:
                gain = n * (1.0 - m2 * (1.0 / 3.0 - m2 * (2.0 / 15.0)))
            else:
                u = sqrt(m2)
                gain = n * tanh(u) / u
            fx = -gain * kx * sx
            fy = -gain * ky * sy
            fx_total += fx
            fy_total += fy
            moment += xi * fy - yi * fx
            wheel_acc.append((-r * fx - coulomb * tanh(w * r_over_vs) - viscous * w) * inv_iw)
        wheel_acc[0] += tau1 * inv_iw
        wheel_acc[3] += tau4 * inv_iw
        mc_om = mc * om
        rx = fx_total + mc_om * (vy + om * dx)
        ry = fy_total - mc_om * (vx - om * dy)
        rw = moment - mc_om * (dx * vx + dy * vy)
        m0, m1, m2_, m3, m4, m5, m6, m7, m8 = self._inverse
        c, s = math.cos(phi), math.sin(phi)
        result = [
            vx * c - vy * s,
            vx * s + vy * c,
            om,
            *rates,
            m0 * rx + m1 * ry + m2_ * rw,
            m3 * rx + m4 * ry + m5 * rw,
            m6 * rx + m7 * ry + m8 * rw,
            *wheel_acc,
        ]
        if self.load_transfer:
            inv_tau = self._inv_tau_n
            result.append((fx_total / mc - state[FILTERED_ACCELERATION]) * inv_tau)
            result.append((fy_total / mc - state[FILTERED_ACCELERATION + 1]) * inv_tau)
        return result

    # -- reference evaluation (truth) ------------------------------------------------------

    def contacts(self, state: Sequence[float]) -> ContactState:
        """Slip, forces, loads and spin resistance of the four contacts at ``state``.

        Uses ``tyre.tyre_force`` and ``tyre.spin_resistance_torque`` (the reference law), so
        the tests can check the hot path against it.
        """
        p = self.params
        vx, vy, om = state[TWIST], state[TWIST + 1], state[TWIST + 2]
        rates = _four(state[WHEEL_RATE:BASE_STATE_SIZE])
        loads = self.normal_loads(state)
        slip_x = _four(
            vx - om * wy - p.wheel_radius * w for wy, w in zip(p.wheel_y, rates, strict=True)
        )
        slip_y = _four(vy + om * wx for wx in p.wheel_x)
        forces = [
            tyre_force(sx, sy, n, self.physical.surface)
            for sx, sy, n in zip(slip_x, slip_y, loads, strict=True)
        ]
        return ContactState(
            longitudinal_slip=slip_x,
            lateral_velocity=slip_y,
            longitudinal_force=_four(f[0] for f in forces),
            lateral_force=_four(f[1] for f in forces),
            normal_load=loads,
            resistance_torque=_four(
                spin_resistance_torque(w, n, p.wheel_radius, self.physical)
                for w, n in zip(rates, loads, strict=True)
            ),
        )

    # -- stability ---------------------------------------------------------------------------

    def velocity_jacobian_at_rest(self, loads: Sequence[float] | None = None) -> np.ndarray:
        """d(nu_dot, w_dot)/d(vx, vy, omega, w1..w4) (7x7, 1/s) at rest, for ``loads`` (N).

        At rest the tyre law has its largest slope (N*kappa per m/s, tanh(u)/u <= 1 and the
        tangent stiffness only softens with slip), the spin resistance its largest slope
        c_i = (c_rr*N*r + T_b)*r/v_s + c_b, and the gyroscopic terms h(nu) are quadratic, so
        this is the stiffest linearization of the velocity dynamics. Default: static loads.
        """
        p = self.params
        r, Iw = p.wheel_radius, p.wheel_inertia
        phys = self.physical
        chosen = self.static_loads if loads is None else tuple(loads)
        slip_x = np.zeros((4, 7))
        slip_y = np.zeros((4, 7))
        for i in range(4):
            slip_x[i, 0:3] = (1.0, 0.0, -p.wheel_y[i])
            slip_x[i, 3 + i] = -r
            slip_y[i, 0:3] = (0.0, 1.0, p.wheel_x[i])
        d_fx = -np.diag([n * self._kx for n in chosen]) @ slip_x
        d_fy = -np.diag([n * self._ky for n in chosen]) @ slip_y
        generalized = slip_x[:, 0:3].T @ d_fx + slip_y[:, 0:3].T @ d_fy
        jacobian = np.zeros((7, 7))
        jacobian[0:3] = np.linalg.solve(self.mass_matrix, generalized)
        for i in range(4):
            spin_slope = (
                phys.surface.rolling_resistance * chosen[i] * r + phys.bearing_coulomb
            ) * self._r_over_vs + phys.bearing_viscous
            jacobian[3 + i] = -r * d_fx[i] / Iw
            jacobian[3 + i, 3 + i] -= spin_slope / Iw
        return jacobian

    def worst_case_loads(self) -> list[tuple[float, float, float, float]]:
        """Load sets the step bound is checked at: static, plus, with load transfer, the four
        corners of the reachable effective-CoM box d +- h*mu (|CoM acceleration| <= mu*g
        because every horizontal force is a tyre force bounded by mu*N)."""
        sets = [self.static_loads]
        if self.load_transfer:
            dx, dy = self.params.com_offset
            reach = self.physical.com_height * self.physical.surface.mu
            for sign_x in (-1.0, 1.0):
                for sign_y in (-1.0, 1.0):
                    sets.append(
                        bilinear_loads(self.params, dx + sign_x * reach, dy + sign_y * reach)
                    )
        return sets

    def stable_step_limit(self) -> float:
        """Largest RK4 step (s) stable for every mode of the at-rest linearization.

        The minimum over ``worst_case_loads``; with load transfer also the filter mode
        -1/tau_N. The motor lag is integrated exactly (``PhysicalPlant``) and sets no bound.
        """
        limit = float("inf")
        for loads in self.worst_case_loads():
            eigenvalues = np.linalg.eigvals(self.velocity_jacobian_at_rest(loads))
            limit = min(limit, *(rk4_stable_step(complex(mu)) for mu in eigenvalues))
        if self.load_transfer:
            limit = min(limit, rk4_stable_step(complex(-self._inv_tau_n)))
        return limit
