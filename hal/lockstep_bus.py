"""A python-can bus for deterministic single-thread lockstep simulation (interface ``lockstep``).

Semantics are those of python-can's ``virtual`` interface — every bus object on the same channel
in this process receives every frame another one sends, in order — with two differences that
make it ~10x cheaper per frame: frames are delivered by reference (receivers must not mutate a
received ``can.Message``; nothing in this project does) and a receive never blocks (lockstep runs
in one thread, so a frame that is not there now cannot arrive while waiting).  Receive filters
are checked once per receiver when a frame is sent (an id set for the DBC's exact-id filters), so
a frame a receiver's filters drop is never queued or handed to its handler, and ``recv`` is one
``popleft``.  A bus may instead
hand every frame it receives to a handler as it is sent (:meth:`LockstepBus.answer_with`): the
simulator node answers a SYNC inside the firmware's ``send``, so the answers are waiting when
the firmware reads, and nobody has to call the node between the two.  Use ``virtual``
for anything with threads; ``ssmp sim`` uses ``lockstep`` for its in-process lockstep run.

Registered as a python-can interface through the ``can.interface`` entry point, so
``can.Bus(interface="lockstep", channel="x")`` works.

:class:`FrameChannel` is the same lockstep channel for the in-process fast path, on compact
``(frame_id, bytes)`` frames (:mod:`hal.packed`) with per-endpoint id sets instead of python-can
filters; ``can.Message`` belongs only at a real bus.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Collection
from typing import Any

import can
from can.bus import BusABC, CanProtocol

from hal.errors import BusSendError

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
        self._exact_ids: frozenset[int] | None = None  # the filters as an id set (None: all)
        self._open = True
        self._peers = _CHANNELS.setdefault(self.channel_id, [])
        self._peers.append(self)
        super().__init__(channel=channel, **kwargs)
        self._can_protocol = CanProtocol.CAN_20

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("lockstep bus is shut down")
        if self._queue:
            return self._queue.popleft(), True  # filtered when it was sent
        return None, False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The oldest queued frame that passes this bus's filters, or None (never blocks).

        The filters were applied when the frame was sent (:meth:`send`), so this is one
        ``popleft``, without python-can's per-frame filter loop and timeout arithmetic; a frame
        the filters drop is never queued, so None means the queue is really empty."""
        del timeout  # lockstep: a frame that is not here cannot arrive while waiting
        if not self._open:
            raise can.CanOperationError("lockstep bus is shut down")
        queue = self._queue
        return queue.popleft() if queue else None

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        """python-can's hook for hardware filters: here they are checked once per receiver in
        :meth:`send`; exact 11-bit standard-id filters (what :func:`hal.bus.open_bus` applies)
        become an id set, anything else is matched by python-can's own rule."""
        self._exact_ids = None
        if not filters:
            return
        ids = []
        for flt in filters:
            exact = flt["can_mask"] == 0x7FF and flt["can_id"] <= 0x7FF
            if not exact or flt.get("extended", False):
                return  # a general filter: send() falls back to _matches_filters
            ids.append(flt["can_id"])
        self._exact_ids = frozenset(ids)

    def _accepts(self, msg: can.Message) -> bool:
        """This bus's receive filters pass ``msg`` (python-can's matching rule)."""
        if self._filters is None:
            return True
        ids = self._exact_ids
        if ids is not None:
            return not msg.is_extended_id and msg.arbitration_id in ids
        return self._matches_filters(msg)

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
            if (peer is not self or self.receive_own_messages) and peer._accepts(msg):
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


# ------------------------------------------------------------------ compact in-process frames
Frame = tuple[int, bytes]  # (11-bit frame id, payload): hal.packed.Frame


class EndpointShut(can.CanOperationError, BusSendError):
    """A send on a shut :class:`FrameEndpoint`: python-can's operation error and the
    :class:`hal.errors.BusSendError` a frame port raises, so the port hands sends straight to
    the endpoint."""


class FrameChannel:
    """An in-process lockstep channel on compact frames ``(frame_id, data)``, without python-can.

    The semantics of :class:`LockstepBus`: every endpoint receives, in send order and by
    reference, every frame another endpoint sends (its own too with ``receive_own``), and a
    receive never blocks. The difference is where filtering happens: each endpoint has an id set
    (``receive_ids``; None: every id) that the sender checks once per receiver, so a receive is a
    ``deque.popleft`` and a filtered-out frame is never queued, instead of python-can's
    per-frame loop over filter dicts in ``BusABC.recv`` (whose ``recv(0)`` also returns None at a
    dropped frame with more behind it). Frames are tuples of an int and
    ``bytes``: immutable, so sharing them is safe. Single-threaded, like lockstep.
    """

    def __init__(self, name: str = "lockstep") -> None:
        self.name = name
        self._endpoints: list[FrameEndpoint] = []

    @property
    def endpoints(self) -> tuple[FrameEndpoint, ...]:
        """The connected endpoints, in connection order."""
        return tuple(self._endpoints)

    def connect(
        self, receive_ids: Collection[int] | None = None, *, receive_own: bool = False
    ) -> FrameEndpoint:
        """A new endpoint on this channel (see :class:`FrameEndpoint`)."""
        endpoint = FrameEndpoint(self, receive_ids, receive_own)
        self._endpoints.append(endpoint)
        self._reroute()
        return endpoint

    def _reroute(self) -> None:
        """Forget every endpoint's routes (an endpoint joined or left, or changed what it
        receives or how): each sender rebuilds a route when it next sends that id."""
        for endpoint in self._endpoints:
            endpoint._routes.clear()

    def _route(self, sender: FrameEndpoint, frame_id: int) -> Callable[[Frame], None]:
        """Where a frame ``frame_id`` from ``sender`` goes: the queues of the endpoints that
        receive it, then the handlers of the answering ones, in connection order. One queue
        alone is its ``append`` itself, so such a send is one C call."""
        queues: list[Callable[[Frame], None]] = []
        handlers: list[Callable[[Frame], None]] = []
        for peer in self._endpoints:
            ids = peer._ids
            if (ids is None or frame_id in ids) and (peer is not sender or peer._receive_own):
                if peer._handler is None:
                    queues.append(peer._queue.append)
                else:
                    handlers.append(peer._handler)
        targets = (*queues, *handlers)
        if len(targets) == 1:
            return targets[0]

        def deliver(frame: Frame) -> None:
            for target in targets:
                target(frame)

        return deliver


class FrameEndpoint:
    """One node's connection to a :class:`FrameChannel`."""

    def __init__(
        self, channel: FrameChannel, receive_ids: Collection[int] | None, receive_own: bool
    ) -> None:
        self.channel = channel
        self._receive_own = receive_own
        self._ids: frozenset[int] | None = None
        self._queue: deque[Frame] = deque()  # never replaced: routes hold its ``append``
        self._handler: Callable[[Frame], None] | None = None
        self._routes: dict[int, Callable[[Frame], None]] = {}  # frame id -> its delivery
        self._open = True
        self.set_receive_ids(receive_ids)

    @property
    def receive_own(self) -> bool:
        """True if this endpoint receives the frames it sends itself."""
        return self._receive_own

    @receive_own.setter
    def receive_own(self, receive_own: bool) -> None:
        self._receive_own = receive_own
        self.channel._reroute()

    def answer_with(self, handler: Callable[[Frame], None] | None) -> None:
        """Hand each frame this endpoint receives to ``handler`` within the sender's ``send``
        (after every queuing endpoint has it) instead of queuing it; None: queue again. The
        simulator node answers a Sync this way, so the answers wait when the firmware reads."""
        self._handler = handler
        self.channel._reroute()

    @property
    def receive_ids(self) -> frozenset[int] | None:
        """The ids this endpoint receives (None: all)."""
        return self._ids

    def set_receive_ids(self, receive_ids: Collection[int] | None) -> None:
        """Receive only frames with these ids from now on (None: all; queued frames stay)."""
        if receive_ids is None:
            self._ids = None
            self.channel._reroute()
            return
        ids = frozenset(receive_ids)
        for frame_id in sorted(ids, key=repr):
            if isinstance(frame_id, bool) or not isinstance(frame_id, int):
                raise ValueError(f"receive_ids: {frame_id!r} is not an 11-bit CAN id")
            if not 0 <= frame_id <= 0x7FF:
                raise ValueError(f"receive_ids: 0x{frame_id:X} is not an 11-bit CAN id")
        self._ids = ids
        self.channel._reroute()

    def _check_open(self) -> None:
        if not self._open:
            raise can.CanOperationError(
                f"lockstep channel {self.channel.name}: endpoint is shut down"
            )

    def send(self, frame: Frame) -> None:
        """Queue ``frame`` at every endpoint that receives its id, then hand it to the answering
        ones (:class:`EndpointShut` if this endpoint is shut). The route of each id is built
        once (:meth:`FrameChannel._route`), so a send is a dict lookup and the delivery."""
        try:
            deliver = self._routes[frame[0]]
        except KeyError:
            if not self._open:
                raise EndpointShut(
                    f"send 0x{frame[0]:03X} on lockstep channel {self.channel.name}: "
                    "endpoint is shut down"
                ) from None
            deliver = self._routes[frame[0]] = self.channel._route(self, frame[0])
        deliver(frame)

    def recv(self) -> Frame | None:
        """The oldest queued frame, or None if there is none (never blocks)."""
        self._check_open()
        queue = self._queue
        return queue.popleft() if queue else None

    def take(self, limit: int) -> list[Frame]:
        """Up to ``limit`` (>= 1) queued frames, oldest first, taken off the queue at once (never
        blocks; empty if none): a reader's drain in one call instead of one :meth:`recv` each."""
        if not self._open:
            self._check_open()
        queue = self._queue
        if len(queue) <= limit:
            frames = list(queue)
            queue.clear()
            return frames
        popleft = queue.popleft
        return [popleft() for _ in range(limit)]

    def unread(self, frames: list[Frame]) -> None:
        """Put frames that :meth:`take` returned but the reader did not handle back at the front
        of the queue, in their order (the next :meth:`recv` or :meth:`take` returns them first)."""
        self._queue.extendleft(reversed(frames))

    def drain(self) -> list[Frame]:
        """Every queued frame, oldest first, emptying the queue."""
        self._check_open()
        frames = list(self._queue)
        self._queue.clear()
        return frames

    @property
    def pending(self) -> int:
        """Frames queued for this endpoint."""
        return len(self._queue)

    def shutdown(self) -> None:
        """Leave the channel and drop the queue (idempotent)."""
        if self._open:
            self._open = False
            self._queue.clear()
            self.channel._endpoints.remove(self)
            self.channel._reroute()
            self._routes.clear()

    def __enter__(self) -> FrameEndpoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()
