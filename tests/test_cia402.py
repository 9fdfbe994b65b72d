"""The CiA 402 adapter against the emulated drive, over python-can's virtual bus.

Each test gets its own virtual channel with two canopen Networks on it: the host's (adapter)
and the plant's (emulated drive). The virtual bus delivers on notifier threads, so tests wait
with bounded polling (``wait_for``), never with a fixed sleep.
"""

from __future__ import annotations

import math
import struct
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import canopen
import pytest
from canopen.sdo.exceptions import SdoAbortedError
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.drivers import cia402_od as p
from hal.drivers.base import DriverError, DriverFault, DriverSide, DriverState, DriverStatus
from hal.drivers.cia402 import Cia402ConfigError, Cia402Driver
from sim_bus.cia402_drive import (
    DrivePowerState,
    EmulatedCia402Drive,
    build_drive_object_dictionary,
    next_power_state,
)

NODE_ID = 5
RATED_NM = 10.0
STATUS_TIMEOUT_S = 0.05
HEARTBEAT_TIMEOUT_S = 0.15
SDO_TIMEOUT_S = 0.1
WAIT_S = 2.0


def wait_for(predicate: Callable[[], bool], what: str, timeout_s: float = WAIT_S) -> None:
    """Poll ``predicate`` until true; fail the test naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.001)


def _network(channel: str) -> canopen.Network:
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.02  # short recv timeout: disconnect() returns quickly
    network.connect(interface="virtual", channel=channel)
    return network


@dataclass
class Rig:
    """Host network + adapter, plant network + emulated drive, on one virtual channel."""

    host: canopen.Network
    plant: canopen.Network
    drive: EmulatedCia402Drive | None = None
    driver: Cia402Driver | None = None
    extra_drivers: list[Cia402Driver] = field(default_factory=list)

    def attach(self, **overrides: Any) -> Cia402Driver:
        kwargs: dict[str, Any] = {
            "rated_torque_nm": RATED_NM,
            "status_timeout_s": STATUS_TIMEOUT_S,
            "heartbeat_timeout_s": HEARTBEAT_TIMEOUT_S,
            "sdo_timeout_s": SDO_TIMEOUT_S,
        }
        kwargs.update(overrides)
        node_id = kwargs.pop("node_id", NODE_ID)
        driver = Cia402Driver(DriverSide.LEFT, self.host, node_id, **kwargs)
        self.extra_drivers.append(driver)
        self.driver = driver
        return driver

    @property
    def adapter(self) -> Cia402Driver:
        assert self.driver is not None
        return self.driver

    @property
    def emulated(self) -> EmulatedCia402Drive:
        assert self.drive is not None
        return self.drive

    def enable(self, driver: Cia402Driver | None = None) -> DriverStatus:
        """One enable step per SYNC cycle (the adapter never waits) until the TPDO reports
        ENABLED; fails after eight cycles."""
        driver = driver if driver is not None else self.adapter
        for _ in range(8):
            driver.enable(time.monotonic())
            status = self.sync_cycle(driver=driver)
            if status is not None and status.state is DriverState.ENABLED:
                return status
        pytest.fail("drive not ENABLED after 8 enable steps")

    def reset_fault(self) -> DriverStatus | None:
        """The fault-reset levels FaultResetSequence sends: low, high, low (one SYNC each)."""
        status = None
        for step in (self.adapter.disable, self.adapter.reset_fault, self.adapter.disable):
            step(time.monotonic())
            status = self.sync_cycle()
        return status

    def sync_cycle(
        self, now: float | None = None, driver: Cia402Driver | None = None
    ) -> DriverStatus | None:
        """SYNC, wait for the TPDO it triggers, return the status at ``now``."""
        driver = driver if driver is not None else self.adapter
        before = driver.received_status_count
        self.host.sync.transmit()
        wait_for(lambda: driver.received_status_count > before, "TPDO after SYNC")
        return driver.status(time.monotonic() if now is None else now)


def wait_alive(driver: Cia402Driver) -> None:
    """Until the first OPERATIONAL heartbeat (the drive's timer thread sends it)."""
    wait_for(lambda: driver.heartbeat_state(time.monotonic()) == "alive", "OPERATIONAL heartbeat")


@pytest.fixture
def rig() -> Iterator[Rig]:
    channel = f"cia402-{uuid.uuid4().hex}"
    setup = Rig(host=_network(channel), plant=_network(channel))
    yield setup
    for driver in setup.extra_drivers:
        driver.close()
    if setup.drive is not None:
        setup.drive.close()
    setup.host.disconnect()
    setup.plant.disconnect()


@pytest.fixture
def running(rig: Rig) -> Rig:
    """A rig with the emulated drive present and the adapter started."""
    rig.drive = EmulatedCia402Drive(rig.plant, NODE_ID, rated_torque_nm=RATED_NM)
    wait_alive(rig.attach())
    return rig


def sdo_value(rig: Rig, index: int, subindex: int = 0) -> int:
    """Read the drive's object through the host's SDO client (ordered after earlier frames)."""
    var = rig.adapter.node.object_dictionary.get_variable(index, subindex)
    assert var is not None
    return var.decode_raw(rig.adapter.node.sdo.upload(index, subindex))


# --- start-up ---------------------------------------------------------------------------------


def test_start_up_maps_pdos_sets_cst_and_starts_the_node(running: Rig) -> None:
    drive = running.emulated.node
    assert [drive.sdo[0x1600][sub].raw for sub in range(3)] == [2, 0x60400010, 0x60710010]
    assert [drive.sdo[0x1A00][sub].raw for sub in range(4)] == [
        3,
        0x60410010,
        0x60770010,
        0x603F0010,
    ]
    assert drive.sdo[0x1400][2].raw == 1 and drive.sdo[0x1800][2].raw == 1  # every SYNC
    assert drive.sdo[0x1400][1].raw == 0x200 + NODE_ID
    assert drive.sdo[0x1800][1].raw == 0x180 + NODE_ID
    assert drive.sdo[0x6060].raw == p.MODE_CYCLIC_SYNC_TORQUE
    assert drive.sdo[0x1017].raw == int(HEARTBEAT_TIMEOUT_S * 1000 / 3)  # was 0
    assert running.emulated.nmt_state == "OPERATIONAL"
    assert running.adapter.rated_torque_nm == pytest.approx(RATED_NM)
    status = running.sync_cycle()
    assert status is not None and status.state is DriverState.DISABLED
    assert running.adapter.is_fresh(time.monotonic())


def test_a_heartbeat_period_already_short_enough_is_kept(rig: Rig) -> None:
    rig.drive = EmulatedCia402Drive(rig.plant, NODE_ID, heartbeat_period_ms=20)
    rig.attach()
    assert rig.emulated.node.sdo[0x1017].raw == 20


def test_absent_drive_fails_fast_with_driver_error(rig: Rig) -> None:
    started = time.monotonic()
    with pytest.raises(DriverError, match=r"node 5 .*0x1000"):
        rig.attach(sdo_timeout_s=0.05)
    assert time.monotonic() - started < 0.5
    assert NODE_ID not in rig.host  # cleaned up: a later attempt may use the id again
    rig.drive = EmulatedCia402Drive(rig.plant, NODE_ID)
    wait_alive(rig.attach())
    assert rig.emulated.nmt_state == "OPERATIONAL"


def test_a_device_that_is_not_cia402_is_refused(rig: Rig) -> None:
    rig.drive = EmulatedCia402Drive(rig.plant, NODE_ID, device_type=0x0000_0191)
    with pytest.raises(DriverError, match="0x00000191, not a CiA 402"):
        rig.attach()


def test_rated_torque_disagreeing_with_0x6076_is_refused(rig: Rig) -> None:
    rig.drive = EmulatedCia402Drive(rig.plant, NODE_ID, rated_torque_nm=RATED_NM)
    with pytest.raises(Cia402ConfigError, match="0x6076 = 10000 mN·m"):
        rig.attach(rated_torque_nm=12.0)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("status_timeout_s", -1.0, "status_timeout_s"),
        ("sdo_timeout_s", math.nan, "sdo_timeout_s"),
        ("node_id", 0, "node_id"),
        ("torque_limit_nm", 400.0, "INTEGER16 full scale"),
        ("object_dictionary", "/nonexistent/drive.eds", "/nonexistent/drive.eds"),
    ],
)
def test_bad_settings_are_refused_naming_the_key(
    rig: Rig, key: str, value: object, message: str
) -> None:
    rig.drive = EmulatedCia402Drive(rig.plant, NODE_ID)
    with pytest.raises(Cia402ConfigError, match=message):
        rig.attach(**{key: value})


def test_vendor_eds_file_can_describe_the_drive(rig: Rig, tmp_path: Path) -> None:
    eds = tmp_path / "drive.eds"
    dictionary = build_drive_object_dictionary(
        NODE_ID, rated_torque_mnm=10_000, heartbeat_period_ms=0
    )
    canopen.export_od(dictionary, str(eds))
    rig.drive = EmulatedCia402Drive(rig.plant, NODE_ID)
    wait_alive(rig.attach(object_dictionary=eds))
    rig.enable()
    assert rig.emulated.power_state is DrivePowerState.OPERATION_ENABLED


# --- state machine ----------------------------------------------------------------------------


def test_enable_walks_the_state_machine_one_step_per_sync(running: Rig) -> None:
    running.sync_cycle()  # the adapter steps from the state the latest TPDO reports
    seen = []
    for _ in range(4):
        running.adapter.enable(time.monotonic())
        status = running.sync_cycle()  # the step acts at the SYNC, its TPDO reports it
        assert status is not None
        seen.append(running.emulated.power_state)
    assert seen == [
        DrivePowerState.READY_TO_SWITCH_ON,
        DrivePowerState.SWITCHED_ON,
        DrivePowerState.OPERATION_ENABLED,
        DrivePowerState.OPERATION_ENABLED,  # already enabled: it stays
    ]
    assert status.state is DriverState.ENABLED and status.faults == DriverFault.NONE


def test_disable_zeroes_torque_and_switches_the_power_stage_off(running: Rig) -> None:
    running.enable()
    running.adapter.set_torque(2.0, time.monotonic())
    running.sync_cycle()
    assert running.emulated.applied_torque_nm == pytest.approx(2.0)
    running.adapter.disable(time.monotonic())
    status = running.sync_cycle()  # the RPDO acts at this SYNC
    assert running.emulated.power_state is DrivePowerState.SWITCH_ON_DISABLED
    assert running.emulated.applied_torque_nm == 0.0
    assert status is not None and status.state is DriverState.DISABLED
    assert status.measured_torque_nm == 0.0
    assert running.emulated.target_torque_permille == 0


# --- torque -----------------------------------------------------------------------------------


def test_torque_by_rpdo_acts_at_sync_with_per_mille_scaling(running: Rig) -> None:
    running.enable()
    running.adapter.set_torque(2.5, time.monotonic())
    assert sdo_value(running, p.TARGET_TORQUE) == 0  # RPDO received, waits for SYNC (CST)
    status = running.sync_cycle()
    assert running.emulated.target_torque_permille == 250
    assert running.emulated.applied_torque_nm == pytest.approx(2.5)
    assert status is not None and status.measured_torque_nm == pytest.approx(2.5)
    running.adapter.set_torque(-0.0125, time.monotonic())  # rounds to -1 ‰
    running.sync_cycle()
    assert running.emulated.target_torque_permille == -1


def test_torque_is_refused_unless_enabled_and_not_applied_by_the_drive(running: Rig) -> None:
    with pytest.raises(DriverError, match="while not enabled"):
        running.adapter.set_torque(3.0, time.monotonic())
    running.adapter.set_torque(0.0, time.monotonic())  # zero keeps the RPDO stream alive
    running.sync_cycle()
    assert running.emulated.applied_torque_nm == 0.0
    running.enable()
    running.adapter.set_torque(3.0, time.monotonic())
    running.emulated.inject_fault(0x2310)  # the drive leaves OPERATION ENABLED
    running.sync_cycle()
    assert running.emulated.target_torque_permille == 300
    assert running.emulated.applied_torque_nm == 0.0


def test_gear_ratio_and_reversed_motor_scale_and_flip_torque(rig: Rig) -> None:
    rig.drive = EmulatedCia402Drive(rig.plant, NODE_ID, rated_torque_nm=RATED_NM)
    rig.attach(
        rated_torque_nm=2 * RATED_NM, gear_ratio=2.0, reverse_direction=True, torque_limit_nm=30.0
    )
    wait_alive(rig.adapter)
    rig.enable()
    rig.adapter.set_torque(5.0, time.monotonic())
    status = rig.sync_cycle()
    assert rig.emulated.target_torque_permille == -250
    assert rig.emulated.applied_torque_nm == pytest.approx(-2.5)  # motor shaft
    assert status is not None and status.measured_torque_nm == pytest.approx(5.0)  # wheel


@pytest.mark.parametrize("torque", [3.0001, -3.5, math.nan, math.inf])
def test_torque_beyond_the_limit_is_refused_and_not_sent(rig: Rig, torque: float) -> None:
    rig.drive = EmulatedCia402Drive(rig.plant, NODE_ID, rated_torque_nm=RATED_NM)
    driver = rig.attach(torque_limit_nm=3.0)
    wait_alive(driver)
    rig.enable()
    driver.set_torque(3.0, time.monotonic())  # at the limit: accepted
    rig.sync_cycle()
    with pytest.raises(DriverError, match="torque"):
        driver.set_torque(torque, time.monotonic())
    rig.sync_cycle()
    assert rig.emulated.target_torque_permille == 300


def test_left_and_right_drives_share_a_bus_without_crosstalk(rig: Rig) -> None:
    left = EmulatedCia402Drive(rig.plant, 1, rated_torque_nm=RATED_NM)
    right = EmulatedCia402Drive(rig.plant, 2, rated_torque_nm=RATED_NM)
    try:
        left_driver = rig.attach(node_id=1)
        right_driver = Cia402Driver(
            DriverSide.RIGHT,
            rig.host,
            2,
            rated_torque_nm=RATED_NM,
            status_timeout_s=STATUS_TIMEOUT_S,
            heartbeat_timeout_s=HEARTBEAT_TIMEOUT_S,
            sdo_timeout_s=SDO_TIMEOUT_S,
        )
        rig.extra_drivers.append(right_driver)
        for driver in (left_driver, right_driver):
            wait_alive(driver)
        for _ in range(8):  # both step together: one SYNC serves both drives
            if left.power_state is right.power_state is DrivePowerState.OPERATION_ENABLED:
                break
            for driver in (left_driver, right_driver):
                driver.enable(time.monotonic())
            seen = right_driver.received_status_count
            rig.sync_cycle()
            wait_for(lambda: right_driver.received_status_count > seen, "right TPDO")  # noqa: B023
        assert left.power_state is right.power_state is DrivePowerState.OPERATION_ENABLED
        left_driver.set_torque(1.0, time.monotonic())
        right_driver.set_torque(-4.0, time.monotonic())
        before = right_driver.received_status_count
        rig.sync_cycle()
        wait_for(lambda: right_driver.received_status_count > before, "right TPDO")
        assert left.applied_torque_nm == pytest.approx(1.0)
        assert right.applied_torque_nm == pytest.approx(-4.0)
        right_status = right_driver.status(time.monotonic())
        assert right_status is not None and right_status.side is DriverSide.RIGHT
        assert right_status.measured_torque_nm == pytest.approx(-4.0)
    finally:
        for driver in rig.extra_drivers:
            driver.close()
        rig.extra_drivers.clear()
        left.close()
        right.close()


# --- faults -----------------------------------------------------------------------------------


def test_injected_fault_is_reported_and_reset_fault_recovers(running: Rig) -> None:
    running.enable()
    running.adapter.set_torque(1.0, time.monotonic())
    running.sync_cycle()
    running.emulated.inject_fault(0x2310)  # continuous over-current
    status = running.sync_cycle()
    assert status is not None
    assert status.state is DriverState.FAULT
    assert status.error_code == 0x2310
    assert status.faults == DriverFault.OVER_CURRENT
    assert status.measured_torque_nm == 0.0 and running.emulated.applied_torque_nm == 0.0
    with pytest.raises(DriverError, match="0x2310"):
        running.adapter.enable(time.monotonic())
    status = running.reset_fault()
    assert running.emulated.power_state is DrivePowerState.SWITCH_ON_DISABLED
    assert status is not None
    assert status.state is DriverState.DISABLED and status.faults == DriverFault.NONE
    assert status.error_code == 0
    running.enable()
    assert running.emulated.power_state is DrivePowerState.OPERATION_ENABLED


def test_reset_fault_fails_while_the_cause_persists(running: Rig) -> None:
    running.emulated.inject_fault(0x4310, persistent=True)  # drive over-temperature
    status = running.sync_cycle()
    assert status is not None and status.faults == DriverFault.OVER_TEMPERATURE
    status = running.reset_fault()  # the edge comes, the cause stays: still FAULT
    assert status is not None and status.state is DriverState.FAULT
    assert status.error_code == 0x4310
    assert running.emulated.power_state is DrivePowerState.FAULT
    running.emulated.clear_fault_cause()
    status = running.reset_fault()
    assert status is not None and status.state is DriverState.DISABLED
    assert running.emulated.power_state is DrivePowerState.SWITCH_ON_DISABLED


def test_emulated_fault_reset_acts_on_the_rising_edge_only(running: Rig) -> None:
    sdo = running.adapter.node.sdo
    running.emulated.inject_fault(0x2310)
    sdo.download(p.CONTROLWORD, 0, struct.pack("<H", 0x80))
    assert running.emulated.power_state is DrivePowerState.SWITCH_ON_DISABLED
    running.emulated.inject_fault(0x2310)
    sdo.download(p.CONTROLWORD, 0, struct.pack("<H", 0x80))  # bit 7 stayed high: no edge
    assert running.emulated.power_state is DrivePowerState.FAULT
    running.adapter.reset_fault(time.monotonic())  # bit 7 still high by RPDO: no edge
    running.sync_cycle()
    assert running.emulated.power_state is DrivePowerState.FAULT
    running.reset_fault()  # low, high, low: the edge
    assert running.emulated.power_state is DrivePowerState.SWITCH_ON_DISABLED


def test_fault_with_an_unknown_code_is_internal(running: Rig) -> None:
    running.emulated.inject_fault(0x5530)
    status = running.sync_cycle()
    assert status is not None and status.faults == DriverFault.INTERNAL
    assert status.error_code == 0x5530


@pytest.mark.parametrize(
    ("code", "fault"),
    [
        (0x0000, DriverFault.NONE),
        (0x2310, DriverFault.OVER_CURRENT),
        (0x2320, DriverFault.OVER_CURRENT),
        (0x3110, DriverFault.OVER_VOLTAGE),
        (0x3210, DriverFault.OVER_VOLTAGE),
        (0x3120, DriverFault.UNDER_VOLTAGE),
        (0x3220, DriverFault.UNDER_VOLTAGE),
        (0x4210, DriverFault.OVER_TEMPERATURE),
        (0x4310, DriverFault.OVER_TEMPERATURE),
        (0x8130, DriverFault.COMMAND_TIMEOUT),
        (0x8250, DriverFault.COMMAND_TIMEOUT),
        (0x8210, DriverFault.COMMAND_REJECTED),
        (0x3100, DriverFault.INTERNAL),
        (0x4120, DriverFault.INTERNAL),
        (0xFF01, DriverFault.INTERNAL),
    ],
)
def test_error_code_mapping(code: int, fault: DriverFault) -> None:
    assert p.fault_of_error_code(code) == fault


def test_error_code_outside_uint16_is_refused() -> None:
    with pytest.raises(ValueError, match="0x603F"):
        p.fault_of_error_code(0x1_0000)


# --- freshness and heartbeat ------------------------------------------------------------------


def test_status_is_stamped_with_the_callers_time_and_goes_stale(running: Rig) -> None:
    status = running.sync_cycle(now=200.0)
    assert status is not None and status.timestamp == 200.0
    assert running.adapter.is_fresh(200.0 + 0.9 * STATUS_TIMEOUT_S)
    assert running.adapter.status(200.0 + STATUS_TIMEOUT_S + 1e-3) is None
    assert not running.adapter.is_fresh(200.0 + STATUS_TIMEOUT_S + 1e-3)


def test_lost_heartbeat_is_reported_within_the_timeout(running: Rig) -> None:
    running.enable()
    assert running.adapter.is_fresh(time.monotonic())
    period_s = running.emulated.node.sdo[0x1017].raw / 1000.0
    running.emulated.stop_heartbeat()
    stopped = time.monotonic()

    def lost() -> bool:
        running.sync_cycle()  # TPDOs keep coming: only the heartbeat is missing
        return not running.adapter.is_fresh(time.monotonic())

    wait_for(lost, "is_fresh() False after the heartbeat stopped")
    elapsed = time.monotonic() - stopped
    assert HEARTBEAT_TIMEOUT_S - period_s - 0.01 < elapsed < HEARTBEAT_TIMEOUT_S + 0.3
    status = running.adapter.status(time.monotonic())
    assert status is not None and DriverFault.HEARTBEAT_LOST in status.faults
    with pytest.raises(DriverError, match="heartbeat lost"):
        running.adapter.enable(time.monotonic())
    running.emulated.resume_heartbeat()
    wait_for(lambda: not running.adapter.heartbeat_lost(time.monotonic()), "heartbeat back")


def test_nmt_stop_disables_the_drive_and_counts_as_lost(running: Rig) -> None:
    running.enable()
    running.adapter.set_torque(1.0, time.monotonic())
    running.sync_cycle()
    running.adapter.node.nmt.state = "STOPPED"
    wait_for(
        lambda: running.adapter.heartbeat_lost(time.monotonic()), "heartbeat reporting STOPPED"
    )
    assert running.emulated.power_state is DrivePowerState.SWITCH_ON_DISABLED
    assert running.emulated.applied_torque_nm == 0.0
    assert not running.adapter.is_fresh(time.monotonic())


# --- the emulated drive and the profile, checked against each other ---------------------------

#: Statusword bits outside the state coding, which a drive may set freely: bits 4 and 7-15,
#: and bit 5 for the states coded on bits 0-3 and 6 only.
_CODED_WITHOUT_BIT5 = {
    DrivePowerState.NOT_READY_TO_SWITCH_ON,
    DrivePowerState.SWITCH_ON_DISABLED,
    DrivePowerState.FAULT_REACTION_ACTIVE,
    DrivePowerState.FAULT,
}


def _free_bits(state: DrivePowerState) -> int:
    return 0xFF90 | (0x20 if state in _CODED_WITHOUT_BIT5 else 0)


@settings(max_examples=200, deadline=None)
@given(state=st.sampled_from(list(DrivePowerState)), extra=st.integers(0, 0xFFFF))
def test_host_decoding_matches_the_drives_state_coding(state: DrivePowerState, extra: int) -> None:
    statusword = state.value | (extra & _free_bits(state))
    assert p.decode_statusword(statusword).name == state.name


@pytest.mark.parametrize("statusword", [0x0001, 0x0003, 0x0025, 0x0061, 0x1_0000])
def test_statusword_coding_no_state_is_refused(statusword: int) -> None:
    with pytest.raises(p.InvalidStatuswordError):
        p.decode_statusword(statusword)


_S = DrivePowerState


@pytest.mark.parametrize(
    ("state", "controlword", "expected"),
    [
        (_S.SWITCH_ON_DISABLED, 0x06, _S.READY_TO_SWITCH_ON),  # 2
        (_S.READY_TO_SWITCH_ON, 0x07, _S.SWITCHED_ON),  # 3
        (_S.SWITCHED_ON, 0x0F, _S.OPERATION_ENABLED),  # 4
        (_S.OPERATION_ENABLED, 0x07, _S.SWITCHED_ON),  # 5
        (_S.SWITCHED_ON, 0x06, _S.READY_TO_SWITCH_ON),  # 6
        (_S.READY_TO_SWITCH_ON, 0x00, _S.SWITCH_ON_DISABLED),  # 7
        (_S.OPERATION_ENABLED, 0x06, _S.READY_TO_SWITCH_ON),  # 8
        (_S.OPERATION_ENABLED, 0x00, _S.SWITCH_ON_DISABLED),  # 9
        (_S.SWITCHED_ON, 0x02, _S.SWITCH_ON_DISABLED),  # 10
        (_S.OPERATION_ENABLED, 0x02, _S.QUICK_STOP_ACTIVE),  # 11
        (_S.QUICK_STOP_ACTIVE, 0x00, _S.SWITCH_ON_DISABLED),  # 12
        (_S.QUICK_STOP_ACTIVE, 0x0F, _S.OPERATION_ENABLED),  # 16
        (_S.READY_TO_SWITCH_ON, 0x0F, _S.OPERATION_ENABLED),  # 3 + 4
        (_S.SWITCH_ON_DISABLED, 0x0F, _S.SWITCH_ON_DISABLED),  # no transition
        (_S.FAULT, 0x0F, _S.FAULT),  # only a fault reset leaves FAULT
        (_S.OPERATION_ENABLED, 0x8F, _S.OPERATION_ENABLED),  # bit 7 set: no command
    ],
)
def test_emulated_state_machine_transitions(
    state: DrivePowerState, controlword: int, expected: DrivePowerState
) -> None:
    assert next_power_state(state, controlword) is expected


def test_host_and_drive_object_dictionaries_agree() -> None:
    drive = build_drive_object_dictionary(1, rated_torque_mnm=1000, heartbeat_period_ms=0)
    p.check_required_objects(drive)
    p.check_required_objects(p.build_host_object_dictionary())
    for index in (p.TARGET_TORQUE, p.TORQUE_ACTUAL, p.MOTOR_RATED_TORQUE):
        host_var = p.build_host_object_dictionary().get_variable(index)
        drive_var = drive.get_variable(index)
        assert host_var is not None and drive_var is not None
        assert host_var.data_type == drive_var.data_type
    del drive[p.TORQUE_ACTUAL]
    with pytest.raises(p.ObjectDictionaryMismatchError, match="0x6077"):
        p.check_required_objects(drive)


def test_drive_refuses_remapping_a_valid_pdo_or_overlong_maps(running: Rig) -> None:
    sdo = running.adapter.node.sdo
    with pytest.raises(SdoAbortedError) as refused:
        sdo.download(0x1A00, 1, struct.pack("<L", 0x60410010))
    assert refused.value.code == 0x08000022  # TPDO 1 still valid
    sdo.download(0x1800, 1, struct.pack("<L", 0x8000_0000 | 0x180 + NODE_ID))
    sdo.download(0x1A00, 0, b"\x00")
    for sub in range(1, 6):
        sdo.download(0x1A00, sub, struct.pack("<L", 0x60410010))
    with pytest.raises(SdoAbortedError) as too_long:
        sdo.download(0x1A00, 0, b"\x05")  # 5 × 16 bit > 64 bit
    assert too_long.value.code == 0x06040042
    with pytest.raises(SdoAbortedError) as not_mappable:
        sdo.download(0x1A00, 1, struct.pack("<L", 0x60760020))  # rated torque
    assert not_mappable.value.code == 0x06040041


# --- issue 12: the emulated drive supervises its commands and the E-stop chain ----------------


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_emulated_drive_latches_an_rpdo_timeout_and_a_fault_reset_clears_it(running: Rig) -> None:
    clock = FakeClock()
    running.emulated.clock = clock
    running.adapter.node.sdo.download(p.RPDO1_COMMUNICATION, 5, struct.pack("<H", 50))  # 50 ms
    running.enable()
    running.adapter.set_torque(2.0, time.monotonic())
    running.sync_cycle()
    clock.t += 0.049
    running.emulated.check_timeouts()
    assert running.emulated.power_state is DrivePowerState.OPERATION_ENABLED
    clock.t += 0.002  # 51 ms without an RPDO: the host stalled
    running.emulated.check_timeouts()
    assert running.emulated.power_state is DrivePowerState.FAULT
    assert running.emulated.error_code == 0x8250 and running.emulated.applied_torque_nm == 0.0
    status = running.sync_cycle()
    assert status is not None and status.state is DriverState.FAULT
    assert status.faults == DriverFault.COMMAND_TIMEOUT
    running.reset_fault()  # controlword bit 7 rising edge
    assert running.emulated.power_state is DrivePowerState.SWITCH_ON_DISABLED
    running.enable()  # monitoring restarts at enable: no stale timeout
    assert running.emulated.power_state is DrivePowerState.OPERATION_ENABLED


def test_emulated_drive_without_an_event_timer_never_times_out(running: Rig) -> None:
    clock = FakeClock()
    running.emulated.clock = clock
    running.enable()
    clock.t += 60.0
    running.emulated.check_timeouts()
    assert running.emulated.power_state is DrivePowerState.OPERATION_ENABLED


def test_emulated_drive_switches_off_on_estop_silence_and_re_enables_after_it(
    running: Rig,
) -> None:
    clock = FakeClock()
    running.emulated.clock = clock
    running.emulated.on_estop(False)
    running.enable()
    running.adapter.set_torque(3.0, time.monotonic())
    running.sync_cycle()
    assert running.emulated.applied_torque_nm == pytest.approx(3.0, abs=0.01)
    clock.t += 0.301  # no E-stop input for 3 of its cycles: safe torque off
    running.emulated.check_timeouts()
    assert running.emulated.safe_torque_off
    assert running.emulated.power_state is DrivePowerState.SWITCH_ON_DISABLED
    assert running.emulated.applied_torque_nm == 0.0
    for _ in range(4):  # the power stage stays off meanwhile, however often enable steps
        running.adapter.enable(time.monotonic())
        status = running.sync_cycle()
        assert status is not None and status.state is DriverState.DISABLED
    running.emulated.on_estop(False)  # the chain is back and released
    running.enable()
    assert running.emulated.power_state is DrivePowerState.OPERATION_ENABLED


def test_emulated_drive_switches_off_at_once_on_an_active_estop(running: Rig) -> None:
    running.enable()
    running.emulated.on_estop(True)
    assert running.emulated.power_state is DrivePowerState.SWITCH_ON_DISABLED
    assert running.emulated.safe_torque_off
