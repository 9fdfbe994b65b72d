"""A python-can bus for deterministic single-thread lockstep simulation (interface ``lockstep``).

Semantics are those of python-can's ``virtual`` interface — every bus object on the same channel
in this process receives every frame another one sends, in order — with two differences that
make it ~10x cheaper per frame: frames are delivered by reference (receivers must not mutate a
received ``can.Message``; nothing in this project does) and a receive never blocks (lockstep runs
in one thread, so a frame that is not there now cannot arrive while waiting).  A bus may instead
hand every frame it receives to a handler as it is sent (:meth:`LockstepBus.answer_with`): the
simulator node answers a SYNC inside the firmware's ``send``, so the answers are waiting when
the firmware reads, and nobody has to call the node between the two.  Use ``virtual``
for anything with threads; ``ssmp sim`` uses ``lockstep`` for its in-process lockstep run.

Registered as a python-can interface through the ``can.interface`` entry point, so
``can.Bus(interface="lockstep", channel="x")`` works.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import can
from can.bus import BusABC, CanProtocol

_CHANNELS: dict[str, list[LockstepBus]] = {}


class LockstepBus(BusABC):
    """One node's connection to an in-process lockstep channel."""

    def __init__(
        self,
        channel: Any = "lockstep",
        receive_own_messages: bool = False,
        **kwargs: Any,
    ) -> None:
        self.channel_id = str(channel)
        self.channel_info = f"lockstep channel {self.channel_id}"
        self.receive_own_messages = receive_own_messages
        self._queue: deque[can.Message] = deque()
        self._handler: Callable[[can.Message], None] | None = None
        self._open = True
        self._peers = _CHANNELS.setdefault(self.channel_id, [])
        self._peers.append(self)
        super().__init__(channel=channel, **kwargs)
        self._can_protocol = CanProtocol.CAN_20

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("lockstep bus is shut down")
        if self._queue:
            return self._queue.popleft(), False
        return None, False

    def answer_with(self, handler: Callable[[can.Message], None] | None) -> None:
        """Hand each frame this bus receives to ``handler`` within the sender's ``send``
        (after every queuing peer has it) instead of queuing it; None: queue again."""
        self._handler = handler

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("lockstep bus is shut down")
        msg.channel = self.channel_id
        handlers = []
        for peer in self._peers:
            if peer is not self or self.receive_own_messages:
                if peer._handler is None:
                    peer._queue.append(msg)
                else:
                    handlers.append(peer._handler)
        for handler in handlers:
            handler(msg)

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            if self in self._peers:
                self._peers.remove(self)
            if not self._peers:
                _CHANNELS.pop(self.channel_id, None)
        super().shutdown()
