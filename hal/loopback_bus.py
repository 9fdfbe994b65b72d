"""A CAN bus between processes of one machine over unicast UDP on the loopback interface: the
python-can interface ``udp_loopback``, for hosts without SocketCAN (no PF_CAN, no vcan).

A *channel* is a directory (``channel="/tmp/ssmp-can0"``, created with mode 0700 if missing).
Every bus opened on it binds a UDP socket on 127.0.0.1 (a free port) and announces itself with
an empty file ``PID-PORT.can`` there; a frame one bus sends goes to every other bus of the
channel, never back to its sender: what SocketCAN does for the sockets of one interface with
``receive_own_messages`` off. A sender lists the directory again every
:data:`RELIST_PERIOD_S` (and on every send while it knows no other node), so a bus that joins
receives the frames sent from at most that long after it joined — where a SocketCAN socket
receives from the moment it is bound; the file of a node whose process is gone (a crash) is
removed at a listing. On the wire each frame is SocketCAN's 16-byte
``struct can_frame`` (``can_id`` with the EFF/RTR/ERR flags, ``len``, 8 data bytes); receive
times are the kernel's (``SO_TIMESTAMPNS``), as on SocketCAN. Receive filters are matched in
the interface before a :class:`can.Message` is built: a frame no filter passes costs one
``recv`` and is not returned (python-can's ``recv`` then goes on with the time left, as after a
frame it filtered itself).

Why it exists: python-can's ``udp_multicast``, the only two-process transport python-can
offers on such a host, sends msgpack datagrams and loops each one back to its sender, so every
process reads every frame of the bus, its own included, at ~13 µs a frame (``ssmp bench loop``
measures that floor); here a frame costs a few µs to send and to receive, closer to SocketCAN
on a vehicle computer, so the benchmarks judge the firmware rather than the transport. UDP, not
Unix datagram sockets: Linux queues at most ``net.unix.max_dgram_qlen`` (often 10) datagrams
per Unix socket, fewer than one SYNC's answers in a burst; a UDP socket's queue is bounded in
bytes (:data:`RECEIVE_BUFFER_BYTES`).

What it is not: no arbitration, no bit timing, no bus load, no error frames or bus-off; a
frame that finds its receiver's queue full is lost (as on a SocketCAN socket whose receive
queue overflowed). Any local process could send datagrams to the port; only 16-byte ones are
read as frames. A node that left is sent to until the next listing (≤ :data:`RELIST_PERIOD_S`).
Classic CAN only (8 data bytes); CAN FD frames are refused.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import struct
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can

CAN_EFF_FLAG = 0x80000000  # extended (29-bit) identifier, linux/can.h
CAN_RTR_FLAG = 0x40000000  # remote transmission request
CAN_ERR_FLAG = 0x20000000  # error frame
CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x000007FF
FRAME = struct.Struct("=IB3x8s")  # struct can_frame: can_id, len, pad, res0, len8_dlc, data[8]
HOST = "127.0.0.1"
NODE_SUFFIX = ".can"
RECEIVE_BUFFER_BYTES = 1 << 20  # ~1000 queued frames per receiver (a datagram costs ~1 kB)
RELIST_PERIOD_S = 0.01  # s; a sender lists the channel directory again this often
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_TIMESTAMP_SPACE = socket.CMSG_SPACE(16)  # struct timespec
_TIMESPEC = struct.Struct("=qq")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


class LoopbackBus(can.BusABC):
    """One node on the ``udp_loopback`` CAN channel ``channel`` (a directory path).

    Keyword arguments python-can passes on for a common config (``bitrate``) are accepted and
    ignored; ``fd=True`` and ``receive_own_messages=True`` are refused, since this transport
    carries neither.
    """

    def __init__(
        self,
        channel: Any,
        can_filters: Sequence[dict[str, Any]] | None = None,
        *,
        fd: bool = False,
        receive_own_messages: bool = False,
        **kwargs: Any,
    ) -> None:
        if fd:
            raise can.CanInterfaceNotImplementedError("udp_loopback carries classic CAN only")
        if receive_own_messages:
            raise can.CanInterfaceNotImplementedError(
                "udp_loopback never delivers a bus's own frames back (receive_own_messages)"
            )
        if not isinstance(channel, str | os.PathLike) or not os.fspath(channel):
            raise can.CanInitializationError(
                f"udp_loopback: the channel must be a directory path, got {channel!r}"
            )
        self._directory = os.fspath(channel)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            os.makedirs(self._directory, mode=0o700, exist_ok=True)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
            sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            sock.bind((HOST, 0))
            self.port: int = sock.getsockname()[1]
            self.node_file = Path(self._directory, f"{os.getpid()}-{self.port}{NODE_SUFFIX}")
            self.node_file.touch(exist_ok=False)
        except OSError as exc:
            sock.close()
            raise can.CanInitializationError(f"udp_loopback {channel}: {exc}") from None
        sock.setblocking(False)
        self._socket = sock
        self._peers: tuple[tuple[str, int], ...] = ()
        self._next_listing = 0.0  # time.monotonic() of the next directory listing
        self._exact_ids: frozenset[tuple[int, bool]] | None = None
        self._masked: tuple[tuple[int, int, bool | None], ...] = ()
        self.frames_lost = 0
        """Frames this node could not hand to the kernel (its own send buffer full)."""
        self.channel_info = f"udp_loopback {self._directory}"
        super().__init__(channel=self._directory, can_filters=can_filters, **kwargs)

    # -- python-can interface -----------------------------------------------------------------
    def fileno(self) -> int:
        """The receiving socket's descriptor (for ``select``: readable when a frame is queued)."""
        return self._socket.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Hand ``msg`` to every other bus of the channel; never blocks (``timeout`` is accepted
        for the interface's signature)."""
        if msg.is_fd or len(msg.data) > 8:
            raise can.CanOperationError("udp_loopback carries classic CAN frames (≤ 8 bytes) only")
        can_id = msg.arbitration_id & (CAN_EFF_MASK if msg.is_extended_id else CAN_SFF_MASK)
        if msg.is_extended_id:
            can_id |= CAN_EFF_FLAG
        if msg.is_remote_frame:
            can_id |= CAN_RTR_FLAG
        if msg.is_error_frame:
            can_id |= CAN_ERR_FLAG
        datagram = FRAME.pack(can_id, msg.dlc, bytes(msg.data))
        sendto = self._socket.sendto
        for peer in self._current_peers():
            try:
                sendto(datagram, peer)
            except BlockingIOError:
                self.frames_lost += 1
            except OSError as exc:
                raise can.CanOperationError(f"udp_loopback send to {peer[1]}: {exc}") from None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        sock = self._socket
        try:
            data, ancillary, _, _ = sock.recvmsg(FRAME.size + 1, _TIMESTAMP_SPACE)
        except BlockingIOError:
            if timeout is not None and timeout <= 0.0:
                return None, True
            if not select.select((sock,), (), (), timeout)[0]:
                return None, True
            try:
                data, ancillary, _, _ = sock.recvmsg(FRAME.size + 1, _TIMESTAMP_SPACE)
            except BlockingIOError:
                return None, True
            except OSError as exc:
                raise can.CanOperationError(f"udp_loopback receive: {exc}") from None
        except OSError as exc:
            raise can.CanOperationError(f"udp_loopback receive: {exc}") from None
        if len(data) != FRAME.size:
            return None, True  # not a datagram of this transport
        can_id, dlc, payload = FRAME.unpack(data)
        extended = bool(can_id & CAN_EFF_FLAG)
        arbitration_id = can_id & (CAN_EFF_MASK if extended else CAN_SFF_MASK)
        if not self._passes(arbitration_id, extended):
            return None, True
        stamp = 0.0
        for level, kind, value in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                seconds, nanoseconds = _TIMESPEC.unpack_from(value)
                stamp = seconds + nanoseconds * 1e-9
        length = dlc if dlc < 8 else 8
        message = can.Message(
            timestamp=stamp,
            arbitration_id=arbitration_id,
            is_extended_id=extended,
            is_remote_frame=bool(can_id & CAN_RTR_FLAG),
            is_error_frame=bool(can_id & CAN_ERR_FLAG),
            dlc=length,
            data=payload[:length],
            channel=self.channel_info,
            check=False,
        )
        return message, True

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        """Compile python-can's filter list: full-mask filters into one id set, the rest kept
        as (id, mask, extended-or-None) and tried in turn."""
        if not filters:
            self._exact_ids, self._masked = None, ()
            return
        exact: set[tuple[int, bool]] = set()
        masked: list[tuple[int, int, bool | None]] = []
        for spec in filters:
            can_id, mask = int(spec["can_id"]), int(spec["can_mask"])
            extended = spec.get("extended")
            if extended is not None and mask == (CAN_EFF_MASK if extended else CAN_SFF_MASK):
                exact.add((can_id & mask, bool(extended)))
            else:
                masked.append((can_id & mask, mask, extended))
        self._exact_ids, self._masked = frozenset(exact), tuple(masked)

    def shutdown(self) -> None:
        """Close the socket and remove this node's file from the channel directory."""
        if self._is_shutdown:
            return
        super().shutdown()
        self._socket.close()
        with contextlib.suppress(FileNotFoundError):
            self.node_file.unlink()

    # -- helpers ------------------------------------------------------------------------------
    def _passes(self, arbitration_id: int, extended: bool) -> bool:
        exact = self._exact_ids
        if exact is None:
            return True  # no filters: every frame
        if (arbitration_id, extended) in exact:
            return True
        for can_id, mask, wanted in self._masked:
            if (wanted is None or wanted == extended) and arbitration_id & mask == can_id:
                return True
        return False

    def _current_peers(self) -> tuple[tuple[str, int], ...]:
        """The other nodes of the channel, as listed at most :data:`RELIST_PERIOD_S` ago (on
        every call while there is none: the first peer is found at once). A listing costs a
        directory scan; between listings a send costs a clock read, not a system call."""
        now = time.monotonic()
        if now < self._next_listing and self._peers:
            return self._peers
        peers: list[tuple[str, int]] = []
        try:
            entries = list(os.scandir(self._directory))
        except OSError as exc:
            raise can.CanOperationError(f"udp_loopback {self._directory}: {exc}") from None
        for entry in entries:
            if not entry.name.endswith(NODE_SUFFIX):
                continue
            pid_text, _, port_text = entry.name.removesuffix(NODE_SUFFIX).partition("-")
            if not (pid_text.isdigit() and port_text.isdigit()) or int(port_text) == self.port:
                continue
            if not _alive(int(pid_text)):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)  # a node that crashed: not on the bus
                continue
            peers.append((HOST, int(port_text)))
        self._peers = tuple(sorted(peers))
        self._next_listing = now + RELIST_PERIOD_S
        return self._peers
