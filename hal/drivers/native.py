"""Motor-driver adapter for the native SSMP protocol (``TorqueCommandL/R``, ``DriverStatusL/R``).

The adapter is fire-and-forget on the command side: every call encodes one E2E-protected
``TorqueCommand`` frame with the shared :class:`~hal.packed.PackedCodec` and sends it on the
:class:`~hal.frame_port.FramePort` (bounded send timeout at a real bus); the drive's reaction
shows up in its next ``DriverStatus`` frame, whose decoded values the runtime's receive
dispatcher hands to the handler :meth:`NativeDriver.frame_handlers` prepared for its id.

Command semantics (the drive side is specified in docs/can-protocol.md):

- ``Enable = 1``: power stage on, torque follows ``TorqueSetpoint``; ``Enable = 0``: off, zero
  torque. The adapter keeps sending the enable state it was last told (:meth:`enable` /
  :meth:`disable`), and drops it by itself when the drive reports FAULT, so a drive is never
  re-enabled without an explicit :meth:`enable`.
- ``FaultReset = 1`` (sent by :meth:`reset_fault`, with Enable = 0 and zero torque) asks a
  faulted drive to return to DISABLED.
- ``CommandTimeout``: the timeout the drive applies, from ``command_timeout_s`` (0 = the drive's
  own setting). The drive zeroes its torque when commands stop for longer.

Times: ``now`` and frame timestamps are host seconds on the runtime's clock (the handler is
called with the frame's arrival time on it), so ages compare times of one clock. A status
stamped after ``now`` (read later in the tick, up to 100 ms) counts as fresh; one stamped
further ahead is on another clock and does not.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from hal.drivers.base import (
    DriverError,
    DriverFault,
    DriverSide,
    DriverState,
    DriverStatus,
    FrameHandler,
    MotorDriver,
    driver_status,
)
from hal.drivers.factory import DriverSet
from hal.errors import BusError, EncodeError
from hal.frame_port import FramePort
from hal.packed import PackedCodec
from ssmp_config.schema import DriversSection

COMMAND_FRAMES = {DriverSide.LEFT: "TorqueCommandL", DriverSide.RIGHT: "TorqueCommandR"}
STATUS_FRAMES = {DriverSide.LEFT: "DriverStatusL", DriverSide.RIGHT: "DriverStatusR"}
FUTURE_TOLERANCE_S = 0.1
"""s: a status stamped up to this long after ``now`` was read later in the same tick (fresh);
further ahead it is on another clock (not fresh)."""
_FAULT_STATE = DriverState.FAULT
STATE_BY_CODE = {0: DriverState.DISABLED, 1: DriverState.ENABLED, 2: DriverState.FAULT}
FAULT_SIGNALS = (
    ("FaultCommandTimeout", DriverFault.COMMAND_TIMEOUT),
    ("FaultOverTemperature", DriverFault.OVER_TEMPERATURE),
    ("FaultOverCurrent", DriverFault.OVER_CURRENT),
    ("FaultUnderVoltage", DriverFault.UNDER_VOLTAGE),
    ("FaultOverVoltage", DriverFault.OVER_VOLTAGE),
    ("FaultCommandRejected", DriverFault.COMMAND_REJECTED),
    ("FaultInternal", DriverFault.INTERNAL),
)
_STATE_OF, _UNKNOWN_STATE = STATE_BY_CODE.get, DriverState.UNKNOWN
_NO_FAULT = DriverFault.NONE
COMMAND_FIELDS = ("Enable", "FaultReset", "TorqueSetpoint", "CommandTimeout")
"""The order :meth:`NativeDriver._send` passes the TorqueCommand payload in."""


def _finite_positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DriverError(f"{name} must be a finite number, got {value!r}")
    if value <= 0:
        raise DriverError(f"{name} must be positive, got {value!r}")
    return float(value)


class NativeDriver(MotorDriver):
    """One native-protocol drive (wheel 1 for LEFT, wheel 4 for RIGHT) on ``port``.

    ``torque_limit_nm``: largest |torque| (N·m, wheel shaft) :meth:`set_torque` accepts; it
    must fit the DBC's TorqueSetpoint range. ``status_timeout_s``: status age (s) after which
    the drive counts as silent. ``command_timeout_s``: the drive's command timeout (s, sent in
    every command, 1 ms resolution, at most 0.255 s; None = the drive's own setting).
    The wait for transmit-queue space per command is the port's (a real bus's
    :class:`~hal.frame_port.MessagePort` bounds it).
    """

    def __init__(
        self,
        side: DriverSide,
        port: FramePort,
        codec: PackedCodec,
        *,
        torque_limit_nm: float,
        status_timeout_s: float = 0.05,
        command_timeout_s: float | None = None,
    ) -> None:
        if not isinstance(side, DriverSide):
            raise DriverError(f"side must be a DriverSide, got {side!r}")
        self.side = side
        self._name = f"native drive {side.value}"
        self._port = port
        self._command_frame = COMMAND_FRAMES[side]
        self._status_frame = STATUS_FRAMES[side]
        try:
            command = codec.frame(self._command_frame)
            setpoint = command.signal("TorqueSetpoint")
            timeout_signal = command.signal("CommandTimeout")
            self._encode = codec.ordered_encoder(self._command_frame, COMMAND_FIELDS)
            self._status_id = codec.frame(self._status_frame).frame_id
        except (EncodeError, KeyError) as exc:
            raise DriverError(f"{self._name}: the DBC lacks the native frames: {exc}") from exc
        self._torque_limit_nm = _finite_positive("torque_limit_nm", torque_limit_nm)
        if self._torque_limit_nm > min(setpoint.maximum, -setpoint.minimum):
            raise DriverError(
                f"{self._name}: torque_limit_nm {torque_limit_nm} N·m exceeds the DBC "
                f"TorqueSetpoint range [{setpoint.minimum}, {setpoint.maximum}] N·m"
            )
        self._status_timeout_s = _finite_positive("status_timeout_s", status_timeout_s)
        if command_timeout_s is None:
            self._command_timeout_ms = 0
        else:
            milliseconds = round(_finite_positive("command_timeout_s", command_timeout_s) * 1e3)
            if not 1 <= milliseconds <= timeout_signal.maximum:
                raise DriverError(
                    f"{self._name}: command_timeout_s {command_timeout_s} s is outside "
                    f"0.001..{timeout_signal.maximum / 1e3} s"
                )
            self._command_timeout_ms = milliseconds
        self._enabled = False
        self._latest: DriverStatus | None = None
        self._closed = False
        self.sent_commands = 0

    # --- read-only views --------------------------------------------------------------------
    @property
    def torque_limit_nm(self) -> float:
        """Largest |torque| (N·m) :meth:`set_torque` accepts."""
        return self._torque_limit_nm

    @property
    def commanded_enable(self) -> bool:
        """The Enable flag the adapter currently sends."""
        return self._enabled

    @property
    def command_frame(self) -> str:
        """Name of the DBC frame this adapter sends."""
        return self._command_frame

    @property
    def status_frame(self) -> str:
        """Name of the DBC frame this adapter consumes."""
        return self._status_frame

    # --- MotorDriver ------------------------------------------------------------------------
    def enable(self, now: float) -> None:
        """Send Enable = 1 with zero torque. DriverError if the drive is silent or FAULT."""
        latest = self.status(now)
        if latest is None:
            raise DriverError(f"{self._name}: cannot enable, no fresh status from the drive")
        if latest.state is DriverState.FAULT:
            raise DriverError(
                f"{self._name}: cannot enable in FAULT ({_fault_names(latest.faults)}); "
                "call reset_fault first"
            )
        self._send(1, 0.0, 0)
        self._enabled = True

    def disable(self, now: float) -> None:
        """Send Enable = 0 with zero torque."""
        self._enabled = False
        self._send(0, 0.0, 0)

    def set_torque(self, torque_nm: float, now: float) -> None:
        """Send ``torque_nm`` (N·m, wheel shaft, positive forward) with the current Enable flag.

        DriverError for a non-finite value, |torque| above ``torque_limit_nm``, or a non-zero
        torque while the adapter is not enabled (zero keeps the command stream alive).
        """
        limit, enabled = self._torque_limit_nm, self._enabled
        if not (
            torque_nm.__class__ is float
            and -limit <= torque_nm <= limit
            and (enabled or torque_nm == 0.0)
        ):  # not a plain float the drive takes now: the exact checks, naming what is wrong
            if (
                isinstance(torque_nm, bool)
                or not isinstance(torque_nm, int | float)
                or not math.isfinite(torque_nm)
            ):
                raise DriverError(f"{self._name}: torque {torque_nm!r} N·m is not a finite number")
            if abs(torque_nm) > limit:
                raise DriverError(
                    f"{self._name}: torque {torque_nm:.4g} N·m exceeds torque_limit_nm "
                    f"{limit:.4g} N·m"
                )
            if torque_nm != 0 and not enabled:
                raise DriverError(
                    f"{self._name}: torque {torque_nm:.4g} N·m commanded while not enabled"
                )
            torque_nm = float(torque_nm)
        self._send(1 if enabled else 0, torque_nm, 0)

    def reset_fault(self, now: float) -> None:
        """Send FaultReset = 1 with Enable = 0 and zero torque; the drive reports DISABLED if
        the cause is gone (seen in a later status)."""
        self._enabled = False
        self._send(0, 0.0, 1)

    def status(self, now: float) -> DriverStatus | None:
        """The latest status, or None when it is older than ``status_timeout_s`` (or none)."""
        latest = self._latest
        # a status read later in the tick than ``now`` is stamped after it: fresh (issue 12
        # item 7); only one far in the future is on another clock
        if latest is not None and (
            -FUTURE_TOLERANCE_S <= now - latest.timestamp <= self._status_timeout_s
        ):
            return latest
        return None

    @property
    def last_heard(self) -> float | None:
        """Receive time (s) of the latest status however old it is (None before the first)."""
        return None if self._latest is None else self._latest.timestamp

    def is_fresh(self, now: float) -> bool:
        """True while the latest status is younger than ``status_timeout_s``."""
        return self.status(now) is not None

    def close(self) -> None:
        """Stop accepting calls (the adapter owns no bus resources). Idempotent."""
        self._closed = True

    # --- receive ----------------------------------------------------------------------------
    def frame_handlers(self) -> Mapping[int, FrameHandler]:
        """This drive's ``DriverStatus`` id -> :meth:`on_status` (its decoder's sink)."""
        return {self._status_id: self.on_status}

    def on_status(
        self,
        now: float,
        crc: int,
        alive_counter: int,
        state: int,
        fault_command_timeout: int,
        fault_over_temperature: int,
        fault_over_current: int,
        fault_under_voltage: int,
        fault_over_voltage: int,
        fault_command_rejected: int,
        fault_internal: int,
        measured_torque: float,
        temperature: float,
        bus_voltage: float,
    ) -> None:
        """This drive's ``DriverStatus`` frame's values (the decoder's sink: DBC order, the
        fault bits 0 or 1), received at ``now`` (s, the runtime's clock). FAULT without a
        fault bit: INTERNAL."""
        drive_state = _STATE_OF(state, _UNKNOWN_STATE)
        faults = _NO_FAULT
        if (  # the decoder's bits are ints 0/1: any set, then which
            fault_command_timeout
            | fault_over_temperature
            | fault_over_current
            | fault_under_voltage
            | fault_over_voltage
            | fault_command_rejected
            | fault_internal
        ):
            bits = (
                fault_command_timeout,
                fault_over_temperature,
                fault_over_current,
                fault_under_voltage,
                fault_over_voltage,
                fault_command_rejected,
                fault_internal,
            )
            for bit, (_, flag) in zip(bits, FAULT_SIGNALS, strict=True):
                if bit:
                    faults |= flag
        if drive_state is _FAULT_STATE:
            self._enabled = False  # a faulted drive is re-enabled only by an explicit enable()
            if faults is _NO_FAULT:
                faults = DriverFault.INTERNAL
        self._latest = driver_status(
            self.side,
            drive_state,
            faults,
            float(measured_torque),
            now,
            float(temperature),
            float(bus_voltage),
        )

    # --- internals --------------------------------------------------------------------------
    def _send(self, enable: int, torque_nm: float, fault_reset: int) -> None:
        """One TorqueCommand: ``enable`` and ``fault_reset`` 0 or 1, ``torque_nm`` a checked
        float (N·m); one encoder call (the frame's payload order, bound at construction)."""
        if self._closed:
            raise DriverError(f"{self._name}: adapter is closed")
        try:
            self._port.send(self._encode(enable, fault_reset, torque_nm, self._command_timeout_ms))
        except (BusError, EncodeError) as exc:
            raise DriverError(f"{self._name}: command not sent: {exc}") from exc
        self.sent_commands += 1


def _fault_names(faults: DriverFault) -> str:
    names = [flag.name.lower() for flag in DriverFault if flag and flag in faults and flag.name]
    return ", ".join(names) or "no fault bits"


def build_drivers(
    section: DriversSection,
    port: FramePort,
    codec: PackedCodec,
    *,
    torque_limit_nm: float,
    command_timeout_s: float | None = None,
) -> DriverSet:
    """The ``native`` protocol (entry point ``ssmp.drivers``): two adapters on ``port``; the
    runtime reads the port itself and hands them their DriverStatus frames' values."""
    drivers: dict[DriverSide, MotorDriver] = {
        side: NativeDriver(
            side,
            port,
            codec,
            torque_limit_nm=torque_limit_nm,
            status_timeout_s=section.status_timeout_s,
            command_timeout_s=command_timeout_s,
        )
        for side in (DriverSide.LEFT, DriverSide.RIGHT)
    }
    return DriverSet(drivers, port, "native")
