"""``take`` and ``unread`` for the frame ports that read a real bus one frame at a time.

:class:`OneFrameAtATime` is shared by :class:`hal.frame_port.MessagePort`,
:class:`hal.socketcan_port.SocketcanPort` and :class:`hal.drivers.canopen_feed.RuntimeThreadFeed`:
each frame comes with its own receive stamp, so :meth:`~OneFrameAtATime.take` hands out one
frame per call and :attr:`timestamp` is always that frame's own stamp.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from hal.packed import Frame

__all__ = ["OneFrameAtATime"]


class OneFrameAtATime(ABC):
    """Mixin: ``take``/``unread`` over the class's ``recv(timeout)``; frames put back wait in
    ``_unread`` (the next one last), each with the stamp it had."""

    timestamp: float
    _unread: list[tuple[Frame, float]]

    @abstractmethod
    def recv(self, timeout: float) -> Frame | None:
        """The next frame, waiting at most ``timeout`` s (each port reads its own way)."""

    def _pop_unread(self) -> Frame | None:
        """The next frame put back (its stamp in :attr:`timestamp`), or None."""
        if not self._unread:
            return None
        frame, self.timestamp = self._unread.pop()
        return frame

    def take(self, limit: int, timeout: float) -> list[Frame]:
        """The next frame as a list of one (empty: none within ``timeout`` s), so that
        :attr:`timestamp` is always that frame's own stamp."""
        del limit
        frame = self.recv(timeout)
        return [] if frame is None else [frame]

    def unread(self, frames: list[Frame]) -> None:
        """Put ``frames`` back (stamped as the latest), for the next ``recv`` or ``take`` to
        return first, in their order."""
        stamp = self.timestamp
        self._unread.extend((frame, stamp) for frame in reversed(frames))
