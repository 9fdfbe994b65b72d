"""One small interface onto a CAN link for the firmware: compact frames in and out.

A :class:`FramePort` moves :data:`hal.packed.Frame` tuples ``(frame_id, data)``; python-can's
``can.Message`` exists only at the real-bus edge (:class:`MessagePort`; on SocketCAN not even
there: :class:`hal.socketcan_port.SocketcanPort`, chosen by :func:`bus_port`), never on the
in-process lockstep path (:class:`ChannelPort` over :class:`hal.lockstep_bus.FrameChannel`).

Received frame ids follow SocketCAN's ``can_id`` convention, so one int says everything the
receiver needs: a standard data frame is its 11-bit id; an extended frame carries
:data:`EXTENDED_FLAG`, a remote frame :data:`REMOTE_FLAG` and an error frame :data:`ERROR_FLAG`
(with the error class bits, e.g. :data:`hal.bus.CAN_ERR_BUSOFF`, below it). A dispatch table
keyed by the DBC's 11-bit ids therefore never matches anything but a standard data frame.

Sending maps python-can's failures onto :mod:`hal.errors` exactly as :func:`hal.bus.send` does
(``SendBufferFull``, ``BusOff``, ``BusSendError``, each a ``BusError``); receiving raises
``can.CanError`` when the link fails (a shut endpoint, an interface that went down).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import can

from hal.bus import DEFAULT_SEND_TIMEOUT_S, checked_send_timeout, recv_queued, send
from hal.frame_reads import OneFrameAtATime
from hal.lockstep_bus import FrameEndpoint
from hal.packed import ERROR_FLAG, EXTENDED_FLAG, ID_MASK, REMOTE_FLAG, Frame, to_message
from hal.socketcan_port import SocketcanPort, socketcan_port

__all__ = [
    "ERROR_FLAG",
    "EXTENDED_FLAG",
    "ID_MASK",
    "REMOTE_FLAG",
    "ChannelPort",
    "FramePort",
    "MessagePort",
    "MessageSource",
    "SocketcanPort",
    "bus_port",
    "frame_of",
]


class MessageSource(Protocol):
    """Anything python-can-like that hands out received messages (a bus, a buffered reader)."""

    def recv(self, timeout: float) -> can.Message | None: ...


class FramePort(Protocol):
    """What the firmware needs of a link: ``send`` one frame, ``recv`` the next one.

    ``timestamp`` is the receive stamp (s, python-can's wall-clock scale) of the frame the
    latest ``recv`` returned; 0.0 where frames carry none (in-process). ``bus`` is the
    python-can bus under the port (None in-process), for drive protocols that run their own
    stack on it (CiA 402 over canopen).
    """

    timestamp: float
    bus: can.BusABC | None

    def send(self, frame: Frame) -> None: ...

    def recv(self, timeout: float) -> Frame | None: ...

    def take(self, limit: int, timeout: float) -> list[Frame]:
        """Up to ``limit`` (>= 1) received frames in arrival order, waiting at most ``timeout``
        s for the first (empty: none came); ``timestamp`` is the last one's stamp."""
        ...

    def unread(self, frames: list[Frame]) -> None:
        """Put frames the latest :meth:`take` returned but the reader did not handle back in
        front of every other, in their order."""
        ...


def frame_of(msg: can.Message) -> Frame:
    """``msg`` as a received :data:`Frame`, its kind in the id's flags (module doc)."""
    frame_id = msg.arbitration_id
    if msg.is_extended_id:
        frame_id |= EXTENDED_FLAG
    if msg.is_error_frame:
        frame_id |= ERROR_FLAG
    elif msg.is_remote_frame:
        frame_id |= REMOTE_FLAG
    return frame_id, bytes(msg.data)


class MessagePort(OneFrameAtATime):
    """The real-bus edge: frames from ``source`` (default the bus itself, read past the frames
    its filters drop: :func:`hal.bus.recv_queued`), sent on ``bus`` with a bounded wait of
    ``send_timeout_s`` s and python-can's errors mapped (:func:`hal.bus.send`)."""

    def __init__(
        self,
        bus: can.BusABC,
        source: MessageSource | None = None,
        *,
        send_timeout_s: float = DEFAULT_SEND_TIMEOUT_S,
    ) -> None:
        self.bus: can.BusABC | None = bus
        self._bus = bus
        self._source = source
        self._send_timeout_s = checked_send_timeout(send_timeout_s)
        self.timestamp = 0.0
        self._unread: list[tuple[Frame, float]] = []  # frames put back, with their stamps

    def recv(self, timeout: float) -> Frame | None:
        if self._unread:
            return self._pop_unread()
        source = self._source
        msg = recv_queued(self._bus, timeout) if source is None else source.recv(timeout)
        if msg is None:
            return None
        self.timestamp = msg.timestamp
        return frame_of(msg)

    def send(self, frame: Frame) -> None:
        send(self._bus, to_message(frame), self._send_timeout_s)


def bus_port(
    bus: can.BusABC, *, send_timeout_s: float = DEFAULT_SEND_TIMEOUT_S
) -> SocketcanPort | MessagePort:
    """The real-bus edge for ``bus``: on a python-can ``socketcan`` bus the raw-socket
    :class:`hal.socketcan_port.SocketcanPort` (one system call per frame, same frames, stamps
    and errors), on any other interface (or CAN FD, or software-only filters)
    :class:`MessagePort`."""
    port = socketcan_port(bus, send_timeout_s=send_timeout_s)
    return port if port is not None else MessagePort(bus, send_timeout_s=send_timeout_s)


class ChannelPort:
    """The in-process lockstep edge: an endpoint of a :class:`hal.lockstep_bus.FrameChannel`.

    Frames are the tuples themselves, shared by reference; a receive never blocks. ``send`` is
    the endpoint's own (no call in between): on a shut endpoint it raises
    :class:`hal.lockstep_bus.EndpointShut`, a :class:`hal.errors.BusSendError`."""

    bus: can.BusABC | None = None
    timestamp = 0.0

    def __init__(self, endpoint: FrameEndpoint) -> None:
        self.endpoint = endpoint
        self.send: Callable[[Frame], None] = endpoint.send

    def recv(self, timeout: float) -> Frame | None:
        del timeout  # lockstep: a frame that is not here cannot arrive while waiting
        return self.endpoint.recv()

    def take(self, limit: int, timeout: float) -> list[Frame]:
        """Every queued frame, at most ``limit``, in one call (never waits: see :meth:`recv`)."""
        del timeout
        return self.endpoint.take(limit)

    def unread(self, frames: list[Frame]) -> None:
        self.endpoint.unread(frames)
