"""Item 8 of issue 12: a late encoder is not an encoder fault, a spun-out wheel is neither.

Frames come from the ideal encoder-node model through the real encoder port and M/T estimator;
"CPU load" is a loop whose Syncs (so the encoder frames, one per Sync) are 30 ms apart while
every frame on the wire is valid.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np
import pytest

from firmware_py.estimation import EncoderSample, MTParameters
from firmware_py.estimation.encoder_port import EncoderPort, EncoderPortConfig
from firmware_py.estimation.ideal_encoder import EncoderNodeModel, simulate_node, speed_profile
from firmware_py.runtime.encoder_condition import (
    EncoderConditionTracker,
    WheelObservation,
    wheel_slips,
)
from firmware_py.runtime.supervisor import (
    EncoderCondition,
    FaultReason,
    Health,
    State,
    Supervisor,
    SupervisorLimits,
)

CPR = 4096
PARAMS = MTParameters(counts_per_rev=CPR)


@dataclasses.dataclass(frozen=True)
class Frame:
    name: str
    signals: Mapping[str, int]
    timestamp: float


def frames(wheel: int, sync_times: np.ndarray, speed: float, **node) -> list[Frame]:
    end = float(sync_times[-1]) + 0.01
    times, angles = speed_profile([(end + 0.2, speed)], start_time_s=-0.2)
    run = simulate_node(EncoderNodeModel(CPR, boot_time_s=-0.2, **node), times, angles, sync_times)
    return [_frame(wheel, s) for s in run.samples]


def _frame(wheel: int, s: EncoderSample) -> Frame:
    signals = {
        "AliveCounter": s.alive_counter,
        "NodeReset": int(s.node_reset),
        "EdgeDirection": int(s.forward),
        "SensorFault": int(s.sensor_fault),
        "EdgeCount": s.edge_count,
        "EdgeTime": s.edge_time,
        "SinceEdge": s.since_edge_ms,
    }
    return Frame(f"WheelEncoder{wheel}", signals, s.host_time_s)


def observe(port: EncoderPort, now: float) -> list[WheelObservation]:
    return [
        WheelObservation(
            valid=port.reading(w, now).valid,
            age_s=port.reading(w, now).age_s,
            frame_time_s=port.estimate(w).host_time_s,
            counters=port.anomalies(w),
        )
        for w in (1, 2, 3, 4)
    ]


def health(now: float, valid: Sequence[bool], **fields) -> Health:
    return Health(
        now=now,
        encoder_age=(0.001,) * 4,
        encoder_valid=tuple(valid),
        localization_age=0.001,
        driver_age=(0.002, 0.002),
        driver_fault=(False, False),
        driver_enabled=(True, True),
        rejected_frames=0,
        consecutive_misses=0,
        **fields,
    )


def run(period: float, *, sensor_fault_from: float | None = None) -> Supervisor:
    sync_times = np.arange(0.0, 0.6, period)
    streams = [frames(w, sync_times, 8.0) for w in (1, 2, 3, 4)]
    if sensor_fault_from is not None:
        streams[1] = [
            dataclasses.replace(f, signals={**f.signals, "SensorFault": 1})
            if f.timestamp >= sensor_fault_from
            else f
            for f in streams[1]
        ]
    port = EncoderPort(EncoderPortConfig(PARAMS))
    tracker = EncoderConditionTracker(stale_after_s=PARAMS.stale_after_s)
    sup = Supervisor(SupervisorLimits(encoder_timeout_s=0.02, loop_stall_s=0.1))
    sup.start()
    for k, now in enumerate(sync_times.tolist()):
        for stream in streams:
            port.update(stream[k])
        wheels = observe(port, now + 0.0005)  # the tick reads right after its frames
        conditions = tracker.classify(wheels)
        valid = [w.valid for w in wheels]
        fields = {"encoder_condition": conditions, "encoder_gap": tracker.gaps}
        h = health(now, valid, **fields)
        if k >= 3:  # the estimator's first windows are invalid by design
            if sup.update(h) is State.FAULT:
                break
        else:
            sup.update(dataclasses.replace(h, encoder_valid=(True,) * 4))
    return sup


def test_on_time_frames_keep_running():
    assert run(0.002).state is State.RUNNING


def test_valid_frames_30_ms_apart_under_load_are_late_not_an_encoder_fault():
    sup = run(0.03)
    # Today's estimator invalidates every frame after a gap beyond stale_after_s (a stale gap);
    # an estimator that keeps a gapless window valid would keep RUNNING. Never EncoderFault.
    assert sup.reason is not FaultReason.ENCODER_FAULT, sup.detail
    if sup.state is State.FAULT:
        assert sup.reason is FaultReason.ENCODER_LATE, sup.detail
        assert "30.0 ms between its frames (frames valid, not fresh)" in sup.detail
    else:
        assert sup.state is State.RUNNING


def test_a_stale_gap_or_an_old_frame_is_late():
    from firmware_py.estimation import AnomalyCounters

    tracker = EncoderConditionTracker(stale_after_s=0.02)
    ok = WheelObservation(valid=True, age_s=0.001, frame_time_s=1.0, counters=AnomalyCounters())
    tracker.classify([ok] * 4)
    gap = WheelObservation(
        valid=False, age_s=0.001, frame_time_s=1.03, counters=AnomalyCounters(stale_gaps=1)
    )
    old = WheelObservation(valid=False, age_s=0.05, frame_time_s=1.0, counters=AnomalyCounters())
    conditions = tracker.classify([gap, old, ok, ok])
    assert conditions[:2] == (EncoderCondition.LATE, EncoderCondition.LATE)
    assert tracker.gaps[0] == pytest.approx(0.03)


def test_a_sensor_fault_is_still_an_encoder_fault():
    sup = run(0.002, sensor_fault_from=0.3)
    assert sup.reason is FaultReason.ENCODER_FAULT
    assert "encoder 2 reports SensorFault" in sup.detail


def test_an_unexplained_invalid_reading_is_reinitialising():
    tracker = EncoderConditionTracker(stale_after_s=0.02)
    from firmware_py.estimation import AnomalyCounters

    fresh = WheelObservation(valid=False, age_s=0.001, frame_time_s=1.0, counters=AnomalyCounters())
    assert tracker.classify([fresh] * 4) == (EncoderCondition.REINITIALISING,) * 4


def test_slips_are_zero_when_wheels_roll_with_the_platform():
    r, b, vx, omega = 0.254, 0.3, 1.0, 0.5
    rates = [(vx - omega * y) / r for y in (b, b, -b, -b)]
    assert wheel_slips(rates, vx, omega, r, b) == pytest.approx((0.0,) * 4, abs=1e-12)


def test_a_wheel_spinning_in_place_has_its_slip_and_the_others_none():
    r, b = 0.254, 0.3
    slips = wheel_slips([0.0, 10.0, 0.0, 0.0], 0.0, 0.0, r, b)
    assert slips == pytest.approx((0.0, 2.54, 0.0, 0.0))
    assert not any(math.isnan(s) for s in slips)
