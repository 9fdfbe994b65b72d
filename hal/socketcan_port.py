"""The real-bus edge on SocketCAN with one system call per frame: :class:`SocketcanPort`.

python-can's ``socketcan`` bus costs three to four system calls per frame: ``recv`` reads the
wall clock, ``select``\\ s, then ``recvmsg``\\ s (and a drain adds a ``select`` per empty check);
``send`` reads the clock, ``select``\\ s for writability, then ``send``\\ s. On a vehicle computer a
system call is ~1 µs, but on a virtual machine or in a user-mode Linux guest (``tools/vcan-run``)
each costs 30-80 µs, so a 50 Hz HIL tick spent milliseconds in them. This port reads and writes
the bus's own raw socket directly, in the common case with one call per frame:

- :meth:`SocketcanPort.recv` / :meth:`~SocketcanPort.take`: ``recvmsg(MSG_DONTWAIT)``; only when
  nothing is queued and the caller may wait, one ``select`` for at most the timeout, then the read.
- :meth:`SocketcanPort.send`: ``send(MSG_DONTWAIT)``; only when the socket's send queue is full,
  ``select`` for writability within ``send_timeout_s`` and again.

Everything else is python-can's: the socket is opened, bound and configured by the bus (receive
filters in the kernel, error frames, ``SO_TIMESTAMPNS``, own messages off), and the frames, errors
and stamps are those :class:`hal.frame_port.MessagePort` gives on the same bus — a received
frame's id is SocketCAN's ``can_id`` itself (the flags of :mod:`hal.frame_port`), its stamp the
kernel's receive time (wall-clock s), a failure raises the ``can.CanOperationError`` python-can
raises, with the same text, and sending maps it onto :mod:`hal.errors` like :func:`hal.bus.send`.

:func:`socketcan_port` gives the port for a python-can bus when this path applies: a classic-CAN
``socketcan`` bus whose filters (if any) are in the kernel; else None (CAN FD, filters python-can
could only apply in software, any other interface) and the caller keeps ``MessagePort``.
"""

from __future__ import annotations

import errno
import select
import socket
import struct
import time

import can

from hal.bus import DEFAULT_SEND_TIMEOUT_S, checked_send_timeout, send_failure
from hal.frame_reads import OneFrameAtATime
from hal.packed import REMOTE_FLAG, Frame

__all__ = ["CAN_MTU", "SocketcanPort", "socketcan_port"]

CAN_MTU = 16  # sizeof(struct can_frame): can_id u32, len u8, 3 pad/res bytes, data[8]
_FRAME = struct.Struct("=IB3x8s")
_HEADER = struct.Struct("=IB")
_TIMESPEC = struct.Struct("@ll")  # SO_TIMESTAMPNS: struct timespec (s, ns)
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_ANCILLARY_BYTES = socket.CMSG_SPACE(_TIMESPEC.size)
_DONTWAIT = socket.MSG_DONTWAIT
_SOL_SOCKET = socket.SOL_SOCKET


class SocketcanPort(OneFrameAtATime):
    """A :class:`hal.frame_port.FramePort` on a SocketCAN raw socket (module doc).

    ``sock``: a bound ``CAN_RAW`` socket with ``SO_TIMESTAMPNS`` on (python-can's bus sets it
    up); ``bus``: the python-can bus that owns it (for drive stacks that run on the bus, and for
    closing), or None; ``where``: how errors name the link (python-can's ``channel_info``);
    ``send_timeout_s``: longest wait (s) for room in a full send queue.
    """

    def __init__(
        self,
        sock: socket.socket,
        bus: can.BusABC | None = None,
        *,
        where: str = "socketcan",
        send_timeout_s: float = DEFAULT_SEND_TIMEOUT_S,
    ) -> None:
        self.bus: can.BusABC | None = bus
        self.timestamp = 0.0
        self._sock = sock
        self._where = where
        self._send_timeout_s = checked_send_timeout(send_timeout_s)
        self._unread: list[tuple[Frame, float]] = []  # frames put back, with their stamps

    # -- receive ----------------------------------------------------------------------------
    def _read(self) -> Frame | None:
        """The next queued frame (its stamp in :attr:`timestamp`), or None if none is queued."""
        try:
            raw, ancillary, _flags, _address = self._sock.recvmsg(
                CAN_MTU, _ANCILLARY_BYTES, _DONTWAIT
            )
        except BlockingIOError:
            return None
        except OSError as exc:
            raise can.CanOperationError(f"Error receiving: {exc.strerror}", exc.errno) from exc
        can_id, length = _HEADER.unpack_from(raw)
        for level, kind, data in ancillary:
            if level == _SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                seconds, nanoseconds = _TIMESPEC.unpack_from(data)
                self.timestamp = seconds + nanoseconds * 1e-9
                break
        else:
            self.timestamp = 0.0  # no stamp: readers fall back to their own clock
        if can_id & REMOTE_FLAG:
            return can_id, b""  # a remote frame carries no data (python-can's Message)
        return can_id, raw[8 : 8 + min(length, 8)]

    def recv(self, timeout: float) -> Frame | None:
        """The next frame, waiting at most ``timeout`` s for one; None if none came."""
        if self._unread:
            return self._pop_unread()
        frame = self._read()
        if frame is not None or not timeout > 0.0:
            return frame
        try:
            ready, _, _ = select.select([self._sock], [], [], timeout)
        except (OSError, ValueError) as exc:
            code = getattr(exc, "errno", None)
            text = getattr(exc, "strerror", None) or str(exc)
            raise can.CanOperationError(f"Failed to receive: {text}", code) from exc
        return self._read() if ready else None

    # -- send -------------------------------------------------------------------------------
    def send(self, frame: Frame) -> None:
        """Send ``frame`` (an 11-bit id and up to 8 data bytes, as :func:`hal.packed.to_message`
        builds it); a full send queue is waited on for at most ``send_timeout_s``.

        Raises :class:`hal.errors.SendBufferFull`, :class:`hal.errors.BusOff` or
        :class:`hal.errors.BusSendError` (:func:`hal.bus.send_failure`)."""
        frame_id, data = frame
        if len(data) > 8:
            raise ValueError(f"0x{frame_id:03X}: {len(data)} data bytes, a CAN frame holds 8")
        raw = _FRAME.pack(frame_id, len(data), data)
        try:
            self._sock.send(raw, _DONTWAIT)
            return
        except BlockingIOError:
            pass  # the socket's send queue is full: wait for room below
        except OSError as exc:
            raise self._failure(exc, frame_id) from exc
        self._send_when_writable(raw, frame_id)

    def _send_when_writable(self, raw: bytes, frame_id: int) -> None:
        deadline = time.monotonic() + self._send_timeout_s
        while (left := deadline - time.monotonic()) > 0.0:
            try:
                _, writable, _ = select.select([], [self._sock], [], left)
                if writable:
                    self._sock.send(raw, _DONTWAIT)
                    return
            except BlockingIOError:
                continue  # another writer took the room first
            except OSError as exc:
                raise self._failure(exc, frame_id) from exc
        raise self._failure(OSError(errno.ENOBUFS, "Transmit buffer full"), frame_id)

    def _failure(self, exc: OSError, frame_id: int) -> Exception:
        """python-can's error for ``exc`` (same text), mapped as :func:`hal.bus.send` maps it."""
        wrapped = can.CanOperationError(f"Failed to transmit: {exc.strerror}", exc.errno)
        return send_failure(wrapped, frame_id, self._where)

    def close(self) -> None:
        """Nothing of its own: the socket belongs to the bus (shut it down there)."""


def socketcan_port(bus: can.BusABC, *, send_timeout_s: float) -> SocketcanPort | None:
    """A :class:`SocketcanPort` on ``bus``'s raw socket if ``bus`` is a classic-CAN python-can
    ``socketcan`` bus with no filters or kernel-applied ones; otherwise None (module doc)."""
    try:
        from can.interfaces.socketcan import SocketcanBus
    except ImportError:  # pragma: no cover - python-can always ships it; a platform may not
        return None
    if not isinstance(bus, SocketcanBus):
        return None
    if getattr(bus, "protocol", can.CanProtocol.CAN_20) is not can.CanProtocol.CAN_20:
        return None  # CAN FD frames are 72 bytes: python-can's own path reads them
    if bus.filters and not getattr(bus, "_is_filtered", False):
        return None  # the kernel refused the filters: python-can filters in software
    sock = getattr(bus, "socket", None)
    if not isinstance(sock, socket.socket):
        return None
    where = str(getattr(bus, "channel_info", "socketcan"))
    return SocketcanPort(sock, bus, where=where, send_timeout_s=send_timeout_s)
