"""Feeding a ``canopen.Network`` from the runtime's own thread: in lockstep, and on a real bus
once the drives are started.

canopen normally reads the bus on a ``can.Notifier`` thread. A lockstep bus
(:mod:`hal.lockstep_bus`) never blocks and has no second thread to answer on: a frame that is
not queued now cannot arrive while anyone waits, and a notifier would make the run depend on
thread scheduling. :class:`SynchronousFeed` replaces the notifier there. It is both

* the network's ``bus`` (``network.bus = feed``, without ``network.connect()``): every frame the
  network sends goes on the lockstep bus, whose peers (the simulator node and its emulated
  drives) answer inside that send; the feed then reads the answers at once and hands each
  CANopen frame to ``network.notify`` — so an SDO request's answer is in the SDO client's queue
  before it starts waiting, and start-up needs no thread;
* the runtime's frame source (``recv``, :class:`hal.drivers.factory.FrameSource`): a read drains
  the bus the same way and returns the frames that are not the network's, in arrival order.

On a real bus canopen's notifier thread reads the bus during the SDO start-up (an SDO round
trip blocks its caller until the answer is read on another thread); then
:func:`take_over_feed` stops it and a :class:`RuntimeThreadFeed` feeds the network from the
runtime's own thread in the same way, through the runtime's frame port.

Which frames are the network's is ``consumed_ids`` (the CANopen ids the host receives: TPDOs,
SDO answers, heartbeats, EMCY). Frames keep their bus stamps; the lockstep feed reads no clock,
the runtime feed a monotonic one once per wait that the network's frames interrupt.
"""

from __future__ import annotations

import contextlib
import time
from collections import deque
from collections.abc import Callable, Collection, Iterable
from typing import Any

import can

from hal.bus import recv_queued
from hal.frame_port import FramePort, frame_of
from hal.frame_reads import OneFrameAtATime
from hal.packed import Frame

NOTIFIER_CYCLE_S = 0.05
"""s; the longest read of canopen's notifier thread during start-up (canopen's default 1 s), so
that :func:`take_over_feed` stops it within this time."""
NOTIFIER_STOP_TIMEOUT_S = 1.0  # s; the longest wait for that thread to end


class NetworkHandOver:
    """Hands CANopen frames to ``network.notify`` for both feeds and counts them: ``notified``
    frames handed over, of those ``refused`` the ones canopen's handlers raised on (a malformed
    frame: a heartbeat without its state byte, a short EMCY) with ``last_refusal`` the latest
    (id and error, one line). A refused frame never reaches the control loop as an exception:
    the drive's data goes stale and its adapter faults on that."""

    notified: int
    refused: int
    last_refusal: str | None
    _notify: Callable[[int, bytes, float], None]

    def _start_hand_over(self, network: Any) -> None:
        self._notify = network.notify
        self.notified = self.refused = 0
        self.last_refusal = None

    def _hand_over(self, frame_id: int, data: bytes, timestamp: float) -> None:
        self.notified += 1
        try:
            self._notify(frame_id, data, timestamp)
        except Exception as exc:  # malformed: must not end the loop (class doc)
            self.refused += 1
            self.last_refusal = f"0x{frame_id:03X}: {exc}"


class SynchronousFeed(NetworkHandOver):
    """The network's bus and the runtime's frame source on one lockstep ``bus`` (module doc).

    ``bus`` stays the caller's: :meth:`shutdown` (called by ``network.disconnect()``) releases
    nothing.
    """

    def __init__(self, bus: can.BusABC, consumed_ids: Collection[int]) -> None:
        self._bus = bus
        self._consumed = frozenset(consumed_ids)
        self._network: Any = None
        self._pending: deque[can.Message] = deque()
        self.channel_info = f"synchronous canopen feed on {bus.channel_info}"
        self.notified = self.refused = 0
        self.last_refusal = None

    def attach(self, network: Any) -> None:
        """Become ``network``'s bus (instead of ``network.connect()``: no notifier thread)."""
        self._network = network
        self._start_hand_over(network)
        network.bus = self

    # --- the network's bus --------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Put ``msg`` on the bus, then hand the answers it caused to the network."""
        self._bus.send(msg, timeout)
        self.pump()

    def send_periodic(self, msg: can.Message, period: float, *args: Any, **kwargs: Any) -> Any:
        """Refused: a timer thread has no place in lockstep (the host produces no cyclic
        CANopen frame; the runtime sends SYNC on its own clock)."""
        raise can.CanOperationError(
            "synchronous canopen feed: periodic sends need a timer thread (not in lockstep)"
        )

    def shutdown(self) -> None:
        """Nothing to release: the bus belongs to the caller."""

    # --- the runtime's frame source -----------------------------------------------------------
    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The oldest frame that is not the network's, or None (never waits: lockstep)."""
        self.pump()
        pending = self._pending
        return pending.popleft() if pending else None

    def pump(self) -> int:
        """Read every queued frame: the network's to ``network.notify``, the rest kept for
        :meth:`recv`. Returns how many frames were read."""
        count = 0
        network = self._network
        while (msg := recv_queued(self._bus, 0.0)) is not None:
            count += 1
            if (
                network is not None
                and not msg.is_extended_id
                and not (msg.is_error_frame or msg.is_remote_frame)
                and msg.arbitration_id in self._consumed
            ):
                self._hand_over(msg.arbitration_id, msg.data, msg.timestamp)
            else:
                self._pending.append(msg)
        return count


class RuntimeThreadFeed(OneFrameAtATime, NetworkHandOver):
    """The runtime's frame port on a real bus once the drives are started: it reads ``port`` on
    the runtime's own thread, hands each of the network's frames (``consumed_ids``) to
    ``network.notify`` on the way and returns the rest (module doc of :func:`take_over_feed`).

    ``backlog``: frames (with their stamps, wall-clock s) read before the take-over, returned
    first. ``clock``: a monotonic clock (s), read only when the network's frames interrupt a
    wait: the wait then ends ``timeout`` s after the first of them arrived, so at most
    2 × ``timeout`` after it began (reading the clock before every wait would cost each read a
    system call, tens of µs in the vcan guest; the runtime's receive budget bounds the tick).
    """

    def __init__(
        self,
        port: FramePort,
        network: Any,
        consumed_ids: Collection[int],
        backlog: Iterable[tuple[Frame, float]] = (),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.bus: can.BusABC | None = port.bus
        self.timestamp = 0.0
        self._port = port
        self._start_hand_over(network)
        self._consumed = frozenset(consumed_ids)
        self._unread = list(reversed(list(backlog)))  # the next frame last
        self._clock = clock

    def recv(self, timeout: float) -> Frame | None:
        """The next frame that is not the network's, waiting at most ``timeout`` s."""
        if self._unread:
            return self._pop_unread()
        port, consumed = self._port, self._consumed
        deadline = None
        wait = timeout
        while True:
            frame = port.recv(wait)
            if frame is None:
                return None
            if frame[0] not in consumed:  # flagged ids (extended, remote, error) never are
                self.timestamp = port.timestamp
                return frame
            self._hand_over(frame[0], frame[1], port.timestamp)
            if wait > 0.0:  # the rest of the wait, from when it began
                if deadline is None:
                    deadline = self._clock() + wait  # (the first frame came just now)
                wait = max(0.0, deadline - self._clock())

    def send(self, frame: Frame) -> None:
        self._port.send(frame)


def take_over_feed(
    network: Any, reader: can.BufferedReader, port: FramePort, consumed_ids: Collection[int]
) -> RuntimeThreadFeed:
    """Stop canopen's notifier thread on ``network`` (started by ``network.connect()`` for the
    SDO start-up, whose blocking round trips need a reader on another thread) and feed the
    network from the runtime's thread from now on, through a :class:`RuntimeThreadFeed` on
    ``port``. Frames the notifier had buffered in ``reader`` for the runtime come first.

    Why: after start-up the adapters never wait on the bus (no SDO), and a notifier costs every
    frame a thread hand-over (a queue put, a wake-up, the GIL) and python-can's ``recv``
    (a clock read and a ``select`` besides the read): on a VM or in a user-mode Linux guest,
    milliseconds per tick.
    """
    notifier = network.notifier
    if notifier is not None:
        notifier.stop(NOTIFIER_STOP_TIMEOUT_S)
        network.notifier = None
    with contextlib.suppress(ValueError):
        network.listeners.remove(reader)
    consumed = frozenset(consumed_ids)
    backlog: list[tuple[Frame, float]] = []
    while (msg := reader.get_message(0.0)) is not None:
        frame = frame_of(msg)
        if frame[0] not in consumed:  # the network had the others already
            backlog.append((frame, msg.timestamp))
    return RuntimeThreadFeed(port, network, consumed, backlog)
