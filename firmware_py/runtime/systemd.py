"""systemd service notifications (sd_notify(3)) without a dependency on libsystemd.

The service manager passes ``NOTIFY_SOCKET``: an AF_UNIX datagram socket, a filesystem path or,
when the value starts with ``@``, a name in the abstract namespace.  Each notification is one
datagram of newline-separated ``VARIABLE=value`` assignments (``READY=1``, ``WATCHDOG=1``, ...).

:class:`Notifier` is a no-op when ``NOTIFY_SOCKET`` is unset (the daemon run by hand, or in
tests), and it never raises into the control loop: a failed send is counted, logged once per run
of failures and reported as ``False``.  The socket is non-blocking, so a stalled service manager
costs one failed ``sendto`` instead of a blocked tick.

``WATCHDOG_USEC`` (with ``WatchdogSec=`` in the unit) is the watchdog timeout in microseconds;
:func:`watchdog_interval_s` gives the ping period, half the timeout, as sd_watchdog_enabled(3)
recommends, and :class:`WatchdogSchedule` tells a loop when the next ping is due (loop clock, s).
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)

NOTIFY_SOCKET_VAR = "NOTIFY_SOCKET"
WATCHDOG_USEC_VAR = "WATCHDOG_USEC"
WATCHDOG_PID_VAR = "WATCHDOG_PID"


class NotifyConfigError(ValueError):
    """A systemd environment variable has a value this module cannot use (message names it)."""


SocketFactory = Callable[[], socket.socket]


def _datagram_socket() -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
    sock.setblocking(False)
    return sock


def notify_address(value: str) -> str | bytes:
    """The ``sendto`` address for a ``NOTIFY_SOCKET`` value: a path, or abstract-namespace bytes.

    Raises :class:`NotifyConfigError` for an empty value or an address family other than
    AF_UNIX (systemd >= 253 may pass ``vsock:CID:PORT`` to virtual machines; not supported here).
    """
    if value.startswith("@"):
        if len(value) < 2:
            raise NotifyConfigError(f"{NOTIFY_SOCKET_VAR}={value!r}: empty abstract socket name")
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    raise NotifyConfigError(
        f"{NOTIFY_SOCKET_VAR}={value!r}: unsupported address "
        "(expected an absolute path or '@name' for the abstract namespace)"
    )


def _one_line(text: str) -> str:
    """A notification value cannot contain a newline: it would start a new assignment."""
    return text.replace("\r", " ").replace("\n", " ")


class Notifier:
    """Sends sd_notify messages to ``address``; every method is a no-op when it is ``None``.

    Methods return True when the datagram was sent, False when disabled or the send failed.
    ``sent`` and ``send_errors`` count datagrams; ``last_error`` holds the last failure.
    """

    def __init__(
        self,
        address: str | bytes | None,
        *,
        socket_factory: SocketFactory = _datagram_socket,
    ) -> None:
        self.address = address
        self.sent = 0
        self.send_errors = 0
        self.last_error: OSError | None = None
        self._socket: socket.socket | None = None
        self._failing = False
        if address is not None:
            try:
                self._socket = socket_factory()
            except OSError as exc:
                self._count_failure(exc)

    @classmethod
    def from_environment(
        cls,
        env: Mapping[str, str] = os.environ,
        *,
        socket_factory: SocketFactory = _datagram_socket,
    ) -> Notifier:
        """A notifier for ``env['NOTIFY_SOCKET']``, disabled when the variable is unset or empty.

        Raises :class:`NotifyConfigError` when the variable is set to an unusable address.
        """
        value = env.get(NOTIFY_SOCKET_VAR, "")
        address = notify_address(value) if value else None
        return cls(address, socket_factory=socket_factory)

    @property
    def enabled(self) -> bool:
        return self.address is not None

    # -- the messages the daemon sends ---------------------------------------------------------
    def ready(self, status: str | None = None) -> bool:
        """Start-up finished (Type=notify leaves 'activating')."""
        return self.notify(READY="1", STATUS=status)

    def watchdog(self) -> bool:
        """Keep-alive ping; send at least every :func:`watchdog_interval_s` seconds."""
        return self.notify(WATCHDOG="1")

    def stopping(self, status: str | None = None) -> bool:
        """Shutdown has begun (the unit shows 'deactivating')."""
        return self.notify(STOPPING="1", STATUS=status)

    def status(self, text: str) -> bool:
        """Free-form one-line status shown by ``systemctl status``."""
        return self.notify(STATUS=text)

    # -- transport -----------------------------------------------------------------------------
    def notify(self, **assignments: str | None) -> bool:
        """Send one datagram of ``KEY=value`` lines; ``None`` values are left out."""
        if self.address is None:
            return False
        lines = [f"{key}={_one_line(v)}" for key, v in assignments.items() if v is not None]
        return self._send("\n".join(lines).encode())

    def _send(self, payload: bytes) -> bool:
        sock = self._socket
        if sock is None:
            self._count_failure(OSError("notify socket could not be created"))
            return False
        try:
            sock.sendto(payload, self.address)
        except OSError as exc:
            self._count_failure(exc)
            return False
        self.sent += 1
        if self._failing:
            self._failing = False
            log.info("sd_notify to %r works again after %d errors", self.address, self.send_errors)
        return True

    def _count_failure(self, exc: OSError) -> None:
        self.send_errors += 1
        self.last_error = exc
        if not self._failing:
            self._failing = True
            log.warning("sd_notify to %r failed: %s (counting further errors)", self.address, exc)

    def close(self) -> None:
        """Close the socket; later calls are counted as send errors (idempotent)."""
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def watchdog_timeout_s(
    env: Mapping[str, str] = os.environ, *, pid: int | None = None
) -> float | None:
    """The service watchdog timeout in s, or None when the watchdog is off or meant for another pid.

    Follows sd_watchdog_enabled(3): ``WATCHDOG_USEC`` is the timeout in µs; when ``WATCHDOG_PID``
    is set it must equal this process's pid (``pid``, default ``os.getpid()``).  Raises
    :class:`NotifyConfigError` for a value that is not a positive integer.
    """
    usec_text = env.get(WATCHDOG_USEC_VAR, "")
    if not usec_text:
        return None
    try:
        usec = int(usec_text)
    except ValueError:
        raise NotifyConfigError(
            f"{WATCHDOG_USEC_VAR}={usec_text!r}: expected a positive integer (µs)"
        ) from None
    if usec <= 0:
        raise NotifyConfigError(f"{WATCHDOG_USEC_VAR}={usec_text!r}: must be > 0 µs")
    pid_text = env.get(WATCHDOG_PID_VAR, "")
    if pid_text:
        try:
            watchdog_pid = int(pid_text)
        except ValueError:
            raise NotifyConfigError(
                f"{WATCHDOG_PID_VAR}={pid_text!r}: expected a process id"
            ) from None
        if watchdog_pid != (os.getpid() if pid is None else pid):
            return None
    return usec / 1e6


def watchdog_interval_s(
    env: Mapping[str, str] = os.environ, *, pid: int | None = None
) -> float | None:
    """How often to send ``WATCHDOG=1``, s: half of :func:`watchdog_timeout_s`, or None if off."""
    timeout = watchdog_timeout_s(env, pid=pid)
    return None if timeout is None else timeout / 2.0


class WatchdogSchedule:
    """When the next watchdog ping is due, on the loop's clock (s).

    ``due(now)`` is True at the first call and then once per ``interval_s``; it re-arms from
    ``now`` so a late tick never causes a burst of pings.
    """

    def __init__(self, interval_s: float) -> None:
        if not interval_s > 0:
            raise ValueError(f"watchdog interval must be > 0 s, got {interval_s!r}")
        self.interval_s = interval_s
        self._next: float | None = None

    def due(self, now: float) -> bool:
        if self._next is not None and now < self._next:
            return False
        self._next = now + self.interval_s
        return True
