"""The simulator's devices in isolation: encoder node, emulated driver, localization, settings,
truth log."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.config import ConfigError
from firmware_py.estimation.ideal_encoder import EncoderNodeModel, simulate_node
from hal.codec import Codec
from hal.packed import PackedCodec
from sim_bus.devices.encoder_node import (
    COUNT_MODULUS,
    ENCODER_FIELDS,
    TIMER_MODULUS,
    EncoderBoot,
    EncoderNode,
    EncoderNodeError,
)
from sim_bus.devices.localization import (
    NOISE_BLOCK_SAMPLES,
    POSE_FIELDS,
    TWIST_FIELDS,
    LocalizationNode,
    wrap_angle,
)
from sim_bus.devices.motor_driver import (
    AMBIENT_TEMPERATURE_C,
    FAULT_SIGNALS,
    OVER_TEMPERATURE_C,
    STATUS_FIELDS,
    DriveFault,
    DriverEmulationError,
    DriveState,
    EmulatedDriver,
)
from sim_bus.settings import (
    DriverSettings,
    EncoderSettings,
    LocalizationSettings,
)
from sim_bus.truth_log import CHUNK_ROWS, COLUMNS, TruthLog, slip_ratio
from ssmp_tools.settings import load_config, sim_settings

CPR = 4096
STEP_RAD = 2 * math.pi / CPR


def _node(settings: EncoderSettings | None = None, boot: EncoderBoot | None = None, seed=0):
    return EncoderNode(
        1,
        settings or EncoderSettings(),
        np.random.default_rng(seed),
        boot or EncoderBoot(timer_ticks=TIMER_MODULUS - 3000, edge_count=COUNT_MODULUS - 5),
    )


def _run(node: EncoderNode, times, angles):
    node.boot(float(times[0]), float(angles[0]))
    readings = [node.sample()]
    for t, angle in zip(times[1:], angles[1:], strict=True):
        node.advance(float(t), float(angle))
        readings.append(node.sample())
    return readings


def _speed_trajectory(speeds_rad_s, period_s=0.002, start_angle=0.37):
    times = np.arange(len(speeds_rad_s) + 1) * period_s
    angles = start_angle + np.concatenate(([0.0], np.cumsum(np.asarray(speeds_rad_s) * period_s)))
    return times, angles


def _assert_matches_reference(times, angles, boot: EncoderBoot) -> None:
    readings = _run(_node(boot=boot), times, angles)
    model = EncoderNodeModel(
        counts_per_rev=CPR, count_at_boot=boot.edge_count, timer_at_boot=boot.timer_ticks
    )
    reference = simulate_node(model, times, angles, times).samples
    for ours, ref in zip(readings, reference, strict=True):
        assert (ours.edge_count, ours.edge_time, ours.since_edge_ms) == (
            ref.edge_count,
            ref.edge_time,
            ref.since_edge_ms,
        )
        assert (ours.forward, ours.node_reset) == (ref.forward, ref.node_reset)


# --------------------------------------------------------------------------------- encoder
def test_encoder_matches_the_reference_node_model_across_wraps_and_reversal():
    speeds = [3.0] * 100 + [0.0] * 60 + [-2.0] * 120 + [0.05] * 300 + [40.0] * 50
    times, angles = _speed_trajectory(speeds)
    boot = EncoderBoot(timer_ticks=TIMER_MODULUS - 3000, edge_count=COUNT_MODULUS - 5)
    _assert_matches_reference(times, angles, boot)
    readings = _run(_node(boot=boot), times, angles)
    counts = [r.edge_count for r in readings]
    assert max(counts) > COUNT_MODULUS - 5 and min(counts) < 100  # the count wrapped
    assert readings[0].edge_time > readings[-1].edge_time  # the timer wrapped
    assert any(not r.forward for r in readings) and readings[-1].forward


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-60.0, 60.0), min_size=2, max_size=60),
    st.integers(0, TIMER_MODULUS - 1),
    st.integers(0, COUNT_MODULUS - 1),
)
def test_encoder_matches_the_reference_for_any_speed_profile(speeds, timer0, count0):
    times, angles = _speed_trajectory(speeds)
    _assert_matches_reference(times, angles, EncoderBoot(timer0, count0))


def test_encoder_count_and_edge_time_follow_the_wheel_angle():
    node = _node(boot=EncoderBoot(timer_ticks=1000, edge_count=0))
    node.boot(0.0, 0.5 * STEP_RAD)  # half a step past boundary 0
    node.advance(0.002, 10.25 * STEP_RAD)  # boundaries 1..10 crossed, the last at u = 10
    reading = node.sample()
    assert reading.edge_count == 10 and reading.forward
    edge_instant = 0.002 * (10 - 0.5) / (10.25 - 0.5)
    assert reading.edge_time == 1000 + math.floor(edge_instant * 1e6)
    node.advance(0.004, 8.5 * STEP_RAD)  # back over boundaries 10 and 9: count 8, backward
    reading = node.sample()
    assert reading.edge_count == 8 and not reading.forward
    edge_instant = 0.002 + 0.002 * (10.25 - 9) / (10.25 - 8.5)
    assert reading.edge_time == 1000 + math.floor(edge_instant * 1e6)
    assert reading.since_edge_ms == math.floor((0.004 - edge_instant) * 1e3)


def test_encoder_reports_its_boot_instant_before_the_first_edge_and_node_reset_for_100_ms():
    boot = EncoderBoot(timer_ticks=123_456, edge_count=777)
    node = _node(boot=boot)
    node.boot(0.0, 0.3 * STEP_RAD)
    flags, since = [], []
    for k in range(1, 200):
        node.advance(k * 0.002, 0.3 * STEP_RAD)
        reading = node.sample()
        assert (reading.edge_time, reading.edge_count, reading.forward) == (123_456, 777, True)
        flags.append(reading.node_reset)
        since.append(reading.since_edge_ms)
    assert all(flags[:48]) and not any(flags[50:])  # set up to 96 ms, clear from 102 ms
    assert since[0] == 2 and since[-1] == 255  # saturates at 255 ms


def test_encoder_cyclic_mode_samples_on_its_own_period_between_syncs():
    settings = EncoderSettings(mode="cyclic", cycle_s=0.005)
    node = _node(settings, boot=EncoderBoot(0, 0))
    speed = 10.0  # rad/s
    node.boot(0.0, 0.0)
    readings = list(node.advance(0.0, 0.0))
    for k in range(1, 11):
        readings += node.advance(k * 0.002, speed * k * 0.002)
    instants = [0.0, 0.005, 0.01, 0.015, 0.02]  # its own period, not the Syncs' 2 ms
    assert len(readings) == len(instants)
    for reading, instant in zip(readings, instants, strict=True):
        assert reading.edge_count == math.floor(speed * instant / STEP_RAD)


def test_encoder_clock_drift_scales_the_node_timer():
    node = _node(EncoderSettings(clock_drift_ppm=500.0), boot=EncoderBoot(0, 0))
    node.boot(0.0, 0.0)
    assert abs(node.ticks(1.0) - 1_000_500) <= 1  # 1 s of simulated time, a clock 500 ppm fast
    node.advance(1.0, 0.5 * STEP_RAD)
    node.advance(2.0, 1.5 * STEP_RAD)  # edge at u = 1 half way: t = 1.5 s
    assert abs(node.sample().edge_time - 1_500_750) <= 1


def test_encoder_edge_jitter_is_seeded_and_bounded():
    times, angles = _speed_trajectory([5.0] * 400)
    jittery = EncoderSettings(edge_jitter_s=3e-6)
    ideal = [r.edge_time for r in _run(_node(), times, angles)]
    first = [r.edge_time for r in _run(_node(jittery, seed=4), times, angles)]
    again = [r.edge_time for r in _run(_node(jittery, seed=4), times, angles)]
    other = [r.edge_time for r in _run(_node(jittery, seed=5), times, angles)]
    assert first == again and first != other
    offsets = np.array([(a - b) % TIMER_MODULUS for a, b in zip(first, ideal, strict=True)])
    offsets = np.where(offsets > TIMER_MODULUS // 2, offsets - TIMER_MODULUS, offsets)
    assert np.all(np.abs(offsets) <= 20)  # within a few sigma of 3 µs
    assert 1.5 < np.std(offsets[1:]) < 4.5


def test_encoder_refuses_time_going_back_and_bad_boot_values():
    node = _node()
    node.boot(0.0, 0.0)
    node.advance(0.01, 0.1)
    with pytest.raises(EncoderNodeError, match="time went back"):
        node.advance(0.005, 0.1)
    with pytest.raises(EncoderNodeError, match="edge_count"):
        EncoderBoot(timer_ticks=0, edge_count=COUNT_MODULUS)


# --------------------------------------------------------------------------------- drivers
def _command(enable=1, torque=0.0, reset=0, timeout_ms=0):
    return {
        "Enable": enable,
        "FaultReset": reset,
        "TorqueSetpoint": torque,
        "CommandTimeout": timeout_ms,
    }


def _drive(**kwargs) -> EmulatedDriver:
    return EmulatedDriver("L", torque_limit_nm=40.0, command_timeout_s=0.02, **kwargs)


def test_driver_follows_enable_and_clips_to_the_torque_limit():
    drive = _drive()
    assert drive.state is DriveState.DISABLED and drive.wheel == 1
    drive.on_command(_command(enable=0, torque=10.0), 0)
    assert drive.applied_torque_nm == 0.0
    drive.on_command(_command(torque=12.5), 2000)
    assert drive.state is DriveState.ENABLED and drive.applied_torque_nm == 12.5
    drive.on_command(_command(torque=-55.0), 4000)
    assert drive.applied_torque_nm == -40.0
    assert drive.status_signals()["MeasuredTorque"] == -40.0
    drive.on_command(_command(enable=0, torque=5.0), 6000)
    assert drive.state is DriveState.DISABLED and drive.applied_torque_nm == 0.0


def test_driver_times_out_to_zero_torque_and_latches_until_reset():
    drive = _drive()
    drive.on_command(_command(torque=8.0), 0)
    drive.update(20_000)  # exactly the timeout: still on time
    assert drive.state is DriveState.ENABLED and drive.applied_torque_nm == 8.0
    drive.update(20_001)
    assert drive.state is DriveState.FAULT and drive.applied_torque_nm == 0.0
    assert drive.faults == DriveFault.COMMAND_TIMEOUT
    status = drive.status_signals()
    assert status["State"] == 2 and status["FaultCommandTimeout"] == 1
    drive.on_command(_command(torque=8.0), 22_000)  # Enable alone does not clear a fault
    assert drive.state is DriveState.FAULT and drive.applied_torque_nm == 0.0
    drive.on_command(_command(enable=1, reset=1), 24_000)  # reset: DISABLED, Enable ignored
    assert drive.state is DriveState.DISABLED and drive.faults == DriveFault.NONE
    drive.on_command(_command(torque=3.0), 26_000)
    assert drive.state is DriveState.ENABLED and drive.applied_torque_nm == 3.0


def test_driver_uses_the_command_timeout_of_the_frame():
    drive = _drive()
    drive.on_command(_command(torque=1.0, timeout_ms=5), 0)
    assert drive.command_timeout_s == 0.005
    drive.update(5_001)
    assert drive.state is DriveState.FAULT


def test_driver_timeout_follows_each_frame_and_back_to_its_own():
    """The limits are recomputed only when CommandTimeout changes: each change still applies
    (5 ms, then 0 = the drive's own 20 ms, then 5 ms again), the heartbeat limit with it."""
    drive = _drive(heartbeat_timeout_s=0.01)
    for timeout_ms, expected_s, heartbeat_us in (
        (5, 0.005, 10_000),
        (0, 0.02, 20_000),
        (5, 0.005, 10_000),
    ):
        drive.on_command(_command(torque=1.0, timeout_ms=timeout_ms), 0)
        drive.on_command(_command(torque=1.0, timeout_ms=timeout_ms), 1_000)
        assert drive.command_timeout_s == expected_s
        drive.on_heartbeat(1_000)
        assert drive.next_deadline_us() == 1_000 + min(heartbeat_us, round(expected_s * 1e6)) + 1


def test_driver_heartbeat_loss_follows_a_changed_command_timeout():
    """The heartbeat limit is the longer of its own and the command timeout: a frame that
    shortens the command timeout shortens the time a lost heartbeat takes to stop the drive."""
    drive = _drive(heartbeat_timeout_s=0.01)
    drive.on_heartbeat(0)
    drive.on_command(_command(torque=2.0, timeout_ms=50), 0)
    drive.update(10_001)  # past the heartbeat's own 10 ms, within the 50 ms limit
    assert drive.state is DriveState.ENABLED and not drive.stopped
    drive.on_command(_command(torque=2.0), 15_000)  # the drive's own 20 ms from now on
    drive.update(20_000)
    assert drive.state is DriveState.ENABLED
    drive.update(20_001)  # 20 ms without a heartbeat: stopped, not a command timeout
    assert drive.stopped and drive.state is DriveState.DISABLED and drive.faults == DriveFault.NONE


def test_driver_decodes_with_the_codec_it_is_handed():
    """A command frame is checked by the codec of the call (its decoder is cached per codec):
    each codec counts its own rejections, and a frame of the other side's id is decoded as that
    frame, not as this drive's."""
    sender, first, second = PackedCodec.default(), PackedCodec.default(), PackedCodec.default()
    drive = _drive()
    frame = sender.encode_signals("TorqueCommandL", _command(torque=2.0))
    assert drive.on_frame(frame, first, 0) and drive.applied_torque_nm == 2.0
    assert drive.on_frame(frame, second, 2_000)  # a fresh codec: the first frame it sees
    assert not drive.on_frame(frame, first, 4_000)  # the same alive counter again: refused
    assert sum(first.rejections.values()) == 1 and sum(second.rejections.values()) == 0
    other = sender.encode_signals("TorqueCommandR", _command(torque=-3.0))
    assert drive.on_frame(other, first, 6_000) and drive.applied_torque_nm == -3.0


def test_driver_next_deadline_is_the_first_update_that_changes_its_state():
    drive = _drive(heartbeat_timeout_s=0.05)
    assert drive.next_deadline_us() is None  # disabled, never commanded: nothing pending
    drive.on_heartbeat(0)
    drive.on_command(_command(torque=2.0), 1_000)
    deadline = drive.next_deadline_us()
    assert deadline == 21_001  # command at 1 ms + 20 ms timeout, one µs past it
    drive.update(deadline - 1)
    assert drive.state is DriveState.ENABLED
    drive.update(deadline)
    assert drive.state is DriveState.FAULT
    assert drive.next_deadline_us() is None  # a faulted drive waits for a command


def test_driver_next_deadline_includes_a_lost_heartbeat():
    drive = _drive(heartbeat_timeout_s=0.05)
    drive.on_heartbeat(0)
    for now in range(0, 60_000, 10_000):  # commands keep coming, heartbeats stopped at 0
        drive.on_command(_command(torque=2.0), now)
    assert drive.next_deadline_us() == 50_001
    drive.update(50_001)
    assert drive.state is DriveState.DISABLED and drive.applied_torque_nm == 0.0


def test_driver_counts_rejected_commands_as_missing_and_flags_them():
    drive = _drive()
    drive.on_command(_command(torque=1.0), 0)
    for now in range(2_000, 22_000, 2_000):
        drive.on_rejected_command(now)
        drive.update(now)
    assert drive.state is DriveState.ENABLED  # within the timeout
    drive.update(22_000)
    assert drive.faults == DriveFault.COMMAND_TIMEOUT | DriveFault.COMMAND_REJECTED
    assert drive.status_signals()["FaultCommandRejected"] == 1


def test_driver_estop_zeroes_torque_and_disables():
    drive = _drive()
    drive.on_command(_command(torque=6.0), 0)
    drive.on_estop(True, 1000)
    assert drive.state is DriveState.DISABLED and drive.applied_torque_nm == 0.0
    drive.on_command(_command(torque=6.0), 2000)  # Enable ignored while the stop is active
    assert drive.state is DriveState.DISABLED and drive.applied_torque_nm == 0.0
    drive.on_estop(False, 3000)
    for now in range(4000, 310_000, 2000):  # commands go on, EStop frames stop after 3 ms
        drive.on_command(_command(torque=6.0), now)
        drive.update(now)
        assert drive.applied_torque_nm == (6.0 if now <= 303_000 else 0.0), now
    assert drive.state is DriveState.DISABLED and drive.faults == DriveFault.NONE


def test_driver_stops_when_the_heartbeat_is_lost():
    drive = _drive()
    drive.on_heartbeat(0)
    for now in range(0, 40_000, 2_000):
        drive.on_command(_command(torque=4.0), now)
        drive.update(now)
        assert drive.applied_torque_nm == (4.0 if now <= 30_000 else 0.0), now
    assert drive.state is DriveState.DISABLED and drive.faults == DriveFault.NONE
    drive.on_heartbeat(40_000)
    drive.on_command(_command(torque=4.0), 40_000)
    assert drive.applied_torque_nm == 4.0


def test_driver_injected_over_temperature_blocks_reset_while_the_cause_lasts():
    drive = _drive()
    drive.on_command(_command(torque=5.0), 0)
    drive.inject_fault("over_temperature", duration_s=0.01)
    assert drive.state is DriveState.FAULT and drive.applied_torque_nm == 0.0
    assert drive.temperature_c == OVER_TEMPERATURE_C
    assert drive.status_signals()["FaultOverTemperature"] == 1
    drive.on_command(_command(enable=0, reset=1), 5_000)
    assert drive.state is DriveState.FAULT  # still hot
    drive.on_command(_command(enable=0, reset=1), 10_000)
    assert drive.state is DriveState.DISABLED and drive.temperature_c == AMBIENT_TEMPERATURE_C


def test_driver_injected_over_current_and_bad_kinds():
    drive = _drive()
    drive.on_command(_command(torque=5.0), 0)
    drive.inject_fault("over_current")
    assert drive.faults == DriveFault.OVER_CURRENT and drive.status_signals()["FaultOverCurrent"]
    with pytest.raises(DriverEmulationError, match="over_voltage"):
        drive.inject_fault("over_voltage")
    with pytest.raises(DriverEmulationError, match="torque_limit_nm"):
        EmulatedDriver("R", torque_limit_nm=-1.0, command_timeout_s=0.02)


def test_driver_status_encodes_with_the_codec():
    codec = Codec.default()
    drive = _drive()
    drive.on_command(_command(torque=-12.34), 0)
    decoded = Codec.default().decode(codec.encode(drive.status_frame, drive.status_signals()))
    assert decoded is not None
    assert decoded.signals["State"] == 1
    assert decoded.signals["MeasuredTorque"] == pytest.approx(-12.34)
    assert decoded.signals["Temperature"] == 35 and decoded.signals["BusVoltage"] == 48.0


def test_driver_status_values_carry_every_latched_fault_bit_in_dbc_order():
    """status_values() reads the fault bits as an int: each Fault* signal of the frame must be
    its DriveFault's membership, for every fault the drive can latch."""
    codec = PackedCodec.default()
    receiver = PackedCodec.default()
    positions = codec.signal_positions("DriverStatusL")
    encode = codec.ordered_encoder("DriverStatusL", STATUS_FIELDS)
    drive = _drive()
    drive.on_command(_command(torque=1.0, timeout_ms=5), 0)
    drive.on_rejected_command(1000)
    drive.update(6000)  # command timeout with a rejected frame: two bits
    drive.inject_fault("over_temperature", 1.0)
    drive.inject_fault("over_current")
    latched = drive.faults
    assert bin(latched.value).count("1") == 4
    values = receiver.decode(*encode(*drive.status_values()))
    assert values is not None
    for name, flag in FAULT_SIGNALS:
        assert values[positions[name]] == int(flag in latched), name
    assert values[positions["Temperature"]] == OVER_TEMPERATURE_C
    assert drive.status_signals() == dict(zip(STATUS_FIELDS, drive.status_values(), strict=True))


def test_device_payload_orders_are_the_dbc_payload_orders():
    """The node encodes the devices' tuples with encoders reordered to these field lists; they
    name exactly each frame's payload signals (no E2E signal, none missing)."""
    codec = PackedCodec.default()
    for frame, fields in (
        ("WheelEncoder1", ENCODER_FIELDS),
        ("LocalizationPose", POSE_FIELDS),
        ("LocalizationTwist", TWIST_FIELDS),
        ("DriverStatusR", STATUS_FIELDS),
    ):
        assert sorted(fields) == sorted(codec.frame(frame).payload_signals), frame


# --------------------------------------------------------------------------------- localization
def _ranges(codec: Codec):
    return {
        (frame, s.name): s
        for frame in ("LocalizationPose", "LocalizationTwist")
        for s in codec.frame(frame).signals
    }


def _truth(**values):
    base = {"x": 0.0, "y": 0.0, "phi": 0.0, "vx": 0.0, "vy": 0.0, "omega": 0.0}
    return SimpleNamespace(**{**base, **values})


def test_localization_reports_truth_wrapped_and_encodable():
    codec = Codec.default()
    node = LocalizationNode(LocalizationSettings(), np.random.default_rng(0), _ranges(codec))
    sample = node.sample(_truth(x=1.23456, y=-7.5, phi=3 * math.pi, vx=0.8, vy=-0.02, omega=0.1))
    assert sample.pose.position_x == 1.23456 and sample.pose.pose_valid == 1
    assert sample.twist.heading == pytest.approx(math.pi)
    receiver = Codec.default()
    twist = receiver.decode(
        codec.encode("LocalizationTwist", dict(zip(TWIST_FIELDS, sample.twist, strict=True)))
    )
    assert twist is not None and twist.signals["VelocityY"] == pytest.approx(-0.02)
    assert wrap_angle(-math.pi) == math.pi and wrap_angle(-3.0) == -3.0


def test_localization_clips_to_the_dbc_range_instead_of_failing():
    codec = Codec.default()
    node = LocalizationNode(LocalizationSettings(), np.random.default_rng(0), _ranges(codec))
    sample = node.sample(_truth(x=2000.0, vx=-9.0, vy=3.0, omega=10.0))
    assert sample.pose.position_x == codec.signal("LocalizationPose", "PositionX").maximum
    assert sample.twist.velocity_x == -4.096 and sample.twist.yaw_rate == 4.094
    assert node.clipped == 4
    codec.encode("LocalizationPose", dict(zip(POSE_FIELDS, sample.pose, strict=True)))
    codec.encode("LocalizationTwist", dict(zip(TWIST_FIELDS, sample.twist, strict=True)))
    invalid = node.sample(_truth(x=math.nan))
    assert invalid.pose.pose_valid == 0 and invalid.pose.position_x == 0.0
    for phi in (math.inf, -math.inf, math.nan):  # a diverged heading: "no fix", never a raise
        diverged = node.sample(_truth(x=1.0, phi=phi))
        assert diverged.pose.pose_valid == 0 and diverged.twist.heading == 0.0


def test_localization_noise_is_seeded_with_the_configured_spread():
    settings = LocalizationSettings(position_noise_m=0.01, heading_noise_rad=0.002)
    ranges = _ranges(Codec.default())
    first = LocalizationNode(settings, np.random.default_rng(3), ranges)
    again = LocalizationNode(settings, np.random.default_rng(3), ranges)
    xs = [first.sample(_truth()).pose.position_x for _ in range(2000)]
    assert xs == [again.sample(_truth()).pose.position_x for _ in range(2000)]
    assert 0.009 < float(np.std(xs)) < 0.011
    vx = [first.sample(_truth(vx=0.5)).twist.velocity_x for _ in range(10)]
    assert vx == [0.5] * 10  # velocity noise 0: exact


def test_localization_noise_is_six_draws_per_sample_though_drawn_in_blocks():
    """The node draws its normals a block at a time: the noise must be the numbers six draws
    per sample would give, scaled the way the numpy product did, across block boundaries."""
    settings = LocalizationSettings(
        position_noise_m=0.01,
        heading_noise_rad=0.002,
        velocity_noise_m_s=0.03,
        yaw_rate_noise_rad_s=0.004,
    )
    node = LocalizationNode(settings, np.random.default_rng([4, 2]), _ranges(Codec.default()))
    reference = np.random.default_rng([4, 2])
    sigma = np.array([0.01, 0.01, 0.002, 0.03, 0.03, 0.004])
    truth = _truth(x=1.0, y=-2.0, phi=0.3, vx=0.5, vy=0.01, omega=0.2)
    for _ in range(NOISE_BLOCK_SAMPLES + 3):
        noise = reference.standard_normal(6) * sigma
        sample = node.sample(truth)
        assert sample.pose.position_x == truth.x + float(noise[0])
        assert sample.pose.position_y == truth.y + float(noise[1])
        assert sample.twist.heading == wrap_angle(truth.phi + float(noise[2]))
        assert sample.twist.velocity_x == truth.vx + float(noise[3])
        assert sample.twist.velocity_y == truth.vy + float(noise[4])
        assert sample.twist.yaw_rate == truth.omega + float(noise[5])


def test_localization_without_noise_draws_nothing_and_sends_the_truth():
    """Every sigma 0: no draw from the generator, and the values are those the noisy path
    gives with zero sigmas (truth + 0·n), heading wrapped, out-of-range values clipped."""
    rng = np.random.default_rng([4, 2])
    state = rng.bit_generator.state
    node = LocalizationNode(LocalizationSettings(), rng, _ranges(Codec.default()))
    for truth in (
        _truth(x=1.0, y=-2.0, phi=0.3, vx=0.5, vy=0.01, omega=0.2),
        _truth(x=-0.0, y=0.0, phi=-math.pi, vx=-0.0, vy=0.0, omega=0.0),
        _truth(x=2000.0, y=-5.0, phi=7.0, vx=9.0, vy=0.0, omega=-0.5),
    ):
        pose, twist = node.sample(truth)
        assert (pose.position_x, pose.position_y) == (
            min(truth.x + 0.0, 838.8607),
            truth.y + 0.0,
        )
        assert twist == (wrap_angle(truth.phi + 0.0), min(truth.vx, 4.095), truth.vy, truth.omega)
    assert rng.bit_generator.state == state and node.clipped == 2


# --------------------------------------------------------------------------------- settings
def test_settings_defaults_and_ignored_plant_keys():
    settings = sim_settings(load_config(None, {"sim": {"plant": "ideal", "duration_s": 5.0}}))
    assert settings.encoder == EncoderSettings(4096, 1.0e6, "on_sync", 0.002, 0.0, 0.0)
    assert settings.driver == DriverSettings(0.02, 0.01)
    assert settings.localization == LocalizationSettings(0.0, 0.0, 0.0, 0.0)
    assert (settings.faults, settings.seed, settings.truth_log) == ((), 0, None)


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ({"encoder": {"mode": "sometimes"}}, "sim.encoder.mode"),
        ({"encoder": {"counts_per_rev": 0}}, "sim.encoder.counts_per_rev"),
        ({"encoder": {"timer_hz": "1e6"}}, "sim.encoder.timer_hz"),
        ({"encoder": {"lines": 1024}}, "sim.encoder.lines: unknown key"),
        ({"driver": {"command_timeout_s": 0}}, "sim.driver.command_timeout_s"),
        ({"localization": {"position_noise_m": -1}}, "sim.localization.position_noise_m"),
        ({"seed": -3}, "sim.seed"),
        ({"truth_log": 5}, "sim.truth_log"),
        ({"faults": {"kind": "drop"}}, "sim.faults: must be a list"),
        ({"faults": [{"kind": "drop", "frames": ["Nope"]}]}, r"sim.faults\[0\].frames"),
        (
            {"faults": [{"kind": "drop", "frames": ["Sync"]}, {"kind": "drop", "probability": 2}]},
            r"sim.faults\[1\].frames: missing",
        ),
        (
            {"faults": [{"kind": "drop", "frames": ["Sync"], "probability": 2}]},
            r"sim.faults\[0\].probability: must be in \[0.0, 1.0\], got 2",
        ),
    ],
)
def test_settings_errors_name_the_key(section, message):
    with pytest.raises(ConfigError, match=message):
        load_config(None, {"sim": section})


# --------------------------------------------------------------------------------- truth log
def _truth_sample():
    return SimpleNamespace(
        x=1.0 / 3.0,
        y=2.0,
        phi=0.1,
        vx=0.5,
        vy=-0.01,
        omega=0.05,
        wheel_angle=(1.0, 2.0, 3.0, 4.0),
        wheel_rate=(2.0, 2.0, 2.2, 2.2),
        longitudinal_slip=(0.0, -0.1, 0.0, 0.0),
        lateral_velocity=(0.01, 0.02, 0.03, 0.04),
        lateral_force=(-1.0, -2.0, -3.0, -4.0),
    )


def test_truth_log_round_trips_through_csv(tmp_path):
    log = TruthLog(wheel_radius_m=0.25)
    truth = _truth_sample()
    log.record(0.002, 1, truth, (3.0, -3.0), (1, 2), (0, 1))
    log.record(0.004, 2, truth, (4.0, -4.0), (1, 1), (0, 0))
    path = log.write_csv(tmp_path / "out" / "truth.csv")
    lines = path.read_text().splitlines()
    assert lines[0].split(",") == list(COLUMNS)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert np.array_equal(data, log.as_array())
    assert log.column("tau4_nm").tolist() == [-3.0, -4.0]
    assert log.column("x_m")[0] == 1.0 / 3.0
    assert log.column("slip_ratio2")[0] == pytest.approx(0.1 / 0.5)
    assert slip_ratio(0.0, 0.0, 0.25) == 0.0
    with pytest.raises(KeyError, match="no column"):
        log.column("speed")


def test_truth_log_keeps_every_row_across_chunks_in_order():
    log, truth = TruthLog(wheel_radius_m=0.25), _truth_sample()
    rows = 2 * CHUNK_ROWS + 7
    for k in range(rows):
        log.record(k * 0.002, k % 256, truth, (float(k), 0.0), (1, 1), (0, 0))
    assert len(log) == rows
    assert log.column("tau1_nm").tolist() == [float(k) for k in range(rows)]
    assert log.as_array().shape == (rows, len(COLUMNS))
    assert log.dropped_rows == 0


def test_a_bounded_truth_log_keeps_the_most_recent_rows():
    log, truth = TruthLog(wheel_radius_m=0.25, max_rows=CHUNK_ROWS), _truth_sample()
    rows = 5 * CHUNK_ROWS + 3
    for k in range(rows):
        log.record(k * 0.002, k % 256, truth, (float(k), 0.0), (1, 1), (0, 0))
    kept = log.column("tau1_nm")
    assert CHUNK_ROWS <= len(kept) <= 2 * CHUNK_ROWS
    assert kept[-1] == rows - 1 and np.all(np.diff(kept) == 1.0)  # the newest, contiguous
    assert log.dropped_rows == rows - len(kept)
    with pytest.raises(ValueError, match="max_rows"):
        log.limit(0)


def test_driver_re_enables_with_the_next_command_once_estop_frames_are_back():
    drive = _drive()
    drive.on_estop(False, 0)
    drive.on_command(_command(torque=6.0), 0)
    for now in range(2_000, 302_000, 2_000):  # EStop frames stop; commands keep coming
        drive.on_command(_command(torque=6.0), now)
    drive.update(302_000)
    assert drive.stopped and drive.state is DriveState.DISABLED
    assert drive.status_signals()["MeasuredTorque"] == 0.0 and drive.faults == DriveFault.NONE
    drive.on_estop(False, 304_000)
    assert drive.state is DriveState.DISABLED  # no command since: still off
    drive.on_command(_command(torque=6.0), 304_500)
    assert drive.state is DriveState.ENABLED
    assert drive.status_signals()["MeasuredTorque"] == 6.0  # what the daemon's ramp must bound


def test_driver_reports_the_torque_a_second_sender_commands():
    drive = _drive()
    drive.on_command(_command(torque=-10.0), 0)
    drive.on_command(_command(torque=300.0), 500)  # a spoofed frame with valid E2E
    assert drive.status_signals()["MeasuredTorque"] == 40.0  # clipped, but reported
