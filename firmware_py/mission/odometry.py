"""Odometry out: the signals of the OdometryPose/OdometryTwist pair, and when to send them.

:func:`odometry_signals` turns the controller's pose (world frame), the body-frame twist, its
state and its lateral-slip estimate into the two frames' signal mappings for
``codec.encode``. The codec refuses values outside a signal's DBC range (it never clips), and a
refused frame in the loop would be a fault, so each value is saturated to its range here (and
a non-finite one sent as 0); ``saturated`` in the result names the signals that were. The
heading is wrapped to (-pi, pi]. :class:`OdometrySchedule` says when the pair is due
(``runtime.odometry.period_s``). Pure: no clock, no bus.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from hal.frames import FrameSpec, default_catalog

POSE_FRAME = "OdometryPose"
TWIST_FRAME = "OdometryTwist"


@dataclass(frozen=True)
class OdometrySignals:
    """The pair's payload signals, ready for ``codec.encode(POSE_FRAME, pose)`` and so on."""

    pose: dict[str, float]
    twist: dict[str, float]
    saturated: tuple[str, ...]  # "Frame.Signal" of every value clipped or non-finite


def _frames() -> Mapping[str, FrameSpec]:
    return {f.name: f for f in default_catalog().frames if f.name in (POSE_FRAME, TWIST_FRAME)}


def odometry_signals(
    pose: tuple[float, float, float],
    twist: tuple[float, float, float],
    state: int,
    slip_estimate_m_s: float,
) -> OdometrySignals:
    """Signals of one odometry sample.

    ``pose``: x (m), y (m), phi (rad), world frame; ``twist``: vx (m/s), vy (m/s, left
    positive), omega (rad/s), body frame; ``state``: supervisor state code (ControllerHeartbeat
    table); ``slip_estimate_m_s``: the controller's r·eta3 (m/s, body frame; NaN when none).
    """
    x, y, phi = pose
    vx, vy, omega = twist
    heading = math.remainder(phi, 2.0 * math.pi) if math.isfinite(phi) else math.nan
    frames = _frames()
    saturated: list[str] = []

    def fit(frame: str, signal: str, value: float) -> float:
        spec = frames[frame].signal(signal)
        if not math.isfinite(value):
            saturated.append(f"{frame}.{signal}")
            return 0.0
        clipped = min(spec.maximum, max(spec.minimum, value))
        if clipped != value:
            saturated.append(f"{frame}.{signal}")
        return float(clipped)

    pose_signals = {
        "PositionX": fit(POSE_FRAME, "PositionX", x),
        "PositionY": fit(POSE_FRAME, "PositionY", y),
        "SlipEstimate": fit(POSE_FRAME, "SlipEstimate", slip_estimate_m_s),
    }
    twist_signals = {
        "State": int(fit(TWIST_FRAME, "State", float(state))),
        "Heading": fit(TWIST_FRAME, "Heading", heading),
        "VelocityX": fit(TWIST_FRAME, "VelocityX", vx),
        "VelocityY": fit(TWIST_FRAME, "VelocityY", vy),
        "YawRate": fit(TWIST_FRAME, "YawRate", omega),
    }
    return OdometrySignals(pose_signals, twist_signals, tuple(saturated))


class OdometrySchedule:
    """Due every ``period_s`` (s) of loop time: ``due(t)`` is True once per period."""

    def __init__(self, period_s: float) -> None:
        if isinstance(period_s, bool) or not isinstance(period_s, int | float) or not period_s > 0:
            raise ValueError(f"runtime.odometry.period_s must be > 0 s, got {period_s!r}")
        self.period_s = float(period_s)
        self._next: float | None = None

    def due(self, t: float) -> bool:
        """True when the pair should be sent at loop time ``t`` (s); the first call is due."""
        if self._next is None or t >= self._next:
            # the next slot on the grid, skipping any missed ones (never a burst)
            start = t if self._next is None else self._next
            missed = math.floor((t - start) / self.period_s)
            self._next = start + (missed + 1) * self.period_s
            return True
        return False
