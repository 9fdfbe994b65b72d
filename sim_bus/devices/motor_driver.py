"""An emulated motor driver speaking the native protocol (TorqueCommandL/R -> DriverStatusL/R).

DriverL turns wheel 1, DriverR wheel 4. Behaviour (docs/can-protocol.md, "The native drive
protocol"; times are integer µs on the clock the node gives: simulated time in lockstep, wall
time in real time):

- States DISABLED / ENABLED / FAULT. In DISABLED or ENABLED a valid command's ``Enable`` sets
  the state (1: ENABLED, 0: DISABLED). A FAULT is latched: ``Enable`` is ignored until a command
  with ``FaultReset = 1`` returns the drive to DISABLED, which works only once the cause is
  gone (an injected over-temperature lasts its duration); ``Enable`` of that same frame is
  ignored.
- Torque: ``TorqueSetpoint`` clipped to ±``torque_limit_nm`` while ENABLED, otherwise 0.
- Command timeout: while ENABLED, more than the timeout (the command's ``CommandTimeout`` ms
  if non-zero, else ``command_timeout_s``) without a valid command latches FAULT with
  ``FaultCommandTimeout``; if the frames of that interval failed the E2E check (the codec
  refused them) ``FaultCommandRejected`` is latched with it. A refused frame counts as missing.
- ``EStop`` with ``Active = 1``, or no EStop frame for 3 of its cycles once one was heard:
  zero torque and DISABLED; ``Enable`` is ignored while the stop lasts and takes effect again
  with the next command after it. The same holds for a lost ``ControllerHeartbeat`` (3 of its
  cycles, or the command timeout if longer, once one was heard).
- :meth:`inject_fault` (``over_temperature`` / ``over_current``) latches FAULT with its bit;
  during an over-temperature cause the reported temperature is :data:`OVER_TEMPERATURE_C`.
- Status: State, fault bits, MeasuredTorque (the applied torque, N·m), Temperature (°C:
  :data:`AMBIENT_TEMPERATURE_C`, or the over-temperature value), BusVoltage (48 V).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hal.packed import Frame, PackedCodec

DEFAULT_HEARTBEAT_TIMEOUT_S = 0.03  # 3 x the 10 ms ControllerHeartbeat cycle of the DBC
DEFAULT_ESTOP_TIMEOUT_S = 0.3  # 3 x the 100 ms EStop cycle of the DBC
AMBIENT_TEMPERATURE_C = 35  # whole °C, the DBC's Temperature resolution
OVER_TEMPERATURE_C = 110
NOMINAL_BUS_VOLTAGE_V = 48.0


class DriverEmulationError(ValueError):
    """An emulated driver was built or driven with an unusable value."""


class DriveState(enum.IntEnum):
    """Power-stage state; the values are the DBC's ``State`` codes."""

    DISABLED = 0
    ENABLED = 1
    FAULT = 2


class DriveFault(enum.Flag):
    """Latched fault bits of the DriverStatus frame."""

    NONE = 0
    COMMAND_TIMEOUT = enum.auto()
    OVER_TEMPERATURE = enum.auto()
    OVER_CURRENT = enum.auto()
    UNDER_VOLTAGE = enum.auto()
    OVER_VOLTAGE = enum.auto()
    COMMAND_REJECTED = enum.auto()
    INTERNAL = enum.auto()


FAULT_SIGNALS: tuple[tuple[str, DriveFault], ...] = (
    ("FaultCommandTimeout", DriveFault.COMMAND_TIMEOUT),
    ("FaultOverTemperature", DriveFault.OVER_TEMPERATURE),
    ("FaultOverCurrent", DriveFault.OVER_CURRENT),
    ("FaultUnderVoltage", DriveFault.UNDER_VOLTAGE),
    ("FaultOverVoltage", DriveFault.OVER_VOLTAGE),
    ("FaultCommandRejected", DriveFault.COMMAND_REJECTED),
    ("FaultInternal", DriveFault.INTERNAL),
)
STATUS_FIELDS: tuple[str, ...] = (
    "State",
    *(name for name, _ in FAULT_SIGNALS),
    "MeasuredTorque",
    "Temperature",
    "BusVoltage",
)
"""The DriverStatus payload signals in the order of :meth:`EmulatedDriver.status_values`."""
if [flag.value for _, flag in FAULT_SIGNALS] != [1 << bit for bit in range(len(FAULT_SIGNALS))]:
    raise AssertionError("FAULT_SIGNALS must list the fault bits in order (status_values)")
INJECTABLE_FAULTS: dict[str, DriveFault] = {
    "over_temperature": DriveFault.OVER_TEMPERATURE,
    "over_current": DriveFault.OVER_CURRENT,
}
SIDES = {"L": 1, "R": 4}
_DISABLED, _ENABLED, _FAULT = DriveState.DISABLED, DriveState.ENABLED, DriveState.FAULT


def _seconds_to_us(name: str, value: float) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DriverEmulationError(f"{name}: must be a finite number of seconds, got {value!r}")
    if value <= 0:
        raise DriverEmulationError(f"{name}: must be > 0 s, got {value!r}")
    return round(value * 1e6)


class EmulatedDriver:
    """The drive of side ``"L"`` (wheel 1) or ``"R"`` (wheel 4); see the module doc.

    ``torque_limit_nm`` (N·m) clips the applied torque; ``command_timeout_s`` (s) is the
    drive's own command timeout; the heartbeat and EStop timeouts (s) apply once such a
    frame has been heard.
    """

    def __init__(
        self,
        side: str,
        *,
        torque_limit_nm: float,
        command_timeout_s: float,
        heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S,
        estop_timeout_s: float = DEFAULT_ESTOP_TIMEOUT_S,
    ) -> None:
        if side not in SIDES:
            raise DriverEmulationError(f"side: must be 'L' or 'R', got {side!r}")
        limit = torque_limit_nm
        if isinstance(limit, bool) or not isinstance(limit, int | float):
            raise DriverEmulationError(f"torque_limit_nm: must be a number, got {limit!r}")
        if not (math.isfinite(limit) and limit > 0):
            raise DriverEmulationError(f"torque_limit_nm: must be > 0 N·m, got {limit!r}")
        self.side = side
        self.wheel = SIDES[side]
        self.torque_limit_nm = float(limit)
        self._own_timeout_us = _seconds_to_us("command_timeout_s", command_timeout_s)
        self._heartbeat_timeout_us = _seconds_to_us("heartbeat_timeout_s", heartbeat_timeout_s)
        self._estop_timeout_us = _seconds_to_us("estop_timeout_s", estop_timeout_s)
        self.state = DriveState.DISABLED
        self._fault_bits = 0  # the latched DriveFault bits (an int: an enum's value is slow)
        self.setpoint_nm = 0.0
        self.applied_torque_nm = 0.0
        self.commands_accepted = 0
        self.commands_rejected = 0
        self._now_us = 0
        self._command_at: tuple[Any, ...] | None = None  # codec, id, decoder, positions
        self._frame_timeout_ms = 0  # the latest command's CommandTimeout (0: the drive's own)
        self._timeout_us = self._own_timeout_us
        self._heartbeat_limit_us = max(self._heartbeat_timeout_us, self._timeout_us)
        self._last_command_us: int | None = None
        self._rejected_since_valid = False
        self._estop_active = False
        self._last_estop_us: int | None = None
        self._last_heartbeat_us: int | None = None
        self._stop_after_us = math.inf  # stopped once the clock is past this (see _rearm)
        self._causes: dict[DriveFault, int] = {}  # fault cause -> active until (µs)
        self.name = f"driver{side}"  # device node name
        self.command_frame = f"TorqueCommand{side}"  # the DBC command frame this drive obeys
        self.status_frame = f"DriverStatus{side}"  # the DBC status frame this drive sends

    status_fields = STATUS_FIELDS
    """The signals of :meth:`status_values`, in its order."""
    sends_raw_frames = False
    """The node encodes this drive's only frame (:attr:`status_frame`)."""

    # ---------------------------------------------------------------- views
    @property
    def command_timeout_s(self) -> float:
        """The command timeout in force (s)."""
        return self._timeout_us / 1e6

    @property
    def stopped(self) -> bool:
        """True while an EStop or a lost heartbeat holds the drive disabled: EStop active, or
        no EStop / heartbeat for longer than its timeout (the heartbeat's at least the command
        timeout) once one was heard."""
        return self._estop_active or self._now_us > self._stop_after_us

    @property
    def temperature_c(self) -> float:
        """Reported power-stage temperature (°C)."""
        if self._causes and self._cause_active(DriveFault.OVER_TEMPERATURE):
            return OVER_TEMPERATURE_C
        return AMBIENT_TEMPERATURE_C

    @property
    def state_code(self) -> int:
        """The DBC ``State`` code (truth log)."""
        return int(self.state)

    @property
    def fault_bits(self) -> int:
        """The latched fault bits (truth log)."""
        return self._fault_bits

    @property
    def faults(self) -> DriveFault:
        """The latched faults."""
        return DriveFault(self._fault_bits)

    # ---------------------------------------------------------------- the node's interface
    def frame_ids(self, codec: PackedCodec) -> frozenset[int]:
        """The id of :attr:`command_frame` (``sim_bus.devices.emulated_drive``)."""
        return frozenset((codec.frame(self.command_frame).frame_id,))

    def on_frame(self, frame: Frame, codec: PackedCodec, now_us: int) -> bool:
        """A TorqueCommand frame: decoded and E2E-checked by ``codec``; True if valid."""
        frame_id, data = frame
        at = self._command_at
        if at is None or at[0] is not codec or at[1] != frame_id:  # once per codec and id
            positions = codec.signal_positions(self.command_frame)
            at = self._command_at = (
                codec,
                frame_id,
                codec.decoder(frame_id),
                positions["Enable"],
                positions["FaultReset"],
                positions["TorqueSetpoint"],
                positions["CommandTimeout"],
            )
        _, _, decode, enable, reset, setpoint, timeout = at
        values = decode(data)  # the frames' payloads are bytes: the decoder does not raise
        if values is None:
            self.on_rejected_command(now_us)
            return False
        self._command(values[enable], values[reset], values[setpoint], values[timeout], now_us)
        return True

    def on_sync(self, now_us: int) -> None:
        """Nothing: the node sends :attr:`status_frame` after the Sync."""

    def take_outgoing(self) -> Sequence[Frame]:
        """Nothing: the node encodes this drive's only frame (:attr:`status_frame`)."""
        return ()

    # ---------------------------------------------------------------- inputs
    def on_command(self, signals: Mapping[str, int | float], now_us: int) -> None:
        """A valid TorqueCommand (decoded signals) received at ``now_us``."""
        self._command(
            signals["Enable"],
            signals["FaultReset"],
            signals["TorqueSetpoint"],
            signals["CommandTimeout"],
            now_us,
        )

    def _command(
        self,
        enable: int | float,
        fault_reset: int | float,
        setpoint_nm: int | float,
        timeout_ms: int | float,
        now_us: int,
    ) -> None:
        """A valid TorqueCommand's Enable, FaultReset, TorqueSetpoint (N·m) and CommandTimeout
        (ms) received at ``now_us``."""
        self._now_us = now_us
        self.commands_accepted += 1
        self._last_command_us = now_us
        self._rejected_since_valid = False
        frame_timeout_ms = int(timeout_ms)
        if frame_timeout_ms != self._frame_timeout_ms:  # the limits follow the frame's timeout
            self._frame_timeout_ms = frame_timeout_ms
            self._timeout_us = frame_timeout_ms * 1000 if frame_timeout_ms else self._own_timeout_us
            self._heartbeat_limit_us = max(self._heartbeat_timeout_us, self._timeout_us)
            self._rearm()
        self.setpoint_nm = setpoint = float(setpoint_nm)
        if self.state is _FAULT:
            if int(fault_reset) and not self._any_cause_active():
                self.state = _DISABLED
                self._fault_bits = 0
        elif self._estop_active or now_us > self._stop_after_us:  # stopped
            self.state = _DISABLED
        elif int(enable):
            self.state = _ENABLED
            limit = self.torque_limit_nm
            self.applied_torque_nm = (
                limit if setpoint > limit else -limit if setpoint < -limit else setpoint
            )
            return
        else:
            self.state = _DISABLED
        self.applied_torque_nm = 0.0

    def on_rejected_command(self, now_us: int) -> None:
        """A command frame of this drive that failed the E2E check, at ``now_us``."""
        self._now_us = now_us
        self.commands_rejected += 1
        self._rejected_since_valid = True

    def on_estop(self, active: bool, now_us: int) -> None:
        """A valid EStop frame (``Active``) at ``now_us``."""
        self._now_us = now_us
        self._last_estop_us = now_us
        self._rearm()
        self._estop_active = bool(active)
        self.update(now_us)

    def on_heartbeat(self, now_us: int) -> None:
        """A valid ControllerHeartbeat at ``now_us``."""
        self._now_us = now_us
        self._last_heartbeat_us = now_us
        self._rearm()

    def inject_fault(self, kind: str, duration_s: float = 0.0) -> None:
        """Latch ``over_temperature`` or ``over_current`` now; its cause lasts ``duration_s``
        (s, 0: gone at once, so a FaultReset clears the fault)."""
        flag = INJECTABLE_FAULTS.get(kind)
        if flag is None:
            known = ", ".join(INJECTABLE_FAULTS)
            raise DriverEmulationError(f"{self.name}: fault must be one of {known}; got {kind!r}")
        duration = duration_s
        if isinstance(duration, bool) or not isinstance(duration, int | float):
            raise DriverEmulationError(f"{self.name}: duration_s must be a number, got {duration}")
        if not (math.isfinite(duration) and duration >= 0):
            raise DriverEmulationError(f"{self.name}: duration_s must be >= 0, got {duration!r}")
        self._causes[flag] = self._now_us + round(duration * 1e6)
        self._latch(flag)

    def next_deadline_us(self) -> int | None:
        """The earliest time (µs, the drive's clock) at which :meth:`update` would change the
        drive's state with no new input: a command, EStop or heartbeat timeout expiring while
        enabled. None while nothing is pending (disabled or faulted drives wait for a command)."""
        if self.state is not DriveState.ENABLED:
            return None
        earliest = None
        last = self._last_command_us
        if last is not None:
            earliest = last + self._timeout_us + 1
        last = self._last_estop_us
        if last is not None:
            due = last + self._estop_timeout_us + 1
            earliest = due if earliest is None or due < earliest else earliest
        last = self._last_heartbeat_us
        if last is not None:
            due = last + self._heartbeat_limit_us + 1
            earliest = due if earliest is None or due < earliest else earliest
        return earliest

    def update(self, now_us: int) -> None:
        """Supervise timeouts at ``now_us`` and recompute the applied torque."""
        self._now_us = now_us
        if self.state is not _ENABLED:
            self.applied_torque_nm = 0.0
            return
        last = self._last_command_us
        if last is not None and now_us - last > self._timeout_us:
            flags = DriveFault.COMMAND_TIMEOUT
            if self._rejected_since_valid:
                flags |= DriveFault.COMMAND_REJECTED
            self._latch(flags)
        elif self._estop_active or now_us > self._stop_after_us:  # stopped
            self.state = _DISABLED
            self.applied_torque_nm = 0.0
        else:
            limit = self.torque_limit_nm
            setpoint = self.setpoint_nm
            self.applied_torque_nm = (
                limit if setpoint > limit else -limit if setpoint < -limit else setpoint
            )

    # ---------------------------------------------------------------- outputs
    def status_values(self) -> tuple[int | float, ...]:
        """Payload values of this drive's DriverStatus frame, in :data:`STATUS_FIELDS` order."""
        bits = self._fault_bits
        return (
            int(self.state),
            bits & 1,
            bits >> 1 & 1,
            bits >> 2 & 1,
            bits >> 3 & 1,
            bits >> 4 & 1,
            bits >> 5 & 1,
            bits >> 6 & 1,
            self.applied_torque_nm,
            self.temperature_c,
            NOMINAL_BUS_VOLTAGE_V,
        )

    def status_signals(self) -> dict[str, int | float]:
        """Payload signals of this drive's DriverStatus frame by name (:meth:`status_values`)."""
        return dict(zip(STATUS_FIELDS, self.status_values(), strict=True))

    # ---------------------------------------------------------------- internals
    def _rearm(self) -> None:
        """The last µs before an EStop or heartbeat loss stops the drive (``now − last >
        timeout`` is ``now > last + timeout`` on integers), after either was heard or the
        heartbeat limit changed; infinite while neither has been heard."""
        after = math.inf
        last = self._last_estop_us
        if last is not None:
            after = last + self._estop_timeout_us
        last = self._last_heartbeat_us
        if last is not None:
            after = min(after, last + self._heartbeat_limit_us)
        self._stop_after_us = after

    def _latch(self, flags: DriveFault) -> None:
        self._fault_bits |= flags.value
        self.state = DriveState.FAULT
        self.applied_torque_nm = 0.0

    def _cause_active(self, flag: DriveFault) -> bool:
        until = self._causes.get(flag)
        return until is not None and self._now_us < until

    def _any_cause_active(self) -> bool:
        return any(self._cause_active(flag) for flag in self._causes)
