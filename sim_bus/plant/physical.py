"""The physical plant: the SSMP as a free planar body on four slipping tyres, integrated by RK4.

No wheel is kinematically constrained: every contact slips longitudinally and laterally and
feels the combined-slip friction-circle law of ``tyre``; wheels 2 and 3 roll freely against
rolling resistance and bearing friction; the motors on wheels 1 and 4 saturate the command at
the platform's ``torque_limit`` and follow it with a first-order lag. The API matches
``sim_bus.plant.ideal.IdealPlant`` (reset / step / time / q / qdot / truth), so a closed-loop
runner can use either. The model and its numbers are in docs/plant-physical.md.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim_bus.parameters import PlantParameters
from sim_bus.physical_parameters import PhysicalParameters
from sim_bus.plant.ideal import PlantTruth
from sim_bus.plant.physical_dynamics import (
    BASE_STATE_SIZE,
    TWIST,
    WHEEL_RATE,
    PhysicalDynamics,
)
from sim_bus.plant.physical_scalar import (
    compile_advance,
    compile_end_at,
    compile_truth_at,
)

INTEGRATORS = ("scalar", "reference", "jit")

DEFAULT_STEP_FRACTION = 0.6
"""Default substep as a fraction of the RK4 stability limit: the stiffest (tyre-spin) mode, a
real eigenvalue at rest, then has |h*lambda| <= 1.67, where RK4 damps it by a factor >= 3.6 per
substep (|R(-1.67)| = 0.27)."""


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return number


class PhysicalPlant:
    """Unconstrained rigid-body plant with tyre slip, bearing friction and lagged motors.

    ``max_step_s`` (s) bounds the RK4 substep; None picks ``DEFAULT_STEP_FRACTION`` of
    ``stable_step_limit_s`` (the RK4 limit of the stiffest, at-rest linearization, computed
    here from the parameters); a larger value is refused with ``ValueError``.

    ``integrator``: ``"scalar"`` (default) runs each period through the generated straight-line
    RK4 of :mod:`sim_bus.plant.physical_scalar`; ``"reference"`` through
    ``PhysicalDynamics.derivative`` on lists, the readable form it is checked against (both give
    the same floats); ``"jit"`` compiles the scalar source with numba
    (:mod:`sim_bus.plant.physical_jit`, ``pip install .[fast]``; the same trajectory to 1e-9).
    """

    def __init__(
        self,
        params: PlantParameters,
        physical: PhysicalParameters,
        *,
        max_step_s: float | None = None,
        integrator: str = "scalar",
    ) -> None:
        if not isinstance(params, PlantParameters):
            raise ValueError(f"params: expected PlantParameters, got {type(params).__name__}")
        if not isinstance(physical, PhysicalParameters):
            raise ValueError(
                f"physical: expected PhysicalParameters, got {type(physical).__name__}"
            )
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator: must be one of {INTEGRATORS}, got {integrator!r}")
        self._params = params
        self._physical = physical
        self._dynamics = PhysicalDynamics(params, physical)
        self.integrator = integrator
        self._end_at = compile_end_at(self._dynamics)
        self._torque_limit = params.torque_limit
        self._lagged = physical.motor_time_constant_s > 0.0
        self._period = (math.nan, 1, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._truth_at = compile_truth_at(self._dynamics)
        self._end: tuple[float, ...] | None = None  # the derivative and contacts at the state
        self._reuses_end = integrator == "scalar"
        if integrator == "scalar":
            self._advance = compile_advance(self._dynamics)
        elif integrator == "jit":
            from sim_bus.plant.physical_jit import JitUnavailable, compile_jit_advance

            try:
                self._advance = compile_jit_advance(self._dynamics)
            except JitUnavailable as exc:
                raise ValueError(f"integrator: {exc}") from None
        else:
            self._advance = None
        self._stable_step_limit_s = self._dynamics.stable_step_limit()
        if max_step_s is None:
            self._max_step_s = DEFAULT_STEP_FRACTION * self._stable_step_limit_s
        else:
            self._max_step_s = _finite("max_step_s", max_step_s)
            if self._max_step_s <= 0.0:
                raise ValueError(f"max_step_s: must be > 0, got {max_step_s!r}")
            if self._max_step_s > self._stable_step_limit_s:
                raise ValueError(
                    f"max_step_s: {self._max_step_s!r} s exceeds the RK4 stability limit "
                    f"{self._stable_step_limit_s:.6g} s of surface "
                    f"{physical.surface.name!r} (tyre stiffness, bearing and load parameters)"
                )
        self._state: list[float] = [0.0] * self._dynamics.state_size
        self._time = 0.0
        self._applied = (0.0, 0.0)
        self._commanded = (0.0, 0.0)
        self.reset(0.0, 0.0, 0.0)

    # -- configuration ----------------------------------------------------------------------

    @property
    def params(self) -> PlantParameters:
        """The rigid-body parameters."""
        return self._params

    @property
    def physical(self) -> PhysicalParameters:
        """The tyre, bearing, motor and load-transfer parameters."""
        return self._physical

    @property
    def max_step_s(self) -> float:
        """Upper bound of one RK4 substep (s)."""
        return self._max_step_s

    @property
    def stable_step_limit_s(self) -> float:
        """RK4 stability limit (s) of the stiffest linearization of these parameters."""
        return self._stable_step_limit_s

    @property
    def dynamics(self) -> PhysicalDynamics:
        """The equations of motion (read-only use: derivative, contacts, Jacobian)."""
        return self._dynamics

    # -- state ------------------------------------------------------------------------------

    def reset(
        self,
        x: float,
        y: float,
        phi: float,
        vx: float = 0.0,
        vy: float = 0.0,
        omega: float = 0.0,
    ) -> None:
        """Place the platform at pose (x, y, phi) (m, m, rad; world) with body twist (vx, vy,
        omega) (m/s, m/s, rad/s). Every wheel rolls without longitudinal slip,
        w_i = (vx - omega*wheel_y_i)/r; wheel angles, time, motor torques and the filtered
        acceleration are zero. vy is taken as given (lateral slip)."""
        pose = [_finite(name, value) for name, value in (("x", x), ("y", y), ("phi", phi))]
        twist = [_finite(name, value) for name, value in (("vx", vx), ("vy", vy), ("omega", omega))]
        r = self._params.wheel_radius
        rates = [(twist[0] - twist[2] * wy) / r for wy in self._params.wheel_y]
        state = [*pose, 0.0, 0.0, 0.0, 0.0, *twist, *rates]
        state += [0.0] * (self._dynamics.state_size - BASE_STATE_SIZE)
        self._state = state
        self._end = None
        self._time = 0.0
        self._applied = (0.0, 0.0)
        self._commanded = (0.0, 0.0)

    def _limit(self, name: str, torque: float) -> float:
        limit = self._params.torque_limit
        return min(limit, max(-limit, _finite(name, torque)))

    def _period_for(self, dt: float) -> tuple[float, int, float, float, float, float, float]:
        """(duration, substeps, substep h, h/2, h/6, decay_half, decay_full) of a period of
        ``dt`` (s): RK4 substeps of at most ``max_step_s`` and the motor-lag decays
        exp(-h/2/T_m), exp(-h/T_m) (0 for an instant motor); ``ValueError`` naming ``dt`` if it
        is not a positive finite number."""
        duration = _finite("dt", dt)
        if duration <= 0.0:
            raise ValueError(f"dt: must be > 0 s, got {dt!r}")
        substeps = max(1, math.ceil(duration / self._max_step_s - 1e-9))
        h = duration / substeps
        half, sixth = 0.5 * h, h / 6.0
        time_constant = self._physical.motor_time_constant_s
        if time_constant > 0.0:
            decay_half = math.exp(-(0.5 * h) / time_constant)
            return duration, substeps, h, half, sixth, decay_half, decay_half * decay_half
        return duration, substeps, h, half, sixth, 0.0, 0.0

    def step(self, tau1: float, tau4: float, dt: float) -> None:
        """Advance ``dt`` (s) holding the motor commands tau1, tau4 (N*m, wheels 1 and 4).

        Each command is clipped to +-torque_limit; the applied torque follows it as
        T_m*d(tau)/dt = command - tau, evaluated in closed form at every RK4 stage time, so the
        lag is exact for a held command and sets no step bound. The substeps and decays of the
        last ``dt`` are kept, so a run at a fixed period computes them once.
        """
        limit = self._torque_limit
        # a float inside the limits is its own clipped value (NaN fails the comparison)
        command1 = tau1 if type(tau1) is float and -limit <= tau1 <= limit else None
        if command1 is None:
            command1 = self._limit("tau1", tau1)
        command4 = tau4 if type(tau4) is float and -limit <= tau4 <= limit else None
        if command4 is None:
            command4 = self._limit("tau4", tau4)
        period = self._period
        if type(dt) is not float or dt != period[0]:
            period = self._period = self._period_for(dt)
        commanded = (command1, command4)
        applied = self._applied if self._lagged else commanded
        if self._reuses_end:
            self._state, self._applied, self._end = self._advance(
                self._state, applied, command1, command4, period, self._end
            )
        else:
            self._end = None
            self._state, self._applied = self._unreused_step(applied, commanded, period)
        self._time += period[0]
        self._commanded = commanded

    def _unreused_step(
        self,
        applied: tuple[float, float],
        commanded: tuple[float, float],
        period: tuple[float, int, float, float, float, float, float],
    ) -> tuple[list[float] | tuple[float, ...], tuple[float, float]]:
        """One period on the jit or the reference path: (new state, applied torques)."""
        _, substeps, h, half, sixth, decay_half, decay_full = period
        (applied1, applied4), (command1, command4) = applied, commanded
        if self._advance is not None:
            state, applied1, applied4 = self._advance(
                self._state,
                applied1,
                applied4,
                command1,
                command4,
                decay_half,
                decay_full,
                h,
                substeps,
            )
            return state, (applied1, applied4)
        derivative = self._dynamics.derivative
        state = self._state
        for _ in range(substeps):
            gap1, gap4 = applied1 - command1, applied4 - command4
            mid1, mid4 = command1 + gap1 * decay_half, command4 + gap4 * decay_half
            end1, end4 = command1 + gap1 * decay_full, command4 + gap4 * decay_full
            k1 = derivative(state, applied1, applied4)
            k2 = derivative([s + half * d for s, d in zip(state, k1, strict=True)], mid1, mid4)
            k3 = derivative([s + half * d for s, d in zip(state, k2, strict=True)], mid1, mid4)
            k4 = derivative([s + h * d for s, d in zip(state, k3, strict=True)], end1, end4)
            state = [
                s + sixth * (a + 2.0 * (b + c) + d)
                for s, a, b, c, d in zip(state, k1, k2, k3, k4, strict=True)
            ]
            applied1, applied4 = end1, end4
        return state, (applied1, applied4)

    @property
    def time(self) -> float:
        """Simulated time (s) since the last reset."""
        return self._time

    @property
    def state(self) -> tuple[float, ...]:
        """The full integrator state (see ``physical_dynamics``), a copy."""
        return tuple(self._state)

    @property
    def q(self) -> NDArray[np.float64]:
        """Generalized coordinates (x, y, phi, th1..th4) (m, m, rad, rad), a copy."""
        return np.array(self._state[:7])

    @property
    def qdot(self) -> NDArray[np.float64]:
        """Generalized velocities (xdot, ydot in the world frame, phidot, w1..w4), a copy."""
        s = self._state
        c, sn = math.cos(s[2]), math.sin(s[2])
        vx, vy, omega = s[TWIST], s[TWIST + 1], s[TWIST + 2]
        rates = s[WHEEL_RATE:BASE_STATE_SIZE]
        return np.array([vx * c - vy * sn, vx * sn + vy * c, omega, *rates])

    @property
    def applied_torque(self) -> tuple[float, float]:
        """Torques (N*m) the motors apply to wheels 1 and 4 now (after limit and lag)."""
        return self._applied

    @property
    def commanded_torque(self) -> tuple[float, float]:
        """The last commands (N*m) after clipping to +-torque_limit."""
        return self._commanded

    def kinetic_energy(self) -> float:
        """T = 1/2 nu^T M nu + 1/2 Iw sum w_i^2 (J), nu the body twist."""
        s = self._state
        nu = np.array(s[TWIST:WHEEL_RATE])
        rates = np.array(s[WHEEL_RATE:BASE_STATE_SIZE])
        chassis = 0.5 * float(nu @ self._dynamics.mass_matrix @ nu)
        return chassis + 0.5 * self._params.wheel_inertia * float(rates @ rates)

    def truth(self) -> PlantTruth:
        """The ground truth at the current state (``PlantTruth`` of the ideal plant).

        longitudinal_force / lateral_force: tyre forces Fx, Fy (N, body frame, ground on
        vehicle); rolling_torque: rolling resistance + bearing friction (N*m); torque: the
        applied motor torques; constraint_residual 0.0 and multipliers () (no constraint);
        dissipated_power = -(sum Fx*v_sx + Fy*v_sy + sum tau_res*w) >= 0 (W).

        The scalar integrator reads the contact values its RK4 evaluated at this state (the
        next period's first stage: the derivative's operation order, so forces, spin torques
        and energies equal the reference ``tyre`` law's to rounding; slips, loads and the state
        are the same floats); the jit path evaluates that stage in Python; the reference
        integrator calls ``PhysicalDynamics.contacts`` and ``kinetic_energy``.
        """
        if self._advance is None:
            return self._reference_truth()
        # the contact values the scalar RK4 computed at this state (the next period's first
        # stage, physical_scalar.end_fields), or the same generated evaluation when no step has
        # run since the reset (or on the jit path); the fields from the generated truth_at
        end = self._end
        if end is None:
            end = self._end = self._end_at(self._state)
        return self._truth_at(self._state, end, self._applied, self._time)

    def _reference_truth(self) -> PlantTruth:
        """``truth()`` through ``PhysicalDynamics.contacts`` and numpy (the reference)."""
        s = self._state
        contacts = self._dynamics.contacts(s)
        applied1, applied4 = self._applied
        rates = tuple(s[WHEEL_RATE:BASE_STATE_SIZE])
        dissipated = -sum(
            fx * sx + fy * sy
            for fx, sx, fy, sy in zip(
                contacts.longitudinal_force,
                contacts.longitudinal_slip,
                contacts.lateral_force,
                contacts.lateral_velocity,
                strict=True,
            )
        ) - sum(t * w for t, w in zip(contacts.resistance_torque, rates, strict=True))
        return PlantTruth(
            time=self._time,
            x=s[0],
            y=s[1],
            phi=s[2],
            vx=s[TWIST],
            vy=s[TWIST + 1],
            omega=s[TWIST + 2],
            wheel_angle=(s[3], s[4], s[5], s[6]),
            wheel_rate=(rates[0], rates[1], rates[2], rates[3]),
            longitudinal_slip=contacts.longitudinal_slip,
            lateral_velocity=contacts.lateral_velocity,
            lateral_force=contacts.lateral_force,
            normal_load=contacts.normal_load,
            constraint_residual=0.0,
            multipliers=(),
            kinetic_energy=self.kinetic_energy(),
            rolling_torque=contacts.resistance_torque,
            longitudinal_force=contacts.longitudinal_force,
            input_power=applied1 * rates[0] + applied4 * rates[3],
            dissipated_power=dissipated,
            torque=(applied1, applied4),
        )
