"""An emulated wheel-encoder node: quadrature edge counter with an edge-latching node timer.

The node sees the wheel angle only at the plant samples (one per Sync) and takes it as linear
in time between two samples; edge instants are exact on that segment. Conventions (those of
the firmware's M/T estimator, docs/velocity-estimation.md):

- position in edge steps ``u = angle · CPR / 2π``; the up/down count is ``floor(u)`` (a
  forward edge at boundary k reads k, a backward edge at k reads k − 1), sent as
  ``EdgeCount = (count_at_boot + floor(u) − floor(u_boot)) mod 2^16``;
- the node timer reads ``timer_at_boot + floor((t − t_boot) · timer_hz · (1 + drift_ppm·1e−6))``
  ticks (t simulated s); ``EdgeTime`` is the tick of the latest edge mod 2^24;
  ``SinceEdge = floor((tick(sample) − tick(edge)) / (timer_hz · 1 ms))``, saturating at 255;
- optional Gaussian jitter (``edge_jitter_s``) moves each latched edge instant, clamped to
  the segment and after the previous latched edge;
- before the first edge after boot the latest edge is the boot instant (forward, count at
  boot); ``NodeReset`` = 1 in every frame sampled less than 100 ms after boot.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sim_bus.settings import EncoderSettings

COUNT_MODULUS = 2**16
TIMER_MODULUS = 2**24
SINCE_EDGE_LSB_S = 1.0e-3
SINCE_EDGE_SATURATED = 255
NODE_RESET_FLAG_S = 0.1
SAMPLE_TIME_TOLERANCE_S = 1.0e-9  # a cyclic sampling instant this close to a Sync belongs to it
ENCODER_FIELDS = ("NodeReset", "EdgeDirection", "SensorFault", "EdgeCount", "EdgeTime", "SinceEdge")
"""The WheelEncoder payload signals in the order of the :class:`EncoderReading` fields."""


class EncoderNodeError(ValueError):
    """An encoder node was set up or driven with an unusable value."""


@dataclass(frozen=True)
class EncoderBoot:
    """Raw counter values of a node at its boot instant: node timer ticks (0 .. 2^24 − 1) and
    EdgeCount (0 .. 2^16 − 1)."""

    timer_ticks: int
    edge_count: int

    def __post_init__(self) -> None:
        for name, modulus in (("timer_ticks", TIMER_MODULUS), ("edge_count", COUNT_MODULUS)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < modulus:
                raise EncoderNodeError(
                    f"EncoderBoot.{name}: must be in 0..{modulus - 1}, got {value!r}"
                )


def boot_counters(
    given: Sequence[EncoderBoot] | None, rng: np.random.Generator
) -> list[EncoderBoot]:
    """The boot counters of encoder nodes 1..4: ``given`` (checked: four :class:`EncoderBoot`),
    or drawn from ``rng`` (timer, then count, node by node)."""
    if given is not None:
        boots = list(given)
        if len(boots) != 4 or not all(isinstance(b, EncoderBoot) for b in boots):
            raise ValueError(f"encoder_boot: expected four EncoderBoot, got {given!r}")
        return boots
    return [
        EncoderBoot(int(rng.integers(0, TIMER_MODULUS)), int(rng.integers(0, COUNT_MODULUS)))
        for _ in range(4)
    ]


class EncoderReading(NamedTuple):
    """One WheelEncoder sample: the payload values in :data:`ENCODER_FIELDS` order (CRC and
    AliveCounter are the codec's), so ``encode(*reading)`` is the frame. Flags are 0/1."""

    node_reset: int
    forward: int
    sensor_fault: int
    edge_count: int
    edge_time: int
    since_edge_ms: int


_new_reading = tuple.__new__  # a NamedTuple from a tuple, without its Python-level __new__
_floor = math.floor
_isfinite = math.isfinite


class EncoderNode:
    """The encoder node of ``wheel`` (1..4). Call :meth:`boot` once with the wheel angle at the
    first Sync, then :meth:`advance` on every Sync with the new plant sample (the counter runs
    whether or not the node hears the Sync) and :meth:`sample` when it does (on_sync mode).
    ``rng`` draws the edge jitter; ``boot`` fixes the raw counters at boot."""

    def __init__(
        self,
        wheel: int,
        settings: EncoderSettings,
        rng: np.random.Generator,
        boot: EncoderBoot,
    ) -> None:
        if isinstance(wheel, bool) or wheel not in (1, 2, 3, 4):
            raise EncoderNodeError(f"wheel: must be 1..4, got {wheel!r}")
        if not isinstance(settings, EncoderSettings):
            raise EncoderNodeError(f"settings: expected EncoderSettings, got {settings!r}")
        if not isinstance(boot, EncoderBoot):
            raise EncoderNodeError(f"boot: expected EncoderBoot, got {boot!r}")
        self.wheel = wheel
        self.name = f"encoder{wheel}"  # device node name
        self.frame_name = f"WheelEncoder{wheel}"  # the DBC frame this node sends
        self.settings = settings
        self.boot_state = boot
        self._timer_at_boot = boot.timer_ticks
        self._count_at_boot = boot.edge_count
        self._rng = rng
        self._steps_per_rad = settings.counts_per_rev / (2.0 * math.pi)
        self._tick_rate = settings.timer_hz * (1.0 + settings.clock_drift_ppm * 1e-6)
        self._ticks_per_lsb = settings.timer_hz * SINCE_EDGE_LSB_S
        self._cyclic = settings.mode == "cyclic"
        self._jitter_s = settings.edge_jitter_s
        self._booted = False
        self._boot_time_s = 0.0
        self._base = 0
        self._time_s = 0.0
        self._steps = 0.0
        self._count = 0
        self._edge_ticks = 0
        self._edge_instant_s = 0.0
        self._forward = 1  # EdgeDirection of the latest edge
        self._next_cyclic = 0

    # ---------------------------------------------------------------- timing
    def ticks(self, time_s: float) -> int:
        """Unwrapped node-timer reading at simulated time ``time_s`` (s)."""
        elapsed = (time_s - self._boot_time_s) * self._tick_rate
        return self._timer_at_boot + _floor(elapsed)

    def boot(self, time_s: float, angle_rad: float) -> None:
        """Start the node at ``time_s`` (s) with the wheel at ``angle_rad`` (rad)."""
        if not (math.isfinite(time_s) and math.isfinite(angle_rad)):
            raise EncoderNodeError(f"{self.name}: boot at a non-finite time or angle")
        self._booted = True
        self._boot_time_s = float(time_s)
        self._time_s = float(time_s)
        self._steps = angle_rad * self._steps_per_rad
        self._base = math.floor(self._steps)
        self._count = 0
        self._edge_ticks = self._timer_at_boot
        self._edge_instant_s = float(time_s)
        self._forward = 1
        self._next_cyclic = 0

    def advance(self, time_s: float, angle_rad: float) -> Sequence[EncoderReading]:
        """Move to the plant sample (``time_s`` s, ``angle_rad`` rad), the angle linear in time
        since the previous one. Returns the cyclic-mode samples due on that segment, oldest
        first (none in on_sync mode)."""
        if not self._booted:
            raise EncoderNodeError(f"{self.name}: advance before boot")
        if not (_isfinite(time_s) and _isfinite(angle_rad)):
            raise EncoderNodeError(
                f"{self.name}: non-finite sample t={time_s!r} s, angle={angle_rad!r} rad"
            )
        if time_s < self._time_s:
            raise EncoderNodeError(
                f"{self.name}: time went back from {self._time_s!r} s to {time_s!r} s"
            )
        steps = angle_rad * self._steps_per_rad
        if not self._cyclic:
            self._segment(time_s, steps)
            return ()
        start_t, start_u = self._time_s, self._steps
        samples: list[EncoderReading] = []
        while True:
            instant = self._boot_time_s + self._next_cyclic * self.settings.cycle_s
            if instant > time_s + SAMPLE_TIME_TOLERANCE_S:
                break
            instant = min(max(instant, start_t), time_s)
            span = time_s - start_t
            fraction = (instant - start_t) / span if span > 0.0 else 1.0
            self._segment(instant, start_u + fraction * (steps - start_u))
            samples.append(self.sample())
            self._next_cyclic += 1
        self._segment(time_s, steps)
        return samples

    def _segment(self, t1: float, u1: float) -> None:
        """Latch the latest edge of the straight segment from the current state to (t1, u1)."""
        t0, u0 = self._time_s, self._steps
        whole = _floor(u1)
        edge_t: float | None = None
        if u1 > u0:
            if whole > u0:
                edge_t = t0 + (whole - u0) / (u1 - u0) * (t1 - t0)
                self._forward = 1
        elif u1 < u0:
            boundary = whole + 1
            if boundary <= u0:
                edge_t = t0 + (u0 - boundary) / (u0 - u1) * (t1 - t0)
                self._forward = 0
        if edge_t is not None:
            jitter = self._jitter_s
            if jitter > 0.0:
                edge_t += float(self._rng.normal(0.0, jitter))
                edge_t = min(max(edge_t, t0, self._edge_instant_s), t1)
            self._edge_instant_s = edge_t
            self._edge_ticks = self.ticks(edge_t)
        self._count = whole - self._base
        self._time_s, self._steps = t1, u1

    # ---------------------------------------------------------------- frames
    def sample(self) -> EncoderReading:
        """The frame fields at the current time (the latest :meth:`advance` instant)."""
        if not self._booted:
            raise EncoderNodeError(f"{self.name}: sample before boot")
        since_boot_s = self._time_s - self._boot_time_s
        edge_ticks = self._edge_ticks
        since_ticks = self._timer_at_boot + _floor(since_boot_s * self._tick_rate) - edge_ticks
        since = _floor(since_ticks / self._ticks_per_lsb) if since_ticks > 0 else 0
        return _new_reading(  # type: ignore[no-any-return]
            EncoderReading,
            (
                1 if since_boot_s < NODE_RESET_FLAG_S else 0,
                self._forward,
                0,
                (self._count_at_boot + self._count) % COUNT_MODULUS,
                edge_ticks % TIMER_MODULUS,
                since if since < SINCE_EDGE_SATURATED else SINCE_EDGE_SATURATED,
            ),
        )
