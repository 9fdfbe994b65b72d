"""The drive fault-reset protocol run by the explicit reset (SIGUSR1), as a pure state machine.

    IDLE ──begin()──▶ EDGE_LOW ──next tick──▶ PULSE ──pulse_s──▶ WAITING ──drives ready──▶ DONE
                                                 │                    │
                                                 └── drives ready ────┴── timeout_s ──▶ FAILED

Every tick the loop calls :meth:`FaultResetSequence.step` with what the drives report and
sends what it returns: a *fault-reset level* per drive, which the drive adapter maps to its
protocol's fault reset, with Enable = 0 and zero torque meanwhile:

- native drives: ``TorqueCommand.FaultReset`` = level (a latched fault clears on a command with
  ``FaultReset = 1`` once its cause is gone);
- CiA 402 drives: controlword bit 7 = level; the level is low for one tick first
  (``EDGE_LOW``), so the drive sees the *rising edge* CiA 402 requires even if bit 7 was left
  high, then high for ``pulse_s``, then low again (FAULT → SWITCH ON DISABLED on the edge).

The drives are *ready* once both have a fresh status and neither reports FAULT. The sequence
ends DONE as soon as they are (never before the pulse began), or FAILED ``timeout_s`` after
:meth:`begin` with a reason that names the drive and what it still reports; the loop puts that
reason in ``Health.fault_reset_failure`` (``FaultResetFailed``). Times are seconds on the loop
clock; nothing here touches a bus.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

SIDES = ("left", "right")


class ResetPhase(enum.Enum):
    IDLE = "idle"
    EDGE_LOW = "edge_low"  # one tick with the level low: a rising edge follows for sure
    PULSE = "pulse"  # level high
    WAITING = "waiting"  # level low, waiting for the drives to report ready
    DONE = "done"
    FAILED = "failed"


@dataclass
class FaultResetSequence:
    """One fault reset of both drives; ``pulse_s`` and ``timeout_s`` in s (see module doc)."""

    pulse_s: float = 0.02
    timeout_s: float = 1.0
    phase: ResetPhase = field(default=ResetPhase.IDLE, init=False)
    failure: str | None = field(default=None, init=False)
    _started: float = field(default=math.nan, init=False)
    _pulse_from: float = field(default=math.nan, init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.pulse_s) and self.pulse_s > 0):
            raise ValueError(f"safety.fault_reset_pulse_s: must be > 0 s, got {self.pulse_s!r}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > self.pulse_s):
            raise ValueError(
                f"safety.fault_reset_timeout_s: must be > the pulse ({self.pulse_s} s), "
                f"got {self.timeout_s!r}"
            )

    @property
    def active(self) -> bool:
        """True while the sequence owns the drives' commands (the loop sends no torque)."""
        return self.phase in (ResetPhase.EDGE_LOW, ResetPhase.PULSE, ResetPhase.WAITING)

    def begin(self, now: float) -> None:
        """Start (or restart) a reset at ``now``."""
        self.phase = ResetPhase.EDGE_LOW
        self.failure = None
        self._started = now
        self._pulse_from = math.nan

    def step(
        self, now: float, faulted: tuple[bool, bool], fresh: tuple[bool, bool]
    ) -> tuple[bool, bool]:
        """Advance at ``now`` given each drive's FAULT flag and status freshness; returns the
        fault-reset level (left, right) to send this tick."""
        phase = self.phase
        if phase is ResetPhase.EDGE_LOW:
            self.phase = ResetPhase.PULSE
            return (False, False)
        if not self.active:
            return (False, False)
        if math.isnan(self._pulse_from):
            self._pulse_from = now
        elif all(fresh) and not any(faulted):
            self.phase = ResetPhase.DONE
            return (False, False)
        if now - self._started >= self.timeout_s:
            self.phase = ResetPhase.FAILED
            self.failure = self._why(faulted, fresh)
            return (False, False)
        if phase is ResetPhase.PULSE and now - self._pulse_from < self.pulse_s:
            return (True, True)
        self.phase = ResetPhase.WAITING
        return (False, False)

    def _why(self, faulted: tuple[bool, bool], fresh: tuple[bool, bool]) -> str:
        after = f"{self.timeout_s:.2f} s after the fault reset"
        for side, is_fresh, is_faulted in zip(SIDES, fresh, faulted, strict=True):
            if not is_fresh:
                return f"{side} drive: no fresh status {after}"
            if is_faulted:
                return f"{side} drive still reports FAULT {after} (cause still present?)"
        return f"drives not ready {after}"
