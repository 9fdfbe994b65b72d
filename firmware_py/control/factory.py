"""Build the tracking controller the config selects (``controller.kind``).

* ``factitious`` (default): Samson's law cascaded with the model-based factitious-force law;
  ``controller.law`` ``generated`` (default) runs the law generated for the constraint set
  (:class:`~firmware_py.control.generated.GeneratedTrackingController`), ``general`` the
  general model's :class:`~firmware_py.control.tracking.TrackingController`.
* ``baseline``: :class:`~firmware_py.control.baseline.BaselineController`, Samson's law over
  per-wheel PI velocity loops (``controller.baseline``: kp, ki, integral_limit,
  track_scale).

Both satisfy :class:`Controller`: the runtime loop and the simulation use only that.
"""

from __future__ import annotations

from typing import Protocol

from firmware_py.control.baseline import BaselineController, BaselineGains
from firmware_py.control.generated import GeneratedTrackingController
from firmware_py.control.governor import SpeedGovernor
from firmware_py.control.tracking import (
    ControllerSettings,
    ControllerState,
    ControlOutput,
    Measurement,
    TrackingController,
)
from firmware_py.model.parameters import PlatformParameters
from firmware_py.trajectory.base import TrajectorySample
from ssmp_config.schema import BaselineSection, ControllerSection

CONTROLLER_KINDS: tuple[str, ...] = ("factitious", "baseline")


class ControllerKindError(ValueError):
    """``controller.kind`` names no known controller."""


class VelocityCoordinates(Protocol):
    @property
    def m(self) -> int: ...


class Controller(Protocol):
    """What the runtime needs of a controller: a pure step at the fixed rate ``1/dt``."""

    settings: ControllerSettings
    dt: float  # s
    governor: SpeedGovernor | None  # the feasible-speed governor; None: reference on the clock

    @property
    def model(self) -> VelocityCoordinates: ...

    def step(
        self, state: ControllerState, measurement: Measurement, desired: TrajectorySample
    ) -> tuple[ControllerState, ControlOutput]: ...


def baseline_gains(section: BaselineSection, torque_limit_nm: float) -> BaselineGains:
    """The baseline's wheel-loop gains from ``controller.baseline``.

    ``integral_limit`` null means ``torque_limit_nm`` (``platform.torque_limit``, N·m).
    """
    limit = section.integral_limit
    return BaselineGains(
        kp=float(section.kp),
        ki=float(section.ki),
        integral_limit=float(torque_limit_nm if limit is None else limit),
    )


def build_controller(
    section: ControllerSection, params: PlatformParameters, settings: ControllerSettings
) -> TrackingController | BaselineController:
    """The controller ``controller.kind`` selects, on ``params`` with ``settings``."""
    kind = section.kind
    if kind == "factitious":
        if section.law == "general":
            return TrackingController(params, settings)
        return GeneratedTrackingController(params, settings)
    if kind == "baseline":
        gains = baseline_gains(section.baseline, params.torque_limit)
        scale = section.baseline.track_scale
        return BaselineController(params, settings, gains, track_scale=scale)
    raise ControllerKindError(
        f"controller.kind: must be one of {', '.join(CONTROLLER_KINDS)}; got {kind!r}"
    )
