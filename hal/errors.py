"""Typed errors of the hardware abstraction layer.

Every error carries a one-line message that names what failed (interface and channel, frame and
signal, config key and value), so a log line or a CLI error is enough to act on.

Hierarchy::

    HalError
     +-- BusError                  anything about the CAN bus itself
     |    +-- BusConfigError       the ``bus`` config section is malformed (also a ValueError)
     |    +-- BusUnavailable       no such interface / channel / driver library / kernel support
     |    +-- BusSendError         a frame could not be sent
     |         +-- SendBufferFull  the transmit queue stayed full for the whole send timeout
     |         +-- BusOff          the controller is bus-off or the network interface is down
     +-- CodecError                anything about the frame catalogue (also a ValueError)
          +-- DbcError             the DBC breaks a rule of the SSMP protocol
          +-- EncodeError          a frame cannot be built from the given signal values
"""

from __future__ import annotations


class HalError(Exception):
    """Base class of every error raised by ``hal``."""


class BusError(HalError):
    """A CAN bus problem."""


class BusConfigError(BusError, ValueError):
    """The ``bus`` configuration section has a missing, unknown or ill-typed key."""


class BusUnavailable(BusError):
    """The bus cannot be opened: unknown interface, missing channel, no kernel CAN support."""


class BusSendError(BusError):
    """A frame could not be handed to the bus."""


class SendBufferFull(BusSendError):
    """The transmit queue stayed full for the whole (bounded) send timeout."""


class BusOff(BusSendError):
    """The CAN controller is bus-off or its network interface is down."""


class CodecError(HalError, ValueError):
    """A frame-catalogue problem."""


class DbcError(CodecError):
    """The DBC file breaks a rule of the SSMP protocol (layout, E2E signals, byte order)."""


class EncodeError(CodecError):
    """A frame cannot be encoded: unknown frame, missing/unknown signal, value out of range."""
