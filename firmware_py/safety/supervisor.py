"""Safety supervisor: the firmware's state machine (pure: inputs in, verdict out).

    INIT ──inputs fresh──▶ READY ──start()──▶ RUNNING
      │                      │                   │
      └──────────── any fault ───────────────────┴──▶ FAULT ──reset()──▶ INIT
    any state ──E-stop frame──▶ ESTOP ──released + reset()──▶ INIT
    any state ──stop request (SIGTERM/SIGINT)──▶ SAFE (terminal)

An encoder reading may be invalid for a frame or two (the M/T estimator re-anchors after a boot
pseudo-edge or a node reset rather than output a spike); it is a fault once it stays invalid for
longer than ``encoder_timeout_s``.  Why it is invalid decides the reason
(:class:`EncoderCondition`): a sensor fault or a re-initialising node is ``EncoderFault``, a
reading that is only late (no frame within the freshness window, typically because the loop
itself ticked late under CPU load) is ``EncoderLate``, a wheel whose valid reading disagrees
with the platform's motion is ``WheelSpin``.  Torque is allowed in RUNNING only; in every other
state the loop sends zero torque and keeps the drivers disabled. Leaving FAULT or ESTOP needs an
explicit :meth:`Supervisor.reset`.

Drive supervision: a drive that is not enabled while RUNNING (it disabled itself: E-stop
silence, lost heartbeat, its own protection) ends RUNNING in FAULT ``DriverDisabled`` rather
than a hold: the daemon cannot know why the drive stopped, a hold that resumes by itself would
re-apply torque without an operator's decision, and the FAULT → reset → INIT path rebuilds the
controller with its integrators and references reset. After any re-enable the torque ramps from
zero (:class:`firmware_py.safety.torque_ramp.TorqueRamp`).

The E-stop node is supervised like the drives supervise it: once an EStop frame has been heard,
no valid one for ``estop_timeout_s`` (the DBC: 3 cycles of 100 ms) is an active stop (ESTOP,
reason ``EStopTimeout``); with ``estop_required`` the node must be heard before READY.

Every new field of :class:`Health` defaults to "not observed", which skips its check, so a
caller that does not fill it in behaves as before.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field, fields

from firmware_py.slot_constructor import slot_constructor


class State(enum.IntEnum):
    """Values match the DBC's ControllerHeartbeat.State table."""

    INIT = 0
    READY = 1
    RUNNING = 2
    FAULT = 3
    ESTOP = 4
    SAFE = 5


_INIT, _READY, _RUNNING, _FAULT, _ESTOP, _SAFE = State  # an enum attribute costs ~0.1 µs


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
    ESTOP_SILENT = 16
    DRIVER_DISABLED = 17
    TORQUE_IMPLAUSIBLE = 18
    FOREIGN_SENDER = 19
    LOOP_STALL = 20
    RECEIVE_FLOOD = 21
    WHEEL_SPIN = 22
    ENCODER_LATE = 23
    FAULT_RESET_FAILED = 24
    TICK_HOOK_ERROR = 25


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
    FaultReason.ESTOP_SILENT: "EStopTimeout",
    FaultReason.DRIVER_DISABLED: "DriverDisabled",
    FaultReason.TORQUE_IMPLAUSIBLE: "TorqueImplausible",
    FaultReason.FOREIGN_SENDER: "ForeignSender",
    FaultReason.LOOP_STALL: "LoopStall",
    FaultReason.RECEIVE_FLOOD: "ReceiveFlood",
    FaultReason.WHEEL_SPIN: "WheelSpin",
    FaultReason.ENCODER_LATE: "EncoderLate",
    FaultReason.FAULT_RESET_FAILED: "FaultResetFailed",
    FaultReason.TICK_HOOK_ERROR: "TickHookError",
}


class EncoderCondition(enum.Enum):
    """Why a wheel's reading is (in)valid, as the loop classified it this tick
    (:class:`firmware_py.safety.encoder_condition.EncoderConditionTracker`)."""

    OK = "ok"
    LATE = "late"  # no fresh frame (gap between frames beyond the freshness window)
    SENSOR_FAULT = "sensor_fault"  # the node flags SensorFault
    REINITIALISING = "reinitialising"  # node reset (flagged or inferred): no velocity yet


#: Faults that end INIT at once instead of waiting for the start-up timeout: waiting cannot
#: cure them (the drive reset has already given up; a second sender is on the bus).
_IMMEDIATE_IN_INIT = frozenset({FaultReason.FAULT_RESET_FAILED, FaultReason.FOREIGN_SENDER})


ESTOP_DBC_CYCLES = 3  # "no valid EStop for 3 cycles -> stop active" (DBC comment on EStop)
ESTOP_CYCLES_BEFORE_BLAME = 2  # missed E-stop cycles after which a stopping drive is its doing


@dataclass(frozen=True, slots=True)
class SupervisorLimits:
    encoder_timeout_s: float = 0.02
    localization_timeout_s: float = 0.02
    driver_timeout_s: float = 0.05
    e2e_reject_limit: int = 20
    e2e_reject_window_s: float = 1.0
    max_consecutive_misses: int = 5
    startup_timeout_s: float = 2.0
    estop_timeout_s: float = 0.3
    estop_required: bool = False
    torque_tolerance_nm: float = 10.0
    torque_implausible_s: float = 0.1
    loop_stall_s: float = 0.02
    flood_ticks: int = 3
    spin_slip_m_s: float = 1.5
    spin_time_s: float = 0.2

    def __post_init__(self) -> None:
        """Counts are integers >= 1; every other limit but ``estop_required`` is > 0."""
        for name in (spec.name for spec in fields(self)):
            value = getattr(self, name)
            if name in ("e2e_reject_limit", "max_consecutive_misses", "flood_ticks"):
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ValueError(
                        f"SupervisorLimits.{name}: must be an integer >= 1, got {value!r}"
                    )
            elif name != "estop_required" and not (
                isinstance(value, int | float) and math.isfinite(value) and value > 0
            ):
                raise ValueError(f"SupervisorLimits.{name}: must be > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class Health:
    """What the loop observed this tick (ages in s; None = never heard / not observed).

    Torques are wheel-shaft N·m, positive driving the platform forward; slips are m/s at the
    wheel contact along the body x axis (``r·θ̇ − (vx − ω·y_wheel)``).
    """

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
    estop_age: float | None = None  # since the last valid EStop frame
    # a fresh status says the drive is not enabled (native State Disabled, CiA 402 not
    # OPERATION ENABLED); a missing or stale status is driver silence, not this
    driver_disabled: tuple[bool, bool] = (False, False)
    encoder_condition: tuple[EncoderCondition, ...] | None = None  # per wheel 1..4
    encoder_gap: tuple[float | None, ...] | None = None  # latest gap between frames, per wheel
    driver_torque: tuple[float | None, float | None] = (None, None)  # measured, left, right
    commanded_torque: tuple[float, float] = (0.0, 0.0)  # in force at the drives, left, right
    foreign_frames: int = 0  # frames on the daemon's own ids it did not send (monotonic)
    foreign_frame: str = ""  # the latest of them, e.g. "TorqueCommandL (0x020)"
    tick_gap: float | None = None  # s the drives have had no command (between or inside ticks)
    flood_ticks: int = 0  # ticks in a row whose receive budget ran out
    wheel_slip: tuple[float, ...] | None = None  # per wheel 1..4, m/s
    fault_reset_failure: str | None = None  # the drive fault reset did not finish (why)


new_health = slot_constructor(Health)
"""Builds a :class:`Health` (the same fields, by position or name) at a third of the frozen
dataclass's ``__init__`` cost: for the IO's one per tick."""


@dataclass(frozen=True, slots=True)
class Transition:
    time: float
    source: State
    target: State
    reason: FaultReason
    detail: str


def _within(values: tuple[float, ...], limit: float) -> bool:
    """True if every value is in [-limit, limit] (a NaN is not); a loop of comparisons costs
    half of ``max`` and ``min`` on a tick's four values."""
    low = -limit
    for value in values:  # noqa: SIM110 - all() over a generator costs twice the loop
        if not low <= value <= limit:
            return False
    return True


def _held_for(since: dict[int, float], key: int, active: bool, now: float) -> float | None:
    """How long (s) condition ``key`` has held without a break as of ``now`` (``since``: the
    start times of the conditions that hold); None while it does not hold, which forgets its
    start."""
    if not active:
        since.pop(key, None)
        return None
    return now - since.setdefault(key, now)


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
    _implausible_since: dict[int, float] = field(default_factory=dict)
    _spin_since: dict[int, float] = field(default_factory=dict)
    _foreign_seen: int = 0
    _foreign_new: int = 0
    _estop_heard: bool = False

    @property
    def torque_allowed(self) -> bool:
        return self.state is _RUNNING

    def start(self) -> None:
        """Ask to go RUNNING as soon as READY (the drivers have been enabled)."""
        self._start_requested = True

    def request_stop(self, now: float, why: str = "stop requested") -> None:
        self._go(now, _SAFE, FaultReason.STOP_REQUESTED, why)

    def fault(self, now: float, reason: FaultReason, detail: str) -> None:
        """FAULT ``reason`` from outside the health checks (at ``now``, s): the loop's own
        machinery failed (an exception in its tick hook). A latched FAULT or ESTOP keeps its
        first reason and SAFE stays SAFE; from INIT, READY or RUNNING it is FAULT at once."""
        if self.state in (_INIT, _READY, _RUNNING):
            self._go(now, _FAULT, reason, detail)

    def reset(self, now: float) -> bool:
        """Leave FAULT/ESTOP for INIT (an ESTOP only once released). True if it reset."""
        if self.state in (_FAULT, _ESTOP):
            self._go(now, _INIT, FaultReason.NONE, "reset")
            self._init_since = now
            self._rejections.clear()
            self._invalid_since.clear()
            self._implausible_since.clear()
            self._spin_since.clear()
            return True
        return False

    def update(self, h: Health) -> State:
        # frames of a second sender are counted in every state: those seen while latched in
        # FAULT are not reported again after the reset, new ones are
        self._foreign_new = h.foreign_frames - self._foreign_seen
        self._foreign_seen = h.foreign_frames
        state = self.state
        if state is _SAFE:
            return state
        if h.estop_active:
            if state is not _ESTOP:
                self._go(h.now, _ESTOP, FaultReason.ESTOP, "E-stop frame active")
            return self.state
        estop_age = h.estop_age
        if estop_age is not None:
            self._estop_heard = True
            estop_timeout = self.limits.estop_timeout_s
            timed_out = estop_age > estop_timeout
            # a drive that faulted or disabled itself once the E-stop node has missed
            # ESTOP_CYCLES_BEFORE_BLAME of its cycles: the drives supervise the E-stop with the
            # same DBC rule and, checking it on their own timer, may stop one control period
            # before this tick does; the cause to report is then the silent E-stop node
            if timed_out or (
                estop_age > estop_timeout * ESTOP_CYCLES_BEFORE_BLAME / ESTOP_DBC_CYCLES
                and (any(h.driver_fault) or any(h.driver_disabled))
            ):
                if state is not _ESTOP:
                    silent = f"E-stop node silent for {estop_age * 1e3:.0f} ms"
                    timeout_ms = f"{estop_timeout * 1e3:.0f} ms"
                    detail = (
                        f"{silent} (> {timeout_ms}): stop treated as active"
                        if timed_out
                        else f"{silent} (of {timeout_ms}) and a drive stopped: the drives "
                        "apply the E-stop timeout on their own timer"
                    )
                    self._go(h.now, _ESTOP, FaultReason.ESTOP_SILENT, detail)
                return self.state
        if state is _FAULT or state is _ESTOP:
            return state
        if self._init_since is None:
            self._init_since = h.now
        fault = self._first_fault(h)  # the checks change no state
        if state is _INIT:
            if fault is not None and fault[0] in _IMMEDIATE_IN_INIT:
                self._go(h.now, _FAULT, fault[0], fault[1])
            elif fault is None and self._inputs_present(h):
                self._go(h.now, _READY, FaultReason.NONE, "inputs fresh")
            elif h.now - self._init_since > self.limits.startup_timeout_s:
                why = fault[1] if fault else "not every input has been heard"
                self._go(h.now, _FAULT, FaultReason.STARTUP_TIMEOUT, why)
            return self.state
        if fault is not None:
            self._go(h.now, _FAULT, fault[0], fault[1])
            return self.state
        left_disabled, right_disabled = h.driver_disabled
        if state is _RUNNING and (left_disabled or right_disabled):
            side = "left" if left_disabled else "right"
            detail = f"{side} drive not enabled while RUNNING (it disabled itself)"
            self._go(h.now, _FAULT, FaultReason.DRIVER_DISABLED, detail)
            return self.state
        if state is _READY and self._start_requested and all(h.driver_enabled):
            self._go(h.now, _RUNNING, FaultReason.NONE, "drivers enabled")
        return self.state

    # -- checks -------------------------------------------------------------------------------
    def _inputs_present(self, h: Health) -> bool:
        return (
            all(a is not None for a in h.encoder_age)
            and all(h.encoder_valid)
            and h.localization_age is not None
            and all(a is not None for a in h.driver_age)
            and (self._estop_heard or not self.limits.estop_required)
        )

    def _first_fault(self, h: Health) -> tuple[FaultReason, str] | None:
        """The first fault of the checks, in this order, or None: the machinery (the drive reset,
        the bus, the values, a second sender, the loop's own timing), the encoders (silent,
        invalid, a wheel spinning), localization, the drivers, torque plausibility, the traffic
        (E2E rejections, deadline misses). Every check runs each tick until one fires: the
        encoder, spin, torque and rejection checks keep time windows. One pass in one frame,
        each check's common outcome first (the healthy tick costs its comparisons only)."""
        lim = self.limits
        if h.fault_reset_failure is not None:
            return FaultReason.FAULT_RESET_FAILED, h.fault_reset_failure
        if h.bus_error is not None:
            return FaultReason.BUS_ERROR, h.bus_error
        if h.non_finite:
            return FaultReason.NON_FINITE, "non-finite value in measurement or command"
        if self._foreign_new > 0:
            what = f" ({h.foreign_frame})" if h.foreign_frame else ""
            return (
                FaultReason.FOREIGN_SENDER,
                f"{self._foreign_new} frame(s) on the daemon's own ids{what} from another sender",
            )
        gap = h.tick_gap
        if gap is not None and gap > lim.loop_stall_s:
            return (
                FaultReason.LOOP_STALL,
                f"loop stalled: no command to the drives for {gap * 1e3:.1f} ms "
                f"(> drive command timeout {lim.loop_stall_s * 1e3:.1f} ms)",
            )
        if h.flood_ticks >= lim.flood_ticks:
            return (
                FaultReason.RECEIVE_FLOOD,
                f"receive budget exhausted for {h.flood_ticks} ticks in a row (frame flood)",
            )
        # the encoders: silent, then invalid for too long, then a wheel spinning
        timeout = lim.encoder_timeout_s
        first, second, third, fourth = h.encoder_age
        if not (  # the common tick: every age unknown or within the timeout, no loop
            (first is None or first <= timeout)
            and (second is None or second <= timeout)
            and (third is None or third <= timeout)
            and (fourth is None or fourth <= timeout)
        ):
            for wheel, age in enumerate(h.encoder_age, start=1):
                if age is not None and age > timeout:
                    detail = f"encoder {wheel} silent for {age * 1e3:.1f} ms"
                    return FaultReason.ENCODER_SILENT, detail
        since = self._invalid_since
        if all(h.encoder_valid):  # the common tick: no invalid wheel, no window to keep
            if since:
                since.clear()
        else:
            found: tuple[FaultReason, str] | None = None
            for wheel, valid in enumerate(h.encoder_valid, start=1):
                lasted = _held_for(since, wheel, not valid, h.now)
                if lasted is None:
                    continue
                if found is None and self.state is _RUNNING and lasted > timeout:
                    found = self._invalid_reason(h, wheel, lasted)
            if found is not None:
                return found
        if h.wheel_slip is None or self.state is not _RUNNING:
            self._spin_since.clear()
        elif _within(h.wheel_slip, lim.spin_slip_m_s):  # the common tick: no wheel spins
            if self._spin_since:
                self._spin_since.clear()
        else:
            spin = self._spin_fault(h)
            if spin is not None:
                return spin
        # localization and the drivers
        age = h.localization_age
        if age is not None and age > lim.localization_timeout_s:
            return FaultReason.LOCALIZATION_SILENT, f"localization silent for {age * 1e3:.1f} ms"
        timeout = lim.driver_timeout_s
        (left_age, right_age), (left_fault, right_fault) = h.driver_age, h.driver_fault
        if left_age is not None and left_age > timeout:
            return FaultReason.DRIVER_SILENT, f"left driver silent for {left_age * 1e3:.1f} ms"
        if right_age is not None and right_age > timeout:
            return FaultReason.DRIVER_SILENT, f"right driver silent for {right_age * 1e3:.1f} ms"
        if left_fault or right_fault:
            side = "left" if left_fault else "right"
            return FaultReason.DRIVER_FAULT, f"{side} driver reports FAULT"
        if h.driver_error is not None:
            return FaultReason.DRIVER_FAULT, h.driver_error
        # torque plausibility
        (measured_left, measured_right), (commanded_left, commanded_right) = (
            h.driver_torque,
            h.commanded_torque,
        )
        tolerance = lim.torque_tolerance_nm
        if (measured_left is None or abs(measured_left - commanded_left) <= tolerance) and (
            measured_right is None or abs(measured_right - commanded_right) <= tolerance
        ):  # the common tick: both plausible, no window to keep
            if self._implausible_since:
                self._implausible_since.clear()
        else:
            implausible = self._torque_fault(h)
            if implausible is not None:
                return implausible
        # the traffic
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

    def _invalid_reason(self, h: Health, wheel: int, lasted: float) -> tuple[FaultReason, str]:
        ms = lasted * 1e3
        condition = None if h.encoder_condition is None else h.encoder_condition[wheel - 1]
        if condition is EncoderCondition.LATE:
            gap = None if h.encoder_gap is None else h.encoder_gap[wheel - 1]
            why = "" if gap is None else f", {gap * 1e3:.1f} ms between its frames"
            return (
                FaultReason.ENCODER_LATE,
                f"encoder {wheel} late for {ms:.1f} ms{why} (frames valid, not fresh)",
            )
        if condition is EncoderCondition.SENSOR_FAULT:
            return FaultReason.ENCODER_FAULT, f"encoder {wheel} reports SensorFault for {ms:.1f} ms"
        if condition is EncoderCondition.REINITIALISING:
            return (
                FaultReason.ENCODER_FAULT,
                f"encoder {wheel} re-initialising for {ms:.1f} ms (node reset or counter jump)",
            )
        detail = f"encoder {wheel} invalid for {ms:.1f} ms (fault or reset)"
        return FaultReason.ENCODER_FAULT, detail

    def _spin_fault(self, h: Health) -> tuple[FaultReason, str] | None:
        """WheelSpin once a wheel with a valid reading has slipped beyond the limit for longer
        than ``spin_time_s`` (RUNNING, slips known and one of them beyond the limit)."""
        assert h.wheel_slip is not None
        lim = self.limits
        for wheel, slip in enumerate(h.wheel_slip, start=1):
            spinning = abs(slip) > lim.spin_slip_m_s and h.encoder_valid[wheel - 1]
            lasted = _held_for(self._spin_since, wheel, spinning, h.now)
            if lasted is not None and lasted > lim.spin_time_s:
                return (
                    FaultReason.WHEEL_SPIN,
                    f"wheel {wheel} spun out: slip {slip:+.2f} m/s for "
                    f"{lasted * 1e3:.0f} ms (encoder valid)",
                )
        return None

    def _torque_fault(self, h: Health) -> tuple[FaultReason, str] | None:
        """TorqueImplausible once a drive's measured torque has been off its command by more
        than the tolerance for longer than ``torque_implausible_s`` (one of them off now)."""
        lim = self.limits
        pairs = zip(("left", "right"), h.driver_torque, h.commanded_torque, strict=True)
        for index, (side, measured, commanded) in enumerate(pairs):
            off = measured is not None and abs(measured - commanded) > lim.torque_tolerance_nm
            lasted = _held_for(self._implausible_since, index, off, h.now)
            if lasted is not None and lasted > lim.torque_implausible_s:
                return (
                    FaultReason.TORQUE_IMPLAUSIBLE,
                    f"{side} drive applies {measured:+.1f} N·m, commanded {commanded:+.1f} N·m "
                    f"for {lasted * 1e3:.0f} ms (tolerance {lim.torque_tolerance_nm:g})",
                )
        return None

    def _go(self, now: float, target: State, reason: FaultReason, detail: str) -> None:
        if target is self.state and reason is self.reason:
            return
        self.transitions.append(Transition(now, self.state, target, reason, detail))
        self.state = target
        self.reason = reason
        self.detail = detail
