"""Why each wheel's reading is (in)valid, and how far each wheel slips (pure, once per tick).

The encoder port reports a reading *invalid* for several unlike reasons, and the supervisor
must name the right one (:class:`~firmware_py.safety.supervisor.EncoderCondition`):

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

from firmware_py.safety.supervisor import EncoderCondition

WHEEL_LATERAL_SIGN = (1.0, 1.0, -1.0, -1.0)  # wheels 1, 2 on the left (+y), 3, 4 on the right


_OK, _LATE = EncoderCondition.OK, EncoderCondition.LATE
_FAULT, _REINIT = EncoderCondition.SENSOR_FAULT, EncoderCondition.REINITIALISING
_ALL_VALID, _ALL_OK = (True,) * 4, (_OK,) * 4


@dataclass
class EncoderConditionTracker:
    """Classifies the four wheels tick by tick (see the module doc)."""

    stale_after_s: float
    _counts: list[tuple[int, int, int] | None] = field(default_factory=lambda: [None] * 4)
    _cause: list[EncoderCondition] = field(default_factory=lambda: [EncoderCondition.OK] * 4)
    _frame_time: list[float] = field(default_factory=lambda: [math.nan] * 4)
    _gap: list[float | None] = field(default_factory=lambda: [None] * 4)

    def classify(
        self,
        now: float,
        valid: Sequence[bool],
        ages: Sequence[float],
        counts: Sequence[tuple[int, int, int]],
    ) -> tuple[EncoderCondition, ...]:
        """The condition of each wheel 1..4 this tick (``Health.encoder_condition``) from the
        encoder port's ``valid`` flags and reading ages (s, inf: no frame yet) at ``now`` (s)
        and each estimator's ``(fault_frames, reset_count, stale_gaps)``; the frame behind a
        reading was received at ``now - age``."""
        if not len(valid) == len(ages) == len(counts) == 4:
            sizes = f"{len(valid)} valid flags, {len(ages)} ages, {len(counts)} counts"
            raise ValueError(f"wheels: expected 4 of each, got {sizes}")
        frame_times, gaps = self._frame_time, self._gap
        for index, age in enumerate(ages):
            if age - age == 0.0:  # a frame behind the reading: its receive time
                frame_time, last_time = now - age, frame_times[index]
                if frame_time != last_time and frame_time - frame_time == 0.0:
                    if last_time - last_time == 0.0:
                        gaps[index] = frame_time - last_time
                    frame_times[index] = frame_time
        previous_counts, causes = self._counts, self._cause
        if valid == _ALL_VALID:  # the common tick
            previous_counts[:] = counts
            causes[:] = _ALL_OK
            return _ALL_OK
        stale = self.stale_after_s
        conditions: list[EncoderCondition] = []
        for index in range(4):
            before = previous_counts[index]
            current = previous_counts[index] = counts[index]
            age = ages[index]
            if valid[index]:
                causes[index] = _OK
                conditions.append(_OK)
                continue
            cause = None
            if before is not None:
                if current[0] > before[0]:
                    cause = _FAULT
                elif current[1] > before[1]:
                    cause = _REINIT
                elif current[2] > before[2]:
                    cause = _LATE
            if cause is None and age > stale:
                cause = _LATE
            if cause is None:
                previous = causes[index]
                cause = _REINIT if previous is _OK else previous
            causes[index] = cause
            conditions.append(cause)
        return tuple(conditions)

    @property
    def gaps(self) -> tuple[float | None, ...]:
        """The latest gap (s) between two frames of each wheel (``Health.encoder_gap``)."""
        return tuple(self._gap)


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
