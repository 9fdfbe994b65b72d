"""The ideal plant: the constrained 7-DOF SSMP with wheel-ground resistance, integrated by RK4.

The wheels of the constraint set S never slip longitudinally (up to round-off); every contact
feels the smoothed-Coulomb + viscous lateral resistance and, optionally, rolling resistance.
The equations are those of ``lagrangian`` (world frame, KKT) evaluated in the equivalent
closed form of ``body_dynamics``; the derivation is in docs/plant-ideal.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_bus.parameters import PlantParameters
from sim_bus.plant.body_dynamics import STATE_SIZE, TWIST, WHEEL_RATE, BodyFrameDynamics
from sim_bus.plant.constraint_set import constraint_set_name, parse_constraint_set
from sim_bus.plant.ideal_scalar import compile_advance, compile_truth_at
from sim_bus.plant.integrate import rk4_step

INTEGRATORS = ("scalar", "reference")

DEFAULT_MAX_STEP_S = 0.001
"""Default RK4 substep (s); about 1/20 of the stability limit of the paper's defaults."""

DEFAULT_BAUMGARTE = 20.0
"""Default decay rate (1/s) of a longitudinal-constraint residual."""


@dataclass(frozen=True)
class PlantTruth:
    """Ground truth of the plant at one instant (SI units).

    Pose x, y (m), phi (rad, unwrapped) in the world frame; twist vx, vy (m/s), omega (rad/s) of
    the reference point in the body frame. Per wheel (1..4): wheel_angle (rad), wheel_rate
    (rad/s), longitudinal_slip = vx - omega*wheel_y - r*wheel_rate (m/s), lateral_velocity of
    the contact point (m/s, body y), lateral_force (N, body y), rolling_torque (N*m),
    longitudinal_force (N, body x; the multiplier at wheels of S, 0 elsewhere), normal_load (N).
    constraint_residual: max |A qdot| over S (m/s); multipliers: lambda for the wheels of S in
    ascending order (N). kinetic_energy (J); input_power = tau1*w1 + tau4*w4 (W);
    dissipated_power = -(sum F_lat v_lat + sum tau_rr w) >= 0 (W). Force quantities are those
    of the held torques ``torque`` = (tau1, tau4) (N*m) at this state.
    """

    time: float
    x: float
    y: float
    phi: float
    vx: float
    vy: float
    omega: float
    wheel_angle: tuple[float, float, float, float]
    wheel_rate: tuple[float, float, float, float]
    longitudinal_slip: tuple[float, float, float, float]
    lateral_velocity: tuple[float, float, float, float]
    lateral_force: tuple[float, float, float, float]
    normal_load: tuple[float, float, float, float]
    constraint_residual: float
    multipliers: tuple[float, ...]
    kinetic_energy: float
    rolling_torque: tuple[float, float, float, float]
    longitudinal_force: tuple[float, float, float, float]
    input_power: float
    dissipated_power: float
    torque: tuple[float, float]


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return number


class IdealPlant:
    """Constrained rigid-body plant for one constraint set S.

    ``max_step_s`` (s) bounds the RK4 substep; it must not exceed the stability limit of the
    stiffest (at-rest) linearization, ``stable_step_limit_s``. ``baumgarte`` (1/s) is the decay
    rate imposed on a constraint residual. ``integrator``: ``"scalar"`` (default) steps through
    the generated straight-line RK4 of :mod:`sim_bus.plant.ideal_scalar`, ``"reference"``
    through ``BodyFrameDynamics.derivative`` and ``rk4_step``; both give the same floats.
    """

    def __init__(
        self,
        params: PlantParameters,
        constraint_set: str | Sequence[int],
        *,
        max_step_s: float = DEFAULT_MAX_STEP_S,
        baumgarte: float = DEFAULT_BAUMGARTE,
        integrator: str = "scalar",
    ) -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator: must be one of {INTEGRATORS}, got {integrator!r}")
        if not isinstance(params, PlantParameters):
            raise ValueError(f"params: expected PlantParameters, got {type(params).__name__}")
        self._params = params
        self._wheels = parse_constraint_set(constraint_set)
        self._max_step_s = _finite("max_step_s", max_step_s)
        if self._max_step_s <= 0.0:
            raise ValueError(f"max_step_s: must be > 0, got {max_step_s!r}")
        rate = _finite("baumgarte", baumgarte)
        if rate < 0.0:
            raise ValueError(f"baumgarte: must be >= 0 (1/s), got {baumgarte!r}")
        self._dynamics = BodyFrameDynamics(params, self._wheels, rate)
        self.integrator = integrator
        self._advance = compile_advance(self._dynamics) if integrator == "scalar" else None
        self._truth_at = (
            compile_truth_at(self._dynamics, PlantTruth) if integrator == "scalar" else None
        )
        self._stable_step_limit_s = self._dynamics.stable_step_limit()
        if self._max_step_s > self._stable_step_limit_s:
            raise ValueError(
                f"max_step_s: {self._max_step_s!r} s exceeds the RK4 stability limit "
                f"{self._stable_step_limit_s:.6g} s of these surface/baumgarte parameters"
            )
        self._state: list[float] = [0.0] * STATE_SIZE
        self._time = 0.0
        self._torque = (0.0, 0.0)
        self.reset(0.0, 0.0, 0.0)

    # -- configuration ----------------------------------------------------------------------

    @property
    def params(self) -> PlantParameters:
        """The plant parameters."""
        return self._params

    @property
    def constraint_set(self) -> str:
        """S as its canonical string, e.g. "124"."""
        return constraint_set_name(self._wheels)

    @property
    def constrained_wheels(self) -> tuple[int, ...]:
        """S as ascending wheel numbers."""
        return self._wheels

    @property
    def max_step_s(self) -> float:
        """Upper bound of one RK4 substep (s)."""
        return self._max_step_s

    @property
    def stable_step_limit_s(self) -> float:
        """RK4 stability limit (s) of the at-rest linearization of these parameters."""
        return self._stable_step_limit_s

    @property
    def dynamics(self) -> BodyFrameDynamics:
        """The body-frame evaluator (read-only use: derivatives, accelerations, Jacobian)."""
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
        omega) (m/s, m/s, rad/s). Every wheel rolls: w_i = (vx - omega*wheel_y_i)/r; wheel
        angles, time and held torques are zero. vy is taken as given (lateral slip)."""
        pose = [_finite(name, value) for name, value in (("x", x), ("y", y), ("phi", phi))]
        twist = [_finite(name, value) for name, value in (("vx", vx), ("vy", vy), ("omega", omega))]
        r = self._params.wheel_radius
        rates = [(twist[0] - twist[2] * wy) / r for wy in self._params.wheel_y]
        self._state = [*pose, 0.0, 0.0, 0.0, 0.0, *twist, *rates]
        self._time = 0.0
        self._torque = (0.0, 0.0)

    def step(self, tau1: float, tau4: float, dt: float) -> None:
        """Advance ``dt`` (s) holding the wheel-1 and wheel-4 torques (N*m) constant."""
        torque1, torque4 = _finite("tau1", tau1), _finite("tau4", tau4)
        duration = _finite("dt", dt)
        if duration <= 0.0:
            raise ValueError(f"dt: must be > 0 s, got {dt!r}")
        substeps = max(1, math.ceil(duration / self._max_step_s - 1e-9))
        h = duration / substeps
        if self._advance is not None:
            self._state = self._advance(self._state, torque1, torque4, h, substeps)
            self._time += duration
            self._torque = (torque1, torque4)
            return
        derivative = self._dynamics.derivative

        def rate(state: Sequence[float]) -> list[float]:
            return derivative(state, torque1, torque4)

        state = self._state
        for _ in range(substeps):
            state = rk4_step(rate, state, h)
        self._state = state
        self._time += duration
        self._torque = (torque1, torque4)

    @property
    def time(self) -> float:
        """Simulated time (s) since the last reset."""
        return self._time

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
        return np.array([vx * c - vy * sn, vx * sn + vy * c, omega, *s[WHEEL_RATE:]])

    def kinetic_energy(self) -> float:
        """T = 1/2 nu^T M nu + 1/2 Iw sum w_i^2 (J), nu = (vx, vy, omega) the body twist.

        M = [[mc, 0, -mc dy], [0, mc, mc dx], [-mc dy, mc dx, Icw]]."""
        s = self._state
        p = self._params
        vx, vy, omega = s[TWIST], s[TWIST + 1], s[TWIST + 2]
        dx, dy = p.com_offset
        mc = p.chassis_mass
        chassis = 0.5 * mc * (vx * vx + vy * vy) + mc * omega * (dx * vy - dy * vx)
        chassis += 0.5 * p.yaw_inertia * omega * omega
        spin = sum(rate * rate for rate in s[WHEEL_RATE:])
        return chassis + 0.5 * p.wheel_inertia * spin

    def truth(self) -> PlantTruth:
        """The full ground truth at the current state with the last held torques.

        The scalar integrator computes it with the generated ``truth_at``
        (:func:`~sim_bus.plant.ideal_scalar.truth_source`) on plain floats in the operation order
        of the reference (``BodyFrameDynamics.accelerations`` and the ``contact`` law): the same
        values.
        """
        if self._truth_at is not None:
            return self._truth_at(self._state, self._torque, self._time)
        return self._reference_truth()

    def _reference_truth(self) -> PlantTruth:
        """``truth()`` through ``BodyFrameDynamics.accelerations`` (the reference)."""
        s = self._state
        p = self._params
        torque1, torque4 = self._torque
        details = self._dynamics.accelerations(s, torque1, torque4)
        vx, vy, omega = s[TWIST], s[TWIST + 1], s[TWIST + 2]
        rates = tuple(s[WHEEL_RATE:])
        slip = tuple(
            vx - omega * wy - p.wheel_radius * w for wy, w in zip(p.wheel_y, rates, strict=True)
        )
        longitudinal = [0.0, 0.0, 0.0, 0.0]
        for wheel, force in zip(self._wheels, details.multipliers, strict=True):
            longitudinal[wheel - 1] = force
        dissipated = -sum(
            f * v for f, v in zip(details.lateral_force, details.lateral_velocity, strict=True)
        ) - sum(t * w for t, w in zip(details.rolling_torque, rates, strict=True))
        return PlantTruth(
            time=self._time,
            x=s[0],
            y=s[1],
            phi=s[2],
            vx=vx,
            vy=vy,
            omega=omega,
            wheel_angle=tuple(s[3:7]),
            wheel_rate=rates,
            longitudinal_slip=slip,
            lateral_velocity=details.lateral_velocity,
            lateral_force=details.lateral_force,
            normal_load=self._dynamics.normal_loads,
            constraint_residual=max(abs(res) for res in details.constraint_residual),
            multipliers=details.multipliers,
            kinetic_energy=self.kinetic_energy(),
            rolling_torque=details.rolling_torque,
            longitudinal_force=tuple(longitudinal),
            input_power=torque1 * rates[0] + torque4 * rates[3],
            dissipated_power=dissipated,
            torque=(torque1, torque4),
        )
