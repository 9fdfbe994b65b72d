"""Which steady turns the ground allows: the largest yaw rate and smallest radius at a speed.

A steady turn at forward speed v (m/s) and yaw rate ω (rad/s) is η̇ = 0 in the reduced model
of set 1234 (no longitudinal wheel slip, the model the controller itself uses)::

    B* τ = C*(η) η + D*(η),   η = (v/r, ω/r, η3)

Three equations, unknowns τ1, τ4 and the lateral slip η3 (vy = −r·η3).  With n the left null
vector of B* (nᵀB* = 0) the slip solves the scalar equation nᵀ(C*η + D*(η)) = 0 (bisection: the
lateral friction is monotonic in vy), and then τ = B*⁺(C*η + D*).  The turn is *holdable* when each
driven wheel's torque fits both the motor limit and its friction circle, what is left of μ·N_i
after the lateral force the model puts on that contact::

    |τ_i| ≤ min(τ_max, r·sqrt((μ·N_i)² − F_lat,i²))

The largest holdable |ω| at v is found by a scan and bisection, separately for left (ω > 0) and
right (ω < 0) turns: the centre of mass is off the centre line, so they differ.  Radius = v/|ω|.
Pure: static normal loads, the ground model given (a surface preset is mapped onto the model by
:func:`ground_from_surface`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from firmware_py.model.constraint_set import ConstraintSet
from firmware_py.model.ground import GroundResistance
from firmware_py.model.parameters import DRIVEN_WHEELS, GroundModel, PlatformParameters
from firmware_py.model.reduced import ReducedModel

Vector = NDArray[np.float64]

LATERAL_SLIP_BRACKET = 20.0  # rad/s of η3: |vy| up to r·20 ≈ 5 m/s
YAW_RATE_CEILING = 5.0  # rad/s, the scan never looks above this
SCAN_STEPS = 200
BISECTIONS = 60


@dataclass(frozen=True, slots=True)
class SteadyTurn:
    """One steady turn: torques (τ1, τ4) N·m, lateral slip vy (m/s, body), holdable or not."""

    speed: float
    yaw_rate: float
    torque: tuple[float, float]
    torque_available: tuple[float, float]
    lateral_velocity: float
    holdable: bool


@dataclass(frozen=True, slots=True)
class TurnLimits:
    """Largest steady yaw rates (rad/s, magnitudes) and smallest radii (m) at ``speed`` (m/s)."""

    speed: float
    max_yaw_rate_left: float
    max_yaw_rate_right: float

    @property
    def min_radius_left(self) -> float:
        return _radius(self.speed, self.max_yaw_rate_left)

    @property
    def min_radius_right(self) -> float:
        return _radius(self.speed, self.max_yaw_rate_right)


def _radius(speed: float, yaw_rate: float) -> float:
    return abs(speed) / yaw_rate if yaw_rate > 0.0 else math.inf


def ground_from_surface(mu: float, lateral_stiffness: float, rolling: float) -> GroundModel:
    """The controller's ground law closest to a tyre surface: same μ, same small-slip slope.

    μ·N·tanh(v/v_s) with v_s = μ/κy has the tyre law's slope κy·N and its saturation μ·N.
    """
    return GroundModel(mu, 0.0, mu / lateral_stiffness, rolling)


class SteadyTurnModel:
    """The steady-turn equations of one platform and ground (constant matrices built once)."""

    def __init__(self, params: PlatformParameters) -> None:
        self.params = params
        self.model = ReducedModel(params, ConstraintSet((1, 2, 3, 4)))
        u, _, _ = np.linalg.svd(self.model.b_star)
        self._null = u[:, -1]
        self._b_pinv = np.linalg.pinv(self.model.b_star)
        self._ground = GroundResistance(params)
        loads = np.asarray(params.normal_loads())
        self._driven = [w - 1 for w in DRIVEN_WHEELS]
        self._grip = params.ground.lateral_friction_coefficient * loads[self._driven]
        # the residual nᵀ(C*η + D*(η)) folded onto plain floats (see :meth:`_lateral_residual`)
        g_body = self.model.g_body
        lateral = g_body[1, :][None, :] + np.asarray(params.wheel_x)[:, None] * g_body[2, :]
        spin = g_body[3:7, :]
        ground = params.ground
        self._coriolis_along_null = tuple((self._null @ self.model.c_unit).tolist())
        self._lateral_rows = tuple(map(tuple, lateral.tolist()))
        self._lateral_along_null = tuple((lateral @ self._null).tolist())
        self._spin_rows = tuple(map(tuple, spin.tolist()))
        self._spin_along_null = tuple((spin @ self._null).tolist())
        self._friction = tuple((ground.lateral_friction_coefficient * loads).tolist())  # μ·N, N
        self._rolling = tuple((ground.rolling_resistance * loads * params.wheel_radius).tolist())
        self._viscous = ground.lateral_viscous  # c_v, N·s/m
        self._inv_smoothing = 1.0 / ground.smoothing_velocity  # 1/v_s, s/m

    def _generalized_load(self, eta: Vector) -> Vector:
        return self.model.coriolis(eta) @ eta + self.model.resistance(eta)

    def _lateral_residual(self, eta1: float, eta2: float) -> Callable[[float], float]:
        """η3 ↦ nᵀ(C*(η)η + D*(η)) at η = (η1, η2, η3) (N·m), on plain floats.

        The same law as :meth:`_generalized_load` projected on the null vector n, with every
        term that does not depend on η3 computed once: C*η = r·η2·C₁η gives
        r·η2·(nᵀC₁)·η; the lateral contact velocities are v_i = L_i·η (m/s) and D* adds
        Σ (L·n)_i·(μN_i·tanh(v_i/v_s) + c_v·v_i) and the rolling terms
        Σ (S·n)_i·c_rr·N_i·r·tanh(r·s_i/v_s) with s_i = S_i·η the wheel spins (rad/s).
        Equal to the matrix form up to rounding (the bisection's midpoints see the same signs
        except within rounding of the root).
        """
        r, inv_vs, viscous = self.params.wheel_radius, self._inv_smoothing, self._viscous
        c0, c1, c2 = self._coriolis_along_null
        yaw = r * eta2
        coriolis_base, coriolis_slope = yaw * (c0 * eta1 + c1 * eta2), yaw * c2
        lateral = [
            (w * mu_n, w * viscous, row[0] * eta1 + row[1] * eta2, row[2])
            for w, mu_n, row in zip(
                self._lateral_along_null, self._friction, self._lateral_rows, strict=True
            )
            if w != 0.0
        ]
        rolling = [
            (w * arm, row[0] * eta1 + row[1] * eta2, row[2])
            for w, arm, row in zip(
                self._spin_along_null, self._rolling, self._spin_rows, strict=True
            )
            if w != 0.0 and arm != 0.0
        ]
        tanh, spin_gain = math.tanh, r * inv_vs

        def residual(eta3: float) -> float:
            total = coriolis_base + coriolis_slope * eta3
            for friction, damping, base, slope in lateral:
                v = base + slope * eta3
                total += friction * tanh(v * inv_vs) + damping * v
            for arm, base, slope in rolling:
                total += arm * tanh(spin_gain * (base + slope * eta3))
            return total

        return residual

    def turn(self, speed: float, yaw_rate: float) -> SteadyTurn:
        """The steady turn at (v, ω) and whether the driven wheels can hold it."""
        r = self.params.wheel_radius
        eta = np.array((speed / r, yaw_rate / r, 0.0))
        residual = self._lateral_residual(speed / r, yaw_rate / r)
        low, high = -LATERAL_SLIP_BRACKET, LATERAL_SLIP_BRACKET
        f_low, f_high = residual(low), residual(high)
        if f_low * f_high > 0.0:
            return SteadyTurn(speed, yaw_rate, (math.nan, math.nan), (0.0, 0.0), math.nan, False)
        for _ in range(BISECTIONS):
            mid = 0.5 * (low + high)
            f_mid = residual(mid)
            if (f_mid > 0.0) == (f_low > 0.0):
                low, f_low = mid, f_mid
            else:
                high = mid
        eta[2] = 0.5 * (low + high)
        torque = self._b_pinv @ self._generalized_load(eta)
        vy = -r * eta[2]
        lateral = self._ground.lateral_forces(vy, yaw_rate)[self._driven]
        room = np.sqrt(np.maximum(0.0, self._grip**2 - lateral**2))
        available = np.minimum(self.params.torque_limit, r * room)
        holdable = bool(np.all(np.abs(torque) <= available))
        return SteadyTurn(
            speed,
            yaw_rate,
            (float(torque[0]), float(torque[1])),
            (float(available[0]), float(available[1])),
            float(vy),
            holdable,
        )

    def max_yaw_rate(self, speed: float, direction: float) -> float:
        """Largest holdable |ω| (rad/s) at ``speed`` turning left (+1) or right (−1)."""
        if not self.turn(speed, 0.0).holdable:
            return 0.0
        step = YAW_RATE_CEILING / SCAN_STEPS
        good = 0.0
        for k in range(1, SCAN_STEPS + 1):
            if not self.turn(speed, direction * k * step).holdable:
                bad = k * step
                break
            good = k * step
        else:
            return YAW_RATE_CEILING
        for _ in range(BISECTIONS // 2):
            mid = 0.5 * (good + bad)
            if self.turn(speed, direction * mid).holdable:
                good = mid
            else:
                bad = mid
        return good

    def limits(self, speed: float) -> TurnLimits:
        return TurnLimits(speed, self.max_yaw_rate(speed, 1.0), self.max_yaw_rate(speed, -1.0))


def turn_limits(params: PlatformParameters, speeds: tuple[float, ...]) -> tuple[TurnLimits, ...]:
    """:meth:`SteadyTurnModel.limits` at each speed (m/s)."""
    model = SteadyTurnModel(params)
    return tuple(model.limits(v) for v in speeds)
