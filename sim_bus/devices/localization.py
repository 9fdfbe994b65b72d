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
from typing import NamedTuple, Protocol

import numpy as np

from sim_bus.settings import LocalizationSettings

POSE_FRAME = "LocalizationPose"
TWIST_FRAME = "LocalizationTwist"
POSE_FIELDS = ("PoseValid", "PoseReset", "PositionX", "PositionY")
"""The LocalizationPose payload signals in the order of :class:`PoseValues`."""
TWIST_FIELDS = ("Heading", "VelocityX", "VelocityY", "YawRate")
"""The LocalizationTwist payload signals in the order of :class:`TwistValues`."""
_RANGED_SIGNALS = (
    (POSE_FRAME, "PositionX"),
    (POSE_FRAME, "PositionY"),
    (TWIST_FRAME, "Heading"),
    (TWIST_FRAME, "VelocityX"),
    (TWIST_FRAME, "VelocityY"),
    (TWIST_FRAME, "YawRate"),
)
NOISE_BLOCK_SAMPLES = 512  # samples' worth of normal draws taken from the generator at once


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
    """``angle_rad`` wrapped to (−π, π]; NaN for a non-finite angle (``math.remainder`` raises
    on ±inf, and a diverged plant must end in "no fix", not in an exception in the node)."""
    if angle_rad - angle_rad != 0.0:  # ±inf or NaN
        return math.nan
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped <= -math.pi else wrapped


class PoseValues(NamedTuple):
    """LocalizationPose payload values (:data:`POSE_FIELDS` order): flags 0/1, world x, y (m)."""

    pose_valid: int
    pose_reset: int
    position_x: float
    position_y: float


class TwistValues(NamedTuple):
    """LocalizationTwist payload values (:data:`TWIST_FIELDS` order): heading (rad, world),
    body vx, vy (m/s), yaw rate (rad/s)."""

    heading: float
    velocity_x: float
    velocity_y: float
    yaw_rate: float


class LocalizationSample(NamedTuple):
    """One pose/twist pair: ``encode(*sample.pose)``, ``encode(*sample.twist)``."""

    pose: PoseValues
    twist: TwistValues


_new = tuple.__new__  # a NamedTuple from a tuple, without its Python-level __new__


class LocalizationNode:
    """Samples the plant truth; ``ranges`` maps (frame, signal) to its DBC range.

    The six normal draws of a sample are taken from ``rng`` :data:`NOISE_BLOCK_SAMPLES`
    samples at a time: the same numbers, in the same order, as six per sample."""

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
        self._limits = tuple((ranges[key].minimum, ranges[key].maximum) for key in _RANGED_SIGNALS)
        self._bounds = tuple(bound for limits in self._limits for bound in limits)
        self._sigma = (
            settings.position_noise_m,
            settings.position_noise_m,
            settings.heading_noise_rad,
            settings.velocity_noise_m_s,
            settings.velocity_noise_m_s,
            settings.yaw_rate_noise_rad_s,
        )
        self._noise: list[float] = []
        self._noisy = any(sigma > 0.0 for sigma in self._sigma)
        self._noise_at = 0
        self.clipped = 0  # values clipped to a DBC range so far

    def _clip(self, index: int, value: float) -> float:
        low, high = self._limits[index]
        if value < low:
            self.clipped += 1
            return low
        if value > high:
            self.clipped += 1
            return high
        return value

    def sample(self, truth: PoseTruth) -> LocalizationSample:
        """The pose and twist values for ``truth`` (noise added, heading wrapped, clipped)."""
        if self._noisy:
            at = self._noise_at
            if at == len(self._noise):  # the block is used up: the next one
                self._noise = self._rng.standard_normal(6 * NOISE_BLOCK_SAMPLES).tolist()
                at = 0
            self._noise_at = at + 6
            noise = self._noise
            s0, s1, s2, s3, s4, s5 = self._sigma
            x = truth.x + noise[at] * s0
            y = truth.y + noise[at + 1] * s1
            phi = truth.phi + noise[at + 2] * s2
            vx = truth.vx + noise[at + 3] * s3
            vy = truth.vy + noise[at + 4] * s4
            omega = truth.omega + noise[at + 5] * s5
        else:  # no noise: no draws (adding 0·n would change nothing a frame carries)
            x, y, phi, vx, vy, omega = truth.x, truth.y, truth.phi, truth.vx, truth.vy, truth.omega
        heading = wrap_angle(phi)
        isfinite = math.isfinite
        valid = (
            isfinite(x)
            and isfinite(y)
            and isfinite(heading)
            and isfinite(vx)
            and isfinite(vy)
            and isfinite(omega)
        )
        if not valid:  # a diverged plant: report "no fix" rather than a value out of range
            x = y = heading = vx = vy = omega = 0.0
        b = self._bounds
        if not (
            b[0] <= x <= b[1]
            and b[2] <= y <= b[3]
            and b[4] <= heading <= b[5]
            and b[6] <= vx <= b[7]
            and b[8] <= vy <= b[9]
            and b[10] <= omega <= b[11]
        ):
            x, y, heading, vx, vy, omega = (
                self._clip(index, value)
                for index, value in enumerate((x, y, heading, vx, vy, omega))
            )
        return _new(  # type: ignore[no-any-return]
            LocalizationSample,
            (
                _new(PoseValues, (int(valid), 0, x, y)),
                _new(TwistValues, (heading, vx, vy, omega)),
            ),
        )
