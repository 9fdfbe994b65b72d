"""Build the two motor drivers the config asks for (``drivers.protocol``) on an open bus.

Protocols are plugins, as python-can's interfaces are: each is a builder registered under the
``ssmp.drivers`` entry-point group (this project registers ``native`` and ``cia402`` in
pyproject.toml), called with the ``drivers`` section and returning a :class:`DriverSet`. The
native adapter reads nothing itself: the runtime reads the bus and offers each frame to the
drivers through the handlers they prepare (:meth:`MotorDriver.frame_handlers`, on the packed
codec's values). The CiA 402 adapter runs on ``canopen`` over the port's python-can bus
(:attr:`hal.frame_port.FramePort.bus`): in real time its notifier thread becomes the only reader
of the bus and the runtime reads the frames it needs from a buffered listener on that notifier,
so no frame is taken by two readers; on a lockstep bus a
:class:`hal.drivers.canopen_feed.SynchronousFeed` feeds the network from the runtime's thread and
is the runtime's frame source. Either way the runtime reads compact frames from
:attr:`DriverSet.frames` (a :class:`hal.frame_port.FramePort`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol

from hal.drivers.base import DriverSide, MotorDriver
from hal.frame_port import FramePort
from hal.packed import PackedCodec
from ssmp_config.schema import DriversSection

ENTRY_POINT_GROUP = "ssmp.drivers"


class RefusedFrames(Protocol):
    """What a protocol stack refused of its own frames (CiA 402: malformed CANopen frames
    canopen's handlers raised on, :class:`hal.drivers.canopen_feed.NetworkHandOver`)."""

    refused: int
    last_refusal: str | None


@dataclass
class DriverSet:
    """The two adapters, the frame source the runtime reads, and the protocol's own ids:
    ``consumed_ids`` the adapters read from their network themselves (CiA 402: TPDOs, SDO
    answers, heartbeats, EMCY: the runtime skips them instead of counting them as unknown
    frames), ``sent_ids`` (id -> name) the host sends for them (NMT, RPDOs, SDO requests: one
    received there is a second sender's)."""

    drivers: dict[DriverSide, MotorDriver]
    frames: FramePort
    protocol: str
    _network: Any = field(default=None, repr=False)
    consumed_ids: frozenset[int] = frozenset()
    sent_ids: Mapping[int, str] = field(default_factory=dict)
    refusals: RefusedFrames | None = None  # None: the protocol hands the runtime every frame

    @property
    def refused_frames(self) -> tuple[int, str | None]:
        """(how many of the protocol's own frames its stack refused, the latest: id and
        error) — (0, None) for a protocol whose frames the runtime decodes itself."""
        refusals = self.refusals
        return (0, None) if refusals is None else (refusals.refused, refusals.last_refusal)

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
"""``builder(section, port, codec, *, torque_limit_nm, command_timeout_s) -> DriverSet``."""


def make_drivers(
    section: DriversSection,
    port: FramePort,
    codec: PackedCodec,
    *,
    torque_limit_nm: float,
    command_timeout_s: float | None = None,
) -> DriverSet:
    """Adapters for wheel 1 (LEFT) and wheel 4 (RIGHT) from the typed ``drivers`` section, on
    ``port`` (``codec``: the firmware's packed codec, for protocols that speak the DBC)."""
    protocol = section.protocol
    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == protocol]
    if not found:
        known = ", ".join(sorted(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)))
        raise ValueError(f"drivers.protocol: unknown protocol {protocol!r} (known: {known})")
    builder: DriverBuilder = found[0].load()
    return builder(
        section, port, codec, torque_limit_nm=torque_limit_nm, command_timeout_s=command_timeout_s
    )
