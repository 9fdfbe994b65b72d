"""M/T wheel-velocity estimator: accuracy, no-edge bound and every frame anomaly.

The node side is simulated by ``firmware_py.estimation.ideal_encoder`` (exact edge instants of
a piecewise-linear angle trajectory, quantised wrapping node counters).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.estimation import (
    ALIVE_COUNTER_MODULUS,
    CountPerWindowEstimator,
    EncoderSample,
    EncoderSampleError,
    EstimatorParameterError,
    FrameVerdict,
    MethodInputError,
    MTEstimator,
    MTParameters,
    VelocityEstimate,
    VelocitySource,
    count_per_window_velocity,
    edge_period_velocity,
)
from firmware_py.estimation.ideal_encoder import (
    EncoderNodeModel,
    NodeRun,
    TrajectoryError,
    edge_train,
    simulate_node,
    speed_profile,
)
from firmware_py.estimation.wrap import forward_delta, signed_delta

CPR = 4096
STEP = 2.0 * math.pi / CPR
COUNT_MOD = 2**16
TIME_MOD = 2**24
PARAMS = MTParameters(counts_per_rev=CPR)
FAST = settings(max_examples=25, deadline=None)

speeds_above_resolution = st.floats(1.0, 200.0).flatmap(lambda v: st.sampled_from((v, -v)))
count_near_wrap = st.integers(COUNT_MOD - 60, COUNT_MOD - 1) | st.integers(0, 60)


def boot_values_wrapping_soon(
    speed: float, lead_s: float, edges_to_wrap: int, ticks_to_wrap: int
) -> tuple[int, int]:
    """Node count and timer at boot such that both wrap shortly after the first sample."""
    edges_in_lead = round(abs(speed) * lead_s / STEP)
    if speed > 0:
        count = COUNT_MOD - edges_in_lead - edges_to_wrap
    else:
        count = edges_in_lead + edges_to_wrap
    timer = TIME_MOD - round(lead_s * 1e6) - ticks_to_wrap
    return count % COUNT_MOD, timer % TIME_MOD


def constant_run(
    speed: float,
    sample_hz: float = 500.0,
    duration_s: float = 0.4,
    count_at_boot: int = 0,
    timer_at_boot: int = 0,
    lead_s: float = 0.15,
) -> NodeRun:
    """Node booted ``lead_s`` before the first sample, wheel at ``speed`` rad/s throughout."""
    node = EncoderNodeModel(
        CPR, boot_time_s=-lead_s, count_at_boot=count_at_boot, timer_at_boot=timer_at_boot
    )
    times, angles = speed_profile([(lead_s + duration_s + 0.01, speed)], start_time_s=-lead_s)
    return simulate_node(node, times, angles, np.arange(0.0, duration_s, 1.0 / sample_hz))


def feed(
    samples: list[EncoderSample] | tuple[EncoderSample, ...], params: MTParameters = PARAMS
) -> tuple[MTEstimator, list[FrameVerdict], list[VelocityEstimate]]:
    estimator = MTEstimator(params)
    verdicts, estimates = [], []
    for sample in samples:
        verdicts.append(estimator.update(sample))
        estimates.append(estimator.estimate)
    return estimator, verdicts, estimates


def after_first_mt(estimates: list[VelocityEstimate]) -> list[int]:
    """Indices from the first exact M/T window on."""
    first = next(i for i, e in enumerate(estimates) if e.source is VelocitySource.MT)
    return list(range(first, len(estimates)))


def rel_error(value: float, truth: float) -> float:
    return abs(value - truth) / abs(truth)


# -- accuracy -------------------------------------------------------------------------------


@FAST
@given(
    speed=speeds_above_resolution,
    sample_hz=st.floats(100.0, 500.0),
    edges_to_wrap=st.integers(1, 60),
    ticks_to_wrap=st.integers(1_000, 300_000),
)
def test_constant_speed_within_0_1_percent_across_counter_wraps(
    speed: float, sample_hz: float, edges_to_wrap: int, ticks_to_wrap: int
) -> None:
    count_at_boot, timer_at_boot = boot_values_wrapping_soon(
        speed, 0.15, edges_to_wrap, ticks_to_wrap
    )
    run = constant_run(speed, sample_hz, 0.4, count_at_boot, timer_at_boot)
    raw_counts = [s.edge_count for s in run.samples]
    raw_times = [s.edge_time for s in run.samples]
    assert max(raw_times) - min(raw_times) > TIME_MOD // 2  # the edge timer wrapped
    estimator, verdicts, estimates = feed(run.samples)
    assert verdicts[0] is FrameVerdict.ANCHORED
    assert all(v is FrameVerdict.ACCEPTED for v in verdicts[1:])
    indices = after_first_mt(estimates)
    assert indices[0] <= 2
    for i in indices:
        est = estimates[i]
        assert est.valid and est.source in (VelocitySource.MT, VelocitySource.HELD)
        assert rel_error(est.velocity_rad_s, speed) <= 1e-3, (i, est)
    # the angle is the unwrapped count, exactly
    assert estimates[-1].angle_rad == pytest.approx(
        (run.true_count[-1] - run.true_count[0]) * STEP, abs=1e-12
    )
    assert max(raw_counts) - min(raw_counts) > COUNT_MOD // 2  # the count wrapped too
    assert estimator.counters.reset_count == 0 and estimator.counters.missing == 0


@FAST
@given(speed=st.floats(0.01, 1.0), jitter_seed=st.integers(0, 2**32 - 1))
def test_slow_wheel_holds_exact_mean_and_bound_stays_above_truth(
    speed: float, jitter_seed: int
) -> None:
    run = constant_run(speed, 500.0, 1.2, lead_s=0.3)
    rng = np.random.default_rng(jitter_seed)
    samples = [
        dataclasses.replace(s, host_time_s=s.host_time_s + float(rng.uniform(0.0, 0.001)))
        for s in run.samples
    ]
    _, _, estimates = feed(samples)
    for est in estimates:
        assert est.speed_bound_rad_s >= speed  # the bound holds on every frame
    for i in after_first_mt(estimates):
        est = estimates[i]
        assert est.valid
        assert est.velocity_rad_s <= est.speed_bound_rad_s or est.source is VelocitySource.MT
        assert rel_error(est.velocity_rad_s, speed) <= 1e-3, (i, est)


def test_no_edge_bound_decays_to_zero_and_stays_above_creeping_speed() -> None:
    creep = 0.02  # rad/s: one edge every 77 ms
    lead = 0.3
    times, angles = speed_profile([(lead + 0.3, 3.0), (1.0, creep), (1.5, 0.0)], start_time_s=-lead)
    node = EncoderNodeModel(CPR, boot_time_s=-lead)
    sample_t = np.arange(0.0, 2.7, 0.002)
    run = simulate_node(node, times, angles, sample_t)
    _, _, estimates = feed(run.samples)
    creeping = (sample_t > 0.45) & (sample_t < 1.3)
    stopped_at = 1.3
    no_edge = [i for i, e in enumerate(estimates) if e.source is not VelocitySource.MT]
    # while creeping: the bound (and the reported value) never falls below the true speed
    for i in np.flatnonzero(creeping):
        est = estimates[i]
        assert est.valid
        assert est.speed_bound_rad_s >= creep
        if est.bounded:
            assert est.velocity_rad_s >= creep
    # between two edges the bound only decreases
    for i, j in itertools.pairwise(no_edge):
        if j == i + 1 and run.samples[i].edge_time == run.samples[j].edge_time:
            assert estimates[j].speed_bound_rad_s <= estimates[i].speed_bound_rad_s
    # after the stop: |v| decays monotonically to 0 once max_edge_age_s passed
    after = [i for i in range(len(estimates)) if sample_t[i] > stopped_at + 0.08]
    values = [abs(estimates[i].velocity_rad_s) for i in after]
    assert all(b <= a + 1e-15 for a, b in itertools.pairwise(values))
    assert values[0] > 0.0
    last = estimates[-1]
    assert last.valid and last.bounded and last.velocity_rad_s == 0.0
    assert last.source is VelocitySource.STANDSTILL
    assert last.speed_bound_rad_s < STEP / PARAMS.max_edge_age_s * 1.01


def test_bound_is_the_value_once_the_wheel_slows_below_the_held_speed() -> None:
    lead = 0.3
    times, angles = speed_profile([(lead + 0.2, -2.0), (0.6, 0.0)], start_time_s=-lead)
    run = simulate_node(
        EncoderNodeModel(CPR, boot_time_s=-lead), times, angles, np.arange(0.0, 0.8, 0.002)
    )
    _, _, estimates = feed(run.samples)
    stopped = [e for e, t in zip(estimates, run.sample_times_s, strict=True) if 0.21 < t < 0.69]
    assert all(e.velocity_rad_s <= 0.0 for e in stopped)  # sign of the last motion
    bounded = [e for e in stopped if e.source is VelocitySource.BOUND]
    assert bounded, "the decaying bound must take over from the held value"
    for est in bounded:
        assert est.bounded
        assert est.velocity_rad_s == pytest.approx(-est.speed_bound_rad_s)


# -- reversal -------------------------------------------------------------------------------


@FAST
@given(
    segments=st.lists(
        st.tuples(st.floats(0.01, 0.15), st.floats(-40.0, 40.0)), min_size=2, max_size=8
    ),
    count_at_boot=count_near_wrap,
)
def test_reversals_give_no_spike_and_exact_angle(
    segments: list[tuple[float, float]], count_at_boot: int
) -> None:
    lead = 0.2
    profile = [(lead, segments[0][1]), *segments]
    times, angles = speed_profile(profile, start_time_s=-lead)
    duration = times[-1] - 0.001
    node = EncoderNodeModel(CPR, boot_time_s=-lead, count_at_boot=count_at_boot)
    run = simulate_node(node, times, angles, np.arange(0.0, duration, 0.002))
    _, _, estimates = feed(run.samples)
    v_max = max(abs(v) for _, v in profile)
    seen_mt = False
    for est, count in zip(estimates, run.true_count, strict=True):
        assert est.angle_rad == pytest.approx((count - run.true_count[0]) * STEP, abs=1e-9)
        seen_mt = seen_mt or est.source is VelocitySource.MT
        if seen_mt:
            # a window mean can never exceed the largest true speed (timer quantisation aside)
            assert abs(est.velocity_rad_s) <= v_max * 1.05 + 1e-9, est


def test_dither_across_one_edge_reads_zero_mean_motion() -> None:
    # triangle wave ±0.7 step around boundary 1000 at 1.5 rad/s: every edge is the same edge
    lead, speed = 0.2, 1.5
    half = 1.4 * STEP / speed
    profile = [(lead, 0.0)] + [(half, speed if k % 2 == 0 else -speed) for k in range(500)]
    times, angles = speed_profile(profile, start_time_s=-lead, start_angle_rad=999.3 * STEP)
    run = simulate_node(
        EncoderNodeModel(CPR, boot_time_s=-lead), times, angles, np.arange(0.0, 0.5, 0.002)
    )
    assert len({s.forward for s in run.samples}) == 2  # the direction does flip
    _, _, estimates = feed(run.samples)
    mt = [e for e in estimates if e.source is VelocitySource.MT]
    assert len(mt) > 50
    # mt[0] starts at the node's boot pseudo-edge (no edge since boot): skip it
    assert all(abs(e.velocity_rad_s) < 1e-9 for e in mt[1:])


# -- frame anomalies ------------------------------------------------------------------------


@FAST
@given(
    speed=speeds_above_resolution,
    data=st.data(),
)
def test_lost_frames_still_exact_and_counted(speed: float, data: st.DataObject) -> None:
    run = constant_run(speed, 500.0, 0.4, count_at_boot=COUNT_MOD - 30)
    n = len(run.samples)
    drops: set[int] = set()
    i = 2
    while i < n - 1:
        i += data.draw(st.integers(1, 12), label="gap to next loss")
        run_len = data.draw(st.integers(1, 6), label="frames lost")
        drops.update(range(i, min(i + run_len, n - 1)))
        i += run_len
    kept = [s for k, s in enumerate(run.samples) if k not in drops]
    params = dataclasses.replace(PARAMS, stale_after_s=0.1)
    estimator, verdicts, estimates = feed(kept, params)
    assert all(v is FrameVerdict.ACCEPTED for v in verdicts[1:])
    assert estimator.counters.missing == len(drops)
    for i in after_first_mt(estimates):
        assert rel_error(estimates[i].velocity_rad_s, speed) <= 1e-3


@FAST
@given(speed=st.floats(0.05, 150.0), data=st.data())
def test_repeated_frames_are_ignored(speed: float, data: st.DataObject) -> None:
    run = constant_run(speed, 500.0, 0.3)
    repeats = data.draw(st.lists(st.integers(0, len(run.samples) - 1), max_size=30, unique=True))
    stream: list[EncoderSample] = []
    for k, sample in enumerate(run.samples):
        stream.append(sample)
        if k in repeats:  # the same payload received again a little later
            stream.append(dataclasses.replace(sample, host_time_s=sample.host_time_s + 3e-4))
    _, _, reference = feed(run.samples)
    estimator, verdicts, estimates = feed(stream)
    assert verdicts.count(FrameVerdict.REPEATED) == len(repeats)
    assert estimator.counters.repeated == len(repeats)
    unique_estimates = [
        e for e, v in zip(estimates, verdicts, strict=True) if v is not FrameVerdict.REPEATED
    ]
    assert unique_estimates == reference  # identical: no zero velocity from a repeat


@FAST
@given(speed=st.floats(0.05, 150.0).flatmap(lambda v: st.sampled_from((v, -v))), data=st.data())
def test_late_out_of_order_frames_are_ignored(speed: float, data: st.DataObject) -> None:
    run = constant_run(speed, 500.0, 0.4)
    samples = list(run.samples)
    swaps = data.draw(
        st.lists(st.integers(2, len(samples) - 3), max_size=12, unique=True).map(
            lambda xs: sorted(x for x in xs if x - 1 not in xs and x + 1 not in xs)
        )
    )
    for k in swaps:  # frame k arrives after frame k + 1
        newer, older = samples[k + 1], samples[k]
        samples[k] = newer
        samples[k + 1] = dataclasses.replace(older, host_time_s=newer.host_time_s + 2e-4)
    estimator, verdicts, estimates = feed(samples)
    assert verdicts.count(FrameVerdict.LATE) == len(swaps)
    assert estimator.counters.late == len(swaps)
    assert estimator.counters.reset_count == 0
    for i in after_first_mt(estimates):
        assert rel_error(estimates[i].velocity_rad_s, speed) <= 1e-3


def test_delayed_delivery_does_not_change_the_estimate() -> None:
    run = constant_run(25.0, 500.0, 0.3)
    rng = np.random.default_rng(7)
    delayed = [
        dataclasses.replace(s, host_time_s=s.host_time_s + float(rng.uniform(0.0, 0.0018)))
        for s in run.samples
    ]
    _, _, estimates = feed(delayed)
    for i in after_first_mt(estimates):
        assert rel_error(estimates[i].velocity_rad_s, 25.0) <= 1e-3


def _reset_stream(
    speed: float, reset_at: float, boot_delay: float, drop_flagged: bool = False
) -> tuple[list[EncoderSample], NodeRun, NodeRun]:
    """Node A runs until ``reset_at``; node B boots ``boot_delay`` later, counters from 0."""
    lead, period = 0.2, 0.002
    times, angles = speed_profile([(lead + 1.2, speed)], start_time_s=-lead)
    grid = np.arange(0.0, 0.9, period)
    node_a = EncoderNodeModel(
        CPR,
        boot_time_s=-lead,
        count_at_boot=40_000,
        timer_at_boot=9_000_000,
        alive_at_first_frame=5,
    )
    run_a = simulate_node(node_a, times, angles, grid[grid < reset_at])
    boot_b = reset_at + boot_delay
    node_b = EncoderNodeModel(CPR, boot_time_s=boot_b)
    run_b = simulate_node(node_b, times, angles, grid[grid > boot_b])
    b_samples = [s for s in run_b.samples if not (drop_flagged and s.node_reset)]
    return list(run_a.samples) + b_samples, run_a, run_b


@FAST
@given(
    speed=speeds_above_resolution,
    reset_at=st.floats(0.1, 0.6),
    boot_delay=st.floats(0.0002, 0.02),
)
def test_node_reset_mid_run_no_spike_recovers_keeps_angle(
    speed: float, reset_at: float, boot_delay: float
) -> None:
    stream, run_a, run_b = _reset_stream(speed, reset_at, boot_delay)
    estimator, verdicts, estimates = feed(stream)
    first_b = len(run_a.samples)
    assert verdicts[first_b] is FrameVerdict.NODE_RESET
    assert verdicts.count(FrameVerdict.NODE_RESET) == 1
    assert estimator.counters.node_resets == 1 and estimator.counters.reset_count == 1
    assert not estimates[first_b].valid
    for est in estimates:
        if est.valid and est.source is not VelocitySource.BOUND:
            assert rel_error(est.velocity_rad_s, speed) <= 1e-3  # no spike, ever
    recovered = [e.source is VelocitySource.MT for e in estimates[first_b:]]
    assert any(recovered[:4]), "valid again within two good windows"
    assert all(e.valid for e in estimates[first_b + 3 :])
    # the accumulated angle is continuous: only the motion while the node was down is lost
    lost = abs(speed) * (run_b.sample_times_s[0] - run_a.sample_times_s[-1]) + 3 * STEP
    true_change = run_b.true_angle_rad[-1] - run_a.true_angle_rad[0]
    assert abs(estimates[-1].angle_rad - true_change) <= lost


@pytest.mark.parametrize("speed", [-80.0, -3.0, 2.5, 60.0])
def test_unflagged_node_reset_is_detected_without_spike(speed: float) -> None:
    stream, run_a, _ = _reset_stream(speed, 0.3, 0.001, drop_flagged=True)
    params = dataclasses.replace(PARAMS, stale_after_s=0.2)  # so the 100 ms gap is not stale
    estimator, verdicts, estimates = feed(stream, params)
    assert estimator.counters.inconsistent == 1
    first_b = len(run_a.samples)
    assert verdicts[first_b] in (FrameVerdict.INCONSISTENT, FrameVerdict.LATE)
    for est in estimates:
        if est.valid and est.source is not VelocitySource.BOUND:
            assert rel_error(est.velocity_rad_s, speed) <= 1e-3
    assert all(e.valid for e in estimates[first_b + 10 :])


def test_sensor_fault_invalidates_then_recovers() -> None:
    run = constant_run(12.0, 500.0, 0.4)
    samples = [
        dataclasses.replace(s, sensor_fault=True) if 60 <= k < 70 else s
        for k, s in enumerate(run.samples)
    ]
    estimator, verdicts, estimates = feed(samples)
    assert verdicts[60:70] == [FrameVerdict.FAULT] * 10
    assert estimator.counters.fault_frames == 10
    assert not any(e.valid for e in estimates[60:72])  # fault, anchor, untrusted window
    assert all(e.valid and rel_error(e.velocity_rad_s, 12.0) <= 1e-3 for e in estimates[72:])


def test_gap_longer_than_stale_reanchors_and_keeps_exact_angle() -> None:
    run = constant_run(-7.0, 500.0, 0.4)
    # 16 frames lost = 32 ms > stale_after_s (20 ms); the alive counter (modulo 15) shows
    # the loss. A long host gap with no frame lost is a late read and stays valid (below)
    kept = run.samples[:50] + run.samples[66:]
    estimator, verdicts, estimates = feed(kept)
    assert verdicts[50] is FrameVerdict.STALE_GAP
    assert estimator.counters.stale_gaps == 1
    assert not estimates[50].valid and estimates[51].valid
    assert rel_error(estimates[51].velocity_rad_s, -7.0) <= 1e-3
    assert estimates[-1].angle_rad == pytest.approx(
        (run.true_count[-1] - run.true_count[0]) * STEP, abs=1e-9
    )


def test_a_late_frame_after_a_long_host_gap_with_none_lost_stays_valid() -> None:
    # issue 12 item 8: the loop ticked 30 ms late (a loaded CPU), so the node answered its Sync
    # 30 ms after the previous one, but no frame was lost (alive counter +1): the node's times
    # keep the window exact and the reading stays valid
    lead = 0.15
    node = EncoderNodeModel(CPR, boot_time_s=-lead)
    times, angles = speed_profile([(lead + 0.5, -7.0)], start_time_s=-lead)
    grid = np.concatenate([np.arange(0.0, 0.1, 0.002), np.arange(0.13, 0.4, 0.002)])
    run = simulate_node(node, times, angles, grid)
    estimator, verdicts, estimates = feed(run.samples)
    assert verdicts[50] is FrameVerdict.ACCEPTED
    assert estimator.counters.stale_gaps == 0 and estimator.counters.missing == 0
    assert estimates[50].valid
    assert rel_error(estimates[50].velocity_rad_s, -7.0) <= 1e-3


@pytest.mark.parametrize("tracked_from_start", [True, False])
def test_one_edge_after_a_standstill_longer_than_the_timer_wrap(tracked_from_start: bool) -> None:
    # stand still 20 s (> 2^24 us = 16.8 s), then 0.5 rad/s; frames at 50 Hz
    lead, still, speed = 0.3, 20.0, 0.5
    times, angles = speed_profile(
        [(lead, 3.0), (still, 0.0), (1.0, speed)],
        start_time_s=-lead,
        start_angle_rad=0.37 * STEP,
    )
    first = 0.0 if tracked_from_start else 1.0  # 1.0: SinceEdge already saturated at start
    grid = np.arange(first, still + 0.9, 0.02)
    node = EncoderNodeModel(CPR, boot_time_s=-lead, timer_at_boot=TIME_MOD - 1000)
    run = simulate_node(node, times, angles, grid)
    params = dataclasses.replace(PARAMS, stale_after_s=0.1, clock_tolerance_s=0.05)
    _, verdicts, estimates = feed(run.samples, params)
    assert all(v in (FrameVerdict.ACCEPTED, FrameVerdict.ANCHORED) for v in verdicts)
    standstill = [e for e, t in zip(estimates, grid, strict=True) if 1.5 < t < still]
    assert all(
        e.source is VelocitySource.STANDSTILL and e.velocity_rad_s == 0.0 for e in standstill
    )
    k = next(
        i
        for i in range(1, len(grid))
        if run.edges_since_boot[i] > run.edges_since_boot[i - 1] and grid[i] > still
    )
    span = run.latest_edge_ticks[k] - run.latest_edge_ticks[k - 1]
    assert span > TIME_MOD  # the window really is longer than the timer wrap
    dx = int(run.true_count[k] - run.true_count[k - 1])
    exact_mean = STEP * dx * 1e6 / span
    est = estimates[k]
    if tracked_from_start:
        assert est.source is VelocitySource.MT
        assert est.velocity_rad_s == pytest.approx(exact_mean, rel=1e-9)
    else:  # the edge age was unknown when the estimator started: an upper bound of the mean
        assert est.source is VelocitySource.BOUND and est.bounded
        assert exact_mean <= est.velocity_rad_s < STEP / 0.25
    later = [e for e, t in zip(estimates, grid, strict=True) if t > still + 0.3]
    assert all(rel_error(e.velocity_rad_s, speed) <= 1e-3 for e in later)


def test_node_boot_frames_never_give_a_velocity_from_the_boot_pseudo_edge() -> None:
    # the estimator starts with the node: the first frames carry NodeReset and the boot edge
    times, angles = speed_profile([(0.5, 0.8)], start_angle_rad=0.9 * STEP)
    run = simulate_node(EncoderNodeModel(CPR), times, angles, np.arange(0.0005, 0.4, 0.002))
    estimator, verdicts, estimates = feed(run.samples)
    assert verdicts[0] is FrameVerdict.ANCHORED  # a node booting with us is not a reset
    assert estimator.counters.reset_count == 0
    for est in estimates:
        if est.source in (VelocitySource.MT, VelocitySource.HELD):
            assert rel_error(est.velocity_rad_s, 0.8) <= 1e-3


# -- parameters, samples, helpers -----------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "fragment"),
    [
        ({"counts_per_rev": 0}, "counts_per_rev must be >= 1"),
        ({"counts_per_rev": 4096.0}, "counts_per_rev must be an integer"),
        ({"timer_hz": -1.0}, "timer_hz must be finite and > 0"),
        ({"max_edge_age_s": math.nan}, "max_edge_age_s"),
        ({"stale_after_s": 0}, "stale_after_s"),
        ({"time_modulus": True}, "time_modulus must be an integer"),
    ],
)
def test_bad_parameters_raise_naming_the_key(changes: dict[str, object], fragment: str) -> None:
    kwargs: dict[str, object] = {"counts_per_rev": CPR, **changes}
    with pytest.raises(EstimatorParameterError, match=fragment):
        MTParameters(**kwargs)  # type: ignore[arg-type]


def test_parameters_derived_steps() -> None:
    params = MTParameters(counts_per_rev=2048, stale_after_s=0.05)
    assert params.counts_per_rev == 2048 and params.stale_after_s == 0.05
    assert params.step_rad == pytest.approx(2 * math.pi / 2048)
    assert params.time_wrap_s == pytest.approx(16.777216)


@pytest.mark.parametrize(
    ("field", "value", "signal"),
    [
        ("edge_count", COUNT_MOD, "EdgeCount"),
        ("edge_time", -1, "EdgeTime"),
        ("since_edge_ms", 256, "SinceEdge"),
        ("alive_counter", ALIVE_COUNTER_MODULUS, "AliveCounter"),
    ],
)
def test_out_of_range_sample_names_the_signal(field: str, value: int, signal: str) -> None:
    good = EncoderSample(0.0, 0, 0, 0, 0, True)
    with pytest.raises(EncoderSampleError, match=signal):
        MTEstimator(PARAMS).update(dataclasses.replace(good, **{field: value}))
    with pytest.raises(EncoderSampleError, match="finite"):
        MTEstimator(PARAMS).update(dataclasses.replace(good, host_time_s=math.nan))


@given(old=st.integers(0, COUNT_MOD - 1), delta=st.integers(-(2**15), 2**15 - 1))
def test_signed_delta_recovers_any_half_range_step(old: int, delta: int) -> None:
    assert signed_delta((old + delta) % COUNT_MOD, old, COUNT_MOD) == delta
    assert forward_delta((old + delta) % COUNT_MOD, old, COUNT_MOD) == delta % COUNT_MOD


def test_pure_methods_on_ideal_inputs() -> None:
    assert count_per_window_velocity(8, 0.002, CPR) == pytest.approx(8 * STEP / 0.002)
    assert edge_period_velocity(250, False, CPR, 1e6) == pytest.approx(-STEP / 250e-6)
    with pytest.raises(MethodInputError, match="window"):
        count_per_window_velocity(1, 0.0, CPR)
    with pytest.raises(MethodInputError, match="edge period"):
        edge_period_velocity(0, True, CPR, 1e6)
    counter = CountPerWindowEstimator(CPR)
    assert counter.update(COUNT_MOD - 3, 0.0) is None
    assert counter.update(5, 0.004) == pytest.approx(8 * STEP / 0.004)  # across the wrap


def test_ideal_encoder_edges_follow_the_up_down_count_convention() -> None:
    times, angles = speed_profile([(0.01, 1.0), (0.01, -1.0)], start_angle_rad=0.5 * STEP)
    train = edge_train(times, angles, CPR)
    up = int(np.count_nonzero(train.forward))
    assert up == math.floor(0.5 + 0.01 / STEP) and np.count_nonzero(~train.forward) == up
    assert np.all(np.diff(train.times_s) > 0)
    # a backward edge over boundary k leaves count k - 1; the forward one over k leaves k
    assert list(train.counts_after[up - 1 : up + 1]) == [up, up - 1]
    with pytest.raises(TrajectoryError, match="increasing"):
        edge_train([0.0, 0.0], [0.0, 1.0], CPR)
    run = simulate_node(EncoderNodeModel(CPR), *speed_profile([(1.0, 0.0)]), [0.1, 0.5])
    assert [s.since_edge_ms for s in run.samples] == [100, 255]  # saturates
    assert [s.node_reset for s in run.samples] == [False, False]
    assert run.samples[1].alive_counter == 1


def test_benchmark_compares_the_three_methods_like_with_like() -> None:
    from ssmp_tools.benchmarks.bench_estimator import format_table, run

    result = run(speeds=(0.1, 10.0, 150.0), n_samples=150)
    rows = {round(r["speed_rad_s"], 3): r for r in result["rows"]}
    assert rows[0.1]["m_median"] > 0.5  # pure M: at most one count per sample
    assert rows[150.0]["t_max"] > 0.01  # pure T: one edge period is a few timer ticks
    for row in result["rows"]:
        assert row["mt_max"] <= min(row["m_max"], row["t_max"]) * (1 + 1e-9)
        assert row["mt_invalid_samples"] == 0
    assert result["mt_max_error_from_1_rad_s"] <= result["mt_target"]
    assert "| M/T median % |" in format_table(result)
