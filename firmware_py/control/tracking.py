"""The complete tracking controller: kinematic law (Samson) cascaded with the factitious-force law.

Pure: :meth:`TrackingController.step` maps (state, measurement, desired sample) to (next state,
output) and touches no bus and no clock.  The controller runs at ``rate_hz``; dt = 1/rate_hz is the
integration step of the extra reference velocities.

Around the paper's law, each switchable (docs/control-core.md): the traction limiter on the
driven wheels (:mod:`~firmware_py.control.traction`), the online ground estimation
(:mod:`~firmware_py.control.ground_estimation`), torque clipping fed back into the extra
references, and a sideslip compensation with β̇ that fades out smoothly at low speed.  The
feasible-speed governor (:mod:`~firmware_py.control.governor`) acts on the reference, outside
:meth:`step`: the runtime samples ``desired`` through :attr:`TrackingController.governor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import NDArray

from firmware_py.control.factitious import DynamicCommand, DynamicGains, FactitiousForceController
from firmware_py.control.governor import GovernorSettings, SpeedGovernor
from firmware_py.control.ground_estimation import GroundEstimationSettings, GroundEstimator
from firmware_py.control.samson import (
    BodyTwist,
    Pose,
    SamsonGains,
    UnicycleReference,
    samson_law,
    slip_compensated_law,
)
from firmware_py.control.traction import TractionLimiter, TractionSettings
from firmware_py.model.constraint_set import ConstraintSet
from firmware_py.model.parameters import PlatformParameters
from firmware_py.model.reduced import ReducedModel
from firmware_py.trajectory.base import TrajectorySample

Vector = NDArray[np.float64]

# The sideslip angle is faded in by vx²/(vx² + v0²) with v0 this speed (m/s): ill-defined at
# standstill, fully used above a few v0, and continuous everywhere (no switch).
SIDESLIP_FADE_SPEED = 0.05
SIDESLIP_LIMIT = 0.5  # rad
SIDESLIP_RATE_TIME_CONSTANT_S = 0.1  # low-pass on the finite-difference β̇
# Below about this forward speed (m/s) a traction bound scales both driven torques by one factor
# (the asked yaw moment must not become a forward push); above it each wheel is bounded alone.
DIRECTION_KEEPING_SPEED = 0.3

TRACTION_OFF = TractionSettings(enabled=False)
GOVERNOR_OFF = GovernorSettings(enabled=False)
GROUND_ESTIMATION_OFF = GroundEstimationSettings(enabled=False)


@dataclass(frozen=True, slots=True)
class ControllerSettings:
    constraint_set: ConstraintSet
    samson: SamsonGains
    dynamic: DynamicGains
    rate_hz: float = 500.0
    slip_compensation: bool = False
    traction: TractionSettings = TRACTION_OFF
    governor: GovernorSettings = GOVERNOR_OFF
    ground_estimation: GroundEstimationSettings = GROUND_ESTIMATION_OFF
    clip_feedback: bool = False
    sideslip_rate: bool = False  # feed β̇ into the slip-compensated law (docs: why it is off)


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the controller is told each tick.

    ``pose``: world frame; ``body_velocity``: ν = (vx, vy, ω, θ̇1..θ̇4) in m/s, rad/s (body frame),
    a vector or a tuple of seven floats (what the firmware's IO gives).
    """

    pose: Pose
    body_velocity: Vector | tuple[float, ...]


@dataclass(frozen=True, slots=True)
class ControllerState:
    """Controller memory between ticks; every field is None before the first tick.

    ``extra_ref``: integrated extra reference velocities ηx,r (rad/s) of the factitious law;
    ``wheel_integral``: the integral torques (τ1, τ4) N·m of the baseline's wheel-speed PI loops
    (``firmware_py.control.baseline``).
    """

    extra_ref: Vector | tuple[float, ...] | None = None  # the generated law keeps a tuple
    wheel_integral: Vector | None = None
    # N·m, integral torque bounds of wheels 1 and 4 (the generated law keeps a tuple)
    traction_caps: Vector | tuple[float, float] | None = None
    # θ̂ = (θ_lat, c_rr), dimensionless (the generated law keeps a tuple)
    ground_estimate: Vector | tuple[float, float] | None = None
    sideslip: float | None = None  # rad, β of the previous tick
    sideslip_rate: float = 0.0  # rad/s, filtered β̇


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
    traction_limited: bool = False  # a traction bound (not the motor limit) clipped a wheel
    limit_usage: float = 0.0  # ρ: max of |τ asked|/τ_max and |slip|/allowed (the governor's input)
    ground_estimate: tuple[float, float] | None = None  # θ̂ = (θ_lat, c_rr) used this tick


class TrackingController:
    def __init__(self, params: PlatformParameters, settings: ControllerSettings) -> None:
        self.params = params
        self.settings = settings
        self.model = ReducedModel(params, settings.constraint_set)
        self.dt = 1.0 / settings.rate_hz
        self.dynamic = FactitiousForceController(
            self.model, settings.dynamic, self.dt, clip_feedback=settings.clip_feedback
        )
        self.traction = (
            TractionLimiter(params, settings.traction, self.dt)
            if settings.traction.enabled
            else None
        )
        self.ground = (
            GroundEstimator(settings.ground_estimation, params.ground.rolling_resistance, self.dt)
            if settings.ground_estimation.enabled
            else None
        )
        self.governor = (
            SpeedGovernor(settings.governor, self.dt, params) if settings.governor.enabled else None
        )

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
        sideslip, sideslip_rate = 0.0, 0.0
        if self.settings.slip_compensation:
            sideslip = self._sideslip(-r * float(extra_ref[0]), twist.vx)
            if self.settings.sideslip_rate:
                sideslip_rate = self._sideslip_rate(state, sideslip)
            kin = slip_compensated_law(
                measurement.pose, twist, desired, self.settings.samson, sideslip, sideslip_rate
            )
        else:
            kin = samson_law(measurement.pose, twist, desired, self.settings.samson)
        bound = caps = check = None
        slip_usage = 0.0
        if self.traction is not None:
            caps = self.traction.initial() if state.traction_caps is None else state.traction_caps
            check = self.traction.bound(caps, nu)
            bound, slip_usage = check.bound, check.usage
        theta = regressor = resistance = None
        if self.ground is not None:
            theta = state.ground_estimate
            if theta is None:
                theta = self.ground.initial()
            regressor = self.model.resistance_regressor(eta)
            resistance = regressor @ theta
        solve = partial(
            self.dynamic.step,
            eta,
            (kin.v / r, kin.omega / r),
            (kin.v_dot / r, kin.omega_dot / r),
            extra_ref,
            resistance=resistance,
        )  # the torque bound (N·m per driven wheel) still to give
        command, next_extra = solve(torque_bound=bound)
        traction_limited = False
        if self.traction is not None and caps is not None and check is not None:
            traction_limited = bool(np.any(np.abs(command.torque_unclipped) > check.bound))
            if traction_limited:
                command, next_extra = solve(
                    torque_bound=self._direction_keeping_bound(
                        command.torque_unclipped, bound, twist.vx
                    )
                )
            caps = self.traction.next_caps(caps, check, command.torque)
        next_theta = theta
        if self.ground is not None and theta is not None and regressor is not None:
            excited = self.ground.excited(twist.vx, command.saturated)
            next_theta = self.ground.update(theta, regressor, command.eta_error, excited)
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
            traction_limited=traction_limited,
            limit_usage=self._limit_usage(slip_usage, command, measurement.pose.phi - desired.phi),
            ground_estimate=None if theta is None else (float(theta[0]), float(theta[1])),
        )
        next_state = ControllerState(
            next_extra,
            traction_caps=caps,
            ground_estimate=next_theta,
            sideslip=sideslip,
            sideslip_rate=sideslip_rate,
        )
        return next_state, output

    def _direction_keeping_bound(
        self, asked: Vector, bound: Vector | None, forward_speed: float
    ) -> Vector | None:
        """Per-wheel bounds that, at low speed, scale (τ1, τ4) by one common factor instead of
        clipping each wheel on its own.

        Clipping one wheel of the driven pair alone turns the law's yaw moment into a forward
        force (the other wheel keeps pushing): at a corner taken almost in place the platform
        drives off the path instead of turning.  One factor k = min(1, bound_i/|τ_i|,
        τ_max/|τ_i|) keeps the ratio τ1 : τ4, so force and moment shrink together; the bounds
        k·|τ_i| make the law's clip produce exactly k·τ.  At cruising speed the law's forward
        force is what holds the speed along the path, so the per-wheel bounds apply there; the
        two are blended by w = v0²/(vx² + v0²) (v0 = :data:`DIRECTION_KEEPING_SPEED`), continuous
        in vx, no switch.
        """
        if bound is None:
            return None
        magnitude = np.abs(asked)
        limit = np.minimum(bound, self.params.torque_limit)
        with np.errstate(divide="ignore", invalid="ignore"):
            shares = np.where(magnitude > limit, limit / magnitude, 1.0)
        kept = float(shares.min()) * magnitude
        weight = DIRECTION_KEEPING_SPEED**2 / (forward_speed**2 + DIRECTION_KEEPING_SPEED**2)
        return weight * kept + (1.0 - weight) * limit

    def _limit_usage(
        self, slip_usage: float, command: DynamicCommand, heading_error: float
    ) -> float:
        """ρ for the governor: the slip usage, |φ − φd|/heading_tolerance (rad) if set, and
        |τ asked|/τ_max if the governor counts it."""
        cfg = self.settings.governor
        usage = slip_usage
        if cfg.heading_tolerance > 0.0:
            heading = abs(math.remainder(heading_error, 2.0 * math.pi))
            usage = max(usage, heading / cfg.heading_tolerance)
        if cfg.count_torque_limit:
            torque = float(np.abs(command.torque_unclipped).max()) / self.params.torque_limit
            usage = max(usage, torque)
        return usage

    @staticmethod
    def _sideslip(vy_estimate: float, vx: float) -> float:
        """β = atan2(vy, |vx|) faded by vx²/(vx² + v0²): continuous through vx = 0, bounded."""
        fade = vx * vx / (vx * vx + SIDESLIP_FADE_SPEED**2)
        beta = fade * math.atan2(vy_estimate, abs(vx))
        return max(-SIDESLIP_LIMIT, min(SIDESLIP_LIMIT, beta))

    def _sideslip_rate(self, state: ControllerState, sideslip: float) -> float:
        """β̇ (rad/s): finite difference of β, first-order low-pass (0 on the first tick)."""
        if state.sideslip is None:
            return 0.0
        raw = (sideslip - state.sideslip) / self.dt
        alpha = self.dt / (SIDESLIP_RATE_TIME_CONSTANT_S + self.dt)
        return state.sideslip_rate + alpha * (raw - state.sideslip_rate)
