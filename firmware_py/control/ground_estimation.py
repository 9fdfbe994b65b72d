"""Online ground estimation: a gradient adaptation of the resistance D* in the dynamic law.

The controller starts from the config's ``platform.ground`` (one default for every surface) and
estimates the two numbers that matter most for the law, in a parametrisation in which D* is
linear::

    D*(η; θ) = Y(η)·θ,   θ = (θ_lat, c_rr)

θ_lat scales the whole lateral law of the default ground (μ·N·tanh(v/v_s) + c_v·v at every
contact; 1 = the configured ground), c_rr is the rolling-resistance coefficient (-).  Y is the
model's regressor (:meth:`~firmware_py.model.reduced.ReducedModel.resistance_regressor`).

Derivation.  With the law B*e ue = Q* η̇r + C* ηr + Y θ̂ − Kd e (e = η − ηr) and the plant
Q* η̇ + C* η + Y θ = B* u, the error obeys Q* ė + C* e = −Kd e + Y (θ̂ − θ).  With
V = ½ eᵀ Q* e + ½ θ̃ᵀ Γ⁻¹ θ̃ (θ̃ = θ̂ − θ, C* skew) the update

    θ̂̇ = −Γ Yᵀ e

gives V̇ = −eᵀ Kd e ≤ 0 (the Slotine–Li argument, here for the real inputs and the lateral-slip
error e3 = η3 − η3r that the factitious equations provide as the model's prediction of the slip).
θ̂ is projected onto [θ_min, θ_max] per component (the projection never increases V), and frozen
while the excitation is poor: while |vx| < ``min_speed`` (the tanh laws carry no information
near standstill, and measurement noise would drift θ̂), and while the traction limiter or the
torque limit acts (the torques applied are then not the ones the error equation assumes).
Pure: the estimate is passed in and returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]


class GroundEstimationSettingsError(ValueError):
    """A ground-estimation setting outside its range (the message names the config key)."""


@dataclass(frozen=True, slots=True)
class GroundEstimationSettings:
    """``controller.ground_estimation``: gains Γ (1/(N·m·rad/s·s)), bounds (-), min_speed m/s."""

    enabled: bool = True
    lateral_gain: float = 0.02
    rolling_gain: float = 0.03
    lateral_scale_bounds: tuple[float, float] = (0.2, 5.0)
    rolling_bounds: tuple[float, float] = (0.0, 0.2)
    min_speed: float = 0.2

    def __post_init__(self) -> None:
        for key in ("lateral_gain", "rolling_gain", "min_speed"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0.0):
                raise GroundEstimationSettingsError(
                    f"controller.ground_estimation.{key}: must be a number >= 0, got {value!r}"
                )
        for key in ("lateral_scale_bounds", "rolling_bounds"):
            low, high = getattr(self, key)
            if not (math.isfinite(low) and math.isfinite(high) and 0.0 <= low <= high):
                raise GroundEstimationSettingsError(
                    f"controller.ground_estimation.{key}: must be [low, high] with "
                    f"0 <= low <= high, got {[low, high]!r}"
                )


class GroundEstimator:
    """The projected, frozen-when-unexcited gradient update of θ̂ = (θ_lat, c_rr)."""

    def __init__(self, settings: GroundEstimationSettings, rolling: float, dt: float) -> None:
        self.settings = settings
        self.dt = dt
        self._gamma = np.array((settings.lateral_gain, settings.rolling_gain))
        self._low = np.array((settings.lateral_scale_bounds[0], settings.rolling_bounds[0]))
        self._high = np.array((settings.lateral_scale_bounds[1], settings.rolling_bounds[1]))
        self._start = np.clip(np.array((1.0, rolling)), self._low, self._high)

    def initial(self) -> Vector:
        """θ̂ at start: the configured ground (θ_lat = 1, c_rr = platform.ground's), projected."""
        return self._start.copy()

    def excited(self, forward_speed: float, limited: bool) -> bool:
        """True when an update is informative: moving fast enough and no torque limit acting."""
        fast = abs(forward_speed) >= self.settings.min_speed
        return self.settings.enabled and fast and not limited

    def update(self, theta: Vector, regressor: Vector, eta_error: Vector, excited: bool) -> Vector:
        """θ̂ one period later: θ̂ − dt·Γ·Yᵀe, projected onto the bounds; unchanged if not excited."""
        if not excited:
            return theta
        step = self.dt * self._gamma * (regressor.T @ eta_error)
        return np.clip(theta - step, self._low, self._high)
