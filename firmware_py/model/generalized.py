"""The SSMP model in generalized coordinates q = (x, y, φ, θ1..θ4): eq. (1)–(3) of the paper.

``A(q) q̇ = 0`` are the longitudinal no-slip constraints of the wheels in S; ``q̇ = G(q) η``;
``Q(q) q̈ + C(q, q̇) q̇ + D(q, q̇) = A(q)ᵀ λ + B u``.  These are reference implementations: clear,
general, used at construction time and by the tests that check the reduced model against them.
The control loop uses the constant matrices of :class:`firmware_py.model.reduced.ReducedModel`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from firmware_py.model.constraint_set import ConstraintSet
from firmware_py.model.ground import GroundResistance
from firmware_py.model.parameters import DRIVEN_WHEELS, SIDE_SIGN, WHEELS, PlatformParameters

Matrix = NDArray[np.float64]
Vector = NDArray[np.float64]

N_COORDINATES = 7
PHI = 2  # index of φ in q


def theta_index(wheel: int) -> int:
    """Index of θ_wheel in q (wheel 1 → 3 … wheel 4 → 6)."""
    return 2 + wheel


def body_to_world(phi: float) -> Matrix:
    """T(φ) with q̇ = T ν, ν = (vx, vy, ω, θ̇1..θ̇4) body quasi-velocities."""
    c, s = math.cos(phi), math.sin(phi)
    t = np.eye(N_COORDINATES)
    t[0, 0], t[0, 1], t[1, 0], t[1, 1] = c, -s, s, c
    return t


def constraint_matrix(params: PlatformParameters, s: ConstraintSet, q: Vector) -> Matrix:
    """A(q), l×7: one row ``(cos φ, sin φ, s_i b, 0…, −r at θi, …)`` per wheel of S."""
    c, sn = math.cos(q[PHI]), math.sin(q[PHI])
    a = np.zeros((len(s.wheels), N_COORDINATES))
    for row, wheel in enumerate(s.wheels):
        a[row, 0], a[row, 1] = c, sn
        a[row, PHI] = SIDE_SIGN[wheel] * params.half_width
        a[row, theta_index(wheel)] = -params.wheel_radius
    return a


def body_velocity_basis(params: PlatformParameters, s: ConstraintSet) -> Matrix:
    """G_body (7×m): ν = G_body η.

    η1: forward speed (vx = r·η1), η2: yaw (ω = r·η2), η3: lateral slip (vy = −r·η3), then one
    longitudinal slip rate per free wheel k (θ̇k = η1 + s_k·b·η2 + η_k).  All η in rad/s.
    """
    r, b = params.wheel_radius, params.half_width
    g = np.zeros((N_COORDINATES, s.dof))
    g[0, 0] = r
    g[1, 2] = -r
    g[2, 1] = r
    for wheel in WHEELS:
        g[theta_index(wheel), 0] = 1.0
        g[theta_index(wheel), 1] = SIDE_SIGN[wheel] * b
    for column, wheel in enumerate(s.free_wheels, start=3):
        g[theta_index(wheel), column] = 1.0
    return g


def velocity_basis(params: PlatformParameters, s: ConstraintSet, q: Vector) -> Matrix:
    """G(q) (7×m) with A(q) G(q) = 0: the paper's G (its rows 1–3 carry r cos φ, r sin φ, …)."""
    return body_to_world(q[PHI]) @ body_velocity_basis(params, s)


def velocity_basis_dphi(params: PlatformParameters, s: ConstraintSet, q: Vector) -> Matrix:
    """∂G/∂φ (G depends on q only through φ), so Ġ = ∂G/∂φ · φ̇."""
    c, sn = math.cos(q[PHI]), math.sin(q[PHI])
    dt = np.zeros((N_COORDINATES, N_COORDINATES))
    dt[0, 0], dt[0, 1], dt[1, 0], dt[1, 1] = -sn, -c, c, -sn
    return dt @ body_velocity_basis(params, s)


def mass_matrix(params: PlatformParameters, q: Vector) -> Matrix:
    """Q(q) from T = ½ mc |d/dt(p + R(φ)d)|² + ½ (Icw − mc|d|²) φ̇² + ½ Iw Σ θ̇i²."""
    m = params.chassis_mass
    dx, dy = params.com_offset
    c, sn = math.cos(q[PHI]), math.sin(q[PHI])
    mq = np.zeros((N_COORDINATES, N_COORDINATES))
    mq[0, 0] = mq[1, 1] = m
    mq[0, 2] = mq[2, 0] = -m * (dx * sn + dy * c)
    mq[1, 2] = mq[2, 1] = m * (dx * c - dy * sn)
    mq[2, 2] = params.yaw_inertia
    for wheel in WHEELS:
        mq[theta_index(wheel), theta_index(wheel)] = params.wheel_inertia
    return mq


def mass_matrix_dphi(params: PlatformParameters, q: Vector) -> Matrix:
    """∂Q/∂φ (the only coordinate Q depends on)."""
    m = params.chassis_mass
    dx, dy = params.com_offset
    c, sn = math.cos(q[PHI]), math.sin(q[PHI])
    dq = np.zeros((N_COORDINATES, N_COORDINATES))
    dq[0, 2] = dq[2, 0] = -m * (dx * c - dy * sn)
    dq[1, 2] = dq[2, 1] = -m * (dx * sn + dy * c)
    return dq


def coriolis_matrix(params: PlatformParameters, q: Vector, qdot: Vector) -> Matrix:
    """C(q, q̇) from the Christoffel symbols of Q (so Q̇ − 2C is skew-symmetric).

    With Q depending on φ alone, C_kj = ½(∂Q_kj φ̇ + δ_jφ (∂Q q̇)_k − δ_kφ (∂Q q̇)_j).
    """
    dq = mass_matrix_dphi(params, q)
    dq_qdot = dq @ qdot
    c = 0.5 * dq * qdot[PHI]
    c[:, PHI] += 0.5 * dq_qdot
    c[PHI, :] -= 0.5 * dq_qdot
    return c


def input_matrix() -> Matrix:
    """B (7×2): u = (τ1, τ4) acts on θ1 and θ4."""
    b = np.zeros((N_COORDINATES, 2))
    for column, wheel in enumerate(DRIVEN_WHEELS):
        b[theta_index(wheel), column] = 1.0
    return b


def resistance(ground: GroundResistance, q: Vector, qdot: Vector) -> Vector:
    """D(q, q̇) in generalized coordinates (N, N, N·m, wheel torques N·m)."""
    t = body_to_world(q[PHI])
    nu = t.T @ qdot
    return t @ ground.body_resistance(nu)


def constrained_acceleration(
    params: PlatformParameters,
    s: ConstraintSet,
    ground: GroundResistance,
    q: Vector,
    qdot: Vector,
    u: Vector,
) -> tuple[Vector, Vector]:
    """Solve eq. (2) with A q̈ + Ȧ q̇ = 0 for (q̈, λ): the full constrained 7-DOF model.

    Used as the reference against which the reduced model is checked.
    """
    mq = mass_matrix(params, q)
    a = constraint_matrix(params, s, q)
    # Ȧ: only the cos φ, sin φ entries depend on q (through φ).
    adot = np.zeros_like(a)
    adot[:, 0] = -math.sin(q[PHI]) * qdot[PHI]
    adot[:, 1] = math.cos(q[PHI]) * qdot[PHI]
    rhs_dyn = (
        input_matrix() @ u - coriolis_matrix(params, q, qdot) @ qdot - resistance(ground, q, qdot)
    )
    n_con = a.shape[0]
    kkt = np.zeros((N_COORDINATES + n_con, N_COORDINATES + n_con))
    kkt[:N_COORDINATES, :N_COORDINATES] = mq
    kkt[:N_COORDINATES, N_COORDINATES:] = -a.T
    kkt[N_COORDINATES:, :N_COORDINATES] = a
    rhs = np.concatenate([rhs_dyn, -adot @ qdot])
    sol = np.linalg.solve(kkt, rhs)
    return sol[:N_COORDINATES], sol[N_COORDINATES:]
