"""Why each wheel's reading is (in)valid, and how far each wheel slips (pure, once per tick).

The encoder port reports a reading *invalid* for several unlike reasons, and the supervisor
must name the right one (:class:`~firmware_py.runtime.supervisor.EncoderCondition`):

- ``LATE``: the frames are valid but not fresh: the port's age check (``age_s`` beyond
  ``stale_after_s``) or the M/T estimator's stale gap (two frames further apart than
  ``stale_after_s``, its ``stale_gaps`` counter). Under CPU load this is what happens: the loop
  ticks late, so it sends its Syncs late, so the encoder frames (one per Sync) come further
  apart than the freshness window, and every one of them is valid on the wire;
- ``SENSOR_FAULT``: the node flagged ``SensorFault`` (``fault_frames`` counter);
- ``REINITIALISING``: a node reset, flagged or inferred from counts and times that contradict
  each other (``node_resets`` / ``inconsistent``), or a window not yet started: no velocity yet.

A cause seen when a reading turns invalid is kept while it stays invalid (one frame of the
cause is enough). :func:`wheel_slips` gives the longitudinal slip of each wheel against the
platform's motion, which tells a spun-out wheel (valid encoder, slip far beyond skid-steering)
from a faulty encoder. Wheels 1..4: front left, rear left, rear right, front right.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from firmware_py.estimation import AnomalyCounters
from firmware_py.runtime.supervisor import EncoderCondition

WHEEL_LATERAL_SIGN = (1.0, 1.0, -1.0, -1.0)  # wheels 1, 2 on the left (+y), 3, 4 on the right


@dataclass(frozen=True, slots=True)
class WheelObservation:
    """What the tick knows of one wheel: the port's reading validity and age (s), the host
    receive time (s) of the estimator's latest frame, and the estimator's anomaly counters."""

    valid: bool
    age_s: float
    frame_time_s: float
    counters: AnomalyCounters


@dataclass
class EncoderConditionTracker:
    """Classifies the four wheels tick by tick (see the module doc)."""

    stale_after_s: float
    _counters: list[AnomalyCounters | None] = field(default_factory=lambda: [None] * 4)
    _cause: list[EncoderCondition] = field(default_factory=lambda: [EncoderCondition.OK] * 4)
    _frame_time: list[float] = field(default_factory=lambda: [math.nan] * 4)
    _gap: list[float | None] = field(default_factory=lambda: [None] * 4)

    def classify(self, wheels: Sequence[WheelObservation]) -> tuple[EncoderCondition, ...]:
        """The condition of each wheel this tick (``Health.encoder_condition``)."""
        if len(wheels) != 4:
            raise ValueError(f"wheels: expected 4 observations, got {len(wheels)}")
        one = self._one
        return (one(0, wheels[0]), one(1, wheels[1]), one(2, wheels[2]), one(3, wheels[3]))

    @property
    def gaps(self) -> tuple[float | None, ...]:
        """The latest gap (s) between two frames of each wheel (``Health.encoder_gap``)."""
        return tuple(self._gap)

    def _one(self, index: int, wheel: WheelObservation) -> EncoderCondition:
        before, self._counters[index] = self._counters[index], wheel.counters
        last_time = self._frame_time[index]
        if math.isfinite(wheel.frame_time_s) and wheel.frame_time_s != last_time:
            if math.isfinite(last_time):
                self._gap[index] = wheel.frame_time_s - last_time
            self._frame_time[index] = wheel.frame_time_s
        if wheel.valid:
            self._cause[index] = EncoderCondition.OK
            return EncoderCondition.OK
        now = wheel.counters
        cause = None
        if before is not None:
            if now.fault_frames > before.fault_frames:
                cause = EncoderCondition.SENSOR_FAULT
            elif now.reset_count > before.reset_count:
                cause = EncoderCondition.REINITIALISING
            elif now.stale_gaps > before.stale_gaps:
                cause = EncoderCondition.LATE
        if cause is None and wheel.age_s > self.stale_after_s:
            cause = EncoderCondition.LATE
        if cause is None:
            previous = self._cause[index]
            cause = EncoderCondition.REINITIALISING if previous is EncoderCondition.OK else previous
        self._cause[index] = cause
        return cause


def wheel_slips(
    wheel_rates_rad_s: Sequence[float],
    vx_m_s: float,
    yaw_rate_rad_s: float,
    wheel_radius_m: float,
    half_width_m: float,
) -> tuple[float, ...]:
    """Longitudinal slip (m/s) of wheels 1..4: ``r·θ̇ − (vx − ω·y)``, with the wheel's contact
    at body-frame ``y = ±half_width`` (left +), ``vx`` the body-frame forward velocity of the
    reference point and ``ω`` the yaw rate (rad/s, counter-clockwise positive)."""
    if len(wheel_rates_rad_s) != 4:
        raise ValueError(f"wheel_rates_rad_s: expected 4 rates, got {len(wheel_rates_rad_s)}")
    r, (w1, w2, w3, w4) = wheel_radius_m, wheel_rates_rad_s
    s1, s2, s3, s4 = WHEEL_LATERAL_SIGN
    return (
        r * w1 - (vx_m_s - yaw_rate_rad_s * s1 * half_width_m),
        r * w2 - (vx_m_s - yaw_rate_rad_s * s2 * half_width_m),
        r * w3 - (vx_m_s - yaw_rate_rad_s * s3 * half_width_m),
        r * w4 - (vx_m_s - yaw_rate_rad_s * s4 * half_width_m),
    )
