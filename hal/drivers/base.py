"""The motor-driver interface every adapter implements.

A motor driver turns one wheel (wheel 1 on the left, wheel 4 on the right). The firmware speaks to
it only through :class:`MotorDriver`; which protocol sits behind it (the native DBC protocol or
CiA 402 over CANopen) is configuration (``drivers.protocol``).

Units: torque in N·m at the wheel shaft, temperature in °C, voltage in V, time in seconds on the
host's monotonic clock (the clock the runtime injects; adapters never read a clock themselves,
callers pass ``now``).
"""

from __future__ import annotations

import abc
import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass


class DriverSide(enum.Enum):
    """Which side of the platform a driver turns: LEFT drives wheel 1, RIGHT drives wheel 4."""

    LEFT = "left"
    RIGHT = "right"


class DriverState(enum.Enum):
    """Power-stage state as reported by the driver itself."""

    UNKNOWN = "unknown"  # nothing heard yet, or the report is stale
    DISABLED = "disabled"  # power stage off, torque is zero
    ENABLED = "enabled"  # power stage on, following torque commands
    FAULT = "fault"  # latched fault, torque is zero until reset_fault()


class DriverFault(enum.Flag):
    """Fault bits a driver can report (native protocol bit order; CiA 402 maps onto these)."""

    NONE = 0
    COMMAND_TIMEOUT = enum.auto()  # no valid torque command within the driver's timeout
    OVER_TEMPERATURE = enum.auto()
    OVER_CURRENT = enum.auto()
    UNDER_VOLTAGE = enum.auto()
    OVER_VOLTAGE = enum.auto()
    COMMAND_REJECTED = enum.auto()  # E2E check of the command failed at the driver
    HEARTBEAT_LOST = enum.auto()  # the host's view: the driver's heartbeat/status stopped
    INTERNAL = enum.auto()  # anything else the drive reports (CiA 402 error code kept apart)


@dataclass(frozen=True, slots=True)
class DriverStatus:
    """One status report from a driver.

    ``timestamp`` is the host time (s) at which the report was received.
    """

    side: DriverSide
    state: DriverState
    faults: DriverFault
    measured_torque_nm: float
    timestamp: float
    temperature_c: float | None = None
    bus_voltage_v: float | None = None
    error_code: int | None = None  # protocol-specific detail (e.g. CiA 402 0x603F), if any


class _StatusBuilder:
    """DriverStatus's slots on a plain class: filled by plain stores, then made a DriverStatus
    by ``__class__`` assignment (CPython allows it between classes of one slot layout)."""

    __slots__ = DriverStatus.__slots__


def driver_status(
    side: DriverSide,
    state: DriverState,
    faults: DriverFault,
    measured_torque_nm: float,
    timestamp: float,
    temperature_c: float | None = None,
    bus_voltage_v: float | None = None,
    error_code: int | None = None,
) -> DriverStatus:
    """``DriverStatus(...)`` for an adapter that builds one per status frame: the same object
    (type, equality, hash, immutability), filled as a :class:`_StatusBuilder` (a frozen
    dataclass's ``__init__`` stores each field with ``object.__setattr__``: ~3x the cost)."""
    status = _StatusBuilder()
    status.side = side
    status.state = state
    status.faults = faults
    status.measured_torque_nm = measured_torque_nm
    status.timestamp = timestamp
    status.temperature_c = temperature_c
    status.bus_voltage_v = bus_voltage_v
    status.error_code = error_code
    status.__class__ = DriverStatus  # type: ignore[assignment]
    return status  # type: ignore[return-value]


FrameHandler = Callable[..., None]
"""``handler(now, *values)``: one frame's decoded values, received at ``now`` (s, the runtime's
clock), as separate arguments in DBC order — the sink of the frame's decoder
(:meth:`hal.packed.PackedCodec.sink_decoder`: its parameters named after the signals)."""


class DriverError(RuntimeError):
    """A driver could not do what was asked (bus error, state machine refused, timeout)."""


class MotorDriver(abc.ABC):
    """One motor driver, seen from the firmware.

    All methods return promptly (no blocking waits longer than the adapter's own short protocol
    timeouts) and raise :class:`DriverError` on failure; none of them may hang the control loop.

    The runtime sees every driver the same way: the frames it reads for an adapter go to the
    handlers :meth:`frame_handlers` prepares, by frame id (an adapter that reads its own frames,
    like CiA 402 through canopen, has none), and
    :meth:`status` / :attr:`last_heard` say what supervision needs — the drive's state
    (enabled, disabled, fault), its reported torque (N·m) and when it last reported (s).
    """

    side: DriverSide

    @abc.abstractmethod
    def enable(self, now: float) -> None:
        """Ask the driver to switch its power stage on (torque follows commands afterwards)."""

    @abc.abstractmethod
    def disable(self, now: float) -> None:
        """Command zero torque and switch the power stage off."""

    @abc.abstractmethod
    def set_torque(self, torque_nm: float, now: float) -> None:
        """Send a torque setpoint (N·m, wheel shaft, positive drives the platform forward)."""

    @abc.abstractmethod
    def reset_fault(self, now: float) -> None:
        """Request a fault reset; the driver returns to DISABLED if the cause is gone."""

    @abc.abstractmethod
    def status(self, now: float) -> DriverStatus | None:
        """The latest status, or None when nothing fresh has been heard (see ``is_fresh``)."""

    @abc.abstractmethod
    def is_fresh(self, now: float) -> bool:
        """True while the latest status is younger than the configured timeout."""

    @property
    @abc.abstractmethod
    def last_heard(self) -> float | None:
        """Host time (s) of the latest status report however old it is; None before the first."""

    def frame_handlers(self) -> Mapping[int, FrameHandler]:
        """Frame id -> handler of that frame's decoded values (:data:`FrameHandler`), asked
        once when the runtime builds its dispatch table. Default: the adapter reads no frames
        through the runtime."""
        return {}

    def close(self) -> None:  # noqa: B027 - optional hook, most adapters own nothing to close
        """Release anything the adapter owns (listeners, PDO maps). Idempotent."""
