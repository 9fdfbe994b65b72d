"""NativeDriver against a tiny fake drive (made of the codec) over python-can's virtual bus."""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field

import can
import pytest

from hal.bus import open_bus
from hal.codec import Codec
from hal.drivers.base import (
    DriverError,
    DriverFault,
    DriverSide,
    DriverState,
    DriverStatus,
    MotorDriver,
    driver_status,
)
from hal.drivers.native import NativeDriver
from hal.frame_port import MessagePort
from hal.packed import PackedCodec

LIMIT_NM = 40.0
FAULT_SIGNALS = {
    DriverFault.COMMAND_TIMEOUT: "FaultCommandTimeout",
    DriverFault.OVER_TEMPERATURE: "FaultOverTemperature",
    DriverFault.OVER_CURRENT: "FaultOverCurrent",
    DriverFault.UNDER_VOLTAGE: "FaultUnderVoltage",
    DriverFault.OVER_VOLTAGE: "FaultOverVoltage",
    DriverFault.COMMAND_REJECTED: "FaultCommandRejected",
    DriverFault.INTERNAL: "FaultInternal",
}


@dataclass
class FakeDrive:
    """Just enough of a native drive: follows commands, reports status, latches faults."""

    bus: can.BusABC
    side: str = "L"
    codec: Codec = field(default_factory=Codec.default)
    state: int = 0  # 0 Disabled, 1 Enabled, 2 Fault
    faults: DriverFault = DriverFault.NONE
    fault_cause_present: bool = False
    torque_nm: float = 0.0
    commands: list[dict] = field(default_factory=list)

    def poll(self) -> None:
        """Apply every command waiting on the bus."""
        while (msg := self.bus.recv(timeout=0)) is not None:
            frame = self.codec.decode(msg)
            if frame is None or frame.name != f"TorqueCommand{self.side}":
                continue
            command = dict(frame.signals)
            self.commands.append(command)
            if self.state == 2:
                if command["FaultReset"] and not self.fault_cause_present:
                    self.state, self.faults = 0, DriverFault.NONE
            else:
                self.state = 1 if command["Enable"] else 0
            self.torque_nm = command["TorqueSetpoint"] if self.state == 1 else 0.0

    def fault(self, faults: DriverFault) -> None:
        self.state, self.faults, self.torque_nm = 2, faults, 0.0

    def report(self) -> None:
        signals = {name: int(flag in self.faults) for flag, name in FAULT_SIGNALS.items()}
        signals.update(
            State=self.state, MeasuredTorque=self.torque_nm, Temperature=41, BusVoltage=48.0
        )
        self.bus.send(self.codec.encode(f"DriverStatus{self.side}", signals))


@dataclass
class Host:
    port: MessagePort
    codec: PackedCodec
    driver: NativeDriver

    def pump(self, now: float) -> int:
        """The runtime's receive dispatcher: decode, hand the values to the driver's handler
        for the frame's id with the runtime clock; returns how many frames were accepted."""
        handlers = self.driver.frame_handlers()
        accepted = 0
        while (frame := self.port.recv(0.0)) is not None:
            values = self.codec.decode(*frame)
            if values is not None:
                accepted += 1
                handler = handlers.get(frame[0])
                if handler is not None:
                    handler(now, *values)
        return accepted


@pytest.fixture
def rig() -> Iterator[tuple[Host, FakeDrive]]:
    channel = f"ssmp-native-{uuid.uuid4().hex}"
    config = {"interface": "virtual", "channel": channel, "bitrate": 1_000_000}
    with open_bus(config) as host_bus, open_bus(config) as drive_bus:
        port, codec = MessagePort(host_bus), PackedCodec.default()
        driver = NativeDriver(DriverSide.LEFT, port, codec, torque_limit_nm=LIMIT_NM)
        yield Host(port, codec, driver), FakeDrive(drive_bus)


def exchange(host: Host, drive: FakeDrive, now: float) -> None:
    drive.poll()
    drive.report()
    host.pump(now)


def test_is_a_motor_driver_and_starts_silent(rig: tuple[Host, FakeDrive]) -> None:
    host, _ = rig
    assert isinstance(host.driver, MotorDriver)
    assert host.driver.status(0.0) is None
    assert not host.driver.is_fresh(0.0)
    with pytest.raises(DriverError, match="no fresh status"):
        host.driver.enable(0.0)


def test_status_and_freshness_follow_status_frames(rig: tuple[Host, FakeDrive]) -> None:
    host, drive = rig
    exchange(host, drive, now=10.0)
    status = host.driver.status(10.0)
    assert status is not None
    assert (status.side, status.state, status.faults) == (
        DriverSide.LEFT,
        DriverState.DISABLED,
        DriverFault.NONE,
    )
    assert (status.timestamp, status.temperature_c, status.bus_voltage_v) == (10.0, 41.0, 48.0)
    assert host.driver.is_fresh(10.049)
    assert not host.driver.is_fresh(10.051)
    assert host.driver.status(10.051) is None
    assert not host.driver.is_fresh(9.0)  # stamped on another clock: not fresh
    exchange(host, drive, now=10.06)
    assert host.driver.is_fresh(10.1)


def test_enable_torque_disable_cycle(rig: tuple[Host, FakeDrive]) -> None:
    host, drive = rig
    exchange(host, drive, now=1.0)
    host.driver.enable(1.0)
    assert host.driver.commanded_enable
    exchange(host, drive, now=1.01)
    assert drive.commands[-1] == {
        **drive.commands[-1],
        "Enable": 1,
        "FaultReset": 0,
        "TorqueSetpoint": 0.0,
        "CommandTimeout": 0,
    }
    status = host.driver.status(1.01)
    assert status is not None and status.state is DriverState.ENABLED

    host.driver.set_torque(12.34, 1.02)
    host.driver.set_torque(-LIMIT_NM, 1.03)
    exchange(host, drive, now=1.03)
    assert [c["TorqueSetpoint"] for c in drive.commands[-2:]] == [12.34, -LIMIT_NM]
    status = host.driver.status(1.03)
    assert status is not None and status.measured_torque_nm == -LIMIT_NM

    host.driver.disable(1.04)
    exchange(host, drive, now=1.04)
    assert drive.commands[-1]["Enable"] == 0 and drive.commands[-1]["TorqueSetpoint"] == 0.0
    status = host.driver.status(1.04)
    assert status is not None and status.state is DriverState.DISABLED
    assert host.driver.sent_commands == 4
    assert drive.codec.rejections.total() == 0  # every command passed the drive's E2E check


def test_torque_limit_and_bad_values_are_refused(rig: tuple[Host, FakeDrive]) -> None:
    host, drive = rig
    exchange(host, drive, now=1.0)
    host.driver.enable(1.0)
    for bad in (LIMIT_NM + 0.01, -LIMIT_NM - 0.01, math.nan, math.inf, "5", True):
        with pytest.raises(DriverError, match="native drive left"):
            host.driver.set_torque(bad, 1.0)  # type: ignore[arg-type]
    with pytest.raises(DriverError, match=r"40\.01 N·m exceeds torque_limit_nm 40 N·m"):
        host.driver.set_torque(40.01, 1.0)
    drive.poll()
    assert len(drive.commands) == 1  # only the enable: refused torques were never sent
    host.driver.disable(1.0)
    with pytest.raises(DriverError, match="while not enabled"):
        host.driver.set_torque(1.0, 1.0)
    host.driver.set_torque(0.0, 1.0)  # zero keeps the command stream alive while disabled


def test_fault_report_reset_and_refused_enable(rig: tuple[Host, FakeDrive]) -> None:
    host, drive = rig
    exchange(host, drive, now=2.0)
    host.driver.enable(2.0)
    exchange(host, drive, now=2.01)
    drive.fault(DriverFault.OVER_TEMPERATURE | DriverFault.UNDER_VOLTAGE)
    drive.fault_cause_present = True
    exchange(host, drive, now=2.02)
    status = host.driver.status(2.02)
    assert status is not None and status.state is DriverState.FAULT
    assert status.faults == DriverFault.OVER_TEMPERATURE | DriverFault.UNDER_VOLTAGE
    assert not host.driver.commanded_enable  # dropped by the fault report
    with pytest.raises(DriverError, match="over_temperature, under_voltage"):
        host.driver.enable(2.02)
    with pytest.raises(DriverError, match="while not enabled"):
        host.driver.set_torque(5.0, 2.02)

    host.driver.reset_fault(2.03)
    exchange(host, drive, now=2.03)
    assert drive.commands[-1]["FaultReset"] == 1 and drive.commands[-1]["Enable"] == 0
    status = host.driver.status(2.03)
    assert status is not None and status.state is DriverState.FAULT  # cause still present

    drive.fault_cause_present = False
    host.driver.reset_fault(2.04)
    exchange(host, drive, now=2.04)
    status = host.driver.status(2.04)
    assert status is not None
    assert (status.state, status.faults) == (DriverState.DISABLED, DriverFault.NONE)
    host.driver.enable(2.05)


def test_fault_state_without_bits_reports_internal(rig: tuple[Host, FakeDrive]) -> None:
    host, drive = rig
    drive.fault(DriverFault.NONE)
    exchange(host, drive, now=3.0)
    status = host.driver.status(3.0)
    assert status is not None and status.faults == DriverFault.INTERNAL


def test_the_driver_handles_only_its_own_status_id(rig: tuple[Host, FakeDrive]) -> None:
    host, _ = rig
    codec = PackedCodec.default()
    assert set(host.driver.frame_handlers()) == {codec.frame("DriverStatusL").frame_id}
    right = NativeDriver(
        DriverSide.RIGHT, host.port, codec, torque_limit_nm=LIMIT_NM
    ).frame_handlers()
    assert set(right) == {codec.frame("DriverStatusR").frame_id}


def test_right_side_uses_the_right_frames() -> None:
    channel = f"ssmp-native-{uuid.uuid4().hex}"
    config = {"interface": "virtual", "channel": channel}
    with open_bus(config) as host_bus, open_bus(config) as drive_bus:
        port = MessagePort(host_bus)
        host = Host(
            port,
            PackedCodec.default(),
            NativeDriver(
                DriverSide.RIGHT,
                port,
                PackedCodec.default(),
                torque_limit_nm=LIMIT_NM,
                command_timeout_s=0.05,
            ),
        )
        drive = FakeDrive(drive_bus, side="R")
        exchange(host, drive, now=5.0)
        host.driver.enable(5.0)
        host.driver.set_torque(3.0, 5.0)
        exchange(host, drive, now=5.01)
        assert [c["TorqueSetpoint"] for c in drive.commands] == [0.0, 3.0]
        assert drive.commands[-1]["CommandTimeout"] == 50
        status = host.driver.status(5.01)
        assert status is not None and status.side is DriverSide.RIGHT
        assert status.measured_torque_nm == 3.0
        assert host.driver.command_frame == "TorqueCommandR"


class RefusingBus(can.BusABC):
    def __init__(self) -> None:
        super().__init__(channel="refusing0")
        self.channel_info = "refusing0"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("Transmit buffer full")

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False


def test_send_failures_become_driver_errors() -> None:
    driver = NativeDriver(
        DriverSide.LEFT, MessagePort(RefusingBus()), PackedCodec.default(), torque_limit_nm=LIMIT_NM
    )
    for call in (driver.disable, driver.reset_fault):
        with pytest.raises(DriverError, match=r"command not sent.*transmit queue full"):
            call(0.0)
    assert driver.sent_commands == 0
    driver.close()
    driver.close()
    with pytest.raises(DriverError, match="closed"):
        driver.disable(0.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"torque_limit_nm": 301.0}, r"exceeds the DBC TorqueSetpoint range"),
        ({"torque_limit_nm": 0.0}, r"torque_limit_nm must be positive"),
        ({"torque_limit_nm": math.nan}, r"torque_limit_nm must be a finite number"),
        ({"torque_limit_nm": 10.0, "status_timeout_s": -1.0}, r"status_timeout_s must be"),
        ({"torque_limit_nm": 10.0, "command_timeout_s": 0.3}, r"command_timeout_s 0.3 s"),
    ],
)
def test_constructor_validation(kwargs: dict, message: str) -> None:
    with pytest.raises(DriverError, match=message):
        NativeDriver(DriverSide.LEFT, MessagePort(RefusingBus()), PackedCodec.default(), **kwargs)


def test_side_must_be_a_driver_side() -> None:
    with pytest.raises(DriverError, match="DriverSide"):
        NativeDriver(
            "left",  # type: ignore[arg-type]
            MessagePort(RefusingBus()),
            PackedCodec.default(),
            torque_limit_nm=10.0,
        )


def test_driver_status_builds_the_same_frozen_status_as_the_dataclass() -> None:
    args = (DriverSide.RIGHT, DriverState.FAULT, DriverFault.OVER_CURRENT, -2.5, 3.25)
    fast, slow = driver_status(*args, 41.0, 48.5, 0x2310), DriverStatus(*args, 41.0, 48.5, 0x2310)
    assert fast == slow and repr(fast) == repr(slow)
    assert driver_status(*args) == DriverStatus(*args)  # the optional fields' defaults
    with pytest.raises(AttributeError):
        fast.state = DriverState.ENABLED  # type: ignore[misc]
