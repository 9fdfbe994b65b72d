"""The plain-float M/T estimator against a frozen copy of the previous implementation: the same
verdict, estimate and counters after every frame of random streams with every anomaly."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_py.estimation import EncoderSample, MTEstimator, MTParameters
from ssmp_tools.benchmarks.reference_mt import MTEstimator as ReferenceMTEstimator

PARAMS = MTParameters(counts_per_rev=4096, count_modulus=2**16, time_modulus=2**24)
ACTIONS = (
    "normal",
    "normal",
    "normal",
    "normal",
    "repeat",
    "late",
    "drop",
    "fault",
    "reset",
    "jump",
    "still",
    "reverse",
    "gap",
)


@st.composite
def frame_stream(draw: st.DrawFn) -> list[EncoderSample]:
    """Frames of a wheel turning at a constant edge period (50 µs .. 2 s, so SinceEdge
    saturates at low speed) latched by a node whose clock is offset from the host's, received
    with host jitter; with repeated, late, lost, faulty, reset and inconsistent frames, long
    gaps and a direction change."""
    period_us = draw(st.floats(50.0, 2e6))
    offset_us = draw(st.floats(0.0, 2.0**24))
    count0 = draw(st.integers(0, 2**16 - 1))
    forward = draw(st.booleans())
    alive, node_us, edge_base, reversed_at = draw(st.integers(0, 14)), 0.0, 0.0, None
    frames: list[EncoderSample] = []
    for action in draw(st.lists(st.sampled_from(ACTIONS), min_size=2, max_size=80)):
        node_us += draw(st.sampled_from([0.03e6, 0.3e6, 0.6e6])) if action == "gap" else 2000.0
        alive = (alive + (2 if action == "drop" else 1)) % 15
        if action == "repeat" and frames:
            frames.append(frames[-1])
            continue
        if action == "reverse" and reversed_at is None:
            reversed_at = node_us
            forward = not forward
            edge_base = node_us
        latest = math.floor((node_us - edge_base) / period_us)
        edge_us = edge_base + latest * period_us
        count = count0 + (latest if forward else -latest)
        since = min(255, math.floor((node_us - edge_us) / 1000.0))
        edge_time = round(edge_us + offset_us)
        if action == "jump":
            count += draw(st.integers(1, 2**16 - 1))
            edge_time += draw(st.integers(1, 2**24 - 1))
        jitter = draw(st.floats(0.0, 5e-4))
        frame = EncoderSample(
            host_time_s=1.0 + node_us * 1e-6 + jitter,
            alive_counter=alive,
            edge_count=count % 2**16,
            edge_time=edge_time % 2**24,
            since_edge_ms=since,
            forward=forward,
            node_reset=action == "reset",
            sensor_fault=action == "fault",
        )
        if action == "late" and frames:
            frames.insert(len(frames) - 1, frame)
        else:
            frames.append(frame)
    return frames


def same(a: float, b: float) -> bool:
    """Equal floats, the sign of a zero included; or both NaN."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=frame_stream())
def test_every_frame_gives_the_reference_verdict_estimate_and_counters(frames: list) -> None:
    fast, reference = MTEstimator(PARAMS), ReferenceMTEstimator(PARAMS)
    fields = MTEstimator(PARAMS)  # the same frames through update_fields
    for frame in frames:
        expected = reference.update(frame)
        assert fast.update(frame).value == expected.value
        assert (
            fields.update_fields(
                frame.host_time_s,
                frame.alive_counter,
                frame.edge_count,
                frame.edge_time,
                frame.since_edge_ms,
                frame.forward,
                frame.node_reset,
                frame.sensor_fault,
            ).value
            == expected.value
        )
        want = reference.estimate
        for got in (fast.estimate, fields.estimate):
            assert got.source.value == want.source.value
            assert (got.valid, got.bounded) == (want.valid, want.bounded)
            for name in (
                "velocity_rad_s",
                "speed_bound_rad_s",
                "angle_rad",
                "edge_age_s",
                "host_time_s",
            ):
                assert same(getattr(got, name), getattr(want, name)), name
        assert fast.estimate_values == tuple(
            getattr(fast.estimate, f) for f in fast.estimate.__slots__
        )
        assert fast.counters == fields.counters
        assert fast.reset_count == fast.counters.reset_count == reference.counters.reset_count
        assert fast.counters.__slots__ == reference.counters.__slots__
        assert [getattr(fast.counters, n) for n in fast.counters.__slots__] == [
            getattr(reference.counters, n) for n in reference.counters.__slots__
        ]
