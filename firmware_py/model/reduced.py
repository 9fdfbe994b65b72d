"""The model in auxiliary velocities, eq. (4): ``Q* η̇ + C* η + D* = B* u``, for a general S.

With the paper's G the reduced model is invariant under planar rigid motions (η are body-fixed
velocities), so Q* and B* are constant and C*(η) = φ̇·C₁ with a constant skew C₁, φ̇ = r·η2.
All three are *computed* here from the generalized model (Q*, C* = Gᵀ(QĠ + CG), B* = GᵀB) at
φ = 0 once, at construction; nothing is typed in per constraint set.  D* = G_bodyᵀ D_body(G_body η).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from firmware_py.model import generalized as gen
from firmware_py.model.constraint_set import ConstraintSet
from firmware_py.model.ground import GroundResistance
from firmware_py.model.parameters import DRIVEN_WHEELS, SIDE_SIGN, WHEELS, PlatformParameters

Matrix = NDArray[np.float64]
Vector = NDArray[np.float64]

N_KINEMATIC = 2  # η1, η2: the unicycle velocities Samson's law prescribes


@dataclass(frozen=True, slots=True)
class FactitiousInput:
    """One factitious input: a generalized force direction that does not exist on the vehicle."""

    name: str
    column: Vector  # its column of B*e (m entries)


class ReducedModel:
    """Q*, C*, B*, D* and the factitious extension B*e of one constraint set."""

    def __init__(self, params: PlatformParameters, constraint_set: ConstraintSet) -> None:
        self.params = params
        self.constraint_set = constraint_set
        self.m = constraint_set.dof
        self.ground = GroundResistance(params)
        self.g_body = gen.body_velocity_basis(params, constraint_set)
        q0 = np.zeros(gen.N_COORDINATES)
        g0 = gen.velocity_basis(params, constraint_set, q0)
        self.q_star = g0.T @ gen.mass_matrix(params, q0) @ g0
        self.b_star = g0.T @ gen.input_matrix()
        self.c_unit = self._coriolis_per_unit_yaw_rate(q0, g0)
        self.factitious = _choose_factitious_inputs(constraint_set, self.b_star, self.g_body)
        self.b_star_e = np.column_stack([self.b_star, *(f.column for f in self.factitious)])
        self.b_star_e_inv = np.linalg.inv(self.b_star_e)
        self._eta_from_body = self._body_to_eta_matrix()
        self._reduced_resistance = self.ground.reduced(self.g_body)

    def _coriolis_per_unit_yaw_rate(self, q0: Vector, g0: Matrix) -> Matrix:
        """C₁ with C*(q, q̇) = φ̇·C₁, from C* = Gᵀ(QĠ + CG) evaluated with φ̇ = 1."""
        eta = np.zeros(self.m)
        eta[1] = 1.0 / self.params.wheel_radius  # φ̇ = r·η2 = 1
        qdot = g0 @ eta
        gdot = gen.velocity_basis_dphi(self.params, self.constraint_set, q0) * qdot[gen.PHI]
        mq = gen.mass_matrix(self.params, q0)
        cq = gen.coriolis_matrix(self.params, q0, qdot)
        return g0.T @ (mq @ gdot + cq @ g0)

    # --- state maps --------------------------------------------------------------------------
    def auxiliary_velocity(self, q: Vector, qdot: Vector) -> Vector:
        """η (rad/s) from (q, q̇); exact when q̇ satisfies the constraints of S."""
        nu = gen.body_to_world(q[gen.PHI]).T @ qdot
        return self.auxiliary_from_body(nu)

    def _body_to_eta_matrix(self) -> Matrix:
        """E (m×7) with η = E ν: η1 = vx/r, η2 = ω/r, η3 = −vy/r, ηk = θ̇k − (η1 + s_k·b·η2).

        The chassis velocities come from the chassis twist and the free-wheel slips from the
        wheel rates; E·G_body = I.
        """
        r, b = self.params.wheel_radius, self.params.half_width
        e = np.zeros((self.m, gen.N_COORDINATES))
        e[0, 0] = 1.0 / r
        e[1, 2] = 1.0 / r
        e[2, 1] = -1.0 / r
        for row, wheel in enumerate(self.constraint_set.free_wheels, start=3):
            e[row, gen.theta_index(wheel)] = 1.0
            e[row, 0] = -1.0 / r
            e[row, 2] = -SIDE_SIGN[wheel] * b / r
        return e

    def auxiliary_from_body(self, nu: Vector) -> Vector:
        """η (rad/s) from body quasi-velocities ν = (vx, vy, ω, θ̇1..θ̇4)."""
        return self._eta_from_body @ nu

    def body_velocity(self, eta: Vector) -> Vector:
        """ν = G_body η."""
        return self.g_body @ eta

    # --- dynamics terms ----------------------------------------------------------------------
    def coriolis(self, eta: Vector) -> Matrix:
        """C*(η) = φ̇·C₁ with φ̇ = r·η2 (skew-symmetric)."""
        return (self.params.wheel_radius * eta[1]) * self.c_unit

    def resistance(self, eta: Vector) -> Vector:
        """D*(η) = G_bodyᵀ D_body(G_body η)."""
        return self._reduced_resistance(eta)

    def resistance_regressor(self, eta: Vector) -> Matrix:
        """Y (m×2): D*(η) = Y·(θ_lat, c_rr) with θ_lat = 1 and c_rr the configured coefficient."""
        return self._reduced_resistance.regressor(eta)

    def acceleration(self, eta: Vector, u: Vector) -> Vector:
        """η̇ of the reduced model under the real inputs u = (τ1, τ4)."""
        rhs = self.b_star @ u - self.coriolis(eta) @ eta - self.resistance(eta)
        return np.linalg.solve(self.q_star, rhs)

    def velocity_labels(self) -> tuple[str, ...]:
        labels = ["eta1 forward (vx = r·eta1)", "eta2 yaw (omega = r·eta2)", "eta3 lateral slip"]
        labels += [
            f"eta{i} wheel {w} slip" for i, w in enumerate(self.constraint_set.free_wheels, 4)
        ]
        return tuple(labels)


def _choose_factitious_inputs(
    s: ConstraintSet, b_star: Matrix, g_body: Matrix
) -> tuple[FactitiousInput, ...]:
    """Pick m − 2 generalized force directions that make B*e = [B* | B*v] invertible.

    Candidates, in order of preference: a lateral force on the chassis (the paper's column
    (0, 0, r)), torques on the free non-driven wheels (the paper's wheel columns), torques on the
    constrained non-driven wheels, a yaw moment, a longitudinal force.  A candidate is kept when it
    raises the rank.  Whether the factitious equations are solvable does not depend on this choice
    (see :mod:`firmware_py.model.feasibility`).
    """
    m = s.dof
    non_driven = [w for w in WHEELS if w not in DRIVEN_WHEELS]
    ordered = [w for w in non_driven if w in s.free_wheels] + [
        w for w in non_driven if w in s.wheels
    ]
    candidates: list[tuple[str, Vector]] = [("lateral force", -g_body[1, :])]
    candidates += [(f"wheel {w} torque", g_body[gen.theta_index(w), :]) for w in ordered]
    candidates += [("yaw moment", g_body[2, :]), ("longitudinal force", g_body[0, :])]
    chosen: list[FactitiousInput] = []
    current = b_star
    for name, column in candidates:
        if len(chosen) == m - N_KINEMATIC:
            break
        trial = np.column_stack([current, column])
        if np.linalg.matrix_rank(trial) > np.linalg.matrix_rank(current):
            chosen.append(FactitiousInput(name, column.copy()))
            current = trial
    if len(chosen) != m - N_KINEMATIC:
        raise ArithmeticError(f"no invertible factitious extension for set {s.label}")
    return tuple(chosen)
