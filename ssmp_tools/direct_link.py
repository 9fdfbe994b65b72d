"""The direct link: the firmware loop on the plant's truth, no CAN and no estimation.

:class:`DirectIO` is a :class:`~firmware_py.runtime.loop.LoopIO`: the same loop, supervisor and
controller as over the bus, but the measurement is the plant's true pose (world frame) and body
velocity, and the torques a tick commands are held until the next tick begins (zero-order hold):
:meth:`DirectIO.begin_cycle` steps the plant to the tick's time. It exercises the control core
and the loop without the bus, the codec or the M/T estimator.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from firmware_py.control.samson import Pose
from firmware_py.control.tracking import Measurement
from firmware_py.safety.supervisor import Health
from hal.clock import Clock
from sim_bus.node import Plant


class DirectIO:
    """Truth in, torques (N·m, wheels 1 and 4) out; times in s on the loop clock."""

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.frames_in = 0
        self.frames_out = 0
        self.last_encoder_time: float | None = None
        self._torque = (0.0, 0.0)
        self._enabled = False
        self._time: float | None = None

    def begin_cycle(self, start: float) -> None:
        """Step the plant from the previous tick to ``start`` with the torques held."""
        if self._time is not None and start > self._time:
            self.plant.step(self._torque[0], self._torque[1], start - self._time)
        self._time = start
        self.last_encoder_time = start

    def receive(self, now: float, timeout: float = 0.0, poll_clock: Clock | None = None) -> int:
        return 0

    def receive_until(self, until: float, clock: Clock) -> int:
        return 0

    def send_frame(
        self, name: str, signals: Mapping[str, float | int] | tuple[float | int, ...]
    ) -> None:
        """No bus: Sync and heartbeat go nowhere."""

    def measurement(self, now: float) -> Measurement:
        truth = self.plant.truth()
        nu = np.array([truth.vx, truth.vy, truth.omega, *truth.wheel_rate])
        return Measurement(Pose(truth.x, truth.y, truth.phi), nu)

    def health(self, now: float, misses: int, non_finite: bool) -> Health:
        """Always fresh: the truth is never late; the drives are as last commanded."""
        return Health(
            now=now,
            encoder_age=(0.0, 0.0, 0.0, 0.0),
            encoder_valid=(True, True, True, True),
            localization_age=0.0,
            driver_age=(0.0, 0.0),
            driver_fault=(False, False),
            driver_enabled=(self._enabled, self._enabled),
            rejected_frames=0,
            consecutive_misses=misses,
            non_finite=non_finite,
        )

    def command(self, torques: tuple[float, float] | None, now: float, enable: bool) -> None:
        self._enabled = torques is not None or enable
        self._torque = torques if torques is not None else (0.0, 0.0)

    def clear_latched(self) -> None:
        """Nothing latches on the direct link."""

    def close(self) -> None:
        """Nothing to release."""
