"""World-frame constrained Lagrangian model of the plant: Q, C, A, Adot, D, B and the KKT solve.

Generalized coordinates q = (x, y, phi, th1, th2, th3, th4): (x, y) world position (m) of the
body reference point, phi heading (rad, world frame, CCW), th_i wheel spin angles (rad). The
equations of motion are

    Q(q) qdd + C(q, qd) qd + D(q, qd) = A(q)^T lambda + B u,     A(q) qd = 0,

with T = 1/2 mc |d/dt(p + R(phi) d)|^2 + 1/2 (Icw - mc|d|^2) phid^2 + 1/2 Iw sum th_i_d^2.
This is the reference derivation of the simulator (numpy, 7x7, clear rather than fast); the
integrated plant uses the equivalent body-frame reduction in ``body_dynamics`` and the tests
check that both give the same accelerations and multipliers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from sim_bus.parameters import PlantParameters
from sim_bus.plant.contact import lateral_force, rolling_resistance_torque

COORDINATES = 7
PHI = 2
FIRST_WHEEL = 3
DRIVEN_WHEELS: tuple[int, int] = (1, 4)

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]


def _com_lever(params: PlantParameters, phi: float) -> Vector:
    """w(phi) = R(phi) J d (m): d/dphi of the world-frame CoM offset R(phi) d."""
    dx, dy = params.com_offset
    c, s = np.cos(phi), np.sin(phi)
    return np.array([-dy * c - dx * s, -dy * s + dx * c])


def mass_matrix(params: PlantParameters, q: Vector) -> Matrix:
    """Inertia matrix Q(q) (7x7, SI): T = 1/2 qd^T Q qd."""
    mc = params.chassis_mass
    lever = _com_lever(params, float(q[PHI]))
    Q = np.zeros((COORDINATES, COORDINATES))
    Q[0, 0] = Q[1, 1] = mc
    Q[0:2, PHI] = Q[PHI, 0:2] = mc * lever
    Q[PHI, PHI] = params.yaw_inertia
    Q[FIRST_WHEEL:, FIRST_WHEEL:] = params.wheel_inertia * np.eye(4)
    return Q


def mass_matrix_phi_derivative(params: PlantParameters, q: Vector) -> Matrix:
    """dQ/dphi (7x7); every other partial derivative of Q vanishes."""
    mc = params.chassis_mass
    dx, dy = params.com_offset
    c, s = np.cos(float(q[PHI])), np.sin(float(q[PHI]))
    dlever = np.array([dy * s - dx * c, -dy * c - dx * s])  # = -R(phi) d
    P = np.zeros((COORDINATES, COORDINATES))
    P[0:2, PHI] = P[PHI, 0:2] = mc * dlever
    return P


def coriolis_matrix(params: PlantParameters, q: Vector, qdot: Vector) -> Matrix:
    """C(q, qd) from the Christoffel symbols of Q.

    C_kj = sum_i 1/2 (d_i Q_kj + d_j Q_ki - d_k Q_ij) qd_i. With only d_phi Q = P non-zero:
    C = 1/2 (phid P + (P qd) e_phi^T - e_phi (P qd)^T), so Qdot - 2C is skew-symmetric.
    """
    P = mass_matrix_phi_derivative(params, q)
    Pq = P @ qdot
    C = 0.5 * float(qdot[PHI]) * P
    C[:, PHI] += 0.5 * Pq
    C[PHI, :] -= 0.5 * Pq
    return C


def constraint_matrix(params: PlantParameters, constraint_set: Sequence[int], q: Vector) -> Matrix:
    """Pfaffian A(q) (|S| x 7): row of wheel i is (cos phi, sin phi, -wheel_y_i, ..., -r, ...)."""
    c, s = np.cos(float(q[PHI])), np.sin(float(q[PHI]))
    A = np.zeros((len(constraint_set), COORDINATES))
    for row, wheel in enumerate(constraint_set):
        A[row, 0:3] = (c, s, -params.wheel_y[wheel - 1])
        A[row, FIRST_WHEEL + wheel - 1] = -params.wheel_radius
    return A


def constraint_matrix_rate(
    params: PlantParameters, constraint_set: Sequence[int], q: Vector, qdot: Vector
) -> Matrix:
    """dA/dt (|S| x 7): every row is phid (-sin phi, cos phi, 0, ...)."""
    phi, phidot = float(q[PHI]), float(qdot[PHI])
    Adot = np.zeros((len(constraint_set), COORDINATES))
    Adot[:, 0] = -np.sin(phi) * phidot
    Adot[:, 1] = np.cos(phi) * phidot
    return Adot


def input_matrix() -> Matrix:
    """B (7x2): tau1 acts on th1, tau4 on th4."""
    B = np.zeros((COORDINATES, 2))
    B[FIRST_WHEEL + DRIVEN_WHEELS[0] - 1, 0] = 1.0
    B[FIRST_WHEEL + DRIVEN_WHEELS[1] - 1, 1] = 1.0
    return B


def contact_lateral_velocities(params: PlantParameters, q: Vector, qdot: Vector) -> Vector:
    """Body-y velocity (m/s) of the four contact points: vy + omega * wheel_x_i."""
    phi = float(q[PHI])
    vy = -np.sin(phi) * qdot[0] + np.cos(phi) * qdot[1]
    return vy + float(qdot[PHI]) * np.asarray(params.wheel_x)


def resistance_vector(params: PlantParameters, q: Vector, qdot: Vector) -> Vector:
    """D(q, qd) (7), the wheel-ground resistance on the left side of the equations.

    The lateral force F_i at contact i has the virtual-power Jacobian d(v_lat_i)/d(qd) =
    (-sin phi, cos phi, wheel_x_i, 0...), so D_(x,y,phi) = -sum F_i (-sin phi, cos phi, x_i);
    the rolling torque gives D_th_i = -tau_rr_i.
    """
    phi = float(q[PHI])
    c, s = np.cos(phi), np.sin(phi)
    loads = params.static_normal_loads()
    v_lat = contact_lateral_velocities(params, q, qdot)
    D = np.zeros(COORDINATES)
    for wheel in range(4):
        force = lateral_force(float(v_lat[wheel]), loads[wheel], params.surface)
        D[0:3] -= force * np.array([-s, c, params.wheel_x[wheel]])
        D[FIRST_WHEEL + wheel] = -rolling_resistance_torque(
            float(qdot[FIRST_WHEEL + wheel]), loads[wheel], params.wheel_radius, params.surface
        )
    return D


def kkt_accelerations(
    params: PlantParameters,
    constraint_set: Sequence[int],
    q: Vector,
    qdot: Vector,
    torques: Vector,
    baumgarte: float = 0.0,
) -> tuple[Vector, Vector]:
    """Solve the augmented system for (qdd, lambda).

    [ Q  -A^T ] [ qdd    ]   [ B u - C qd - D           ]
    [ A   0   ] [ lambda ] = [ -Adot qd - baumgarte A qd ]

    The second row is the differentiated constraint with a velocity-level stabilisation that
    makes the residual A qd decay at ``baumgarte`` (1/s). lambda_i is the longitudinal ground
    force (N, body x) at wheel i.
    """
    Q = mass_matrix(params, q)
    C = coriolis_matrix(params, q, qdot)
    A = constraint_matrix(params, constraint_set, q)
    Adot = constraint_matrix_rate(params, constraint_set, q, qdot)
    D = resistance_vector(params, q, qdot)
    rows = len(constraint_set)
    system = np.zeros((COORDINATES + rows, COORDINATES + rows))
    system[:COORDINATES, :COORDINATES] = Q
    system[:COORDINATES, COORDINATES:] = -A.T
    system[COORDINATES:, :COORDINATES] = A
    rhs = np.concatenate(
        (input_matrix() @ torques - C @ qdot - D, -Adot @ qdot - baumgarte * (A @ qdot))
    )
    solution = np.linalg.solve(system, rhs)
    return solution[:COORDINATES], solution[COORDINATES:]
