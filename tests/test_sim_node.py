"""The simulator node on python-can's virtual bus, driven by a fake firmware: lockstep
protocol, encoder frames against the plant, drivers over the bus, determinism, real time."""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import SimpleNamespace

import can
import numpy as np
import pytest

from firmware_py.estimation import MTParameters
from firmware_py.estimation.encoder_port import EncoderPort, EncoderPortConfig
from hal.clock import SimClock
from hal.codec import Codec, DecodedFrame
from hal.frame_port import MessagePort
from hal.packed import PackedCodec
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
    """The firmware side of the lockstep protocol, with its own codec, bus and the clock."""

    bus: can.BusABC
    node: SimulatorNode
    clock: SimClock
    codec: Codec = field(default_factory=Codec.default)
    tick: int = 0
    raw: list[can.Message] = field(default_factory=list)  # every frame the node sent
    _period_s: float = 0.0  # the period the previous Sync started

    def sync(self, period_us: int = PERIOD_US) -> list[DecodedFrame]:
        """Let the previous Sync's period pass, send Sync, let the node poll, return the
        decoded frames it answered with."""
        self.clock.advance(self._period_s)
        self._period_s = period_us / 1e6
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
    clock = SimClock()
    with (
        can.Bus(interface="virtual", channel=channel) as firmware_bus,
        can.Bus(interface="virtual", channel=channel) as sim_bus,
    ):
        node = SimulatorNode(
            plant if plant is not None else paper_plant(),
            MessagePort(sim_bus),
            PackedCodec.default(),
            settings or SimSettings(),
            clock=clock,
            period_s=PERIOD_US / 1e6,
            torque_limit_nm=40.0,
            wheel_radius_m=0.254,
            encoder_boot=encoder_boot,
        )
        for fault in faults:
            node.injector.add(fault)
        yield FakeFirmware(firmware_bus, node, clock)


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


def test_a_sync_advances_the_plant_to_the_clocks_time():
    plant = SpinningPlant([1.0] * 4, [0.0] * 4)
    with lockstep(plant=plant) as fw:
        fw.sync(2000)
        fw.sync(1000)  # 2 ms of clock time have passed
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
    port = EncoderPort(EncoderPortConfig(MTParameters(counts_per_rev=CPR)))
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


def test_a_corrupt_sync_advances_the_world_but_nothing_answers_it():
    """Time is the harness's clock: the plant follows it even when a Sync is corrupted (the
    physics does not depend on the frame's content), but no device samples on a bad Sync."""
    with lockstep() as fw:
        fw.sync()
        fw.clock.advance(0.002)
        signals = {"SyncCounter": 1, "ControllerTime": 2000, "CyclePeriod": 2000}
        bad = fw.codec.encode("Sync", signals)
        bad.data[3] ^= 0x01
        fw.bus.send(bad)
        fw.node.poll()
        assert fw.node.syncs_seen == 2 and fw.node.time == pytest.approx(0.002)
        assert fw.collect() == []  # the devices saw no valid Sync


# ------------------------------------------------------------------------------ real time
REALTIME_PERIOD_S = 0.010


@dataclass
class RealtimeRig:
    """A real-time node on an injected clock: the test moves time, nothing sleeps."""

    node: SimulatorNode
    bus: can.BusABC
    clock: SimClock
    codec: Codec = field(default_factory=Codec.default)
    tick: int = 0

    def send(self, frame: str, signals: dict[str, float | int]) -> None:
        """Send ``frame`` stamped with the clock's now (its kernel arrival time)."""
        msg = self.codec.encode(frame, signals)
        msg.timestamp = self.clock.now()
        self.bus.send(msg)

    def sync(self) -> None:
        self.send(
            "Sync", {"SyncCounter": self.tick % 256, "ControllerTime": 0, "CyclePeriod": 10_000}
        )
        self.tick += 1

    def command(self, side: str, torque: float, timeout_ms: int = 0) -> None:
        signals = {"Enable": 1, "FaultReset": 0, "TorqueSetpoint": torque}
        self.send(f"TorqueCommand{side}", {**signals, "CommandTimeout": timeout_ms})

    def answers(self) -> list[str]:
        names = []
        while (msg := self.bus.recv(timeout=0)) is not None:
            decoded = self.codec.decode(msg)
            if decoded is not None:
                names.append(decoded.name)
        return names


@contextmanager
def realtime(plant: object | None = None) -> Iterator[RealtimeRig]:
    channel = f"ssmp-sim-rt-{uuid.uuid4().hex}"
    clock = SimClock(100.0)
    with (
        can.Bus(interface="lockstep", channel=channel) as firmware_bus,
        can.Bus(interface="lockstep", channel=channel) as sim_bus,
    ):
        node = SimulatorNode(
            plant if plant is not None else paper_plant(),
            MessagePort(sim_bus),
            PackedCodec.default(),
            SimSettings(),
            clock=clock,
            period_s=REALTIME_PERIOD_S,
            torque_limit_nm=40.0,
            wheel_radius_m=0.254,
            stamp_clock=clock.now,
        )
        node.start_realtime()
        yield RealtimeRig(node, firmware_bus, clock)


def test_realtime_mode_answers_syncs_and_sends_status_on_wall_time():
    with realtime() as rig:
        for _ in range(3):
            rig.clock.advance(REALTIME_PERIOD_S)
            rig.sync()
            rig.node.serve_once(0.0)
            answered = [n for n in rig.answers() if not n.startswith("DriverStatus")]
            assert answered[:1] == ["WheelEncoder1"] and len(answered) == 6
        statuses = 0
        for _ in range(3):  # no Sync any more: status keeps coming every 10 ms
            rig.clock.advance(REALTIME_PERIOD_S)
            rig.node.serve_once(0.0)
            statuses += rig.answers().count("DriverStatusL")
        assert statuses == 3
        assert rig.node.syncs_seen == 3
        assert rig.node.time == pytest.approx(2 * REALTIME_PERIOD_S)


def test_realtime_steps_are_clamped_to_five_periods():
    with realtime() as rig:
        rig.sync()
        rig.node.serve_once(0.0)
        rig.clock.advance(1.0)  # the firmware was silent for 100 periods
        rig.sync()
        rig.node.serve_once(0.0)
        assert rig.node.time == pytest.approx(5 * REALTIME_PERIOD_S)


def test_realtime_mode_steps_the_plant_once_both_commands_are_in_not_at_the_next_sync():
    """The physics runs off the Sync's critical path: after both torque commands, the plant is
    stepped one period ahead with those torques; the next (on-time) Sync steps nothing more."""
    plant = SpinningPlant([1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0])
    with realtime(plant) as rig:
        rig.sync()  # the first Sync boots the devices; no step
        rig.node.serve_once(0.0)
        rig.clock.advance(REALTIME_PERIOD_S)
        rig.sync()
        rig.node.serve_once(0.0)
        assert rig.node.syncs_seen == 2
        steps_before = len(plant.steps)
        rig.command("L", 2.0)
        rig.command("R", -1.5)
        rig.node.serve_once(0.0)
        assert len(plant.steps) == steps_before + 1, "no step after both commands"
        tau1, tau4, dt = plant.steps[-1]
        assert (tau1, tau4) == (2.0, -1.5) and dt == pytest.approx(REALTIME_PERIOD_S)
        # to the next Sync's expected time: one period past where the last Sync put it
        assert rig.node.time == pytest.approx(2 * REALTIME_PERIOD_S)
        assert rig.node.syncs_seen == 2  # stepped before the next Sync came
        steps_ahead = len(plant.steps)
        rig.clock.advance(REALTIME_PERIOD_S)
        rig.sync()  # on time: nothing more to step
        rig.node.serve_once(0.0)
        assert rig.node.syncs_seen == 3
        assert plant.steps[steps_ahead:] == []


def test_a_stalled_realtime_node_handles_its_backlog_at_the_frames_arrival_times():
    """Commands and heartbeats that came on time but waited in the queue while the node was
    stalled must not disable the drive (each is handled at its kernel arrival time, and the
    queue is drained before timeouts are supervised)."""
    with realtime() as rig:
        drive = rig.node.drivers.left
        states: list[str] = []
        on_frame = drive.on_frame

        def recording(frame, codec, now_us):
            commanded = on_frame(frame, codec, now_us)
            if commanded:
                states.append(drive.state.name)
            return commanded

        drive.on_frame = recording

        def beat_and_command() -> None:
            rig.send(
                "ControllerHeartbeat",
                {"State": 2, "FaultReason": 0, "TickCounter": 0, "MotionState": 0},
            )
            rig.command("L", 1.0, timeout_ms=100)

        beat_and_command()
        rig.node.serve_once(0.0)
        assert drive.state.name == "ENABLED"
        for _ in range(10):  # the node stalls for 200 ms while the firmware keeps 20 ms
            rig.clock.advance(0.02)
            beat_and_command()
        rig.clock.advance(0.005)
        rig.node.serve_once(0.0)
        assert len(states) == 11, states
        assert states[1:] == ["ENABLED"] * 10, states
        assert drive.faults.value == 0
        # no sim.truth_log to write: a real-time node keeps its memory bounded
        assert rig.node.truth_log.max_rows == REALTIME_UNSAVED_TRUTH_ROWS


def test_advance_to_steps_the_plant_to_the_clock_time_and_never_backwards():
    """The lockstep clock rule alone: no step before the first Sync sets the origin, then the
    plant follows the clock's time holding the applied torques; an earlier time is ignored."""
    plant = SpinningPlant([1.0] * 4, [0.0] * 4)
    with lockstep(plant=plant) as fw:
        fw.node.advance_to(0.5)  # no Sync yet: no origin, no step
        assert plant.steps == [] and fw.node.time == 0.0
        fw.sync()  # the origin: clock time 0
        fw.node.advance_to(fw.clock.now() + 0.004)
        assert plant.steps == [(0.0, 0.0, pytest.approx(0.004))]
        fw.node.advance_to(fw.clock.now() + 0.001)  # behind the plant: ignored
        assert len(plant.steps) == 1 and fw.node.time == pytest.approx(0.004)
