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

Torque clipping fed back (``clip_feedback``).  When a driven wheel's torque is clipped (motor
limit or traction bound), the platform no longer receives ue, and integrating η̇x,r as if it did
makes the extra references (the slip estimate) drift from the real slip.  The law's own
bookkeeping gives the fix: B*e ue = Q* η̇r + h₀ with h₀ = C* ηr + D* − Kd eη, so with the real
inputs u = τc and u_v = 0 the reference accelerations the model actually predicts are
``η̇r,eff = Q*⁻¹ (B* τc − h₀)``, and ηx,r integrates their extra part.  Without clipping
τc = τ and η̇r,eff = η̇r exactly (u_v = 0), so this changes nothing in the unclipped case.  u_v
itself is never altered: the factitious entries stay zero.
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

    def __init__(
        self, model: ReducedModel, gains: DynamicGains, dt: float, clip_feedback: bool = False
    ) -> None:
        require_feasible(model.params, model.constraint_set)
        if not dt > 0.0:
            raise ValueError(f"control period must be > 0 s, got {dt!r}")
        self.model = model
        self.gains = gains
        self.dt = dt
        self.clip_feedback = clip_feedback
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
        self._q_inv_b = np.linalg.solve(model.q_star, model.b_star)
        self._q_inv = np.linalg.inv(model.q_star)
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
        resistance: Vector | None = None,
        torque_bound: Vector | None = None,
    ) -> tuple[DynamicCommand, Vector]:
        """One tick: torques for the measured η, and ηx,r one control period later.

        ``resistance``: D*(η) to use (N·m, m entries; None: the model's own ground);
        ``torque_bound``: per-wheel bounds |τ1|, |τ4| (N·m) below the motor limit (None: the
        motor limit alone).
        """
        model = self.model
        eta_ref = np.empty(model.m)
        eta_ref[:N_KINEMATIC] = eta_kinematic_ref
        eta_ref[N_KINEMATIC:] = extra_ref
        error = eta - eta_ref
        known_dot = np.asarray(eta_kinematic_ref_dot, dtype=float)
        d_star = model.resistance(eta) if resistance is None else resistance
        h_rest = (self._r * eta[1]) * (model.c_unit @ eta_ref) + d_star - self.kd * error
        h_known = self._q_known @ known_dot + h_rest
        extra_dot = self._solve_extra @ h_known
        ue = self._b_inv @ (h_known + self._q_extra @ extra_dot)
        t1, t4 = float(ue[0]), float(ue[1])
        lim1 = lim4 = self.torque_limit
        if torque_bound is not None:
            lim1 = min(lim1, float(torque_bound[0]))
            lim4 = min(lim4, float(torque_bound[1]))
        c1, c4 = min(lim1, max(-lim1, t1)), min(lim4, max(-lim4, t4))
        clipped = (c1 != t1) or (c4 != t4)
        if clipped and self.clip_feedback:
            effective = self._q_inv_b @ np.array((c1, c4)) - self._q_inv @ h_rest
            extra_dot = effective[N_KINEMATIC:]
        eta_ref_dot = np.empty(model.m)
        eta_ref_dot[:N_KINEMATIC] = known_dot
        eta_ref_dot[N_KINEMATIC:] = extra_dot
        command = DynamicCommand(
            torque=np.array((c1, c4)),
            torque_unclipped=ue[:N_KINEMATIC],
            saturated=clipped,
            factitious=ue[N_KINEMATIC:],
            eta_ref=eta_ref,
            eta_ref_dot=eta_ref_dot,
            eta_error=error,
        )
        return command, extra_ref + self._step_matrix @ extra_dot


def all_finite(*arrays: Vector) -> bool:
    """True when every entry of every array is a finite number."""
    return all(bool(np.all(np.isfinite(a))) for a in arrays)
