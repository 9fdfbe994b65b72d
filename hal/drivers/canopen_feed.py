"""Feeding a ``canopen.Network`` from the runtime's own thread: single-threaded lockstep.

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

Which frames are the network's is ``consumed_ids`` (the CANopen ids the host receives: TPDOs,
SDO answers, heartbeats, EMCY). Frames keep their bus stamps; nothing here reads a clock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Collection
from typing import Any

import can

from hal.bus import recv_queued


class SynchronousFeed:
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
        self.notified = 0  # frames handed to the network (diagnostics, tests)

    def attach(self, network: Any) -> None:
        """Become ``network``'s bus (instead of ``network.connect()``: no notifier thread)."""
        self._network = network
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
                self.notified += 1
                network.notify(msg.arbitration_id, msg.data, msg.timestamp)
            else:
                self._pending.append(msg)
        return count
