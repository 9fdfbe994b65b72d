"""Build the two motor drivers the config asks for (``drivers.protocol``) on an open bus.

The native adapter reads nothing itself: the runtime reads the bus and hands it the
``DriverStatus`` frames.  The CiA 402 adapter runs on ``canopen``, whose notifier thread becomes
the only reader of the bus; the runtime then reads the frames it needs from a buffered listener on
that notifier, so no frame is taken by two readers.  Either way the runtime reads from
:attr:`DriverSet.frames`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import can

from hal.codec import Codec
from hal.drivers.base import DriverSide, MotorDriver
from hal.drivers.native import NativeDriver


class FrameSource(Protocol):
    def recv(self, timeout: float) -> can.Message | None: ...


class _BufferedSource:
    """A ``can.BufferedReader`` with the bus's ``recv`` signature."""

    def __init__(self, reader: can.BufferedReader) -> None:
        self._reader = reader

    def recv(self, timeout: float) -> can.Message | None:
        return self._reader.get_message(timeout=timeout)


@dataclass
class DriverSet:
    drivers: dict[DriverSide, MotorDriver]
    frames: FrameSource
    protocol: str
    _network: Any = field(default=None, repr=False)

    def close(self) -> None:
        """Release the adapters and, for CiA 402, stop the canopen notifier. Idempotent."""
        for driver in self.drivers.values():
            with contextlib.suppress(Exception):
                driver.close()
        if self._network is not None:
            with contextlib.suppress(Exception):
                self._network.disconnect()
            self._network = None


def make_drivers(
    section: Mapping[str, Any],
    bus: can.BusABC,
    codec: Codec,
    *,
    torque_limit_nm: float,
    command_timeout_s: float | None = None,
) -> DriverSet:
    """Adapters for wheel 1 (LEFT) and wheel 4 (RIGHT) from the ``drivers`` config section."""
    protocol = section["protocol"]
    if protocol == "native":
        drivers: dict[DriverSide, MotorDriver] = {
            side: NativeDriver(
                side,
                bus,
                codec,
                torque_limit_nm=torque_limit_nm,
                status_timeout_s=section["status_timeout_s"],
                command_timeout_s=command_timeout_s,
            )
            for side in (DriverSide.LEFT, DriverSide.RIGHT)
        }
        return DriverSet(drivers, bus, protocol)
    if protocol == "cia402":
        import canopen

        from hal.drivers.cia402 import Cia402Driver

        network = canopen.Network(bus)
        reader = can.BufferedReader()
        network.listeners.append(reader)
        network.connect()
        try:
            drivers = {
                side: Cia402Driver(
                    side,
                    network,
                    section[key],
                    rated_torque_nm=section["rated_torque_nm"],
                    status_timeout_s=section["status_timeout_s"],
                    heartbeat_timeout_s=section["heartbeat_timeout_s"],
                    sdo_timeout_s=section["sdo_timeout_s"],
                    torque_limit_nm=torque_limit_nm,
                )
                for side, key in (
                    (DriverSide.LEFT, "left_node_id"),
                    (DriverSide.RIGHT, "right_node_id"),
                )
            }
        except Exception:
            network.disconnect()
            raise
        return DriverSet(drivers, _BufferedSource(reader), protocol, network)
    raise ValueError(f"drivers.protocol: unknown protocol {protocol!r}")
