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

from functools import partial
from operator import itemgetter

import numpy as np

from firmware_py.control.factitious import DynamicCommand
from firmware_py.control.generated_source import LawCode, compile_law, value_layout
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
    "next_extra",
    "eta",
)
_command = slot_constructor(DynamicCommand)
_output = slot_constructor(ControlOutput)
_state = slot_constructor(ControllerState)


class GeneratedTrackingController(TrackingController):
    """The tracking controller on the law generated for ``settings.constraint_set``."""

    def __init__(self, params: PlatformParameters, settings: ControllerSettings) -> None:
        super().__init__(params, settings)
        self.code: LawCode = compile_law(
            self.dynamic, settings.samson, settings.slip_compensation, self.ground is not None
        )
        layout = value_layout(self.model.m)
        self._split = itemgetter(*(layout[name] for name in _VECTORS))

    def step(
        self, state: ControllerState, measurement: Measurement, desired: TrajectorySample
    ) -> tuple[ControllerState, ControlOutput]:
        settings = self.settings
        r = self.params.wheel_radius
        nu = measurement.body_velocity
        nu_values = nu.tolist()
        code = self.code
        extra = (
            code.auxiliary(nu_values)[2:] if state.extra_ref is None else state.extra_ref.tolist()
        )
        slip_estimate = -r * extra[0]
        sideslip, sideslip_rate = 0.0, 0.0
        if settings.slip_compensation:
            sideslip = self._sideslip(slip_estimate, nu_values[0])
            if settings.sideslip_rate:
                sideslip_rate = self._sideslip_rate(state, sideslip)
        lim1 = lim4 = self.dynamic.torque_limit
        caps = check = None
        slip_usage = 0.0
        if self.traction is not None:
            caps = self.traction.initial() if state.traction_caps is None else state.traction_caps
            check = self.traction.bound(caps, nu)
            slip_usage = check.usage
            lim1 = min(lim1, float(check.bound[0]))
            lim4 = min(lim4, float(check.bound[1]))
        theta = None
        if self.ground is not None:
            theta = (
                self.ground.initial() if state.ground_estimate is None else state.ground_estimate
            )
        pose = measurement.pose
        law = partial(
            code.law,
            nu_values,
            pose.x,
            pose.y,
            pose.phi,
            desired,
            extra,
            sideslip,
            sideslip_rate,
            None if theta is None else theta.tolist(),
        )  # the torque bounds (N·m) of wheels 1 and 4 still to give
        values, kin, clipped, y = law(lim1, lim4)
        traction_limited = False
        if check is not None:
            bound = check.bound
            traction_limited = bool(abs(values[2]) > bound[0] or abs(values[3]) > bound[1])
            if traction_limited:  # the general law's second solve, with one factor at low speed
                kept = self._direction_keeping_bound(
                    np.array((values[2], values[3])), bound, nu_values[0]
                )
                assert kept is not None
                limit = self.dynamic.torque_limit
                values, kin, clipped, y = law(
                    min(limit, float(kept[0])), min(limit, float(kept[1]))
                )
        flat = np.array(values)
        torque, unclipped, factitious, eta_ref, eta_ref_dot, eta_error, next_extra, eta_v = (
            self._split(flat)
        )
        command = _command(
            torque=torque,
            torque_unclipped=unclipped,
            saturated=clipped,
            factitious=factitious,
            eta_ref=eta_ref,
            eta_ref_dot=eta_ref_dot,
            eta_error=eta_error,
        )
        if self.traction is not None and caps is not None and check is not None:
            caps = self.traction.next_caps(caps, check, torque)
        next_theta = theta
        if self.ground is not None and theta is not None and y is not None:
            excited = self.ground.excited(nu_values[0], clipped)
            next_theta = self.ground.update(theta, np.array(y).T, eta_error, excited)
        limit_usage = self._limit_usage(slip_usage, command, pose.phi - desired.phi)
        output = _output(
            torque=torque,
            saturated=clipped,
            factitious=factitious,
            eta=eta_v,
            eta_ref=eta_ref,
            eta_error=eta_error,
            kinematic=kin,
            lateral_slip_estimate=slip_estimate,
            sideslip=sideslip,
            dynamic=command,
            traction_limited=traction_limited,
            limit_usage=limit_usage,
            ground_estimate=None if theta is None else (float(theta[0]), float(theta[1])),
        )
        next_state = _state(
            extra_ref=next_extra,
            traction_caps=caps,
            ground_estimate=next_theta,
            sideslip=sideslip,
            sideslip_rate=sideslip_rate,
        )
        return next_state, output
