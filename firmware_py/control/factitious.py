"""The model-based dynamic law with factitious forces (eq. 6 of the paper, made consistent).

    ue = B*e⁻¹ (Q* η̇r + C*(η) ηr + D*(η) − Kd (η − ηr)),   ue = (τ1, τ4, u_v)

η1r, η2r and their derivatives come from the kinematic law.  The other reference velocities (η3r:
lateral slip, and one slip rate per free wheel) are controller states: at each tick their
derivatives are solved from the implicit equations u_v = 0 and then integrated to the next tick,
so the factitious entries of ue are zero to round-off by construction.  Kd is one diagonal; its
entries for the extra velocities are the factitious gains K (they must be the same numbers, or
u_v ≠ 0).

Integration of the extra references: η̇x,r is affine in ηx,r, with slope L0 + φ̇·L1 (L0 from
Kd ηr, L1 from C* ηr).  The update is linearly implicit Euler in the stiff constant part,
``ηx,r⁺ = ηx,r + dt (I − dt L0)⁻¹ η̇x,r``, unconditionally stable for the wheel-slip modes
(K/Iw is a few hundred 1/s); the yaw-rate part is explicit (|φ̇ L1| dt ≪ 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from firmware_py.model.feasibility import require_feasible
from firmware_py.model.reduced import N_KINEMATIC, ReducedModel

Vector = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class DynamicGains:
    """Diagonal Kd in N·m·s/rad: ``kd`` for η1, η2; ``k_factitious`` for η3 and wheel slips."""

    kd: tuple[float, float] = (20.0, 20.0)
    k_factitious: float = 20.0

    def diagonal(self, m: int) -> Vector:
        return np.array([*self.kd, *([self.k_factitious] * (m - N_KINEMATIC))])


@dataclass(frozen=True, slots=True)
class DynamicCommand:
    """One output of the dynamic law."""

    torque: Vector  # (τ1, τ4) N·m, after the torque limit
    torque_unclipped: Vector  # (τ1, τ4) N·m, as the law asked
    saturated: bool  # the torque limit clipped at least one wheel
    factitious: Vector  # u_v: must be ≈ 0
    eta_ref: Vector  # ηr used (rad/s)
    eta_ref_dot: Vector  # η̇r used (rad/s²)
    eta_error: Vector  # eη = η − ηr (rad/s)


class FactitiousForceController:
    """The dynamic law for one constraint set; the only state is ηx,r (see :meth:`step`).

    The object itself holds constant matrices only; the extra reference velocities are passed in
    and returned, so a step is a pure function of its arguments.
    """

    def __init__(self, model: ReducedModel, gains: DynamicGains, dt: float) -> None:
        require_feasible(model.params, model.constraint_set)
        if not dt > 0.0:
            raise ValueError(f"control period must be > 0 s, got {dt!r}")
        self.model = model
        self.gains = gains
        self.dt = dt
        m = model.m
        self.kd = gains.diagonal(m)
        self.torque_limit = model.params.torque_limit
        w_v = model.b_star_e_inv[N_KINEMATIC:, :]  # u_v = W_v h
        q_extra = model.q_star[:, N_KINEMATIC:]
        jac_inv = np.linalg.inv(w_v @ q_extra)  # (∂u_v/∂η̇x,r)⁻¹
        # η̇x,r = −J⁻¹ W_v h_known: one constant matrix.
        self._solve_extra = -jac_inv @ w_v
        self._q_known = model.q_star[:, :N_KINEMATIC].copy()
        self._q_extra = q_extra.copy()
        self._b_inv = model.b_star_e_inv
        self._r = model.params.wheel_radius
        # ∂η̇x,r/∂ηx,r = L0 + φ̇·L1; the stiff part L0 (from Kd) is integrated implicitly,
        # the slow yaw-rate part explicitly (|φ̇·L1|·dt ≪ 1).
        kd_extra = np.diag(self.kd)[:, N_KINEMATIC:]
        l0 = self._solve_extra @ kd_extra
        self._step_matrix = dt * np.linalg.inv(np.eye(m - N_KINEMATIC) - dt * l0)

    @property
    def extra_count(self) -> int:
        return self.model.m - N_KINEMATIC

    def initial_extra_reference(self, eta: Vector) -> Vector:
        """Start ηx,r at the measured extra velocities (no initial jump of the law)."""
        return np.array(eta[N_KINEMATIC:], dtype=float)

    def step(
        self,
        eta: Vector,
        eta_kinematic_ref: tuple[float, float],
        eta_kinematic_ref_dot: tuple[float, float],
        extra_ref: Vector,
    ) -> tuple[DynamicCommand, Vector]:
        """One tick: torques for the measured η, and ηx,r one control period later."""
        model = self.model
        eta_ref = np.empty(model.m)
        eta_ref[:N_KINEMATIC] = eta_kinematic_ref
        eta_ref[N_KINEMATIC:] = extra_ref
        error = eta - eta_ref
        known_dot = np.asarray(eta_kinematic_ref_dot, dtype=float)
        h_known = (
            self._q_known @ known_dot
            + (self._r * eta[1]) * (model.c_unit @ eta_ref)
            + model.resistance(eta)
            - self.kd * error
        )
        extra_dot = self._solve_extra @ h_known
        ue = self._b_inv @ (h_known + self._q_extra @ extra_dot)
        t1, t4 = float(ue[0]), float(ue[1])
        lim = self.torque_limit
        c1, c4 = min(lim, max(-lim, t1)), min(lim, max(-lim, t4))
        eta_ref_dot = np.empty(model.m)
        eta_ref_dot[:N_KINEMATIC] = known_dot
        eta_ref_dot[N_KINEMATIC:] = extra_dot
        command = DynamicCommand(
            torque=np.array((c1, c4)),
            torque_unclipped=ue[:N_KINEMATIC],
            saturated=(c1 != t1) or (c4 != t4),
            factitious=ue[N_KINEMATIC:],
            eta_ref=eta_ref,
            eta_ref_dot=eta_ref_dot,
            eta_error=error,
        )
        return command, extra_ref + self._step_matrix @ extra_dot


def all_finite(*arrays: Vector) -> bool:
    """True when every entry of every array is a finite number."""
    return all(bool(np.all(np.isfinite(a))) for a in arrays)
