"""The mission socket: a Unix-domain stream socket speaking JSON lines, on its own thread.

:class:`MissionServer` binds ``path`` (file mode ``mode``, default 0660, group ``group`` when
given), and serves every connection from one thread with non-blocking sockets and a selector,
so no client can hold another one or the control loop up:

- at most ``max_clients`` connections (one more gets an error line and is closed);
- a request line longer than ``max_line_bytes`` gets an error and the connection is closed;
- a connection that completes no request for ``idle_timeout_s`` is closed (a stalled or
  trickling client);
- at most ``max_requests_per_s`` requests per connection (token bucket, bursts of as many) and
  at most ``max_pending`` requests in flight per connection: beyond either, the server stops
  reading that connection until it may take the next request, so a flood backs up in that
  client's own socket and costs the server no more than the allowed rate;
- a client that does not read its replies is closed once ``max_output_bytes`` are queued.

Requests go through :func:`~firmware_py.mission.protocol.parse_request`; a bad one gets
``{"ok": false, "error": ...}`` and changes nothing. ``status`` is answered from the snapshot
the loop publishes in the :class:`~firmware_py.mission.protocol.MissionMailbox`; the other verbs
are posted to the mailbox and answered when the loop completes them, or with an error when the
loop does not take them within ``reply_timeout_s`` (then they are never executed).
"""

from __future__ import annotations

import contextlib
import errno
import grp
import json
import logging
import os
import selectors
import socket
import stat
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_py.mission.protocol import (
    MissionMailbox,
    MissionRequest,
    RequestError,
    parse_request,
)

log = logging.getLogger(__name__)

RECV_BYTES = 4096
POLL_S = 0.002  # selector timeout while replies are outstanding
IDLE_POLL_S = 0.05  # selector timeout otherwise (idle timeouts, shutdown)


class MissionSocketError(OSError):
    """The socket cannot be set up (path, permissions, group); one line naming it."""


@dataclass(frozen=True)
class ServerLimits:
    """Per-connection limits of the mission socket (runtime.mission, validated there: all > 0).

    Times in s, sizes in bytes; ``max_output_bytes`` is not configurable."""

    max_clients: int = 8
    max_line_bytes: int = 65536
    idle_timeout_s: float = 30.0
    reply_timeout_s: float = 1.0
    max_requests_per_s: float = 50.0
    max_pending: int = 4
    max_output_bytes: int = 1 << 20


@dataclass
class _Pending:
    """One reply owed to a client, in request order: ready now, or waiting for the loop."""

    reply: dict[str, Any] | None = None
    request: MissionRequest | None = None
    deadline: float = 0.0


@dataclass
class _Connection:
    sock: socket.socket
    last_request: float
    tokens: float
    stamp: float
    inbox: bytearray = field(default_factory=bytearray)
    outbox: bytearray = field(default_factory=bytearray)
    pending: deque[_Pending] = field(default_factory=deque)
    eof: bool = False  # the client shut its sending side
    resume_at: float = 0.0  # rate-limited: take no request before this (monotonic s)
    events: int = selectors.EVENT_READ  # what the selector watches
    registered: bool = True


def _error_reply(error: str, verb: str | None = None) -> dict[str, Any]:
    return {"ok": False, "verb": verb, "error": error}


def _encode(reply: dict[str, Any]) -> bytes:
    try:
        text = json.dumps(reply, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as exc:  # a loop-side extra that JSON cannot carry
        text = json.dumps(_error_reply(f"internal: reply not JSON-serialisable ({exc})"))
    return text.encode() + b"\n"


class MissionServer:
    """Serve ``mailbox`` on the Unix socket ``path`` (use as a context manager or start/close).

    Counters (read from any thread): ``connections``, ``requests``, ``errors``, ``refused``.
    """

    def __init__(
        self,
        path: str | Path,
        mailbox: MissionMailbox,
        limits: ServerLimits | None = None,
        *,
        mode: int = 0o660,
        group: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.mailbox = mailbox
        self.limits = limits if limits is not None else ServerLimits()
        self.mode = mode
        self.group = group
        self.connections = 0
        self.requests = 0
        self.errors = 0
        self.refused = 0
        self._listener: socket.socket | None = None
        self._selector = selectors.DefaultSelector()
        self._clients: dict[int, _Connection] = {}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None

    # --------------------------------------------------------------------------- lifecycle
    def __enter__(self) -> MissionServer:
        self.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def start(self) -> None:
        """Bind the socket (mode, group) and start the serving thread."""
        try:
            self._listener = self._bind()
        except MissionSocketError:
            self._selector.close()
            raise
        self._listener.setblocking(False)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._selector.register(self._listener, selectors.EVENT_READ, None)
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        self._thread = threading.Thread(target=self._serve, name="ssmp-mission", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the thread, close every connection and remove the socket file."""
        self._stop.set()
        if self._wake_w is not None:
            with contextlib.suppress(OSError):
                self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for conn in list(self._clients.values()):
            self._drop(conn)
        if self._listener is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._selector.unregister(self._listener)
            self._listener.close()
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            self._listener = None
        self._selector.close()
        for wake in (self._wake_r, self._wake_w):
            if wake is not None:
                wake.close()

    def _bind(self) -> socket.socket:
        path = self.path
        if not path.parent.is_dir():
            raise MissionSocketError(f"runtime.mission.socket_path: {path.parent} is no directory")
        gid = self._group_id()
        self._remove_stale(path)
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old_umask = os.umask(0o177)  # never world- or group-accessible before the chmod
        try:
            listener.bind(str(path))
        except OSError as exc:
            listener.close()
            raise MissionSocketError(
                f"runtime.mission.socket_path: {path}: {exc.strerror}"
            ) from None
        finally:
            os.umask(old_umask)
        try:
            if gid is not None:
                os.chown(path, -1, gid)
            os.chmod(path, self.mode)
        except OSError as exc:
            listener.close()
            path.unlink()
            raise MissionSocketError(
                f"runtime.mission.socket_group {self.group!r}: {path}: {exc.strerror}"
            ) from None
        listener.listen(self.limits.max_clients)
        return listener

    def _group_id(self) -> int | None:
        if self.group is None:
            return None
        try:
            return grp.getgrnam(self.group).gr_gid
        except KeyError:
            raise MissionSocketError(
                f"runtime.mission.socket_group: no group named {self.group!r}"
            ) from None

    @staticmethod
    def _remove_stale(path: Path) -> None:
        """Remove a socket file left by a dead server; refuse a live one or a non-socket."""
        try:
            info = path.lstat()
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(info.st_mode):
            raise MissionSocketError(
                f"runtime.mission.socket_path: {path} exists and is not a socket"
            )
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(str(path))
        except OSError:
            path.unlink()  # nobody listens: stale
            return
        finally:
            probe.close()
        raise MissionSocketError(
            f"runtime.mission.socket_path: {path} is served by another process"
        )

    # ------------------------------------------------------------------------------ serving
    def _serve(self) -> None:
        while not self._stop.is_set():
            waiting = any(conn.pending or conn.resume_at > 0.0 for conn in self._clients.values())
            events = self._selector.select(POLL_S if waiting else IDLE_POLL_S)
            now = time.monotonic()
            for key, mask in events:
                if key.fileobj is self._listener:
                    self._accept(now)
                elif key.fileobj is self._wake_r:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(64)  # type: ignore[union-attr]
                else:
                    self._guarded(key.data, self._on_event, mask, now)
            for conn in list(self._clients.values()):
                self._guarded(conn, self._settle, now)

    def _on_event(self, conn: _Connection, mask: int, now: float) -> None:
        if mask & selectors.EVENT_READ:
            self._read(conn, now)
        if mask & selectors.EVENT_WRITE and conn.sock.fileno() >= 0:
            self._write(conn)

    def _guarded(self, conn: _Connection, handler: Any, *args: Any) -> None:
        """Run ``handler(conn, *args)``; a bug costs that connection, never the server."""
        try:
            handler(conn, *args)
        except Exception:
            log.exception("mission socket: dropping a connection after an internal error")
            self.errors += 1
            self._drop(conn)

    def _accept(self, now: float) -> None:
        try:
            sock, _ = self._listener.accept()  # type: ignore[union-attr]
        except OSError:  # EAGAIN, EINTR, EMFILE: nothing to accept now
            return
        sock.setblocking(False)
        if len(self._clients) >= self.limits.max_clients:
            self.refused += 1
            error = f"too many clients (max {self.limits.max_clients}); try again later"
            with contextlib.suppress(OSError):
                sock.send(_encode(_error_reply(error)))
            sock.close()
            return
        self.connections += 1
        conn = _Connection(sock, now, float(self.limits.max_requests_per_s), now)
        self._clients[sock.fileno()] = conn
        self._selector.register(sock, selectors.EVENT_READ, conn)

    def _read(self, conn: _Connection, now: float) -> None:
        try:
            chunk = conn.sock.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(conn)
            return
        if not chunk:  # the client closed its end: answer what is owed, then close
            conn.eof = True
            return
        conn.inbox += chunk
        self._take_lines(conn, now)
        partial = conn.sock.fileno() >= 0 and b"\n" not in conn.inbox
        if partial and len(conn.inbox) > self.limits.max_line_bytes:
            self._fail_and_close(conn, self._line_too_long())

    def _take_lines(self, conn: _Connection, now: float) -> None:
        """Handle the complete lines received, while fewer than max_pending are in flight and
        the connection's rate allows (token bucket: ``max_requests_per_s``, burst as many)."""
        rate = self.limits.max_requests_per_s
        while len(conn.pending) < self.limits.max_pending:
            newline = conn.inbox.find(b"\n")
            if newline < 0:
                return
            conn.tokens = min(rate, conn.tokens + (now - conn.stamp) * rate)
            conn.stamp = now
            if conn.tokens < 1.0:  # over the rate: read nothing more until a token is due
                conn.resume_at = now + (1.0 - conn.tokens) / rate
                return
            conn.tokens -= 1.0
            line = bytes(conn.inbox[:newline])
            del conn.inbox[: newline + 1]
            if len(line) > self.limits.max_line_bytes:
                self._fail_and_close(conn, self._line_too_long())
                return
            if line.strip():
                conn.last_request = now
                self._handle(conn, line, now)

    def _line_too_long(self) -> str:
        return f"request line longer than {self.limits.max_line_bytes} bytes"

    def _handle(self, conn: _Connection, line: bytes, now: float) -> None:
        self.requests += 1
        try:
            command = parse_request(line)
        except RequestError as exc:
            self.errors += 1
            conn.pending.append(_Pending(_error_reply(str(exc))))
            return
        if command.verb == "status":
            conn.pending.append(_Pending(self._status_reply(command.request_id)))
            return
        request = self.mailbox.post(command)
        if request is None:
            self.errors += 1
            reply = _error_reply("busy: the control loop has requests waiting", command.verb)
            conn.pending.append(_Pending(reply))
            return
        conn.pending.append(_Pending(request=request, deadline=now + self.limits.reply_timeout_s))

    def _status_reply(self, request_id: str | int | None) -> dict[str, Any]:
        status = self.mailbox.status
        if status is None:
            reply = _error_reply("no status yet: the control loop has not published one", "status")
        else:
            reply = {"ok": True, "verb": "status", **status.as_json()}
        if request_id is not None:
            reply["id"] = request_id
        return reply

    def _settle(self, conn: _Connection, now: float) -> None:
        """Move finished replies (in order) to the outbox; enforce the timeouts and limits."""
        while conn.pending:
            head = conn.pending[0]
            if head.request is not None:
                request = head.request
                if request.done:
                    head.reply = request.reply
                elif now >= head.deadline and request.claim():
                    self.errors += 1
                    timeout = self.limits.reply_timeout_s
                    head.reply = _error_reply(
                        f"the control loop did not take the request within {timeout:g} s "
                        "(nothing was done)",
                        request.command.verb,
                    )
                    if request.command.request_id is not None:
                        head.reply["id"] = request.command.request_id
                else:
                    break
            conn.pending.popleft()
            conn.outbox += _encode(head.reply)  # type: ignore[arg-type]
        if len(conn.outbox) > self.limits.max_output_bytes:
            self._drop(conn)  # not reading its replies
            return
        if conn.outbox:
            self._write(conn)
        if conn.sock.fileno() < 0:
            return
        self._take_lines(conn, now)
        if conn.sock.fileno() < 0:
            return
        if conn.eof and not conn.pending and not conn.outbox and b"\n" not in conn.inbox:
            self._drop(conn)
            return
        if not conn.pending and now - conn.last_request > self.limits.idle_timeout_s:
            self._fail_and_close(conn, f"idle for {self.limits.idle_timeout_s:g} s, closing")
            return
        self._update_interest(conn, now)

    def _update_interest(self, conn: _Connection, now: float) -> None:
        if conn.resume_at and now >= conn.resume_at:
            conn.resume_at = 0.0
        events = 0
        reading = not conn.eof and len(conn.pending) < self.limits.max_pending
        if reading and not conn.resume_at and len(conn.inbox) <= self.limits.max_line_bytes:
            events |= selectors.EVENT_READ
        if conn.outbox:
            events |= selectors.EVENT_WRITE
        if events == conn.events and conn.registered == bool(events):
            return
        conn.events = events
        if not events:
            self._selector.unregister(conn.sock)
        elif conn.registered:
            self._selector.modify(conn.sock, events, conn)
        else:
            self._selector.register(conn.sock, events, conn)
        conn.registered = bool(events)

    def _write(self, conn: _Connection) -> None:
        if not conn.outbox:
            return
        try:
            sent = conn.sock.send(conn.outbox)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK):
                self._drop(conn)
            return
        del conn.outbox[:sent]

    def _fail_and_close(self, conn: _Connection, error: str) -> None:
        self.errors += 1
        conn.outbox += _encode(_error_reply(error))
        with contextlib.suppress(OSError):
            conn.sock.send(conn.outbox)
        self._drop(conn)

    def _drop(self, conn: _Connection) -> None:
        for pending in conn.pending:  # requests the loop has not taken are never executed
            if pending.request is not None:
                pending.request.claim()
        conn.pending.clear()
        fileno = conn.sock.fileno()
        if fileno >= 0:
            if conn.registered:
                with contextlib.suppress(KeyError, ValueError):
                    self._selector.unregister(conn.sock)
            self._clients.pop(fileno, None)
            conn.sock.close()
