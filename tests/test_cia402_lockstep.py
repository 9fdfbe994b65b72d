"""The CiA 402 adapter against the emulated drive device in single-threaded lockstep.

No notifier thread and no timer: the host network is fed by :class:`SynchronousFeed` on a
lockstep bus, the drive is a :class:`Cia402DriveDevice` whose frames a small handler passes on
inside the host's send, and time is a number the test advances. Every step is deterministic:
the adapter moves the power state machine one transition per SYNC, by RPDO only.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass, field

import can
import canopen
import pytest

from firmware_py.safety.fault_reset import FaultResetSequence, ResetPhase
from hal.drivers.base import DriverError, DriverFault, DriverSide, DriverState, DriverStatus
from hal.drivers.canopen_feed import SynchronousFeed
from hal.drivers.cia402 import Cia402Driver, build_drivers, consumed_cob_ids
from hal.frame_port import MessagePort, frame_of
from hal.packed import PackedCodec, to_message
from sim_bus.cia402_drive import DrivePowerState
from sim_bus.devices.cia402_device import Cia402DriveDevice
from ssmp_config.schema import DriversSection

NODE_ID = 3
RATED_NM = 40.0
PERIOD_S = 0.002
HEARTBEAT_TIMEOUT_S = 0.15
SDO_REQUEST = 0x600 + NODE_ID
RPDO1 = 0x200 + NODE_ID
_CHANNELS = itertools.count()
CODEC = PackedCodec.default()  # what the node would pass; the CiA 402 device reads raw frames


@dataclass
class Rig:
    """Host bus + feed + adapter; the drive device answers inside the host's sends."""

    host_bus: can.BusABC
    drive_bus: can.BusABC
    device: Cia402DriveDevice
    feed: SynchronousFeed
    driver: Cia402Driver | None = None
    now: float = 0.0
    sent_ids: list[tuple[int, int]] = field(default_factory=list)  # (id, syncs so far)
    syncs: int = 0

    def _on_frame(self, msg: can.Message) -> None:
        self.sent_ids.append((msg.arbitration_id, self.syncs))
        now_us = round(self.now * 1e6)
        if msg.arbitration_id == 0x080:
            self.device.on_sync(now_us)
        elif msg.arbitration_id in self.device.frame_ids(CODEC):
            self.device.on_frame(frame_of(msg), CODEC, now_us)
        self.flush()

    def flush(self) -> None:
        for out in self.device.take_outgoing():
            self.drive_bus.send(to_message(out))

    def attach(self) -> Cia402Driver:
        network = canopen.Network()
        self.feed.attach(network)
        self.driver = Cia402Driver(
            DriverSide.LEFT,
            network,
            NODE_ID,
            rated_torque_nm=RATED_NM,
            status_timeout_s=0.05,
            heartbeat_timeout_s=HEARTBEAT_TIMEOUT_S,
            sdo_timeout_s=0.1,
        )
        return self.driver

    @property
    def adapter(self) -> Cia402Driver:
        assert self.driver is not None
        return self.driver

    def cycle(self) -> DriverStatus | None:
        """One control period: time on, SYNC (the drive applies the RPDO, answers by TPDO),
        the device's timers (heartbeat), the host reads; the status at the new time."""
        self.now += PERIOD_S
        self.syncs += 1
        self.device.update(round(self.now * 1e6))
        self.flush()
        self.host_bus.send(can.Message(arbitration_id=0x080, data=bytes(8), is_extended_id=False))
        while self.feed.recv(0.0) is not None:
            pass
        return self.adapter.status(self.now)


@pytest.fixture
def rig() -> Iterator[Rig]:
    channel = f"cia402-lockstep-{next(_CHANNELS)}"
    host_bus = can.Bus(interface="lockstep", channel=channel)
    drive_bus = can.Bus(interface="lockstep", channel=channel)
    device = Cia402DriveDevice(
        "L",
        node_id=NODE_ID,
        rated_torque_nm=RATED_NM,
        torque_limit_nm=RATED_NM,
        estop_timeout_s=0.3,
    )
    setup = Rig(
        host_bus, drive_bus, device, SynchronousFeed(host_bus, consumed_cob_ids((NODE_ID,)))
    )
    drive_bus.answer_with(setup._on_frame)
    setup.flush()  # boot-up
    yield setup
    if setup.driver is not None:
        setup.driver.close()
    device.close()
    host_bus.shutdown()
    drive_bus.shutdown()


@pytest.fixture
def started(rig: Rig) -> Rig:
    rig.attach()
    rig.cycle()  # the first SYNC: TPDO and the OPERATIONAL heartbeat
    return rig


def enable(rig: Rig) -> list[DrivePowerState]:
    states = []
    for _ in range(3):
        rig.adapter.enable(rig.now)
        rig.cycle()
        states.append(rig.device.drive.power_state)
    return states


def test_start_up_configures_by_sdo_and_returns_without_waiting_for_a_heartbeat(rig: Rig) -> None:
    driver = rig.attach()  # single thread: a heartbeat wait here would never return
    assert rig.device.drive.nmt_state == "OPERATIONAL"
    assert any(frame_id == SDO_REQUEST for frame_id, _ in rig.sent_ids)
    assert driver.status(rig.now) is None  # no TPDO, no OPERATIONAL heartbeat yet
    assert driver.heartbeat_state(rig.now) == "awaited"
    status = rig.cycle()
    assert driver.heartbeat_state(rig.now) == "alive"
    assert status is not None and status.state is DriverState.DISABLED


def test_each_enable_call_is_one_transition_at_the_next_sync(started: Rig) -> None:
    assert enable(started) == [
        DrivePowerState.READY_TO_SWITCH_ON,
        DrivePowerState.SWITCHED_ON,
        DrivePowerState.OPERATION_ENABLED,
    ]
    status = started.adapter.status(started.now)
    assert status is not None and status.state is DriverState.ENABLED
    started.adapter.enable(started.now)  # enabled: it stays
    started.cycle()
    assert started.device.drive.power_state is DrivePowerState.OPERATION_ENABLED


def test_an_enable_step_does_not_act_before_the_sync(started: Rig) -> None:
    started.adapter.enable(started.now)
    assert started.device.drive.power_state is DrivePowerState.SWITCH_ON_DISABLED
    started.cycle()
    assert started.device.drive.power_state is DrivePowerState.READY_TO_SWITCH_ON


def test_quick_stop_active_is_left_by_disable_voltage_then_enabled_again(started: Rig) -> None:
    enable(started)
    started.device.drive.node.sdo[0x6040].raw = 0x0002  # somebody commanded quick stop
    assert started.device.drive.power_state is DrivePowerState.QUICK_STOP_ACTIVE
    started.cycle()
    started.adapter.enable(started.now)  # QUICK STOP ACTIVE -> disable voltage
    started.cycle()
    assert started.device.drive.power_state is DrivePowerState.SWITCH_ON_DISABLED
    assert enable(started)[-1] is DrivePowerState.OPERATION_ENABLED


def test_torque_applies_at_the_sync_after_the_rpdo_and_disable_stops_it(started: Rig) -> None:
    enable(started)
    started.adapter.set_torque(12.5, started.now)
    assert started.device.applied_torque_nm == 0.0  # CST: waits for SYNC
    status = started.cycle()
    assert started.device.applied_torque_nm == pytest.approx(12.5, abs=0.04)
    assert status is not None and status.measured_torque_nm == pytest.approx(12.5, abs=0.04)
    started.adapter.disable(started.now)
    status = started.cycle()
    assert started.device.applied_torque_nm == 0.0
    assert status is not None and status.state is DriverState.DISABLED


def test_fault_reset_is_the_rising_edge_of_controlword_bit_7(started: Rig) -> None:
    enable(started)
    started.device.inject_fault("over_current")
    status = started.cycle()
    assert status is not None and status.state is DriverState.FAULT
    assert status.faults == DriverFault.OVER_CURRENT
    with pytest.raises(DriverError, match="0x2310"):
        started.adapter.enable(started.now)
    sequence = FaultResetSequence(pulse_s=0.004, timeout_s=0.1)
    sequence.begin(started.now)
    controlwords = []
    while sequence.active:
        status = started.adapter.status(started.now)
        faulted = status is not None and status.state is DriverState.FAULT
        levels = sequence.step(started.now, (faulted, False), (status is not None, True))
        if levels[0]:
            started.adapter.reset_fault(started.now)
        else:
            started.adapter.disable(started.now)
        controlwords.append(started.adapter.node.rpdo[1][0x6040].raw)
        started.cycle()
    assert sequence.phase is ResetPhase.DONE
    assert controlwords[0] == 0x0000 and 0x0080 in controlwords  # low first, then the edge
    assert started.device.drive.power_state is DrivePowerState.SWITCH_ON_DISABLED
    assert enable(started)[-1] is DrivePowerState.OPERATION_ENABLED


def test_a_fault_reset_while_the_cause_lasts_fails_naming_the_drive(started: Rig) -> None:
    started.device.inject_fault("over_temperature", duration_s=10.0)
    started.cycle()
    sequence = FaultResetSequence(pulse_s=0.004, timeout_s=0.05)
    sequence.begin(started.now)
    while sequence.active:
        status = started.adapter.status(started.now)
        faulted = status is not None and status.state is DriverState.FAULT
        levels = sequence.step(started.now, (faulted, False), (status is not None, True))
        (started.adapter.reset_fault if levels[0] else started.adapter.disable)(started.now)
        started.cycle()
    assert sequence.phase is ResetPhase.FAILED
    assert sequence.failure is not None and "left drive still reports FAULT" in sequence.failure


def test_no_sdo_request_after_start_up(started: Rig) -> None:
    after_start = len(started.sent_ids)
    enable(started)
    started.adapter.set_torque(3.0, started.now)
    started.cycle()
    started.device.inject_fault("over_current")
    started.cycle()
    started.adapter.reset_fault(started.now)
    started.cycle()
    started.adapter.disable(started.now)
    started.cycle()
    later = {frame_id for frame_id, _ in started.sent_ids[after_start:]}
    assert SDO_REQUEST not in later
    assert RPDO1 in later
    with pytest.raises(DriverError, match="SDO 0x6041:00 refused after start-up"):
        started.adapter._sdo_read(0x6041)


def test_a_drive_that_never_sends_an_operational_heartbeat_is_lost_after_the_timeout(
    rig: Rig,
) -> None:
    rig.device.drive.stop_heartbeat()
    rig.attach()
    rig.adapter.enable(rig.now)  # awaited: held at disable voltage, no error yet
    while rig.now < HEARTBEAT_TIMEOUT_S - PERIOD_S:
        assert rig.cycle() is None  # TPDOs come, but no status until the heartbeat does
    rig.cycle()
    rig.cycle()
    assert rig.adapter.heartbeat_state(rig.now) == "lost"
    with pytest.raises(DriverError, match="no OPERATIONAL heartbeat within heartbeat_timeout_s"):
        rig.adapter.enable(rig.now)


def test_heartbeats_come_on_the_device_clock_at_the_period_the_host_set(started: Rig) -> None:
    period_s = started.device.drive.node.sdo[0x1017].raw / 1000.0
    assert period_s == pytest.approx(HEARTBEAT_TIMEOUT_S / 3, abs=1e-3)
    seen_before = started.adapter._heartbeat_sample[0]
    for _ in range(round(1.0 / PERIOD_S)):
        started.cycle()
    heartbeats = started.adapter._heartbeat_sample[0] - seen_before
    assert heartbeats == pytest.approx(1.0 / period_s, abs=1)


def test_build_drivers_on_a_lockstep_bus_feeds_the_network_without_a_notifier() -> None:
    channel = f"cia402-build-{next(_CHANNELS)}"
    host_bus = can.Bus(interface="lockstep", channel=channel)
    drive_bus = can.Bus(interface="lockstep", channel=channel)
    devices = {
        node: Cia402DriveDevice(
            side,
            node_id=node,
            rated_torque_nm=RATED_NM,
            torque_limit_nm=RATED_NM,
            estop_timeout_s=0.3,
        )
        for side, node in (("L", 1), ("R", 2))
    }

    def answer(msg: can.Message) -> None:
        for device in devices.values():
            if msg.arbitration_id in device.frame_ids(CODEC):
                device.on_frame(frame_of(msg), CODEC, 0)
            for out in device.take_outgoing():
                drive_bus.send(to_message(out))

    drive_bus.answer_with(answer)
    section = DriversSection(
        protocol="cia402",
        left_node_id=1,
        right_node_id=2,
        rated_torque_nm=RATED_NM,
        status_timeout_s=0.05,
        heartbeat_timeout_s=HEARTBEAT_TIMEOUT_S,
        sdo_timeout_s=0.1,
    )
    drivers = build_drivers(section, MessagePort(host_bus), None, torque_limit_nm=RATED_NM)
    try:
        assert isinstance(drivers.frames, MessagePort)
        assert drivers._network.notifier is None
        assert all(d.drive.nmt_state == "OPERATIONAL" for d in devices.values())
        drive_bus.send(can.Message(arbitration_id=0x010, data=bytes(8), is_extended_id=False))
        other = drivers.frames.recv(0.0)  # a non-CANopen frame reaches the runtime
        assert other is not None and other[0] == 0x010
        assert drivers.refused_frames == (0, None)
        # a heartbeat without its state byte: canopen's handler raises; counted, not raised
        drive_bus.send(can.Message(arbitration_id=0x701, data=b"", is_extended_id=False))
        drive_bus.send(can.Message(arbitration_id=0x011, data=b"\x01", is_extended_id=False))
        after = drivers.frames.recv(0.0)  # the loop reads on past it
        assert after is not None and after[0] == 0x011
        count, latest = drivers.refused_frames
        assert count == 1 and latest is not None and latest.startswith("0x701: ")
    finally:
        drivers.close()
        for device in devices.values():
            device.close()
        host_bus.shutdown()
        drive_bus.shutdown()
