"""The CAN bus factory and a bounded, typed ``send``.

:func:`open_bus` turns the ``bus`` config section into an open python-can bus (any python-can
interface: ``socketcan``, ``virtual``, ``pcan``, ``slcan``, ...) with the DBC's receive filters
applied (kernel filters on SocketCAN, so the host never wakes for foreign frames). The returned
bus is a context manager (``with open_bus(cfg) as bus: ...`` shuts it down).

:func:`send` hands one frame to the bus with a finite timeout and maps python-can's errors onto
:mod:`hal.errors` (``SendBufferFull``, ``BusOff``, ``BusSendError``), so nothing in the control
loop can hang on a full transmit queue or die of an untyped exception.
"""

from __future__ import annotations

import errno
import math
import select
from collections.abc import Collection, Mapping
from typing import TYPE_CHECKING, Any

import can

from hal.errors import BusConfigError, BusOff, BusSendError, BusUnavailable, SendBufferFull
from ssmp_config.schema import BusSection

if TYPE_CHECKING:
    from hal.codec import Codec

DEFAULT_SEND_TIMEOUT_S = 0.005  # s; a 1 Mbit/s bus moves ~37 frames in that time
MAX_SEND_TIMEOUT_S = 1.0  # s; anything longer would stall a control loop


def checked_send_timeout(send_timeout_s: float) -> float:
    """``send_timeout_s`` (s) if it is in (0, :data:`MAX_SEND_TIMEOUT_S`]; else ValueError."""
    if not 0.0 < send_timeout_s <= MAX_SEND_TIMEOUT_S:
        raise ValueError(
            f"send_timeout_s must be in (0, {MAX_SEND_TIMEOUT_S}] s, got {send_timeout_s!r}"
        )
    return send_timeout_s


CAN_ERR_BUSOFF = 0x40  # SocketCAN error class bit (linux/can/error.h) in an error frame's id

_REQUIRED_KEYS = ("interface", "channel")
_OPTIONAL_KEYS = ("bitrate", "fd", "receive_own_messages", "data_bitrate", "port")
DEFAULT_BITRATE = 1_000_000


def _config_value(bus_config: Mapping[str, Any], key: str, kinds: tuple[type, ...]) -> Any:
    value = bus_config[key]
    if isinstance(value, bool) and bool not in kinds:
        raise BusConfigError(f"bus.{key} must be {kinds[0].__name__}, got {value!r}")
    if not isinstance(value, kinds):
        names = " or ".join(k.__name__ for k in kinds)
        raise BusConfigError(f"bus.{key} must be {names}, got {value!r}")
    return value


def settings_kwargs(section: BusSection) -> dict[str, Any]:
    """python-can keyword arguments (without filters) of the typed, validated ``bus`` section:
    no type checks again, only the one rule that spans keys a ``--bus`` value may change
    (``port`` is for ``udp_multicast`` alone)."""
    kwargs: dict[str, Any] = {
        "interface": section.interface,
        "channel": section.channel,
        "bitrate": section.bitrate,
        "fd": section.fd,
        "receive_own_messages": section.receive_own_messages,
    }
    if section.port is not None:
        if section.interface != "udp_multicast":
            raise BusConfigError(
                f"bus.port is for interface udp_multicast, not {section.interface!r}"
            )
        kwargs["port"] = section.port
    return kwargs


def bus_kwargs(bus_config: Mapping[str, Any]) -> dict[str, Any]:
    """Validate the ``bus`` section; python-can keyword arguments (without filters).

    Keys: ``interface`` (str), ``channel`` (str or int), optional ``bitrate`` (int bit/s,
    default 1 Mbit/s; ignored by SocketCAN, where ``ip link`` sets it), ``fd`` (bool, default
    False), ``receive_own_messages`` (bool, default False), ``data_bitrate`` (int bit/s, CAN FD
    data phase, only with ``fd``), ``port`` (int 1..65535 or None, the UDP port of interface
    ``udp_multicast``; only with that interface). Unknown or ill-typed keys raise
    :class:`BusConfigError`.
    """
    if not isinstance(bus_config, Mapping):
        raise BusConfigError(f"bus config must be a mapping, got {type(bus_config).__name__}")
    unknown = sorted(set(bus_config) - set(_REQUIRED_KEYS) - set(_OPTIONAL_KEYS))
    if unknown:
        raise BusConfigError(
            f"unknown bus key(s) {', '.join(map(str, unknown))} "
            f"(known: {', '.join(_REQUIRED_KEYS + _OPTIONAL_KEYS)})"
        )
    missing = [key for key in _REQUIRED_KEYS if key not in bus_config]
    if missing:
        raise BusConfigError(f"bus config is missing {', '.join(missing)}")
    interface = _config_value(bus_config, "interface", (str,))
    if not interface:
        raise BusConfigError("bus.interface must not be empty")
    channel = _config_value(bus_config, "channel", (str, int))
    kwargs: dict[str, Any] = {
        "interface": interface,
        "channel": channel,
        "bitrate": DEFAULT_BITRATE,
        "fd": False,
        "receive_own_messages": False,
    }
    if "bitrate" in bus_config:
        kwargs["bitrate"] = _config_value(bus_config, "bitrate", (int,))
        if kwargs["bitrate"] <= 0:
            raise BusConfigError(f"bus.bitrate must be positive (bit/s), got {kwargs['bitrate']}")
    for flag in ("fd", "receive_own_messages"):
        if flag in bus_config:
            kwargs[flag] = _config_value(bus_config, flag, (bool,))
    if "data_bitrate" in bus_config:
        if not kwargs["fd"]:
            raise BusConfigError("bus.data_bitrate needs bus.fd: true")
        kwargs["data_bitrate"] = _config_value(bus_config, "data_bitrate", (int,))
        if kwargs["data_bitrate"] <= 0:
            raise BusConfigError(
                f"bus.data_bitrate must be positive (bit/s), got {kwargs['data_bitrate']}"
            )
    port = bus_config.get("port")
    if port is not None:
        port = _config_value(bus_config, "port", (int,))
        if interface != "udp_multicast":
            raise BusConfigError(f"bus.port is for interface udp_multicast, not {interface!r}")
        if not 1 <= port <= 65535:
            raise BusConfigError(f"bus.port must be in 1..65535, got {port}")
        kwargs["port"] = port
    return kwargs


def _unavailable_hint(exc: BaseException) -> str:
    code = getattr(exc, "errno", None) or getattr(exc, "error_code", None)
    if code == errno.EAFNOSUPPORT:
        return " (this kernel has no SocketCAN/PF_CAN support)"
    if code == errno.ENODEV:
        return " (no such CAN network device; for a virtual one: ip link add NAME type vcan)"
    if code in (errno.EPERM, errno.EACCES):
        return " (permission denied)"
    return ""


def open_bus(
    bus_config: BusSection | Mapping[str, Any],
    *,
    codec: Codec | None = None,
    apply_filters: bool = True,
    own_nodes: Collection[str] = (),
) -> can.BusABC:
    """Open the bus described by ``bus_config``: the typed ``bus`` section of the settings (see
    :func:`settings_kwargs`) or, for tools without a config, a mapping (see :func:`bus_kwargs`).

    Receive filters pass exactly the DBC ids (``codec.can_filters(own_nodes)``, the default codec
    if none is given), less the frames the DBC nodes ``own_nodes`` send (the caller's own);
    ``apply_filters=False`` receives everything (bus monitors, loggers). Raises
    :class:`BusConfigError` for a malformed section and :class:`BusUnavailable`, naming
    interface and channel, when the bus cannot be opened.
    """
    if isinstance(bus_config, BusSection):
        kwargs = settings_kwargs(bus_config)
    else:
        kwargs = bus_kwargs(bus_config)
    if apply_filters:
        if codec is None:
            from hal.codec import Codec

            codec = Codec.default()
        kwargs["can_filters"] = codec.can_filters(own_nodes)
    where = f"interface {kwargs['interface']!r} channel {kwargs['channel']!r}"
    try:
        return can.Bus(**kwargs)
    except (can.CanInterfaceNotImplementedError, ImportError) as exc:
        raise BusUnavailable(f"CAN bus unavailable: {where}: {exc}") from exc
    except (can.CanInitializationError, can.CanError, OSError) as exc:
        hint = _unavailable_hint(exc)
        raise BusUnavailable(f"CAN bus unavailable: {where}: {exc}{hint}") from exc
    except (TypeError, ValueError) as exc:
        raise BusConfigError(f"CAN bus {where} rejected its settings: {exc}") from exc


def send_failure(exc: BaseException, frame_id: int, where: str) -> BusSendError:
    """The :mod:`hal.errors` error for ``exc``, raised sending ``frame_id`` on the link that
    ``where`` names: :class:`BusOff` (interface down, bus-off), :class:`SendBufferFull` (no room
    in the queue) or :class:`BusSendError`; the message names the frame and the link."""
    code = getattr(exc, "error_code", None) or getattr(exc, "errno", None)
    where = f"send 0x{frame_id:03X} on {where}"
    text = str(exc) or type(exc).__name__
    if code == errno.ENETDOWN or "bus-off" in text.lower() or "bus off" in text.lower():
        return BusOff(f"{where}: controller bus-off or interface down: {text}")
    if code in (errno.ENOBUFS, errno.EAGAIN) or "buffer full" in text.lower():
        return SendBufferFull(f"{where}: transmit queue full: {text}")
    return BusSendError(f"{where} failed: {text}")


def send(bus: can.BusABC, msg: can.Message, timeout: float = DEFAULT_SEND_TIMEOUT_S) -> None:
    """Send ``msg``, waiting at most ``timeout`` s (0 < timeout <= 1 s) for queue space.

    Raises :class:`SendBufferFull` when the queue stays full, :class:`BusOff` when the
    controller is bus-off / the interface is down, :class:`BusSendError` for any other failure.
    """
    if not (isinstance(timeout, (int, float)) and math.isfinite(timeout)) or not (
        0 < timeout <= MAX_SEND_TIMEOUT_S
    ):
        raise ValueError(f"send timeout must be in (0, {MAX_SEND_TIMEOUT_S}] s, got {timeout!r}")
    try:
        bus.send(msg, timeout=timeout)
    except (can.CanError, OSError) as exc:
        raise send_failure(exc, msg.arbitration_id, getattr(bus, "channel_info", "bus")) from exc


def readable_now(bus: can.BusABC) -> bool:
    """True if the socket under ``bus`` holds data at this instant; False if it holds none or
    the bus has no file descriptor (python-can's in-process interfaces).

    A drain loop needs it: python-can's ``recv(timeout=0)`` returns None as soon as it has read
    a frame its receive filters drop (on ``udp_multicast``: the echo of every frame the bus
    itself sent), although more frames may be queued behind it. Read on while this is True.
    """
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError, OSError, ValueError):
        return False
    if not isinstance(fd, int) or isinstance(fd, bool) or fd < 0:
        return False
    try:
        ready, _, _ = select.select([fd], [], [], 0.0)
    except (OSError, ValueError):
        return False
    return bool(ready)


MAX_DROPPED_IN_A_ROW = 64
""":func:`recv_queued` gives up after this many queued frames in a row that the filters drop."""


def recv_queued(bus: can.BusABC, timeout: float = 0.0) -> can.Message | None:
    """The next frame on ``bus`` that its receive filters pass, waiting up to ``timeout`` s for
    one; None once none is queued (or after :data:`MAX_DROPPED_IN_A_ROW` dropped ones: a flood
    stays bounded).

    ``bus.recv`` alone is not enough to drain a bus: it returns None as soon as its time is up
    after a frame the filters drop (at ``timeout=0`` at once), with more frames behind it
    (:func:`readable_now`); those are read on without waiting.
    """
    msg = bus.recv(timeout=timeout)
    dropped = 0
    while msg is None and dropped < MAX_DROPPED_IN_A_ROW and readable_now(bus):
        dropped += 1
        msg = bus.recv(timeout=0.0)
    return msg


def is_bus_off_frame(msg: can.Message) -> bool:
    """True for a SocketCAN error frame that reports bus-off (CAN_ERR_BUSOFF)."""
    return bool(msg.is_error_frame and msg.arbitration_id & CAN_ERR_BUSOFF)


def check_bus_state(bus: can.BusABC) -> None:
    """Raise :class:`BusOff` if the interface reports the ERROR (bus-off) state."""
    try:
        state = bus.state
    except (NotImplementedError, can.CanError, OSError):
        return  # interfaces that cannot tell their state
    if state == can.BusState.ERROR:
        raise BusOff(f"{getattr(bus, 'channel_info', 'bus')}: controller is bus-off")
