"""The tracking controller with its dynamic law generated per constraint set (the default).

:class:`GeneratedTrackingController` is :class:`~firmware_py.control.tracking.TrackingController`
with the per-tick numpy work replaced by the straight-line scalar code of
:mod:`~firmware_py.control.generated_source`: η from ν, D*(η) (or Y(η)·θ with the ground
estimate), the factitious-force law, the torque clip and its feedback into ηx,r.  Everything
around the law is the general controller's own code, called as is: Samson's law (plain or
slip-compensated, with β and β̇), the traction limiter, the ground estimator, the governor and
the limit usage.  The general controller it is built from stays the source of truth; the tests
step both on random states for every constraint set the config accepts and every switch of
``ControllerSettings``.

Pure, like the general controller: :meth:`step` maps (state, measurement, desired) to (next
state, output); the output holds the same fields (numpy vectors, body-frame units as there).
One difference by construction: a term whose coefficient is exactly zero is not evaluated, so a
non-finite entry of ν that the set's law does not read (the wheel rate of a constrained wheel)
does not turn every output into NaN as numpy's product does.  The loop never steps on such a
measurement: it faults on any non-finite ν first (:mod:`firmware_py.runtime.loop`).
"""

from __future__ import annotations

import struct
from operator import itemgetter

import numpy as np

from firmware_py.control.factitious import DynamicCommand
from firmware_py.control.generated_source import value_layout
from firmware_py.control.generated_tick import ControllerCode, compile_controller
from firmware_py.control.tracking import (
    ControllerSettings,
    ControllerState,
    ControlOutput,
    Measurement,
    TrackingController,
)
from firmware_py.model.parameters import PlatformParameters
from firmware_py.slot_constructor import slot_constructor
from firmware_py.trajectory.base import TrajectorySample

CONTROLLER_LAWS: tuple[str, ...] = ("generated", "general")

# The vectors of one tick, in the order ``step`` unpacks them from the law's flat values.
_VECTORS = (
    "torque",
    "torque_unclipped",
    "factitious",
    "eta_ref",
    "eta_ref_dot",
    "eta_error",
    "eta",
)
_from_buffer = np.frombuffer
_command = slot_constructor(DynamicCommand)
_output = slot_constructor(ControlOutput)
_state = slot_constructor(ControllerState)


class GeneratedTrackingController(TrackingController):
    """The tracking controller on the law generated for ``settings.constraint_set``."""

    def __init__(self, params: PlatformParameters, settings: ControllerSettings) -> None:
        super().__init__(params, settings)
        self.code: ControllerCode = compile_controller(self)
        self._ground_start: tuple[float, float] | None = (
            None if self.ground is None else tuple(self.ground.initial().tolist())
        )
        layout = value_layout(self.model.m)
        self._pack = struct.Struct(f"{sum(s.stop - s.start for s in layout.values())}d").pack
        self._split = itemgetter(*(layout[name] for name in _VECTORS))
        self._next_extra = layout["next_extra"]

    def step(
        self, state: ControllerState, measurement: Measurement, desired: TrajectorySample
    ) -> tuple[ControllerState, ControlOutput]:
        nu_values = measurement.body_velocity.tolist()
        code = self.code
        extra = state.extra_ref  # this law's own state holds a tuple; a vector works as well
        if extra is None:
            extra = code.auxiliary(nu_values)[2:]
        theta = state.ground_estimate
        if theta is None:
            theta = self._ground_start
        elif type(theta) is not tuple:
            theta = (float(theta[0]), float(theta[1]))
        pose = measurement.pose
        values, kin, clipped, next_theta, limited, next_caps, beta, beta_rate, usage = code.tick(
            nu_values,
            pose.x,
            pose.y,
            pose.phi,
            desired,
            extra,
            state.traction_caps,
            theta,
            state.sideslip,
            state.sideslip_rate,
        )
        # One buffer for every vector of the tick; the vectors are views into it.
        flat = _from_buffer(bytearray(self._pack(*values)))
        torque, unclipped, factitious, eta_ref, eta_ref_dot, eta_error, eta_v = self._split(flat)
        command = _command(
            torque=torque,
            torque_unclipped=unclipped,
            saturated=clipped,
            factitious=factitious,
            eta_ref=eta_ref,
            eta_ref_dot=eta_ref_dot,
            eta_error=eta_error,
        )
        output = _output(
            torque=torque,
            saturated=clipped,
            factitious=factitious,
            eta=eta_v,
            eta_ref=eta_ref,
            eta_error=eta_error,
            kinematic=kin,
            lateral_slip_estimate=-self.params.wheel_radius * extra[0],
            sideslip=beta,
            dynamic=command,
            traction_limited=limited,
            limit_usage=usage,
            ground_estimate=theta,
        )
        next_state = _state(
            extra_ref=values[self._next_extra],
            traction_caps=next_caps,
            ground_estimate=next_theta,
            sideslip=beta,
            sideslip_rate=beta_rate,
        )
        return next_state, output
