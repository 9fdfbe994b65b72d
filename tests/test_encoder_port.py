"""Encoder port: WheelEncoder frames -> per-wheel angle, velocity, validity, age, counters."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
import pytest

from firmware_py.estimation import ALIVE_COUNTER_MODULUS, EncoderSample, MTParameters
from firmware_py.estimation.encoder_port import (
    EncoderFrameError,
    EncoderPort,
    EncoderPortConfig,
    EncoderPortError,
    WheelReading,
    sample_from_frame,
)
from firmware_py.estimation.ideal_encoder import EncoderNodeModel, simulate_node, speed_profile
from hal.e2e import ALIVE_COUNTER_MODULUS as E2E_ALIVE_MODULUS
from ssmp_config.schema import EstimatorSection

CPR = 4096
STEP = 2.0 * math.pi / CPR
CONFIG = EncoderPortConfig(MTParameters(counts_per_rev=CPR))


@dataclasses.dataclass(frozen=True)
class Frame:
    name: str
    signals: Mapping[str, int]
    timestamp: float


def to_frame(wheel: int, sample: EncoderSample) -> Frame:
    return Frame(
        name=f"WheelEncoder{wheel}",
        signals={
            "CRC": 0,
            "AliveCounter": sample.alive_counter,
            "NodeReset": int(sample.node_reset),
            "EdgeDirection": int(sample.forward),
            "SensorFault": int(sample.sensor_fault),
            "EdgeCount": sample.edge_count,
            "EdgeTime": sample.edge_time,
            "SinceEdge": sample.since_edge_ms,
        },
        timestamp=sample.host_time_s,
    )


def wheel_samples(speed: float, duration: float = 0.3, **node: int) -> list[EncoderSample]:
    lead = 0.2
    times, angles = speed_profile([(lead + duration + 0.01, speed)], start_time_s=-lead)
    run = simulate_node(
        EncoderNodeModel(CPR, boot_time_s=-lead, **node),
        times,
        angles,
        np.arange(0.0, duration, 0.002),
    )
    return list(run.samples)


def test_alive_counter_modulus_matches_the_e2e_profile() -> None:
    assert ALIVE_COUNTER_MODULUS == E2E_ALIVE_MODULUS


def test_four_wheels_are_routed_by_frame_name() -> None:
    port = EncoderPort(CONFIG)
    speeds = {1: 3.0, 2: -8.0, 3: 40.0, 4: 0.9}
    streams = {w: wheel_samples(v, count_at_boot=1000 * w) for w, v in speeds.items()}
    for k in range(len(streams[1])):
        for wheel in (1, 2, 3, 4):
            port.update(to_frame(wheel, streams[wheel][k]))
    now = streams[1][-1].host_time_s + 0.001
    readings = port.readings(now)
    assert len(readings) == 4 and all(isinstance(r, WheelReading) for r in readings)
    for wheel, reading in zip((1, 2, 3, 4), readings, strict=True):
        assert reading == port.reading(wheel, now)
        assert reading.valid and not reading.bounded
        assert reading.velocity_rad_s == pytest.approx(speeds[wheel], rel=1e-3)
        assert reading.angle_rad == pytest.approx(speeds[wheel] * 0.298, abs=3 * STEP)
        assert reading.age_s == pytest.approx(0.001)
        assert reading.reset_count == 0


def test_other_frames_are_ignored() -> None:
    port = EncoderPort(CONFIG)
    sample = wheel_samples(5.0)[0]
    for name in ("DriverStatusL", "WheelEncoder5", "WheelEncoder", "WheelEncoder1x", "SYNC"):
        port.update(dataclasses.replace(to_frame(1, sample), name=name))
    assert port.anomalies(1).accepted == 0
    assert all(math.isinf(r.age_s) and not r.valid for r in port.readings(1.0))


def test_only_the_fed_wheel_becomes_valid() -> None:
    port = EncoderPort(CONFIG)
    samples = wheel_samples(6.0)
    for sample in samples:
        port.update(to_frame(3, sample))
    now = samples[-1].host_time_s
    assert [r.valid for r in port.readings(now)] == [False, False, True, False]
    assert port.reading(1, now).velocity_rad_s == 0.0


def test_stale_reading_is_invalid() -> None:
    port = EncoderPort(CONFIG)
    samples = wheel_samples(6.0)
    for sample in samples:
        port.update(to_frame(2, sample))
    last = samples[-1].host_time_s
    fresh = port.reading(2, last + CONFIG.estimator.stale_after_s * 0.9)
    stale = port.reading(2, last + CONFIG.estimator.stale_after_s * 1.1)
    assert fresh.valid and fresh.velocity_rad_s == pytest.approx(6.0, rel=1e-3)
    assert not stale.valid and stale.velocity_rad_s == 0.0 and not stale.bounded
    assert stale.age_s == pytest.approx(CONFIG.estimator.stale_after_s * 1.1)
    assert stale.angle_rad == fresh.angle_rad  # the angle is kept
    assert port.reading(2, last - 0.5).age_s == 0.0  # a frame newer than `now` is fresh


def test_sensor_fault_reset_and_anomaly_counters() -> None:
    port = EncoderPort(CONFIG)
    samples = wheel_samples(10.0, duration=0.4)
    stream = []
    for k, sample in enumerate(samples):
        if 40 <= k < 45:
            sample = dataclasses.replace(sample, sensor_fault=True)
        if k == 100:
            continue  # lost
        stream.append(sample)
        if k == 20:
            stream.append(dataclasses.replace(sample, host_time_s=sample.host_time_s + 1e-4))
    for k, sample in enumerate(stream):
        port.update(to_frame(4, sample))
        if 41 <= k < 46:
            assert not port.reading(4, sample.host_time_s).valid
    counters = port.anomalies(4)
    assert (counters.fault_frames, counters.missing, counters.repeated) == (5, 1, 1)
    assert port.reading(4, stream[-1].host_time_s).valid
    # the node reboots: counters restart from zero, NodeReset set for 100 ms
    lead = 0.2
    times, angles = speed_profile([(lead + 1.0, 10.0)], start_time_s=-lead)
    boot = stream[-1].host_time_s + 0.003
    rebooted = simulate_node(
        EncoderNodeModel(CPR, boot_time_s=boot),
        times,
        angles,
        np.arange(boot + 0.0005, boot + 0.2, 0.002),
    ).samples
    angle_before = port.reading(4, boot).angle_rad
    port.update(to_frame(4, rebooted[0]))
    after_reset = port.reading(4, rebooted[0].host_time_s)
    assert not after_reset.valid and after_reset.reset_count == 1
    assert after_reset.angle_rad == angle_before  # continuous: no jump from the new counters
    for sample in rebooted[1:]:
        port.update(to_frame(4, sample))
    final = port.reading(4, rebooted[-1].host_time_s)
    assert final.valid and final.velocity_rad_s == pytest.approx(10.0, rel=1e-3)
    assert final.reset_count == 1 and port.anomalies(4).node_resets == 1


def test_wheel_signs_flip_mirrored_wheels() -> None:
    config = EncoderPortConfig(MTParameters(counts_per_rev=CPR), wheel_signs=(1, 1, -1, -1))
    port = EncoderPort(config)
    samples = wheel_samples(4.0)
    for sample in samples:
        port.update(to_frame(1, sample))
        port.update(to_frame(3, sample))
    now = samples[-1].host_time_s
    left, right = port.reading(1, now), port.reading(3, now)
    assert right.velocity_rad_s == pytest.approx(-left.velocity_rad_s)
    assert right.angle_rad == pytest.approx(-left.angle_rad)
    assert port.estimate(3).velocity_rad_s == pytest.approx(left.velocity_rad_s)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"EdgeCount": None}, "WheelEncoder2: signal EdgeCount missing"),
        ({"EdgeTime": 2.5}, "WheelEncoder2: signal EdgeTime=2.5 is not an integer"),
        ({"NodeReset": 2}, "WheelEncoder2: signal NodeReset=2 is not 0 or 1"),
        ({"EdgeCount": 70_000}, "WheelEncoder2: EdgeCount=70000 outside 0..65535"),
        ({"SinceEdge": -1}, "WheelEncoder2: SinceEdge=-1 outside 0..255"),
    ],
)
def test_bad_frames_raise_naming_frame_and_signal(
    change: dict[str, float | None], message: str
) -> None:
    frame = to_frame(2, wheel_samples(1.0)[0])
    signals = dict(frame.signals)
    for key, value in change.items():
        if value is None:
            del signals[key]
        else:
            signals[key] = value  # type: ignore[assignment]
    port = EncoderPort(CONFIG)
    with pytest.raises(EncoderFrameError) as info:
        port.update(dataclasses.replace(frame, signals=signals))
    assert str(info.value) == message


def test_integral_floats_are_accepted_and_decoded() -> None:
    frame = to_frame(1, wheel_samples(1.0)[3])
    floats = {k: float(v) for k, v in frame.signals.items()}
    assert sample_from_frame(dataclasses.replace(frame, signals=floats)) == sample_from_frame(frame)


def test_bad_wheel_now_and_config_are_rejected() -> None:
    port = EncoderPort(CONFIG)
    for wheel in (0, 5, True, 1.0):
        with pytest.raises(EncoderPortError, match=r"wheel must be an integer 1\.\.4"):
            port.reading(wheel, 0.0)  # type: ignore[arg-type]
    with pytest.raises(EncoderPortError, match="now must be a finite time"):
        port.reading(1, math.nan)
    with pytest.raises(EncoderPortError, match="wheel_signs"):
        EncoderPortConfig(MTParameters(counts_per_rev=CPR), wheel_signs=(1, 1, 0, 1))
    with pytest.raises(EncoderPortError, match="config must be EncoderPortConfig"):
        EncoderPort({"counts_per_rev": CPR})  # type: ignore[arg-type]


def test_config_from_the_estimator_section() -> None:
    section = EstimatorSection(
        counts_per_rev=2048, timer_hz=1.0e6, max_edge_age_s=0.3, stale_after_s=0.05
    )
    config = EncoderPortConfig.from_section(section)
    assert config.estimator == MTParameters(
        counts_per_rev=2048, timer_hz=1.0e6, max_edge_age_s=0.3, stale_after_s=0.05
    )
    assert config.wheel_signs == (1, 1, 1, 1)


def test_the_plain_int_path_gives_what_the_sample_path_gives_on_random_streams() -> None:
    """``update`` on the decoder's plain ints goes straight to ``update_fields``: frame by frame
    the same readings and counters as the sample path (``sample_from_frame`` + ``update``), on
    streams with jumps, repeats, faults, resets and signals given as integral floats."""
    rng = np.random.default_rng(16)
    fast = EncoderPort(CONFIG)
    slow = EncoderPort(CONFIG)
    slow_estimators = slow._estimators
    t, counts = 0.0, [0, 0, 0, 0]
    for _ in range(3000):
        wheel = int(rng.integers(1, 5))
        t += float(rng.uniform(0.0, 0.004))
        counts[wheel - 1] = (counts[wheel - 1] + int(rng.integers(-3, 40))) % 65536
        signals = {
            "AliveCounter": int(rng.integers(0, E2E_ALIVE_MODULUS)),
            "NodeReset": int(rng.random() < 0.02),
            "EdgeDirection": int(rng.random() < 0.8),
            "SensorFault": int(rng.random() < 0.02),
            "EdgeCount": counts[wheel - 1],
            "EdgeTime": int(rng.integers(0, 65536)),
            "SinceEdge": int(rng.integers(0, 256)),
        }
        if rng.random() < 0.1:
            signals = {k: float(v) for k, v in signals.items()}  # the exact-check path
        frame = Frame(f"WheelEncoder{wheel}", signals, t)
        fast.update(frame)
        slow_estimators[wheel - 1].update(sample_from_frame(frame))
        assert fast.readings(t) == slow.readings(t)
        counters = fast.anomalies(wheel)  # kept up to date frame by frame
        expected = (counters.fault_frames, counters.reset_count, counters.stale_gaps)
        assert fast.condition_counts()[wheel - 1] == expected
    for wheel in range(1, 5):
        assert fast.anomalies(wheel) == slow.anomalies(wheel)
        counters = fast.anomalies(wheel)
        expected = (counters.fault_frames, counters.reset_count, counters.stale_gaps)
        assert fast.condition_counts()[wheel - 1] == expected


@pytest.mark.parametrize("signs", [(1, 1, 1, 1), (1, 1, -1, -1)])
def test_readings_and_columns_are_the_four_single_readings_fresh_stale_and_unfed(signs) -> None:
    port = EncoderPort(EncoderPortConfig(MTParameters(counts_per_rev=CPR), wheel_signs=signs))
    streams = {1: wheel_samples(3.0), 3: wheel_samples(-7.0, count_at_boot=500)}
    for k in range(len(streams[1])):
        for wheel, stream in streams.items():
            port.update(to_frame(wheel, stream[k]))
        now = streams[1][k].host_time_s
        stale = CONFIG.estimator.stale_after_s
        for at in (now, now + 0.5 * stale, now + 2.0 * stale, now - 1.0, int(now)):
            readings = tuple(port.reading(w, at) for w in (1, 2, 3, 4))
            assert port.readings(at) == readings
            assert port.columns(at) == (
                tuple(r.velocity_rad_s for r in readings),
                tuple(r.valid for r in readings),
                tuple(r.age_s for r in readings),
            )
    last = port.readings(streams[1][-1].host_time_s)
    assert last[0].valid and last[2].valid and not last[1].valid
    assert last[2].velocity_rad_s == pytest.approx(-7.0 * signs[2], rel=1e-3)
    with pytest.raises(EncoderPortError, match="now must be a finite time"):
        port.readings(math.nan)
    with pytest.raises(EncoderPortError, match="now must be a finite time"):
        port.columns(math.inf)
