"""Build the two motor drivers the config asks for (``drivers.protocol``) on an open bus.

Protocols are plugins, as python-can's interfaces are: each is a builder registered under the
``ssmp.drivers`` entry-point group (this project registers ``native`` and ``cia402`` in
pyproject.toml), called with the ``drivers`` section and returning a :class:`DriverSet`. The
native adapter reads nothing itself: the runtime reads the bus and offers each frame to the
drivers (:meth:`MotorDriver.handle_frame`). The CiA 402 adapter runs on ``canopen``: in real
time its notifier thread becomes the only reader of the bus and the runtime reads the frames it
needs from a buffered listener on that notifier, so no frame is taken by two readers; on a
lockstep bus a :class:`hal.drivers.canopen_feed.SynchronousFeed` feeds the network from the
runtime's thread and is the runtime's frame source. Either way the runtime reads from
:attr:`DriverSet.frames`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol

import can

from hal.bus import recv_queued
from hal.codec import Codec
from hal.drivers.base import DriverSide, MotorDriver
from ssmp_config.schema import DriversSection

ENTRY_POINT_GROUP = "ssmp.drivers"


class FrameSource(Protocol):
    def recv(self, timeout: float) -> can.Message | None: ...


class QueuedBus:
    """The bus itself as a frame source, read past the frames its filters drop (own echoes,
    :func:`hal.bus.recv_queued`)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def recv(self, timeout: float) -> can.Message | None:
        return recv_queued(self.bus, timeout)


class BufferedSource:
    """A ``can.BufferedReader`` with the bus's ``recv`` signature."""

    def __init__(self, reader: can.BufferedReader) -> None:
        self._reader = reader

    def recv(self, timeout: float) -> can.Message | None:
        return self._reader.get_message(timeout=timeout)


@dataclass
class DriverSet:
    """The two adapters, the frame source the runtime reads, and the protocol's own ids:
    ``consumed_ids`` the adapters read from their network themselves (CiA 402: TPDOs, SDO
    answers, heartbeats, EMCY: the runtime skips them instead of counting them as unknown
    frames), ``sent_ids`` (id -> name) the host sends for them (NMT, RPDOs, SDO requests: one
    received there is a second sender's)."""

    drivers: dict[DriverSide, MotorDriver]
    frames: FrameSource
    protocol: str
    _network: Any = field(default=None, repr=False)
    consumed_ids: frozenset[int] = frozenset()
    sent_ids: Mapping[int, str] = field(default_factory=dict)

    def close(self) -> None:
        """Release the adapters and, for CiA 402, stop the canopen notifier. Idempotent."""
        for driver in self.drivers.values():
            with contextlib.suppress(Exception):
                driver.close()
        if self._network is not None:
            with contextlib.suppress(Exception):
                self._network.disconnect()
            self._network = None


DriverBuilder = Callable[..., DriverSet]
"""``builder(section, bus, codec, *, torque_limit_nm, command_timeout_s) -> DriverSet``."""


def make_drivers(
    section: DriversSection,
    bus: can.BusABC,
    codec: Codec,
    *,
    torque_limit_nm: float,
    command_timeout_s: float | None = None,
) -> DriverSet:
    """Adapters for wheel 1 (LEFT) and wheel 4 (RIGHT) from the typed ``drivers`` section."""
    protocol = section.protocol
    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == protocol]
    if not found:
        known = ", ".join(sorted(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)))
        raise ValueError(f"drivers.protocol: unknown protocol {protocol!r} (known: {known})")
    builder: DriverBuilder = found[0].load()
    return builder(
        section, bus, codec, torque_limit_nm=torque_limit_nm, command_timeout_s=command_timeout_s
    )
