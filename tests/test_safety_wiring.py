"""Issue 12 end to end through FirmwareIO and the supervisor: each fault the bus can bring reaches
the supervisor with its own reason (flood, E-stop silence, a drive that disabled itself, a second
sender, implausible torque, a loop stall) and the tick's answers (torque ramp, drive fault reset)
go out on the bus."""

from __future__ import annotations

import dataclasses
import itertools

import can
import pytest

from firmware_py.config import load_config
from firmware_py.runtime.firmware import firmware_io
from firmware_py.runtime.io import FirmwareIO
from firmware_py.runtime.loop import TickStats
from firmware_py.safety.supervisor import FaultReason, State, Supervisor, SupervisorLimits
from hal.clock import SimClock
from hal.codec import Codec
from hal.drivers.native import FAULT_SIGNALS
from hal.frame_port import MessagePort
from hal.packed import PackedCodec
from hal.timestamps import KernelTimestamps
from tests.test_frame_timestamps import ScriptedBus

CODEC = Codec.default()
STATE_CODE = {"disabled": 0, "enabled": 1, "fault": 2}
FAULT_BITS = tuple(name for name, _ in FAULT_SIGNALS)


class RecordingBus(ScriptedBus):
    """A scripted bus that keeps what the firmware sends."""

    def __init__(self) -> None:
        super().__init__()
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def commands(self, name: str = "TorqueCommandL") -> list[dict]:
        frame_id = CODEC.frame(name).frame_id
        receiver = Codec.default()  # the drive's side: its own alive-counter state
        return [dict(receiver.decode(m).signals) for m in self.sent if m.arbitration_id == frame_id]


def _io(bus: ScriptedBus, clock: SimClock | None = None) -> FirmwareIO:
    return firmware_io(load_config(), MessagePort(bus), PackedCodec.default(), clock=clock)


def _status(io: FirmwareIO, side: str, state: str, now: float, torque: float = 0.0) -> None:
    faults = dict.fromkeys(FAULT_BITS, 0)
    faults["FaultCommandTimeout"] = int(state == "fault")
    msg = CODEC.encode(
        f"DriverStatus{side}",
        {
            "State": STATE_CODE[state],
            "MeasuredTorque": torque,
            "Temperature": 30,
            "BusVoltage": 48,
            **faults,
        },
    )
    io.port.bus.queue.append(msg)  # type: ignore[attr-defined]
    io.receive(now)


def _running() -> Supervisor:
    sup = Supervisor(SupervisorLimits())
    sup.start()
    sup.state = State.RUNNING
    return sup


def test_item1_a_flood_is_read_within_the_budget_and_ends_in_receive_flood() -> None:
    bus = ScriptedBus()
    io = _io(bus)
    spec = CODEC.frame("LocalizationPose")
    flood = [can.Message(arbitration_id=spec.frame_id, data=bytes(8)) for _ in range(10_000)]
    bus.queue.extend(flood)
    budget = io.safety.budget  # type: ignore[union-attr]
    counts = [io.receive(float(k) * 0.002) for k in range(3)]
    assert counts == [budget.max_frames] * 3  # the old drain read all 10 000 at once
    health = io.health(0.004, 0, False)
    assert health.flood_ticks == 3
    sup = _running()
    sup.update(health)
    assert sup.state is State.FAULT and sup.reason is FaultReason.RECEIVE_FLOOD
    io.receive(0.006)
    assert io.health(0.006, 0, False).flood_ticks == 4
    bus.queue.clear()
    io.receive(0.008)
    assert io.health(0.008, 0, False).flood_ticks == 0  # an emptied bus is no flood


def test_item1_the_time_budget_stops_a_drain_that_keeps_getting_frames() -> None:
    class EndlessBus(ScriptedBus):
        def __init__(self, clock: SimClock) -> None:
            super().__init__()
            self.clock = clock
            spec = CODEC.frame("LocalizationPose")
            self.msg = can.Message(arbitration_id=spec.frame_id, data=bytes(8))

        def _recv_internal(self, timeout):
            self.clock.advance(1e-4)  # one frame per 100 µs, forever: under the frame budget
            return self.msg, False

    clock = SimClock(1.0)
    io = _io(EndlessBus(clock), clock)
    budget = io.safety.budget  # type: ignore[union-attr]
    read = io.receive(1.0)
    assert 0 < read < budget.max_frames
    assert clock.now() - 1.0 <= budget.max_time_s + 1e-4
    # out of time is no flood by itself (a slow host): only the frame budget counts
    assert io.health(clock.now(), 0, False).flood_ticks == 0


def test_item2_estop_node_silent_beyond_its_dbc_timeout_is_an_active_stop() -> None:
    bus = ScriptedBus()
    io = _io(bus)
    bus.queue.append(CODEC.encode("EStop", {"Active": 0, "Source": 0}))
    io.receive(1.0)
    sup = _running()
    sup.update(io.health(1.2, 0, False))
    assert sup.state is State.RUNNING
    health = io.health(1.31, 0, False)
    assert health.estop_age == pytest.approx(0.31)
    sup.update(health)
    assert sup.state is State.ESTOP and sup.reason is FaultReason.ESTOP_SILENT


def test_item3_a_drive_that_disabled_itself_ends_running() -> None:
    io = _io(ScriptedBus())
    _status(io, "L", "disabled", 1.0)
    _status(io, "R", "enabled", 1.0)
    health = io.health(1.001, 0, False)
    assert health.driver_disabled == (True, False)
    sup = _running()
    sup.update(health)
    assert sup.state is State.FAULT and sup.reason is FaultReason.DRIVER_DISABLED


def test_item3_after_a_re_enable_the_torque_ramps_from_zero() -> None:
    bus = RecordingBus()
    io = _io(bus)
    limit = load_config()["platform"]["torque_limit"]
    ramp_s = load_config()["safety"]["torque_ramp_s"]
    _status(io, "L", "disabled", 0.99)
    _status(io, "R", "disabled", 0.99)
    io.command(None, 0.99, enable=True)  # READY: the adapters enable the drives
    for now in (1.0, 1.0 + ramp_s / 2):
        _status(io, "L", "enabled", now)
        _status(io, "R", "enabled", now)
        io.command((30.0, 30.0), now, enable=True)
    io.command(None, 1.0 + ramp_s / 2 + 0.002, enable=False)  # the drive went away
    io.command(None, 1.99, enable=True)
    _status(io, "L", "enabled", 2.0)
    _status(io, "R", "enabled", 2.0)
    io.command((30.0, 30.0), 2.0, enable=True)  # re-enabled: from zero again
    torques = [c["TorqueSetpoint"] for c in bus.commands()][1:]  # after the enable
    torques.pop(3)  # the second enable
    assert torques[0] == 0.0
    assert torques[1] == pytest.approx(min(30.0, limit / 2), abs=0.01)
    assert torques[2] == 0.0 and torques[3] == 0.0


def test_item4_the_explicit_reset_sends_the_drive_fault_reset_until_the_drives_are_ready() -> None:
    bus = RecordingBus()
    io = _io(bus)
    _status(io, "L", "fault", 1.0)
    _status(io, "R", "fault", 1.0)
    io.clear_latched()  # the explicit reset (SIGUSR1)
    for k in range(4):
        io.command(None, 1.0 + 0.01 * k, enable=False)
    sent = bus.commands()
    assert [c["FaultReset"] for c in sent] == [0, 1, 1, 0]  # low first: a rising edge for sure
    assert all(c["Enable"] == 0 and c["TorqueSetpoint"] == 0.0 for c in sent)
    _status(io, "L", "disabled", 1.05)
    _status(io, "R", "disabled", 1.05)
    io.command(None, 1.05, enable=True)
    assert not io.safety.fault_reset.active  # type: ignore[union-attr]
    assert io.health(1.05, 0, False).fault_reset_failure is None


def test_item4_a_fault_that_stays_fails_the_reset_with_its_own_reason() -> None:
    io = _io(RecordingBus())
    timeout = load_config()["safety"]["fault_reset_timeout_s"]
    io.clear_latched()
    now = 1.0
    while now < 1.0 + timeout + 0.05:
        _status(io, "L", "fault", now)
        _status(io, "R", "disabled", now)
        io.command(None, now, enable=False)
        now += 0.01
    health = io.health(now, 0, False)
    assert health.fault_reset_failure is not None and "left drive" in health.fault_reset_failure
    sup = Supervisor(SupervisorLimits())
    sup.update(health)
    assert sup.state is State.FAULT and sup.reason is FaultReason.FAULT_RESET_FAILED


def test_item5_a_frame_on_the_daemons_own_id_is_a_second_sender() -> None:
    bus = ScriptedBus()
    io = _io(bus)
    spoof = CODEC.encode(
        "TorqueCommandL", {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": 300, "CommandTimeout": 0}
    )
    bus.queue.append(spoof)
    io.receive(1.0)
    health = io.health(1.0, 0, False)
    assert health.foreign_frames == 1 and "TorqueCommandL" in health.foreign_frame
    sup = _running()
    sup.update(health)
    assert sup.state is State.FAULT and sup.reason is FaultReason.FOREIGN_SENDER


def test_item5_a_drive_applying_other_torque_than_commanded_is_implausible() -> None:
    io = _io(RecordingBus())
    sup = _running()
    for k in range(20):
        now = 1.0 + 0.01 * k
        _status(io, "L", "enabled", now, torque=40.0)
        _status(io, "R", "enabled", now)
        io.command((0.0, 0.0), now, enable=True)
        encoders_fine = {"encoder_valid": (True,) * 4, "encoder_age": (None,) * 4}
        sup.update(dataclasses.replace(io.health(now, 0, False), **encoders_fine))
    assert sup.state is State.FAULT and sup.reason is FaultReason.TORQUE_IMPLAUSIBLE
    assert "left drive applies +40.0" in sup.detail


def test_item10_a_tick_later_than_the_drives_timeout_leaves_running() -> None:
    io = _io(ScriptedBus())
    io.begin_cycle(1.0)
    io.begin_cycle(1.002)
    assert io.health(1.002, 0, False).tick_gap == pytest.approx(0.002)
    io.begin_cycle(1.302)  # stopped for 0.3 s (SIGSTOP, a GC pause)
    health = io.health(1.302, 0, False)
    assert health.tick_gap == pytest.approx(0.3)
    sup = _running()
    sup.update(health)
    assert sup.state is State.FAULT and sup.reason is FaultReason.LOOP_STALL


def test_item10_a_stall_inside_a_tick_after_its_sync_is_a_loop_stall_too() -> None:
    """SIGSTOP may land after a tick's Sync, before its health check: the tick must not then
    command torque into drives that timed out meanwhile — the stall is seen in the same tick."""
    clock = SimClock(1.0)
    io = _io(ScriptedBus(), clock)
    io.begin_cycle(1.0)
    io.command((0.0, 0.0), 1.0, enable=True)
    clock.advance(0.002)
    io.begin_cycle(1.002)  # this tick's Sync goes out, then the process is stopped
    clock.advance(0.3)
    health = io.health(1.002, 0, False)  # the tick's own time; the clock says 1.302
    assert health.tick_gap == pytest.approx(0.302)  # since the last command frames
    sup = _running()
    sup.update(health)
    assert sup.state is State.FAULT and sup.reason is FaultReason.LOOP_STALL


def test_item2_a_drive_that_stopped_on_the_silent_estop_is_reported_as_the_estop() -> None:
    """The drives apply the same DBC rule on their own timer and may stop a tick before the
    daemon's check: after 2 of the 3 E-stop cycles, a stopping drive is the E-stop's doing."""
    for age, reason in ((0.25, FaultReason.ESTOP_SILENT), (0.1, FaultReason.DRIVER_FAULT)):
        io = _io(ScriptedBus())
        io.port.bus.queue.append(CODEC.encode("EStop", {"Active": 0, "Source": 0}))  # type: ignore[attr-defined]
        io.receive(1.0)
        _status(io, "L", "fault", 1.0 + age)
        _status(io, "R", "enabled", 1.0 + age)
        sup = _running()
        sup.update(io.health(1.0 + age, 0, False))
        assert sup.reason is reason, (age, sup.detail)
        if reason is FaultReason.ESTOP_SILENT:  # not "> 300 ms": it is 250 ms, a drive stopped
            assert sup.detail.startswith("E-stop node silent for 250 ms (of 300 ms) and a drive")


def test_item9_the_statistics_keep_the_longest_gap_between_syncs() -> None:
    stats = TickStats(8)
    for at in (0.0, 0.002, 0.004, 14.9, 14.902):
        stats.record_sync(at)
    assert stats.max_sync_gap == pytest.approx(14.896)


def test_item8_the_clock_offset_is_kept_when_its_readings_straddle_a_preemption() -> None:
    readings = itertools.chain([10.0, 10.0, 10.0, 20.0], itertools.repeat(20.0))
    wall = iter([1_000.0, 1_000.0])
    stamps = KernelTimestamps(lambda: next(readings), wall=lambda: next(wall))
    assert stamps.stamp(1_000.0, now=10.0) == pytest.approx(10.0)
    stamps.refresh()  # now, wall, now: 10 s apart, the thread was preempted between
    assert stamps.stamp(1_000.0, now=10.0) == pytest.approx(10.0)


def test_item11_the_simulator_node_serves_on_through_a_link_down() -> None:
    from tests.test_sim_node import REALTIME_PERIOD_S, realtime

    with realtime() as rig:
        bus = rig.node._port.bus  # the python-can bus under its MessagePort
        real_recv = bus.recv
        down = {"calls": 5}

        def recv(timeout=None):
            if down["calls"] > 0:
                down["calls"] -= 1
                raise can.CanOperationError("Failed to receive: [Errno 100] Network is down")
            return real_recv(timeout=timeout)

        bus.recv = recv  # type: ignore[method-assign]
        for _ in range(5):  # `ip link set vcan0 down`: every receive fails
            rig.clock.advance(REALTIME_PERIOD_S)
            rig.node.serve_once(0.0)
        assert rig.node.receive_errors == 5 and "Network is down" in rig.node.last_error
        rig.answers()
        rig.clock.advance(REALTIME_PERIOD_S)
        rig.sync()  # the link is back
        rig.node.serve_once(0.0)
        assert [n for n in rig.answers() if n.startswith("WheelEncoder")][:1] == ["WheelEncoder1"]


def test_item6_the_cia402_drives_own_traffic_is_no_rejection_and_a_second_master_is_seen() -> None:
    from firmware_py.runtime.foreign_sender import ForeignFrameCounter, own_frame_ids
    from hal.drivers.cia402 import consumed_cob_ids, sent_cob_ids

    nodes = (5, 6)
    traffic = [0x185, 0x286, 0x585, 0x705, 0x086]  # TPDO1/2, SDO answer, heartbeat, EMCY
    bus = ScriptedBus()
    io = _io(bus)
    bus.queue.extend(
        can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False) for i in traffic
    )
    io.receive(1.0)
    assert sum(io.codec.rejections.values()) == len(traffic)  # without: all UNKNOWN_ID
    io = _io(bus)
    io.safety.foreign = ForeignFrameCounter(own_frame_ids(CODEC.frames, sent_cob_ids(nodes)))  # type: ignore[union-attr]
    io.driver_set.consumed_ids = consumed_cob_ids(nodes)
    io._handlers = io._dispatch_table(io.driver_set)  # the table of a CiA 402 driver set
    before = sum(io.codec.rejections.values())
    bus.queue.extend(
        can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False) for i in traffic
    )
    bus.queue.append(
        can.Message(arbitration_id=0x205, data=bytes(8), is_extended_id=False)
    )  # another master's RPDO
    io.receive(1.0)
    assert sum(io.codec.rejections.values()) - before == 1  # only the foreign RPDO is decoded
    health = io.health(1.0, 0, False)
    assert health.foreign_frames == 1 and "RPDO1 node 5" in health.foreign_frame


def test_item9_the_statistics_keep_the_longest_tick_which_the_miss_count_hides() -> None:
    from tests.test_mission_runtime import Rig

    rig = Rig(kind="circle")
    rig.run(0.1)
    stall_s = 14.9  # the field report's frozen tick: one miss, no late start
    original = rig.io.receive

    def stalled_receive(now: float, timeout: float = 0.0, poll_clock=None) -> int:
        rig.clock.advance(stall_s)
        return original(now, timeout, poll_clock)

    rig.io.receive = stalled_receive  # type: ignore[method-assign]
    rig.clock.sleep_until(rig.t)  # the tick starts on time
    rig.loop.tick(rig.t)
    assert rig.loop.stats.max_tick == pytest.approx(stall_s, abs=1e-6)
    assert rig.loop.stats.max_lateness == 0.0  # the late-start figure does not see it
