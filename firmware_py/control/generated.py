"""The tracking controller generated per constraint set and settings (the default).

:class:`GeneratedTrackingController` is :class:`~firmware_py.control.tracking.TrackingController`
with its whole step replaced by straight-line scalar code generated from it at build time
(:mod:`~firmware_py.control.generated_tick` around the law of
:mod:`~firmware_py.control.generated_source`): η from ν, Samson's law (plain or
slip-compensated, with β and β̇), D*(η) (or Y(η)·θ with the ground estimate), the
factitious-force law, the torque clip and its feedback into ηx,r, the traction limiter
(:mod:`~firmware_py.control.generated_traction`) with its second solve, the ground
estimator's update and the governor's limit usage.  The governor itself (the reference's
re-timing) is the general controller's, used by the loop as for the general law.  The general
controller it is built from stays the source of truth; the tests step both on random states for
every constraint set the config accepts and every switch of ``ControllerSettings``.

Pure, like the general controller: :meth:`step` maps (state, measurement, desired) to (next
state, output); the output holds the same fields (numpy vectors, body-frame units as there;
:mod:`~firmware_py.control.generated_output`: the fields no tick's consumer reads are made when
first read).  The state holds tuples of floats where
the general law's holds vectors (ηx,r, the traction bounds, θ̂); either kind is accepted, and
so is a tuple of floats for the measurement's ν.
One difference by construction: a term whose coefficient is exactly zero is not evaluated, so a
non-finite entry of ν that the set's law does not read (the wheel rate of a constrained wheel)
does not turn every output into NaN as numpy's product does.  The loop never steps on such a
measurement: it faults on any non-finite ν first (:mod:`firmware_py.runtime.loop`).
"""

from __future__ import annotations

from firmware_py.control.generated_tick import ControllerCode, compile_controller
from firmware_py.control.tracking import (
    ControllerSettings,
    ControllerState,
    ControlOutput,
    Measurement,
    TrackingController,
)
from firmware_py.model.parameters import PlatformParameters
from firmware_py.trajectory.base import TrajectorySample

CONTROLLER_LAWS: tuple[str, ...] = ("generated", "general")


class GeneratedTrackingController(TrackingController):
    """The tracking controller on the code generated for ``settings``."""

    def __init__(self, params: PlatformParameters, settings: ControllerSettings) -> None:
        super().__init__(params, settings)
        self.code: ControllerCode = compile_controller(self)
        # the instance's step is the generated function itself (no method frame around it)
        self.step = self.code.step  # type: ignore[method-assign]

    def step(
        self, state: ControllerState, measurement: Measurement, desired: TrajectorySample
    ) -> tuple[ControllerState, ControlOutput]:
        """The generated step (what the instance's ``step`` is; see the module doc)."""
        return self.code.step(state, measurement, desired)
