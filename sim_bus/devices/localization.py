"""The emulated localization node: LocalizationPose / LocalizationTwist from the plant truth.

Pose: world-frame x, y (m) of the reference point; twist: heading φ wrapped to (−π, π] (rad,
world frame), body-frame vx, vy (m/s) and yaw rate ω (rad/s). Optional seeded Gaussian noise
(standard deviations from ``sim.localization``; six draws per sample, always, so each channel's
noise does not depend on the others' settings). Every value is clipped to its DBC signal range,
so an encode never fails; PoseValid = 1 (0 with zero values if the truth is not finite),
PoseReset = 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sim_bus.settings import LocalizationSettings

POSE_FRAME = "LocalizationPose"
TWIST_FRAME = "LocalizationTwist"
_RANGED_SIGNALS = (
    (POSE_FRAME, "PositionX"),
    (POSE_FRAME, "PositionY"),
    (TWIST_FRAME, "Heading"),
    (TWIST_FRAME, "VelocityX"),
    (TWIST_FRAME, "VelocityY"),
    (TWIST_FRAME, "YawRate"),
)


class SignalRange(Protocol):
    """The part of a DBC signal definition the node needs."""

    minimum: float
    maximum: float


class PoseTruth(Protocol):
    """The plant truth the node reads (world pose, body twist; SI)."""

    x: float
    y: float
    phi: float
    vx: float
    vy: float
    omega: float


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped to (−π, π]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped <= -math.pi else wrapped


@dataclass(frozen=True)
class LocalizationSample:
    """Payload signals of one pose/twist pair."""

    pose: dict[str, int | float]
    twist: dict[str, int | float]


class LocalizationNode:
    """Samples the plant truth; ``ranges`` maps (frame, signal) to its DBC range."""

    name = "localization"

    def __init__(
        self,
        settings: LocalizationSettings,
        rng: np.random.Generator,
        ranges: Mapping[tuple[str, str], SignalRange],
    ) -> None:
        if not isinstance(settings, LocalizationSettings):
            raise ValueError(f"settings: expected LocalizationSettings, got {settings!r}")
        missing = [f"{f}.{s}" for f, s in _RANGED_SIGNALS if (f, s) not in ranges]
        if missing:
            raise ValueError(f"ranges: no DBC range for {', '.join(missing)}")
        self.settings = settings
        self._rng = rng
        self._limits = {key: (ranges[key].minimum, ranges[key].maximum) for key in _RANGED_SIGNALS}
        self._sigma = np.array(
            [
                settings.position_noise_m,
                settings.position_noise_m,
                settings.heading_noise_rad,
                settings.velocity_noise_m_s,
                settings.velocity_noise_m_s,
                settings.yaw_rate_noise_rad_s,
            ]
        )
        self.clipped = 0  # values clipped to a DBC range so far

    def _clip(self, frame: str, signal: str, value: float) -> float:
        low, high = self._limits[(frame, signal)]
        if value < low:
            self.clipped += 1
            return low
        if value > high:
            self.clipped += 1
            return high
        return value

    def sample(self, truth: PoseTruth) -> LocalizationSample:
        """The pose and twist signals for ``truth`` (noise added, heading wrapped, clipped)."""
        noise = self._rng.standard_normal(6) * self._sigma
        x = truth.x + float(noise[0])
        y = truth.y + float(noise[1])
        heading = wrap_angle(truth.phi + float(noise[2]))
        vx = truth.vx + float(noise[3])
        vy = truth.vy + float(noise[4])
        omega = truth.omega + float(noise[5])
        valid = all(math.isfinite(v) for v in (x, y, heading, vx, vy, omega))
        if not valid:  # a diverged plant: report "no fix" rather than a value out of range
            x = y = heading = vx = vy = omega = 0.0
        pose: dict[str, int | float] = {
            "PoseValid": int(valid),
            "PoseReset": 0,
            "PositionX": self._clip(POSE_FRAME, "PositionX", x),
            "PositionY": self._clip(POSE_FRAME, "PositionY", y),
        }
        twist: dict[str, int | float] = {
            "Heading": self._clip(TWIST_FRAME, "Heading", heading),
            "VelocityX": self._clip(TWIST_FRAME, "VelocityX", vx),
            "VelocityY": self._clip(TWIST_FRAME, "VelocityY", vy),
            "YawRate": self._clip(TWIST_FRAME, "YawRate", omega),
        }
        return LocalizationSample(pose, twist)
