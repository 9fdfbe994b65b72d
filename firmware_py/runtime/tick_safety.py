"""The safety state one :class:`~firmware_py.runtime.io.FirmwareIO` carries from tick to tick.

One object per run, built by the composition root from the config (:func:`tick_safety`), so
the IO never reads ``cfg``: the receive budget and its flood monitor, the second-sender counter,
one torque ramp per drive, the drive fault-reset sequence, the encoder-condition tracker and the
platform geometry the wheel slips need (m). Pure pieces; the IO calls them once per tick.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from firmware_py.runtime.foreign_sender import ForeignFrameCounter, own_frame_ids
from firmware_py.runtime.safety_settings import fault_reset_sequence, receive_budget, torque_ramps
from firmware_py.safety.encoder_condition import EncoderConditionTracker
from firmware_py.safety.fault_reset import FaultResetSequence
from firmware_py.safety.receive_budget import FloodMonitor, ReceiveBudget
from firmware_py.safety.torque_ramp import TorqueRamp
from hal.frames import FrameSpec
from ssmp_config.schema import Settings


@dataclass(frozen=True, slots=True)
class WheelGeometry:
    """What :func:`~firmware_py.safety.encoder_condition.wheel_slips` needs: wheel radius r
    and half track width b (m, body frame)."""

    wheel_radius_m: float
    half_width_m: float


@dataclass
class TickSafety:
    """The per-run safety objects the IO uses every tick (see the module doc)."""

    budget: ReceiveBudget
    foreign: ForeignFrameCounter
    ramps: tuple[TorqueRamp, TorqueRamp]
    fault_reset: FaultResetSequence
    encoder_conditions: EncoderConditionTracker
    geometry: WheelGeometry
    flood: FloodMonitor = field(default_factory=FloodMonitor)


def tick_safety(
    settings: Settings,
    frames: tuple[FrameSpec, ...],
    extra_own_ids: Mapping[int, str] | None = None,
) -> TickSafety:
    """The safety objects of ``settings``; ``frames``: the codec's DBC frames (the daemon's own ids
    are those whose sender is ``Controller``), ``extra_own_ids``: CANopen ids it sends too."""
    platform = settings.platform
    return TickSafety(
        budget=receive_budget(settings),
        foreign=ForeignFrameCounter(own_frame_ids(frames, extra_own_ids)),
        ramps=torque_ramps(settings),
        fault_reset=fault_reset_sequence(settings),
        encoder_conditions=EncoderConditionTracker(settings.estimator.stale_after_s),
        geometry=WheelGeometry(platform.wheel_radius, platform.half_width),
    )
