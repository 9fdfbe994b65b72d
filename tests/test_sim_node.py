"""The simulator node on python-can's virtual bus, driven by a fake firmware: lockstep
protocol, encoder frames against the plant, drivers over the bus, determinism, real time."""

from __future__ import annotations

import math
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import SimpleNamespace

import can
import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus

from firmware_py.estimation.encoder_port import EncoderPort, EncoderPortConfig
from hal.codec import Codec, DecodedFrame
from sim_bus.devices.encoder_node import EncoderBoot
from sim_bus.faults import Fault
from sim_bus.node import REALTIME_UNSAVED_TRUTH_ROWS, SimulatorNode
from sim_bus.parameters import PlantParameters
from sim_bus.plant.ideal import IdealPlant
from sim_bus.settings import EncoderSettings, LocalizationSettings, SimSettings

PERIOD_US = 2000
CPR = 4096
STEP_RAD = 2 * math.pi / CPR


@dataclass
class FakeFirmware:
    """The firmware side of the lockstep protocol, with its own codec and bus."""

    bus: can.BusABC
    node: SimulatorNode
    codec: Codec = field(default_factory=Codec.default)
    tick: int = 0
    raw: list[can.Message] = field(default_factory=list)  # every frame the node sent

    def sync(self, period_us: int = PERIOD_US) -> list[DecodedFrame]:
        """Send Sync, let the node poll, return the decoded frames it answered with."""
        signals = {
            "SyncCounter": self.tick % 256,
            "ControllerTime": (self.tick * period_us) % 2**28,
            "CyclePeriod": period_us,
        }
        self.bus.send(self.codec.encode("Sync", signals))
        self.tick += 1
        self.node.poll()
        return self.collect()

    def collect(self) -> list[DecodedFrame]:
        frames = []
        while (msg := self.bus.recv(timeout=0)) is not None:
            self.raw.append(msg)
            decoded = self.codec.decode(msg)
            if decoded is not None:
                frames.append(decoded)
        return frames

    def command(self, side: str, torque: float, *, enable: int = 1, reset: int = 0) -> None:
        signals = {
            "Enable": enable,
            "FaultReset": reset,
            "TorqueSetpoint": torque,
            "CommandTimeout": 0,
        }
        self.bus.send(self.codec.encode(f"TorqueCommand{side}", signals))

    def commands(self, left: float, right: float, **kwargs: int) -> None:
        self.command("L", left, **kwargs)
        self.command("R", right, **kwargs)

    def send(self, frame: str, signals: dict[str, float | int]) -> None:
        self.bus.send(self.codec.encode(frame, signals))

    def frame_log(self) -> list[tuple[int, bytes]]:
        return [(m.arbitration_id, bytes(m.data)) for m in self.raw]


def paper_plant() -> IdealPlant:
    plant = IdealPlant(PlantParameters.paper(), "1234")
    plant.reset(0.0, 0.0, 0.0)
    return plant


@contextmanager
def lockstep(
    settings: SimSettings | None = None,
    *,
    plant: object | None = None,
    faults: Sequence[Fault] = (),
    encoder_boot: Sequence[EncoderBoot] | None = None,
) -> Iterator[FakeFirmware]:
    """A node and a fake firmware on a fresh virtual channel."""
    channel = f"ssmp-sim-node-{uuid.uuid4().hex}"
    with (
        can.Bus(interface="virtual", channel=channel) as firmware_bus,
        can.Bus(interface="virtual", channel=channel) as sim_bus,
    ):
        node = SimulatorNode(
            plant if plant is not None else paper_plant(),
            sim_bus,
            Codec.default(),
            settings or SimSettings(),
            torque_limit_nm=40.0,
            wheel_radius_m=0.254,
            encoder_boot=encoder_boot,
        )
        for fault in faults:
            node.injector.add(fault)
        yield FakeFirmware(firmware_bus, node)


def by_name(frames: Sequence[DecodedFrame], name: str) -> list[DecodedFrame]:
    return [f for f in frames if f.name == name]


class SpinningPlant:
    """A kinematic stand-in with the plant API: wheel i turns at rates[i] rad/s."""

    def __init__(self, rates: Sequence[float], start: Sequence[float]) -> None:
        self.rates = list(rates)
        self.angles = list(start)
        self.time = 0.0
        self.steps: list[tuple[float, float, float]] = []

    def step(self, tau1: float, tau4: float, dt: float) -> None:
        self.steps.append((tau1, tau4, dt))
        self.time += dt
        self.angles = [a + w * dt for a, w in zip(self.angles, self.rates, strict=True)]

    def truth(self) -> SimpleNamespace:
        zeros = (0.0, 0.0, 0.0, 0.0)
        return SimpleNamespace(
            x=0.5 * self.time,
            y=0.0,
            phi=0.0,
            vx=0.5,
            vy=0.0,
            omega=0.0,
            wheel_angle=tuple(self.angles),
            wheel_rate=tuple(self.rates),
            longitudinal_slip=zeros,
            lateral_velocity=zeros,
            lateral_force=zeros,
        )


# ------------------------------------------------------------------------------ lockstep
def test_each_sync_is_answered_with_the_devices_frames_in_order():
    with lockstep() as fw:
        frames = fw.sync()
        assert [f.name for f in frames] == [
            "WheelEncoder1",
            "WheelEncoder2",
            "WheelEncoder3",
            "WheelEncoder4",
            "LocalizationPose",
            "LocalizationTwist",
            "DriverStatusL",
            "DriverStatusR",
        ]
        assert fw.node.time == 0.0 and fw.node.syncs_seen == 1
        assert fw.sync() and fw.node.time == pytest.approx(0.002)
        assert fw.codec.rejections == {}


def test_time_advances_by_the_period_the_previous_sync_started():
    plant = SpinningPlant([1.0] * 4, [0.0] * 4)
    with lockstep(plant=plant) as fw:
        fw.sync(2000)
        fw.sync(1000)  # advances the 2 ms the first Sync started
        fw.sync(1000)
        assert fw.node.time_us == 3000
        assert [dt for _, _, dt in plant.steps] == [0.002, 0.001]


def test_encoder_frames_carry_the_plant_wheel_angles():
    rates = [3.0, -2.0, 0.05, 25.0]
    start = [0.1, 0.2, 0.3, 0.4]
    boots = [EncoderBoot(2**24 - 500 * (i + 1), 2**16 - 3) for i in range(4)]
    plant = SpinningPlant(rates, start)
    with lockstep(plant=plant, encoder_boot=boots) as fw:
        for _ in range(300):
            frames = fw.sync()
            for wheel in (1, 2, 3, 4):
                (frame,) = by_name(frames, f"WheelEncoder{wheel}")
                u = plant.angles[wheel - 1] / STEP_RAD
                base = math.floor(start[wheel - 1] / STEP_RAD)
                expected = (boots[wheel - 1].edge_count + math.floor(u) - base) % 2**16
                assert abs(((frame.signals["EdgeCount"] - expected + 2**15) % 2**16) - 2**15) <= 1
                forward = rates[wheel - 1] > 0 or fw.tick == 1  # the boot pseudo-edge is forward
                assert frame.signals["EdgeDirection"] == forward
        assert fw.node.time == pytest.approx(0.598)


def test_the_firmware_estimator_recovers_the_plant_wheel_motion():
    port = EncoderPort(EncoderPortConfig.from_mapping({"counts_per_rev": CPR}))
    with lockstep() as fw:
        first_angle: list[float] | None = None
        start_truth = None
        errors = []
        for k in range(400):
            frames = fw.sync()
            now = fw.node.time
            for frame in frames:
                port.update(DecodedFrame(frame.name, frame.frame_id, frame.signals, now))
            fw.commands(12.0, 6.0)  # a curving acceleration
            if k < 60:
                continue
            readings = port.readings(now)
            truth = fw.node.truth
            if first_angle is None:
                first_angle = [r.angle_rad for r in readings]
                start_truth = truth.wheel_angle
                continue
            for i, reading in enumerate(readings):
                assert reading.valid
                moved = reading.angle_rad - first_angle[i]
                true_moved = truth.wheel_angle[i] - start_truth[i]
                assert abs(moved - true_moved) <= 1.01 * STEP_RAD
                errors.append(abs(reading.velocity_rad_s - truth.wheel_rate[i]))
        assert max(fw.node.truth.wheel_rate) > 2.0
        assert max(errors) < 0.05  # rad/s: the window mean vs the instantaneous rate


def test_commands_reach_the_plant_through_the_drivers():
    with lockstep() as fw:
        fw.sync()
        fw.commands(12.5, -55.0)
        frames = fw.sync()
        (left,) = by_name(frames, "DriverStatusL")
        (right,) = by_name(frames, "DriverStatusR")
        assert left.signals["State"] == 1 and left.signals["MeasuredTorque"] == 12.5
        assert right.signals["MeasuredTorque"] == -40.0  # clipped to the torque limit
        fw.commands(12.5, -55.0)
        fw.sync()
        log = fw.node.truth_log
        # a command sent after Sync k acts over the step from Sync k to Sync k + 1
        assert log.column("tau1_nm").tolist() == [0.0, 12.5, 12.5]
        assert log.column("tau4_nm").tolist() == [0.0, -40.0, -40.0]
        assert fw.node.truth.torque == (12.5, -40.0)


def test_a_silent_firmware_times_the_drivers_out_and_the_fault_latches():
    with lockstep() as fw:
        fw.sync()
        fw.commands(5.0, 5.0)
        states = []
        for _ in range(15):  # no commands for 30 ms
            status = by_name(fw.sync(), "DriverStatusL")[0].signals
            states.append((status["State"], status["FaultCommandTimeout"]))
        assert states[:10] == [(1, 0)] * 10  # within 20 ms of the last command
        assert states[-1] == (2, 1)
        assert fw.node.truth_log.column("tau1_nm")[-1] == 0.0
        fw.commands(5.0, 5.0)
        assert by_name(fw.sync(), "DriverStatusL")[0].signals["State"] == 2  # latched
        fw.commands(0.0, 0.0, enable=0, reset=1)
        status = by_name(fw.sync(), "DriverStatusL")[0].signals
        assert (status["State"], status["FaultCommandTimeout"]) == (0, 0)


def test_estop_frame_disables_both_drivers():
    with lockstep() as fw:
        fw.sync()
        fw.commands(5.0, 5.0)
        fw.sync()
        fw.send("EStop", {"Active": 1, "Source": 1})
        fw.commands(5.0, 5.0)
        frames = fw.sync()
        for name in ("DriverStatusL", "DriverStatusR"):
            status = by_name(frames, name)[0].signals
            assert status["State"] == 0 and status["MeasuredTorque"] == 0.0
        assert fw.node.applied_torques == (0.0, 0.0)


def _scenario(seed: int) -> tuple[list[tuple[int, bytes]], np.ndarray, list]:
    settings = SimSettings(
        encoder=EncoderSettings(edge_jitter_s=2e-6, clock_drift_ppm=30.0),
        localization=LocalizationSettings(position_noise_m=0.01, yaw_rate_noise_rad_s=0.01),
        faults=(
            Fault("drop", frames=("WheelEncoder2",), probability=0.2),
            Fault("corrupt", frames=("LocalizationTwist",), probability=0.1),
            Fault("babble", frames_per_cycle=2, start_s=0.1, end_s=0.12),
        ),
        seed=seed,
    )
    with lockstep(settings) as fw:
        for k in range(150):
            fw.sync()
            fw.commands(10.0 + 0.1 * k, 8.0)
        return fw.frame_log(), fw.node.truth_log.as_array(), fw.node.injector.log


def test_same_seed_gives_bit_identical_frames_and_truth():
    frames, truth, log = _scenario(seed=11)
    frames_again, truth_again, log_again = _scenario(seed=11)
    assert frames == frames_again and len(frames) > 1000
    assert np.array_equal(truth, truth_again)
    assert log == log_again and log
    frames_other, truth_other, _ = _scenario(seed=12)
    assert frames_other != frames  # the seed matters: boots, noise, faults
    assert np.array_equal(truth_other[:, :8], truth[:, :8])  # but not the physics


def test_truth_log_is_written_on_close(tmp_path):
    path = tmp_path / "truth.csv"
    with lockstep(SimSettings(truth_log=str(path))) as fw:
        for _ in range(5):
            fw.sync()
            fw.commands(1.0, 1.0)
        fw.node.close()
    rows = np.loadtxt(path, delimiter=",", skiprows=1)
    assert rows.shape[0] == 5
    assert rows[:, 0].tolist() == pytest.approx([0.0, 0.002, 0.004, 0.006, 0.008])


def test_a_corrupt_sync_does_not_advance_time():
    with lockstep() as fw:
        fw.sync()
        signals = {"SyncCounter": 1, "ControllerTime": 2000, "CyclePeriod": 2000}
        bad = fw.codec.encode("Sync", signals)
        bad.data[3] ^= 0x01
        fw.bus.send(bad)
        fw.node.poll()
        assert fw.node.syncs_seen == 1 and fw.node.rejected_syncs == 1 and fw.node.time == 0.0
        assert fw.collect() == []  # the devices saw no valid Sync either


# ------------------------------------------------------------------------------ real time
def test_realtime_mode_answers_syncs_and_sends_status_on_wall_time():
    channel = f"ssmp-sim-rt-{uuid.uuid4().hex}"
    codec = Codec.default()
    with (
        can.Bus(interface="virtual", channel=channel) as firmware_bus,
        can.Bus(interface="virtual", channel=channel) as sim_bus,
    ):
        node = SimulatorNode(
            paper_plant(),
            sim_bus,
            Codec.default(),
            SimSettings(),
            torque_limit_nm=40.0,
            wheel_radius_m=0.254,
        )
        ready, stop = threading.Event(), threading.Event()
        thread = threading.Thread(target=node.run_realtime, args=(stop, ready.set), daemon=True)
        thread.start()
        try:
            assert ready.wait(5.0), "the node never signalled READY"

            def answers(count: int) -> list[str]:
                names = []
                while len(names) < count:
                    msg = firmware_bus.recv(timeout=2.0)
                    assert msg is not None, f"only {names} arrived"
                    decoded = codec.decode(msg)
                    if decoded is not None and not decoded.name.startswith("DriverStatus"):
                        names.append(decoded.name)
                return names

            for counter in range(3):
                signals = {"SyncCounter": counter, "ControllerTime": 0, "CyclePeriod": 10_000}
                firmware_bus.send(codec.encode("Sync", signals))
                assert answers(6)[0] == "WheelEncoder1"
            statuses = 0
            while statuses < 3:  # no Sync any more: status keeps coming every 10 ms
                msg = firmware_bus.recv(timeout=2.0)
                assert msg is not None
                statuses += msg.arbitration_id == codec.frame("DriverStatusL").frame_id
        finally:
            stop.set()
            thread.join(timeout=5.0)
        assert not thread.is_alive()
        assert node.syncs_seen == 3
        assert 0.0 <= node.time <= 2 * 5 * 0.010  # each step clamped to 5 periods


def test_realtime_mode_steps_the_plant_once_both_commands_are_in_not_at_the_next_sync():
    """The physics runs off the Sync's critical path: after both torque commands, the plant is
    stepped one period ahead with those torques; the next (on-time) Sync steps nothing more."""
    channel = f"ssmp-sim-rt-{uuid.uuid4().hex}"
    codec = Codec.default()
    plant = SpinningPlant([1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0])
    with (
        can.Bus(interface="virtual", channel=channel) as firmware_bus,
        can.Bus(interface="virtual", channel=channel) as sim_bus,
    ):
        node = SimulatorNode(
            plant, sim_bus, codec, SimSettings(), torque_limit_nm=40.0, wheel_radius_m=0.254
        )
        ready, stop = threading.Event(), threading.Event()
        thread = threading.Thread(target=node.run_realtime, args=(stop, ready.set), daemon=True)
        thread.start()

        def sync(counter: int) -> None:
            signals = {"SyncCounter": counter, "ControllerTime": 0, "CyclePeriod": 10_000}
            firmware_bus.send(codec.encode("Sync", signals))

        def wait_for(predicate, what: str) -> None:
            deadline = time.monotonic() + 2.0
            while not predicate():
                assert time.monotonic() < deadline, what
                time.sleep(0.0005)

        try:
            assert ready.wait(5.0), "the node never signalled READY"
            sync(0)  # the first Sync boots the devices; no step
            wait_for(lambda: node.syncs_seen == 1, "first Sync handled")
            sync(1)
            wait_for(lambda: node.syncs_seen == 2, "second Sync handled")
            sent_at = time.monotonic()
            steps_before = len(plant.steps)
            for side, torque in (("L", 2.0), ("R", -1.5)):
                command = {
                    "Enable": 1,
                    "FaultReset": 0,
                    "TorqueSetpoint": torque,
                    "CommandTimeout": 0,
                }
                firmware_bus.send(codec.encode(f"TorqueCommand{side}", command))
            wait_for(lambda: len(plant.steps) > steps_before, "no step after both commands")
            tau1, tau4, dt = plant.steps[-1]
            assert (tau1, tau4) == (2.0, -1.5)
            # to the next Sync's expected time: one period past where the last Sync put it
            # (the carried sub-threshold lag of the first interval included)
            assert node.time_us == node._target_us + 10_000
            assert dt >= 0.010
            assert node.syncs_seen == 2  # stepped before the next Sync came
            time.sleep(max(0.0, 0.010 - (time.monotonic() - sent_at)))
            steps_ahead = len(plant.steps)
            sync(2)
            wait_for(lambda: node.syncs_seen == 3, "third Sync handled")
        finally:
            stop.set()
            thread.join(timeout=5.0)
        # simulated time keeps up with wall time to within the carried quarter period
        assert abs(node._target_us - node.time_us) <= 0.25 * 10_000
        extra = plant.steps[steps_ahead:]
        # on time: nothing more to step; a loaded machine delayed the Sync: one catch-up step
        assert extra == [] or (len(extra) == 1 and extra[0][2] > 0.25 * 0.010), extra


class GatedBus(VirtualBus):
    """A virtual bus whose receive waits while ``gate`` is clear: a stalled simulator node."""

    def __init__(self, channel: str) -> None:
        super().__init__(channel=channel)
        self.gate = threading.Event()
        self.gate.set()

    def _recv_internal(self, timeout):
        self.gate.wait()
        return super()._recv_internal(timeout)


def test_a_stalled_realtime_node_handles_its_backlog_at_the_frames_arrival_times():
    """Commands and heartbeats that came on time but waited in the queue while the node was
    stalled must not disable the drive (each is handled at its kernel arrival time, and the
    queue is drained before timeouts are supervised)."""
    channel = f"ssmp-sim-stall-{uuid.uuid4().hex}"
    codec = Codec.default()
    with (
        can.Bus(interface="virtual", channel=channel) as firmware_bus,
        GatedBus(channel) as sim_bus,
    ):
        node = SimulatorNode(
            paper_plant(),
            sim_bus,
            codec,
            SimSettings(),
            torque_limit_nm=40.0,
            wheel_radius_m=0.254,
        )
        drive = node.drivers.left
        states: list[str] = []
        on_command = drive.on_command

        def recording(signals, now_us):
            on_command(signals, now_us)
            states.append(drive.state.name)

        drive.on_command = recording
        ready, stop = threading.Event(), threading.Event()
        thread = threading.Thread(target=node.run_realtime, args=(stop, ready.set), daemon=True)
        thread.start()

        def beat_and_command() -> None:
            firmware_bus.send(
                codec.encode(
                    "ControllerHeartbeat", {"State": 2, "FaultReason": 0, "TickCounter": 0}
                )
            )
            firmware_bus.send(
                codec.encode(
                    "TorqueCommandL",
                    {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": 1.0, "CommandTimeout": 100},
                )
            )

        try:
            assert ready.wait(5.0)
            beat_and_command()
            deadline = time.monotonic() + 2.0
            while drive.state.name != "ENABLED":
                assert time.monotonic() < deadline, "the drive never enabled"
                time.sleep(0.001)
            sim_bus.gate.clear()  # the node stalls in recv for 250 ms ...
            for _ in range(10):  # ... while the firmware keeps its 20 ms cadence
                time.sleep(0.02)
                beat_and_command()
            time.sleep(0.05)
            sim_bus.gate.set()
            deadline = time.monotonic() + 2.0
            while len(states) < 11:
                assert time.monotonic() < deadline, f"backlog not handled: {states}"
                time.sleep(0.001)
            time.sleep(0.02)
        finally:
            sim_bus.gate.set()
            stop.set()
            thread.join(timeout=5.0)
        assert states[1:] == ["ENABLED"] * (len(states) - 1), states
        assert drive.faults.value == 0
        # no sim.truth_log to write: a real-time node keeps its memory bounded
        assert node.truth_log.max_rows == REALTIME_UNSAVED_TRUTH_ROWS
