"""A python-can bus for deterministic single-thread lockstep simulation (interface ``lockstep``).

Semantics are those of python-can's ``virtual`` interface — every bus object on the same channel
in this process receives every frame another one sends, in order — with two differences that
make it ~10x cheaper per frame: frames are delivered by reference (receivers must not mutate a
received ``can.Message``; nothing in this project does) and a receive never blocks (lockstep runs
in one thread, so a frame that is not there now cannot arrive while waiting).  Use ``virtual``
for anything with threads; ``ssmp sim`` uses ``lockstep`` for its in-process lockstep run.

Registered as a python-can interface through the ``can.interface`` entry point, so
``can.Bus(interface="lockstep", channel="x")`` works.
"""

from __future__ import annotations

from collections import deque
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

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("lockstep bus is shut down")
        msg.channel = self.channel_id
        for peer in self._peers:
            if peer is not self or self.receive_own_messages:
                peer._queue.append(msg)

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            if self in self._peers:
                self._peers.remove(self)
            if not self._peers:
                _CHANNELS.pop(self.channel_id, None)
        super().shutdown()
