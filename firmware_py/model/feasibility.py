"""Which constraint sets the factitious-force method can use, decided from the model itself.

The dynamic law needs ``u_v = 0`` for the m − 2 factitious entries of
``ue = B*e⁻¹ h`` with ``h = Q* η̇r + C* ηr + D* − Kd eη``.  ``u_v = 0`` holds exactly when h lies in
the span of the real input columns B*, i.e. ``N h = 0`` for a basis N ((m−2)×m) of the left null
space of B*.  Only the reference accelerations of the *extra* velocities (η3 and the free-wheel
slips) are free, so the implicit equations can be solved for them iff
``∂u_v/∂η̇_x,r ∝ N Q*[:, x]`` ((m−2)×(m−2)) has full rank.  This does not depend on which factitious
columns extend B*.  Independently, the chassis is actuated iff some row of Q*⁻¹B* for η1..η3 is
non-zero.  Q* and B* are constant (SE(2) symmetry), so the verdict holds for every state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from firmware_py.model.constraint_set import ConstraintSet, all_constraint_sets
from firmware_py.model.parameters import PlatformParameters
from firmware_py.model.reduced import N_KINEMATIC, ReducedModel

Matrix = NDArray[np.float64]

RANK_TOLERANCE = 1e-9


class InfeasibleConstraintSet(ValueError):
    """The factitious-force method cannot be built on this constraint set."""


@dataclass(frozen=True, slots=True)
class Feasibility:
    """The verdict for one constraint set."""

    label: str
    m: int
    factitious_count: int
    equation_rank: int  # rank of ∂u_v/∂η̇_x,r
    chassis_actuated: bool
    factitious_inputs: tuple[str, ...]

    @property
    def solvable(self) -> bool:
        return self.chassis_actuated and self.equation_rank == self.factitious_count

    @property
    def reason(self) -> str:
        if self.solvable:
            return "solvable"
        parts = []
        if self.equation_rank < self.factitious_count:
            parts.append(
                f"the factitious equations u_v = 0 cannot be solved for the extra reference "
                f"accelerations (rank {self.equation_rank} of {self.factitious_count})"
            )
        if not self.chassis_actuated:
            parts.append("the chassis is unactuated (rows eta1..eta3 of Q*^-1 B* are zero)")
        return "; ".join(parts)


def left_null_space(b: Matrix) -> Matrix:
    """An orthonormal basis N of {n : nᵀ b = 0}, as rows."""
    u, sv, _ = np.linalg.svd(b)
    rank = int((sv > RANK_TOLERANCE * max(1.0, sv.max(initial=0.0))).sum())
    return u[:, rank:].T


def factitious_jacobian(model: ReducedModel) -> Matrix:
    """∂u_v/∂η̇_x,r = W_v Q*[:, x] with W_v the factitious rows of B*e⁻¹."""
    w_v = model.b_star_e_inv[N_KINEMATIC:, :]
    return w_v @ model.q_star[:, N_KINEMATIC:]


def analyse(params: PlatformParameters, constraint_set: ConstraintSet) -> Feasibility:
    model = ReducedModel(params, constraint_set)
    jac = factitious_jacobian(model)
    sv = np.linalg.svd(jac, compute_uv=False)
    scale = max(1.0, float(np.abs(model.q_star).max()))
    rank = int((sv > RANK_TOLERANCE * scale).sum())
    response = np.linalg.solve(model.q_star, model.b_star)[:3, :]
    actuated = bool(np.abs(response).max() > RANK_TOLERANCE * scale)
    return Feasibility(
        label=constraint_set.label,
        m=model.m,
        factitious_count=model.m - N_KINEMATIC,
        equation_rank=rank,
        chassis_actuated=actuated,
        factitious_inputs=tuple(f.name for f in model.factitious),
    )


def require_feasible(params: PlatformParameters, constraint_set: ConstraintSet) -> Feasibility:
    """The verdict, or :class:`InfeasibleConstraintSet` with a one-line reason."""
    verdict = analyse(params, constraint_set)
    if not verdict.solvable:
        raise InfeasibleConstraintSet(
            f"constraint set {constraint_set.label} is not usable: {verdict.reason}"
        )
    return verdict


def feasibility_table(params: PlatformParameters) -> tuple[Feasibility, ...]:
    """The verdict for all 15 non-empty constraint sets."""
    return tuple(analyse(params, s) for s in all_constraint_sets())
