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

_OK, _LATE = EncoderCondition.OK, EncoderCondition.LATE
_FAULT, _REINIT = EncoderCondition.SENSOR_FAULT, EncoderCondition.REINITIALISING
_ALL_VALID, _ALL_OK = (True,) * 4, (_OK,) * 4


@dataclass
class EncoderConditionTracker:
    """Classifies the four wheels tick by tick (see the module doc)."""

    stale_after_s: float
    _counts: tuple[tuple[int, int, int] | None, ...] = (None,) * 4
    _cause: tuple[EncoderCondition, ...] = _ALL_OK
    _frame_time: tuple[float, ...] = (math.nan,) * 4
    gaps: tuple[float | None, ...] = field(default=(None,) * 4, init=False)
    """The latest gap (s) between two frames of each wheel (``Health.encoder_gap``)."""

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
        # each wheel's frame behind its reading, received at now - age (kept when that is not
        # finite: no frame yet); a new one gives the gap since the one before
        first, second, third, fourth = ages
        frame_times = l1, l2, l3, l4 = self._frame_time
        t1, t2, t3, t4 = now - first, now - second, now - third, now - fourth
        times = (
            t1 if t1 - t1 == 0.0 else l1,
            t2 if t2 - t2 == 0.0 else l2,
            t3 if t3 - t3 == 0.0 else l3,
            t4 if t4 - t4 == 0.0 else l4,
        )
        if times != frame_times:
            t1, t2, t3, t4 = times
            g1, g2, g3, g4 = self.gaps
            self.gaps = (
                t1 - l1 if t1 != l1 and l1 - l1 == 0.0 else g1,
                t2 - l2 if t2 != l2 and l2 - l2 == 0.0 else g2,
                t3 - l3 if t3 != l3 and l3 - l3 == 0.0 else g3,
                t4 - l4 if t4 != l4 and l4 - l4 == 0.0 else g4,
            )
            self._frame_time = times
        previous_counts = self._counts
        self._counts = counts = tuple(counts)
        if valid == _ALL_VALID:  # the common tick
            self._cause = _ALL_OK
            return _ALL_OK
        stale, causes = self.stale_after_s, self._cause
        conditions: list[EncoderCondition] = []
        for index in range(4):
            before, current, age = previous_counts[index], counts[index], ages[index]
            if valid[index]:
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
            conditions.append(cause)
        self._cause = result = tuple(conditions)
        return result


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
    # the contacts' forward speed vx − ω·y: y = +b on the left (wheels 1, 2), −b on the right
    # (3, 4); ω·(−b) is exactly −(ω·b), so each side is one subtraction or addition
    turn = yaw_rate_rad_s * half_width_m
    left, right = vx_m_s - turn, vx_m_s + turn
    return (r * w1 - left, r * w2 - left, r * w3 - right, r * w4 - right)
