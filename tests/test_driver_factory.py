"""``drivers.protocol`` picks the adapter: native frames, or CiA 402 drives through canopen."""

from __future__ import annotations

import time
import uuid
from dataclasses import replace

import can
import canopen
import pytest

from hal.codec import Codec
from hal.drivers.base import DriverSide, DriverState
from hal.drivers.canopen_feed import RuntimeThreadFeed
from hal.drivers.cia402 import Cia402Driver
from hal.drivers.factory import make_drivers
from hal.drivers.native import NativeDriver
from hal.frame_port import MessagePort
from hal.packed import PackedCodec
from sim_bus.cia402_drive import EmulatedCia402Drive
from ssmp_config.schema import DriversSection

SECTION = DriversSection(
    protocol="cia402",
    left_node_id=11,
    right_node_id=12,
    status_timeout_s=0.2,
    rated_torque_nm=10.0,
    heartbeat_timeout_s=0.5,
    sdo_timeout_s=0.3,
    command_timeout_s=0.02,
)


def test_native_protocol_reads_frames_from_the_bus_itself():
    """The runtime reads the port itself and hands the drivers their frames' values."""
    with can.Bus(interface="virtual", channel=f"f-{uuid.uuid4().hex}") as bus:
        port = MessagePort(bus)
        drivers = make_drivers(
            replace(SECTION, protocol="native"), port, PackedCodec.default(), torque_limit_nm=40.0
        )
        assert all(isinstance(d, NativeDriver) for d in drivers.drivers.values())
        assert drivers.frames is port
        drivers.close()


def test_cia402_protocol_builds_two_drives_and_keeps_other_frames_readable():
    """After the SDO start-up the runtime's thread feeds the network as it reads the bus:
    canopen's notifier is gone, the drives' TPDOs reach their adapters while the runtime reads
    its frames, and a native frame from another node reaches the runtime."""
    channel = f"f-{uuid.uuid4().hex}"
    plant = canopen.Network()
    plant.NOTIFIER_CYCLE = 0.02
    plant.connect(interface="virtual", channel=channel)
    drives = [
        EmulatedCia402Drive(plant, node, rated_torque_nm=10.0, heartbeat_period_ms=50)
        for node in (11, 12)
    ]
    bus = can.Bus(interface="virtual", channel=channel)
    other = can.Bus(interface="virtual", channel=channel)
    drivers = make_drivers(SECTION, MessagePort(bus), PackedCodec.default(), torque_limit_nm=8.0)
    try:
        assert drivers.protocol == "cia402"
        assert set(drivers.drivers) == {DriverSide.LEFT, DriverSide.RIGHT}
        assert all(isinstance(d, Cia402Driver) for d in drivers.drivers.values())
        assert drivers._network.notifier is None  # no second reader of the bus
        assert isinstance(drivers.frames, RuntimeThreadFeed)
        left = drivers.drivers[DriverSide.LEFT]
        assert isinstance(left, Cia402Driver)
        deadline = time.monotonic() + 3.0
        while drives[0].power_state.name != "OPERATION_ENABLED":  # one step per SYNC
            assert time.monotonic() < deadline, f"drive still {drives[0].power_state.name}"
            seen = left.received_status_count
            left.enable(time.monotonic())
            drivers._network.sync.transmit()
            while left.received_status_count == seen and time.monotonic() < deadline:
                assert drivers.frames.recv(timeout=0.002) is None  # the network's frames only
        assert drivers.frames.notified > 0
        codec = Codec.default()
        other.send(codec.encode("EStop", {"Active": 0, "Source": 0}))
        deadline = time.monotonic() + 2.0
        seen = None
        while time.monotonic() < deadline and seen is None:
            frame = drivers.frames.recv(timeout=0.05)
            if frame is not None and frame[0] == 0x010:
                seen = frame
        assert seen is not None
        drivers._network.sync.transmit()  # the drives answer SYNC with their status TPDO
        deadline = time.monotonic() + 2.0
        status = None
        while time.monotonic() < deadline and status is None:
            drivers.frames.recv(timeout=0.005)
            status = left.status(time.monotonic())
        assert status is not None and status.state is DriverState.ENABLED
    finally:
        drivers.close()
        for drive in drives:
            drive.close()
        plant.disconnect()
        other.shutdown()
        bus.shutdown()


def test_an_unknown_protocol_is_one_line_naming_the_registered_ones():
    with (
        can.Bus(interface="virtual", channel=f"f-{uuid.uuid4().hex}") as bus,
        pytest.raises(ValueError, match=r"drivers.protocol: unknown protocol 'x' .*cia402.*native"),
    ):
        make_drivers(
            replace(SECTION, protocol="x"),
            MessagePort(bus),
            PackedCodec.default(),
            torque_limit_nm=40.0,
        )
