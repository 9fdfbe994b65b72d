"""The complete tracking controller: kinematic law (Samson) cascaded with the factitious-force law.

Pure: :meth:`TrackingController.step` maps (state, measurement, desired sample) to (next state,
output) and touches no bus and no clock.  The controller runs at ``rate_hz``; dt = 1/rate_hz is the
integration step of the extra reference velocities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from firmware_py.control.factitious import DynamicCommand, DynamicGains, FactitiousForceController
from firmware_py.control.samson import (
    BodyTwist,
    Pose,
    SamsonGains,
    UnicycleReference,
    samson_law,
    slip_compensated_law,
)
from firmware_py.model.constraint_set import ConstraintSet
from firmware_py.model.parameters import PlatformParameters
from firmware_py.model.reduced import ReducedModel
from firmware_py.trajectory.base import TrajectorySample

Vector = NDArray[np.float64]

# Below this forward speed (m/s) the sideslip angle is ill-defined and not compensated.
SIDESLIP_MIN_SPEED = 0.05
SIDESLIP_LIMIT = 0.5  # rad


@dataclass(frozen=True, slots=True)
class ControllerSettings:
    constraint_set: ConstraintSet
    samson: SamsonGains
    dynamic: DynamicGains
    rate_hz: float = 500.0
    slip_compensation: bool = False


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the controller is told each tick.

    ``pose``: world frame; ``body_velocity``: ν = (vx, vy, ω, θ̇1..θ̇4) in m/s, rad/s (body frame).
    """

    pose: Pose
    body_velocity: Vector


@dataclass(frozen=True, slots=True)
class ControllerState:
    """Controller memory between ticks; every field is None before the first tick.

    ``extra_ref``: integrated extra reference velocities ηx,r (rad/s) of the factitious law;
    ``wheel_integral``: the integral torques (τ1, τ4) N·m of the baseline's wheel-speed PI loops
    (``firmware_py.control.baseline``).
    """

    extra_ref: Vector | None = None
    wheel_integral: Vector | None = None


@dataclass(frozen=True, slots=True)
class ControlOutput:
    torque: Vector  # (τ1, τ4) N·m, limited
    saturated: bool
    factitious: Vector  # u_v (≈ 0)
    eta: Vector  # measured η, rad/s
    eta_ref: Vector
    eta_error: Vector
    kinematic: UnicycleReference
    lateral_slip_estimate: float  # m/s, body-frame vy implied by η3r (= −r·η3r)
    sideslip: float  # rad, the β fed forward (0 without slip compensation)
    dynamic: DynamicCommand | None = None  # the factitious law's full command; None: baseline


class TrackingController:
    def __init__(self, params: PlatformParameters, settings: ControllerSettings) -> None:
        self.params = params
        self.settings = settings
        self.model = ReducedModel(params, settings.constraint_set)
        self.dt = 1.0 / settings.rate_hz
        self.dynamic = FactitiousForceController(self.model, settings.dynamic, self.dt)

    def step(
        self, state: ControllerState, measurement: Measurement, desired: TrajectorySample
    ) -> tuple[ControllerState, ControlOutput]:
        r = self.params.wheel_radius
        nu = measurement.body_velocity
        eta = self.model.auxiliary_from_body(nu)
        extra_ref = (
            self.dynamic.initial_extra_reference(eta)
            if state.extra_ref is None
            else state.extra_ref
        )
        twist = BodyTwist(float(nu[0]), float(nu[1]), float(nu[2]))
        sideslip = 0.0
        if self.settings.slip_compensation:
            sideslip = self._sideslip(-r * float(extra_ref[0]), twist.vx)
            kin = slip_compensated_law(
                measurement.pose, twist, desired, self.settings.samson, sideslip
            )
        else:
            kin = samson_law(measurement.pose, twist, desired, self.settings.samson)
        command, next_extra = self.dynamic.step(
            eta, (kin.v / r, kin.omega / r), (kin.v_dot / r, kin.omega_dot / r), extra_ref
        )
        output = ControlOutput(
            torque=command.torque,
            saturated=command.saturated,
            factitious=command.factitious,
            eta=eta,
            eta_ref=command.eta_ref,
            eta_error=command.eta_error,
            kinematic=kin,
            lateral_slip_estimate=-r * float(extra_ref[0]),
            sideslip=sideslip,
            dynamic=command,
        )
        return ControllerState(next_extra), output

    @staticmethod
    def _sideslip(vy_estimate: float, vx: float) -> float:
        if abs(vx) < SIDESLIP_MIN_SPEED:
            return 0.0
        beta = math.atan2(vy_estimate, abs(vx))
        return max(-SIDESLIP_LIMIT, min(SIDESLIP_LIMIT, beta))
