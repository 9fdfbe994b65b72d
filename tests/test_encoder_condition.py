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
from firmware_py.safety.encoder_condition import EncoderConditionTracker, wheel_slips
from firmware_py.safety.supervisor import (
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


def observe(port: EncoderPort, now: float) -> tuple[tuple[bool, ...], tuple[float, ...], list]:
    """What the IO hands the tracker: valid flags and ages of the readings at ``now``, and
    each wheel's (fault_frames, reset_count, stale_gaps) from its anomaly counters."""
    readings = [port.reading(w, now) for w in (1, 2, 3, 4)]
    counters = [port.anomalies(w) for w in (1, 2, 3, 4)]
    return (
        tuple(r.valid for r in readings),
        tuple(r.age_s for r in readings),
        [(c.fault_frames, c.reset_count, c.stale_gaps) for c in counters],
    )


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
        valid, ages, counts = observe(port, now + 0.0005)  # the tick reads after its frames
        assert counts == list(port.condition_counts())
        conditions = tracker.classify(now + 0.0005, valid, ages, counts)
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
    tracker = EncoderConditionTracker(stale_after_s=0.02)
    none = (0, 0, 0)
    tracker.classify(1.001, (True,) * 4, (0.001,) * 4, [none] * 4)
    # wheel 1: a new frame 30 ms later after a stale gap; wheel 2: no new frame, now 50 ms old
    conditions = tracker.classify(
        1.031, (False, False, True, True), (0.001, 0.031, 0.001, 0.001), [(0, 0, 1), *[none] * 3]
    )
    assert conditions == (EncoderCondition.LATE, EncoderCondition.LATE, *[EncoderCondition.OK] * 2)
    assert tracker.gaps[0] == pytest.approx(0.03)
    assert tracker.gaps[1] is None  # the same frame again: no gap yet


def test_the_first_cause_seen_is_kept_while_the_reading_stays_invalid():
    tracker = EncoderConditionTracker(stale_after_s=0.02)
    tracker.classify(1.0, (True,) * 4, (0.001,) * 4, [(0, 0, 0)] * 4)
    faulted = [(1, 0, 0), (0, 1, 0), (0, 0, 0), (0, 0, 0)]
    first = tracker.classify(1.002, (False, False, True, True), (0.001,) * 4, faulted)
    assert first[:2] == (EncoderCondition.SENSOR_FAULT, EncoderCondition.REINITIALISING)
    again = tracker.classify(1.004, (False, False, True, True), (0.001,) * 4, faulted)
    assert again == first
    assert tracker.classify(1.006, (True,) * 4, (0.001,) * 4, faulted) == (EncoderCondition.OK,) * 4


def test_classify_wants_four_of_each():
    with pytest.raises(ValueError, match="expected 4 of each"):
        EncoderConditionTracker(stale_after_s=0.02).classify(1.0, (True,) * 3, (0.0,) * 4, [])


def test_a_sensor_fault_is_still_an_encoder_fault():
    sup = run(0.002, sensor_fault_from=0.3)
    assert sup.reason is FaultReason.ENCODER_FAULT
    assert "encoder 2 reports SensorFault" in sup.detail


def test_an_unexplained_invalid_reading_is_reinitialising():
    tracker = EncoderConditionTracker(stale_after_s=0.02)
    fresh = tracker.classify(1.001, (False,) * 4, (0.001,) * 4, [(0, 0, 0)] * 4)
    assert fresh == (EncoderCondition.REINITIALISING,) * 4


def test_slips_are_zero_when_wheels_roll_with_the_platform():
    r, b, vx, omega = 0.254, 0.3, 1.0, 0.5
    rates = [(vx - omega * y) / r for y in (b, b, -b, -b)]
    assert wheel_slips(rates, vx, omega, r, b) == pytest.approx((0.0,) * 4, abs=1e-12)


def test_a_wheel_spinning_in_place_has_its_slip_and_the_others_none():
    r, b = 0.254, 0.3
    slips = wheel_slips([0.0, 10.0, 0.0, 0.0], 0.0, 0.0, r, b)
    assert slips == pytest.approx((0.0, 2.54, 0.0, 0.0))
    assert not any(math.isnan(s) for s in slips)


def test_gaps_and_conditions_follow_the_per_wheel_rule_on_random_ticks():
    """The tracker's four wheels, computed together, against the rule for one wheel at a time:
    a finite receive time ``now - age`` that differs from the last one is a new frame, and its
    gap is measured from the last finite one; other ages (inf, NaN) change nothing."""
    rng = np.random.default_rng(8)
    stale = 0.05
    tracker = EncoderConditionTracker(stale)
    last = [math.nan] * 4
    gaps: list[float | None] = [None] * 4
    counts = [(0, 0, 0)] * 4
    now = 0.0
    for _ in range(3000):
        now += float(rng.choice([0.002, 0.0, 0.03]))
        ages = tuple(
            float(rng.choice([0.0, 0.001, 0.002, 0.07, math.inf, math.nan])) for _ in range(4)
        )
        valid = tuple(bool(v) for v in rng.random(4) < 0.8)
        counts = [tuple(c + int(rng.random() < 0.05) for c in wheel) for wheel in counts]
        conditions = tracker.classify(now, valid, ages, counts)
        for index, age in enumerate(ages):
            frame_time = now - age
            if math.isfinite(frame_time) and frame_time != last[index]:
                if math.isfinite(last[index]):
                    gaps[index] = frame_time - last[index]
                last[index] = frame_time
        assert tracker.gaps == tuple(gaps)
        assert len(conditions) == 4
        for ok, condition in zip(valid, conditions, strict=True):
            assert (condition is EncoderCondition.OK) == ok


def test_wheel_slips_are_the_lateral_sign_formula_to_the_last_bit():
    """``r·θ̇ − (vx − ω·s·b)`` with s = +1 for wheels 1, 2 and −1 for 3, 4, computed as written,
    gives the same floats (signed zeros, infinities and NaN included)."""
    rng = np.random.default_rng(16)
    specials = [0.0, -0.0, math.inf, -math.inf, math.nan, 1e-300, -3.5]
    for _ in range(5000):
        rates = [float(v) for v in rng.normal(0.0, 20.0, 4)]
        vx, omega = float(rng.normal(0.0, 2.0)), float(rng.normal(0.0, 3.0))
        if rng.random() < 0.3:
            vx, omega = float(rng.choice(specials)), float(rng.choice(specials))
        r, b = 0.0825, float(rng.uniform(0.1, 0.5))
        expected = tuple(
            r * w - (vx - omega * s * b) for w, s in zip(rates, (1.0, 1.0, -1.0, -1.0), strict=True)
        )
        assert repr(wheel_slips(rates, vx, omega, r, b)) == repr(expected)
