"""Safety supervisor: the firmware's state machine (pure: inputs in, verdict out).

    INIT ──inputs fresh──▶ READY ──start()──▶ RUNNING
      │                      │                   │
      └──────────── any fault ───────────────────┴──▶ FAULT ──reset()──▶ INIT
    any state ──E-stop frame──▶ ESTOP ──released + reset()──▶ INIT
    any state ──stop request (SIGTERM/SIGINT)──▶ SAFE (terminal)

An encoder reading may be invalid for a frame or two (the M/T estimator re-anchors after a boot
pseudo-edge or a node reset rather than output a spike); it is a fault once it stays invalid for
longer than ``encoder_timeout_s``.  Torque is allowed in RUNNING only; in every other state the
loop sends zero torque and keeps the drivers disabled. Leaving FAULT or ESTOP needs an explicit
:meth:`Supervisor.reset`.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass, field


class State(enum.IntEnum):
    """Values match the DBC's ControllerHeartbeat.State table."""

    INIT = 0
    READY = 1
    RUNNING = 2
    FAULT = 3
    ESTOP = 4
    SAFE = 5


class FaultReason(enum.IntEnum):
    """Why the supervisor left RUNNING; the values are ControllerHeartbeat.FaultReason's table
    in config/ssmp.dbc (``DBC_NAMES`` gives the DBC's name of each)."""

    NONE = 0
    ESTOP = 1
    ENCODER_SILENT = 2
    ENCODER_FAULT = 3
    DRIVER_SILENT = 4
    DRIVER_FAULT = 5
    LOCALIZATION_SILENT = 6
    DEADLINE_MISSES = 7
    BUS_ERROR = 8
    STOP_REQUESTED = 12
    E2E_REJECTIONS = 13
    NON_FINITE = 14
    STARTUP_TIMEOUT = 15


DBC_NAMES: dict[FaultReason, str] = {
    FaultReason.NONE: "None",
    FaultReason.ESTOP: "EStop",
    FaultReason.ENCODER_SILENT: "EncoderTimeout",
    FaultReason.ENCODER_FAULT: "EncoderFault",
    FaultReason.DRIVER_SILENT: "DriverTimeout",
    FaultReason.DRIVER_FAULT: "DriverFault",
    FaultReason.LOCALIZATION_SILENT: "LocalizationTimeout",
    FaultReason.DEADLINE_MISSES: "DeadlineMiss",
    FaultReason.BUS_ERROR: "BusError",
    FaultReason.STOP_REQUESTED: "Shutdown",
    FaultReason.E2E_REJECTIONS: "E2ERejections",
    FaultReason.NON_FINITE: "NonFinite",
    FaultReason.STARTUP_TIMEOUT: "StartupTimeout",
}


@dataclass(frozen=True, slots=True)
class SupervisorLimits:
    encoder_timeout_s: float = 0.02
    localization_timeout_s: float = 0.02
    driver_timeout_s: float = 0.05
    e2e_reject_limit: int = 20
    e2e_reject_window_s: float = 1.0
    max_consecutive_misses: int = 5
    startup_timeout_s: float = 2.0


@dataclass(frozen=True, slots=True)
class Health:
    """What the loop observed this tick (ages in s; None = never heard)."""

    now: float
    encoder_age: tuple[float | None, ...]  # per wheel 1..4
    encoder_valid: tuple[bool, ...]
    localization_age: float | None
    driver_age: tuple[float | None, float | None]  # left, right
    driver_fault: tuple[bool, bool]
    driver_enabled: tuple[bool, bool]
    rejected_frames: int  # total so far (monotonic counter)
    consecutive_misses: int
    non_finite: bool = False
    bus_error: str | None = None
    estop_active: bool = False
    driver_error: str | None = None  # an adapter refused a command (e.g. drive not enabled)


@dataclass(frozen=True, slots=True)
class Transition:
    time: float
    source: State
    target: State
    reason: FaultReason
    detail: str


@dataclass
class Supervisor:
    limits: SupervisorLimits
    state: State = State.INIT
    reason: FaultReason = FaultReason.NONE
    detail: str = ""
    transitions: list[Transition] = field(default_factory=list)
    _init_since: float | None = None
    _start_requested: bool = False
    _rejections: deque[tuple[float, int]] = field(default_factory=deque)
    _invalid_since: dict[int, float] = field(default_factory=dict)

    @property
    def torque_allowed(self) -> bool:
        return self.state is State.RUNNING

    def start(self) -> None:
        """Ask to go RUNNING as soon as READY (the drivers have been enabled)."""
        self._start_requested = True

    def request_stop(self, now: float, why: str = "stop requested") -> None:
        self._go(now, State.SAFE, FaultReason.STOP_REQUESTED, why)

    def reset(self, now: float) -> bool:
        """Leave FAULT/ESTOP for INIT (an ESTOP only once released). True if it reset."""
        if self.state in (State.FAULT, State.ESTOP):
            self._go(now, State.INIT, FaultReason.NONE, "reset")
            self._init_since = now
            self._rejections.clear()
            return True
        return False

    def update(self, h: Health) -> State:
        if self.state is State.SAFE:
            return self.state
        if h.estop_active:
            if self.state is not State.ESTOP:
                self._go(h.now, State.ESTOP, FaultReason.ESTOP, "E-stop frame active")
            return self.state
        if self.state in (State.FAULT, State.ESTOP):
            return self.state
        if self._init_since is None:
            self._init_since = h.now
        fault = self._fault(h)
        if self.state is State.INIT:
            if fault is None and self._inputs_present(h):
                self._go(h.now, State.READY, FaultReason.NONE, "inputs fresh")
            elif h.now - self._init_since > self.limits.startup_timeout_s:
                why = fault[1] if fault else "not every input has been heard"
                self._go(h.now, State.FAULT, FaultReason.STARTUP_TIMEOUT, why)
            return self.state
        if fault is not None:
            self._go(h.now, State.FAULT, fault[0], fault[1])
            return self.state
        if self.state is State.READY and self._start_requested and all(h.driver_enabled):
            self._go(h.now, State.RUNNING, FaultReason.NONE, "drivers enabled")
        return self.state

    # -- checks -------------------------------------------------------------------------------
    def _inputs_present(self, h: Health) -> bool:
        return (
            all(a is not None for a in h.encoder_age)
            and all(h.encoder_valid)
            and h.localization_age is not None
            and all(a is not None for a in h.driver_age)
        )

    def _fault(self, h: Health) -> tuple[FaultReason, str] | None:
        lim = self.limits
        if h.bus_error is not None:
            return FaultReason.BUS_ERROR, h.bus_error
        if h.non_finite:
            return FaultReason.NON_FINITE, "non-finite value in measurement or command"
        for wheel, age in enumerate(h.encoder_age, start=1):
            if age is not None and age > lim.encoder_timeout_s:
                return FaultReason.ENCODER_SILENT, f"encoder {wheel} silent for {age * 1e3:.1f} ms"
        for wheel, valid in enumerate(h.encoder_valid, start=1):
            since = self._invalid_since
            if valid:
                since.pop(wheel, None)
                continue
            start = since.setdefault(wheel, h.now)
            if self.state is State.RUNNING and h.now - start > lim.encoder_timeout_s:
                return (
                    FaultReason.ENCODER_FAULT,
                    f"encoder {wheel} invalid for {(h.now - start) * 1e3:.1f} ms (fault or reset)",
                )
        if h.localization_age is not None and h.localization_age > lim.localization_timeout_s:
            return (
                FaultReason.LOCALIZATION_SILENT,
                f"localization silent for {h.localization_age * 1e3:.1f} ms",
            )
        for side, age in zip(("left", "right"), h.driver_age, strict=True):
            if age is not None and age > lim.driver_timeout_s:
                return FaultReason.DRIVER_SILENT, f"{side} driver silent for {age * 1e3:.1f} ms"
        for side, faulted in zip(("left", "right"), h.driver_fault, strict=True):
            if faulted:
                return FaultReason.DRIVER_FAULT, f"{side} driver reports FAULT"
        if h.driver_error is not None:
            return FaultReason.DRIVER_FAULT, h.driver_error
        window = self._rejections
        window.append((h.now, h.rejected_frames))
        while window and h.now - window[0][0] > lim.e2e_reject_window_s:
            window.popleft()
        recent = h.rejected_frames - window[0][1]
        if recent > lim.e2e_reject_limit:
            return (
                FaultReason.E2E_REJECTIONS,
                f"{recent} rejected frames within {lim.e2e_reject_window_s:g} s",
            )
        if h.consecutive_misses >= lim.max_consecutive_misses:
            return FaultReason.DEADLINE_MISSES, f"{h.consecutive_misses} deadline misses in a row"
        return None

    def _go(self, now: float, target: State, reason: FaultReason, detail: str) -> None:
        if target is self.state and reason is self.reason:
            return
        self.transitions.append(Transition(now, self.state, target, reason, detail))
        self.state = target
        self.reason = reason
        self.detail = detail
