"""Bus factory and typed send: virtual bus, SocketCAN where it is missing, fake failing buses."""

from __future__ import annotations

import errno
import uuid
from typing import Any

import can
import pytest

from hal.bus import (
    CAN_ERR_BUSOFF,
    DEFAULT_SEND_TIMEOUT_S,
    bus_kwargs,
    check_bus_state,
    is_bus_off_frame,
    open_bus,
    send,
)
from hal.codec import Codec
from hal.errors import (
    BusConfigError,
    BusError,
    BusOff,
    BusSendError,
    BusUnavailable,
    SendBufferFull,
)
from tests.bus_doubles import OPEN_TEST_BUSES

SYNC = {"ControllerTime": 1234, "SyncCounter": 7, "CyclePeriod": 2000}


def virtual(channel: str, **extra: Any) -> dict[str, Any]:
    return {"interface": "virtual", "channel": channel, "bitrate": 1_000_000, "fd": False, **extra}


@pytest.fixture
def channel() -> str:
    return f"ssmp-test-{uuid.uuid4().hex}"


class FakeBus(can.BusABC):
    """A bus whose send raises a given exception and records the timeouts it was given."""

    def __init__(self, error: BaseException | None = None, state: can.BusState | None = None):
        super().__init__(channel="fake0")
        self.channel_info = "fake0"
        self.error = error
        self.timeouts: list[float | None] = []
        self._fake_state = state
        OPEN_TEST_BUSES.append(self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.timeouts.append(timeout)
        if self.error is not None:
            raise self.error

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False

    @property
    def state(self) -> can.BusState:
        if self._fake_state is None:
            raise NotImplementedError
        return self._fake_state


def test_virtual_bus_round_trip_with_dbc_filters(channel: str) -> None:
    codec = Codec.default()
    with open_bus(virtual(channel)) as tx, open_bus(virtual(channel)) as rx:
        send(tx, can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8)))
        send(tx, can.Message(arbitration_id=0x020, is_extended_id=True, data=bytes(8)))
        send(tx, codec.encode("Sync", SYNC))
        received = rx.recv(timeout=0.5)
        assert received is not None and received.arbitration_id == 0x080
        assert rx.recv(timeout=0.05) is None  # 0x123 and the extended id were filtered out
        decoded = Codec.default().decode(received)
        assert decoded is not None and decoded.signals["CyclePeriod"] == 2000


def test_own_node_filters_drop_the_frames_that_node_sends(channel: str) -> None:
    """The firmware (DBC node Controller) need not hear Sync, TorqueCommandL/R, Heartbeat, Odometry;
    on a transport that echoes a sender's frames (udp_multicast) each would cost a decode."""
    codec = Codec.default()
    with (
        open_bus(virtual(channel)) as tx,
        open_bus(virtual(channel), own_nodes=("Controller",)) as rx,
    ):
        send(tx, codec.encode("Sync", SYNC))
        send(tx, codec.encode("EStop", {"Active": 1, "Source": 0}))
        received = rx.recv(timeout=0.5)
        assert received is not None and received.arbitration_id == 0x010  # EStop only
        assert rx.recv(timeout=0.05) is None
    ids = {f["can_id"] for f in codec.can_filters(("Controller",))}
    assert ids == {f["can_id"] for f in codec.can_filters()} - {
        0x020, 0x021, 0x060, 0x080, 0x100, 0x101,
    }  # fmt: skip


def test_own_nodes_must_be_dbc_nodes() -> None:
    with pytest.raises(ValueError, match="Controler not a DBC node"):
        Codec.default().can_filters(("Controler",))


def test_unfiltered_bus_receives_everything(channel: str) -> None:
    with open_bus(virtual(channel)) as tx, open_bus(virtual(channel), apply_filters=False) as rx:
        send(tx, can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8)))
        received = rx.recv(timeout=0.5)
        assert received is not None and received.arbitration_id == 0x123


def test_receive_own_messages_option(channel: str) -> None:
    codec = Codec.default()
    with open_bus(virtual(channel, receive_own_messages=True)) as bus:
        send(bus, codec.encode("Sync", SYNC))
        own = bus.recv(timeout=0.5)
        assert own is not None and own.arbitration_id == 0x080
    with open_bus(virtual(channel)) as bus:
        send(bus, codec.encode("Sync", SYNC))
        assert bus.recv(timeout=0.05) is None


def test_closed_bus_send_is_a_typed_error(channel: str) -> None:
    with open_bus(virtual(channel)) as bus:
        pass
    with pytest.raises(BusSendError, match="0x080"):
        send(bus, Codec.default().encode("Sync", SYNC))


def test_socketcan_unavailable_is_one_clear_line() -> None:
    """This machine's kernel has no PF_CAN (elsewhere vcan9 does not exist): BusUnavailable."""
    with pytest.raises(BusUnavailable) as info:
        open_bus({"interface": "socketcan", "channel": "vcan9", "bitrate": 1_000_000})
    text = str(info.value)
    assert "'socketcan'" in text and "'vcan9'" in text
    assert "\n" not in text
    original = info.value.__cause__
    if getattr(original, "errno", None) == errno.EAFNOSUPPORT:
        assert "no SocketCAN/PF_CAN support" in text


def test_unknown_interface_is_unavailable() -> None:
    with pytest.raises(BusUnavailable, match=r"interface 'no-such-can' channel 'x'"):
        open_bus({"interface": "no-such-can", "channel": "x"})


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"interface": "virtual", "channel": "a", "speed": 1}, r"unknown bus key\(s\) speed"),
        ({"interface": "virtual"}, r"missing channel"),
        ({"channel": "a"}, r"missing interface"),
        ({"interface": "", "channel": "a"}, r"bus.interface must not be empty"),
        ({"interface": 3, "channel": "a"}, r"bus.interface must be str, got 3"),
        ({"interface": "virtual", "channel": 1.5}, r"bus.channel must be str or int"),
        ({"interface": "virtual", "channel": "a", "bitrate": "1M"}, r"bus.bitrate must be int"),
        ({"interface": "virtual", "channel": "a", "bitrate": True}, r"bus.bitrate must be int"),
        ({"interface": "virtual", "channel": "a", "bitrate": 0}, r"bus.bitrate must be positive"),
        ({"interface": "virtual", "channel": "a", "fd": "yes"}, r"bus.fd must be bool"),
        (
            {"interface": "virtual", "channel": "a", "receive_own_messages": 1},
            r"bus.receive_own_messages must be bool",
        ),
        (
            {"interface": "virtual", "channel": "a", "data_bitrate": 2_000_000},
            r"data_bitrate needs bus.fd",
        ),
        ("virtual", r"bus config must be a mapping"),
        ({"interface": "virtual", "channel": "a", "port": 4000}, r"bus.port is for interface udp"),
        (
            {"interface": "udp_multicast", "channel": "239.1.1.1", "port": 70000},
            r"bus.port must be in 1..65535, got 70000",
        ),
        (
            {"interface": "udp_multicast", "channel": "239.1.1.1", "port": "x"},
            r"bus.port must be int",
        ),
    ],
)
def test_bus_config_errors(config: Any, message: str) -> None:
    with pytest.raises(BusConfigError, match=message):
        open_bus(config)


def test_bus_kwargs_defaults_and_fd() -> None:
    kwargs = bus_kwargs({"interface": "virtual", "channel": "a"})
    assert kwargs == {
        "interface": "virtual",
        "channel": "a",
        "bitrate": 1_000_000,
        "fd": False,
        "receive_own_messages": False,
    }
    fd = bus_kwargs({"interface": "virtual", "channel": 0, "fd": True, "data_bitrate": 5_000_000})
    assert fd["fd"] is True and fd["data_bitrate"] == 5_000_000 and fd["channel"] == 0


@pytest.mark.parametrize(
    ("error", "expected", "fragment"),
    [
        (can.CanOperationError("Transmit buffer full"), SendBufferFull, "transmit queue full"),
        (
            can.CanOperationError("Failed to transmit: No buffer space", errno.ENOBUFS),
            SendBufferFull,
            "No buffer space",
        ),
        (
            can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN),
            BusOff,
            "bus-off or interface down",
        ),
        (can.CanOperationError("controller in bus off"), BusOff, "bus off"),
        (can.CanOperationError("Failed to transmit: Bad address", errno.EFAULT), BusSendError, ""),
        (OSError(errno.EIO, "I/O error"), BusSendError, "I/O error"),
    ],
)
def test_send_maps_python_can_errors(
    error: BaseException, expected: type[BusError], fragment: str
) -> None:
    bus = FakeBus(error)
    msg = Codec.default().encode("Sync", SYNC)
    with pytest.raises(expected) as info:
        send(bus, msg, timeout=0.002)
    assert type(info.value) is expected
    assert "0x080" in str(info.value) and fragment in str(info.value)
    assert info.value.__cause__ is error
    assert bus.timeouts == [0.002]


def test_send_uses_a_bounded_default_timeout() -> None:
    bus = FakeBus()
    send(bus, Codec.default().encode("Sync", SYNC))
    assert bus.timeouts == [DEFAULT_SEND_TIMEOUT_S]
    assert 0 < DEFAULT_SEND_TIMEOUT_S <= 0.05


@pytest.mark.parametrize("timeout", [0, -1.0, None, float("inf"), float("nan"), 2.0, "0.1"])
def test_send_refuses_unbounded_timeouts(timeout: Any) -> None:
    bus = FakeBus()
    with pytest.raises(ValueError, match="send timeout"):
        send(bus, Codec.default().encode("Sync", SYNC), timeout=timeout)
    assert bus.timeouts == []


def test_bus_off_detection() -> None:
    busoff = can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8))
    other_error = can.Message(arbitration_id=0x04, is_error_frame=True, data=bytes(8))
    data_frame = can.Message(arbitration_id=CAN_ERR_BUSOFF, data=bytes(8))
    assert is_bus_off_frame(busoff)
    assert not is_bus_off_frame(other_error)
    assert not is_bus_off_frame(data_frame)
    with pytest.raises(BusOff, match="fake0"):
        check_bus_state(FakeBus(state=can.BusState.ERROR))
    check_bus_state(FakeBus(state=can.BusState.ACTIVE))
    check_bus_state(FakeBus())  # cannot tell: no error
