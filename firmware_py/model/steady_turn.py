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

    def _generalized_load(self, eta: Vector) -> Vector:
        return self.model.coriolis(eta) @ eta + self.model.resistance(eta)

    def turn(self, speed: float, yaw_rate: float) -> SteadyTurn:
        """The steady turn at (v, ω) and whether the driven wheels can hold it."""
        r = self.params.wheel_radius
        eta = np.array((speed / r, yaw_rate / r, 0.0))

        def residual(eta3: float) -> float:
            eta[2] = eta3
            return float(self._null @ self._generalized_load(eta))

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
