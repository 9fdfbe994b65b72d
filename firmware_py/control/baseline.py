"""The baseline: Samson's kinematic law over per-wheel PI velocity loops (drives in velocity mode).

This is what a conventional differential-drive controller does, and what the factitious-force
law is compared against (``controller.kind: baseline``, docs/evaluation.md):

1. Samson's unicycle law (same gains k1, k2, k3 and the same mapping as the main controller)
   gives the reference body-frame speed vr (m/s) and yaw rate ωr (rad/s).
2. Differential-drive kinematics turn them into set-points of the two driven wheels (rad/s)::

       θ̇1r = (vr − b·ωr)/r     (wheel 1, front left,  s = −1)
       θ̇4r = (vr + b·ωr)/r     (wheel 4, front right, s = +1)

   with b the geometric half track, or ``track_scale·b`` when calibrated for skid steering.

3. One PI loop per driven wheel on its measured spin rate (ν[3] for wheel 1, ν[6] for wheel 4)
   gives the torque, clipped at ``platform.torque_limit``.  Anti-windup by conditional
   integration: the integrator does not move while the torque is clipped and the error pushes
   further into the limit; the integral torque is also bounded by ``integral_limit``.

It is model-free beyond the kinematics (r, b): no feed-forward of inertia, rolling or lateral
resistance, because a velocity-mode drive has none.  It makes no estimate of lateral slip: the
output's ``lateral_slip_estimate`` is 0.0 m/s, the value Samson's law implicitly assumes (so the
slip-estimate error reported for it is the RMS of the true lateral velocity), and ``factitious``
is an empty array.  Pure: no bus, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from firmware_py.control.governor import SpeedGovernor
from firmware_py.control.samson import BodyTwist, samson_law
from firmware_py.control.tracking import (
    ControllerSettings,
    ControllerState,
    ControlOutput,
    Measurement,
)
from firmware_py.model.parameters import PlatformParameters
from firmware_py.trajectory.base import TrajectorySample

Vector = NDArray[np.float64]

WHEEL1_RATE_INDEX = 3  # ν = (vx, vy, ω, θ̇1, θ̇2, θ̇3, θ̇4): wheel 1 (front left)
WHEEL4_RATE_INDEX = 6  # wheel 4 (front right)
VELOCITY_COORDINATES = 2  # η1 = vx/r, η2 = ω/r: what the baseline's errors refer to
_NO_FACTITIOUS = np.zeros(0)


class BaselineGainError(ValueError):
    """A gain of the baseline's wheel-speed loops outside its admissible range."""


@dataclass(frozen=True, slots=True)
class BaselineGains:
    """Per-wheel PI gains of the wheel-speed loops.

    kp: N·m·s/rad (torque per wheel-rate error), > 0.
    ki: N·m/rad (torque per integrated wheel-rate error), >= 0 (0: P only).
    integral_limit: N·m, bound on |integral torque| of each wheel, > 0.
    """

    kp: float
    ki: float
    integral_limit: float

    def __post_init__(self) -> None:
        checks = (
            ("kp", self.kp, self.kp > 0.0),
            ("ki", self.ki, self.ki >= 0.0),
            ("integral_limit", self.integral_limit, self.integral_limit > 0.0),
        )
        for name, value, ok in checks:
            if not (math.isfinite(value) and ok):
                bound = ">= 0" if name == "ki" else "> 0"
                raise BaselineGainError(
                    f"controller.baseline.{name} must be a finite number {bound}, got {value!r}"
                )


@dataclass(frozen=True, slots=True)
class WheelLoopOutput:
    """One tick of the two wheel-speed loops (wheel 1, wheel 4)."""

    torque: Vector  # N·m, after the limit
    torque_unclipped: Vector  # N·m, Kp·e + integral
    saturated: bool  # the limit clipped at least one wheel
    next_integral: Vector  # N·m, the integral torques for the next tick


class WheelSpeedPI:
    """Two independent PI velocity loops with conditional-integration anti-windup.

    ``step(setpoint, measured, integral)`` is pure: rates in rad/s, integral torques in N·m;
    the integral advances by forward Euler over one control period ``dt`` (s).
    """

    def __init__(self, gains: BaselineGains, torque_limit: float, dt: float) -> None:
        if not (math.isfinite(torque_limit) and torque_limit > 0.0):
            raise BaselineGainError(f"platform.torque_limit must be > 0 N·m, got {torque_limit!r}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise BaselineGainError(f"control period must be > 0 s, got {dt!r}")
        self.gains = gains
        self.torque_limit = torque_limit
        self.dt = dt

    def step(self, setpoint: Vector, measured: Vector, integral: Vector) -> WheelLoopOutput:
        g, lim = self.gains, self.torque_limit
        error = setpoint - measured
        unclipped = g.kp * error + integral
        torque = np.clip(unclipped, -lim, lim)
        clipped = torque != unclipped
        # Conditional integration: freeze a wheel's integrator while its torque is clipped and
        # the error would drive it further into the limit.
        winding_up = clipped & (np.sign(error) == np.sign(unclipped))
        increment = np.where(winding_up, 0.0, g.ki * error * self.dt)
        next_integral = np.clip(integral + increment, -g.integral_limit, g.integral_limit)
        return WheelLoopOutput(torque, unclipped, bool(clipped.any()), next_integral)


@dataclass(frozen=True, slots=True)
class DifferentialDriveModel:
    """All the baseline knows of the platform: wheel radius r (m), half track b (m).

    ``track_scale`` is the skid-steer calibration of differential-drive practice (a "wheel
    separation multiplier"): the kinematics use the effective half track ``track_scale·b``.
    1.0 (the default) is the geometry.
    """

    wheel_radius: float
    half_width: float
    track_scale: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.track_scale) and self.track_scale > 0.0):
            raise BaselineGainError(
                f"controller.baseline.track_scale must be a finite number > 0, "
                f"got {self.track_scale!r}"
            )

    @property
    def m(self) -> int:
        """Number of velocity coordinates of the controller's errors (η1, η2)."""
        return VELOCITY_COORDINATES

    def wheel_rates(self, v: float, omega: float) -> Vector:
        """Spin rates (θ̇1, θ̇4) in rad/s of the driven wheels for body speed v (m/s), yaw ω."""
        r, b = self.wheel_radius, self.half_width * self.track_scale
        return np.array(((v - b * omega) / r, (v + b * omega) / r))


class BaselineController:
    """Samson's law → wheel-rate set-points → per-wheel PI; same step interface as the main law.

    ``settings`` is the main controller's (Samson gains, rate; the constraint set and dynamic
    gains are unused); ``gains`` are the wheel-speed loops'; ``track_scale`` see
    :class:`DifferentialDriveModel`.
    """

    def __init__(
        self,
        params: PlatformParameters,
        settings: ControllerSettings,
        gains: BaselineGains,
        track_scale: float = 1.0,
    ) -> None:
        self.params = params
        self.settings = settings
        self.gains = gains
        self.dt = 1.0 / settings.rate_hz
        self.model = DifferentialDriveModel(params.wheel_radius, params.half_width, track_scale)
        self.wheel_loops = WheelSpeedPI(gains, params.torque_limit, self.dt)
        self.governor = (
            SpeedGovernor(settings.governor, self.dt) if settings.governor.enabled else None
        )

    def step(
        self, state: ControllerState, measurement: Measurement, desired: TrajectorySample
    ) -> tuple[ControllerState, ControlOutput]:
        r = self.params.wheel_radius
        nu = measurement.body_velocity
        integral = state.wheel_integral if state.wheel_integral is not None else np.zeros(2)
        twist = BodyTwist(float(nu[0]), float(nu[1]), float(nu[2]))
        kin = samson_law(measurement.pose, twist, desired, self.settings.samson)
        setpoint = self.model.wheel_rates(kin.v, kin.omega)
        measured = np.array((nu[WHEEL1_RATE_INDEX], nu[WHEEL4_RATE_INDEX]), dtype=float)
        loop = self.wheel_loops.step(setpoint, measured, integral)
        eta = np.array((twist.vx / r, twist.omega / r))
        eta_ref = np.array((kin.v / r, kin.omega / r))
        output = ControlOutput(
            torque=loop.torque,
            saturated=loop.saturated,
            factitious=_NO_FACTITIOUS,
            eta=eta,
            eta_ref=eta_ref,
            eta_error=eta - eta_ref,
            kinematic=kin,
            lateral_slip_estimate=0.0,
            sideslip=0.0,
            dynamic=None,
            limit_usage=1.0
            if loop.saturated
            else float(np.abs(loop.torque).max()) / self.params.torque_limit,
        )
        return ControllerState(wheel_integral=loop.next_integral), output
