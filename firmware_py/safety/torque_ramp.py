"""Torque ramp after a (re-)enable: the torque the loop may send grows from zero (pure).

A drive that was disabled (E-stop, lost heartbeat, a fault reset, start-up) and is enabled
again must not receive the controller's full output at once: the allowed magnitude starts at
0 N·m on the tick the drive is enabled and grows linearly to the full limit over
``ramp_time_s``; a disabled drive sets it back to zero. The ramp only clips: within the
allowance the controller's torque passes unchanged, so a ramp that has finished changes
nothing. One :class:`TorqueRamp` per drive; times are seconds on the loop clock, torques N·m
at the wheel shaft.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class TorqueRamp:
    """The allowance of one drive: 0 N·m at enable, ``full_nm`` after ``ramp_time_s``."""

    full_nm: float
    ramp_time_s: float
    _enabled_at: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.full_nm) and self.full_nm > 0):
            raise ValueError(f"TorqueRamp.full_nm: must be > 0 N·m, got {self.full_nm!r}")
        if not (math.isfinite(self.ramp_time_s) and self.ramp_time_s >= 0):
            raise ValueError(f"TorqueRamp.ramp_time_s: must be >= 0 s, got {self.ramp_time_s!r}")

    def allowance(self, now: float) -> float:
        """The largest |torque| (N·m) the drive may be sent at ``now`` (0 while disabled)."""
        start = self._enabled_at
        if start is None:
            return 0.0
        if self.ramp_time_s == 0.0:
            return self.full_nm
        return self.full_nm * min(max((now - start) / self.ramp_time_s, 0.0), 1.0)

    def apply(self, torque_nm: float, now: float, enabled: bool) -> float:
        """The torque to send at ``now``: ``torque_nm`` clipped to the allowance. ``enabled``
        is the drive's reported state this tick; its rising edge restarts the ramp from 0."""
        if not enabled:
            self._enabled_at = None
            return 0.0
        start = self._enabled_at
        if start is None:
            self._enabled_at = start = now
        ramp = self.ramp_time_s
        if now - start >= ramp or ramp == 0.0:  # the ramp is over (or none): the full limit
            limit = self.full_nm
        else:  # allowance(now), inline: the loop calls this twice per tick
            limit = self.full_nm * min(max((now - start) / ramp, 0.0), 1.0)
        # min(max(torque_nm, -limit), limit) without the two calls (a NaN passes as there)
        if torque_nm > limit:
            return limit
        return -limit if torque_nm < -limit else torque_nm
