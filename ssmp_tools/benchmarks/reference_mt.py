"""A frozen copy of the M/T estimator before its plain-float rewrite (issue 16): the reference
the current one is checked against (tests/test_mt_fast_path.py) and timed against
(benchmarks/bench_estimator.py). Not used by the firmware.

The original module doc follows.

Mixed frequency/period (M/T) wheel-velocity estimation from WheelEncoder frames. Pure code.

Each frame latches the latest quadrature edge: its wrapping count, its node-timer time and its
direction. Between two frames the estimator takes

    ω = (2π / CPR) · Δx / Δt_edge

where Δt_edge is the node time between the latest edges latched at the two frames (unwrapped
modulo the timer wrap) and Δx the distance in edge steps between those two edges. An up/down
counter reads ``c`` after a forward edge at boundary ``c`` and after a backward edge at boundary
``c + 1``, so the latched edge sits at boundary ``EdgeCount + (0 if forward else 1)`` and

    Δx = ΔEdgeCount + forward_prev − forward_now

which is exact across a reversal (forward 1 edge, back over the same edge: Δcount = 0 − …,
Δx = 0). Count and time both cover a whole number of edge periods, so at constant speed the
only error is the timer quantisation (< 1 tick over the window).

When no edge arrived since the previous frame the wheel cannot have moved a whole step since the
latest edge: |ω| <= (2π / CPR) / age, where age is the time since the latest edge (``SinceEdge``;
once it saturates at 255 ms, 255 ms plus the host time since the frame where it saturated). The
estimate holds the last M/T value while that is below the bound and follows the decaying bound
after it, with the sign of the latest edge; after ``max_edge_age_s`` it is 0.

Anomalies: repeated frames (same payload) and late frames (older than the last one) are
ignored; a missing frame just widens the window (still exact); ``SensorFault`` makes the
estimate invalid and drops the window; a node reset (``NodeReset`` rising edge, or counts and
times that contradict the host clock) re-initialises: invalid until two consecutive good frames,
no spike, the accumulated angle kept. Times are host seconds passed in; nothing reads a clock.
"""

from __future__ import annotations

import math

from firmware_py.estimation.params import MTParameters
from firmware_py.estimation.results import (
    AnomalyCounters,
    FrameVerdict,
    VelocityEstimate,
    VelocitySource,
)
from firmware_py.estimation.sample import (
    ALIVE_COUNTER_MODULUS,
    SINCE_EDGE_LSB_S,
    SINCE_EDGE_SATURATED,
    EncoderSample,
    check_sample,
)
from firmware_py.estimation.wrap import forward_delta, signed_delta

_SATURATED_AGE_S = SINCE_EDGE_SATURATED * SINCE_EDGE_LSB_S
_BEHIND = (ALIVE_COUNTER_MODULUS + 1) // 2  # alive deltas >= this mean "behind" (out of order)
_SLACK_TICKS = 2  # node rounding of EdgeTime / SinceEdge, in timer ticks


class MTEstimator:
    """M/T velocity and accumulated angle of one wheel, updated once per WheelEncoder frame."""

    def __init__(self, params: MTParameters) -> None:
        if not isinstance(params, MTParameters):
            raise TypeError(f"params must be MTParameters, got {type(params).__name__}")
        self._p = params
        self._step = params.step_rad
        self._hz = params.timer_hz
        self._tick_s = 1.0 / params.timer_hz
        self._counts: dict[str, int] = dict.fromkeys(AnomalyCounters.__slots__, 0)
        self._angle_counts = 0
        self._last_received: EncoderSample | None = None
        self._ref: EncoderSample | None = None  # reference frame of the current window
        self._prev_reset_flag = False
        self._had_data = False
        self._after_fault = False
        self._age_lo = 0.0  # latest-edge age at the reference frame's sampling instant (s)
        self._age_hi = math.inf
        self._window_trusted = False  # the reference frame's latched edge is a real edge
        self._held: float | None = None  # |ω| of the last edge window
        self._held_exact = False
        self._held_sign = 0
        self._estimate = self._invalid(math.nan, math.inf)

    @property
    def params(self) -> MTParameters:
        """The parameters this estimator was built with."""
        return self._p

    @property
    def estimate(self) -> VelocityEstimate:
        """The estimate after the latest handled frame."""
        return self._estimate

    @property
    def counters(self) -> AnomalyCounters:
        """Snapshot of the anomaly counters."""
        return AnomalyCounters(**self._counts)

    def update(self, sample: EncoderSample) -> FrameVerdict:
        """Feed one frame; returns how it was handled. Raises EncoderSampleError on bad fields."""
        check_sample(sample, self._p.count_modulus, self._p.time_modulus)
        last = self._last_received
        if last is not None and sample.same_payload(last):
            self._counts["repeated"] += 1
            return FrameVerdict.REPEATED
        self._last_received = sample
        previous_flag = self._prev_reset_flag
        self._prev_reset_flag = sample.node_reset
        if sample.sensor_fault:
            self._counts["fault_frames"] += 1
            self._ref = None
            self._after_fault = True
            self._estimate = self._invalid(sample.host_time_s, math.inf)
            return FrameVerdict.FAULT
        if sample.node_reset and not previous_flag:
            counted = self._had_data
            if counted:
                self._counts["node_resets"] += 1
            self._anchor(sample, trusted=False)
            return FrameVerdict.NODE_RESET if counted else FrameVerdict.ANCHORED
        ref = self._ref
        if ref is None:
            self._anchor(sample, trusted=not (sample.node_reset or self._after_fault))
            return FrameVerdict.ANCHORED
        verdict = self._advance(ref, sample)
        if verdict is FrameVerdict.LATE:
            self._prev_reset_flag = previous_flag
        return verdict

    # -- frame handling -------------------------------------------------------------------

    def _advance(self, ref: EncoderSample, sample: EncoderSample) -> FrameVerdict:
        host_dt = sample.host_time_s - ref.host_time_s
        alive_delta = (sample.alive_counter - ref.alive_counter) % ALIVE_COUNTER_MODULUS
        behind = alive_delta >= _BEHIND
        edge_same = (
            sample.edge_count == ref.edge_count
            and sample.edge_time == ref.edge_time
            and sample.forward == ref.forward
        )
        if edge_same:
            # older data; with equal (saturated) ages only the alive counter can tell
            if sample.since_edge_ms < ref.since_edge_ms or (
                behind and sample.since_edge_ms == ref.since_edge_ms
            ):
                return self._older(sample, behind)
            age_lo, age_hi = self._same_edge_age(sample, host_dt)
            span_ticks, exact = 0, True
        else:
            age_lo, age_hi = self._new_edge_age(sample, host_dt)
            window = self._edge_span(ref, sample, host_dt, age_lo, age_hi)
            if window is None:
                return self._older(sample, behind)
            span_ticks, exact = window
        delta_count = signed_delta(sample.edge_count, ref.edge_count, self._p.count_modulus)
        delta_x = delta_count + int(ref.forward) - int(sample.forward)
        velocity = self._step * delta_x * self._hz / span_ticks if span_ticks else 0.0
        if abs(velocity) > self._p.max_speed_rad_s:
            return self._inconsistent(sample)
        self._counts["missing"] += max(alive_delta - 1, 0)
        self._angle_counts += delta_count
        self._ref = sample
        self._age_lo, self._age_hi = age_lo, age_hi
        if host_dt > self._p.stale_after_s and alive_delta > 1:  # a frame lost, not late
            self._counts["stale_gaps"] += 1
            self._window_trusted = self._window_trusted or not edge_same
            self._held = None
            self._estimate = self._invalid(sample.host_time_s, self._bound(age_lo))
            return FrameVerdict.STALE_GAP
        self._counts["accepted"] += 1
        if edge_same:
            self._estimate = self._no_edge_estimate(sample, age_lo)
        else:
            self._estimate = self._window_estimate(sample, velocity, exact, age_lo)
        return FrameVerdict.ACCEPTED

    def _older(self, sample: EncoderSample, behind: bool) -> FrameVerdict:
        """Data older than the reference: a late frame if the alive counter agrees, else reset."""
        if behind:
            self._counts["late"] += 1
            self._last_received = self._ref
            return FrameVerdict.LATE
        return self._inconsistent(sample)

    def _inconsistent(self, sample: EncoderSample) -> FrameVerdict:
        self._counts["inconsistent"] += 1
        self._anchor(sample, trusted=False)
        return FrameVerdict.INCONSISTENT

    def _anchor(self, sample: EncoderSample, trusted: bool) -> None:
        """Start a new window at ``sample``: no velocity yet, accumulated angle kept."""
        self._ref = sample
        self._had_data = True
        self._after_fault = False
        self._window_trusted = trusted
        self._held = None
        if sample.since_edge_saturated:
            self._age_lo, self._age_hi = _SATURATED_AGE_S, math.inf
        else:
            self._age_lo = sample.since_edge_ms * SINCE_EDGE_LSB_S
            self._age_hi = self._age_lo + SINCE_EDGE_LSB_S
        self._estimate = self._invalid(sample.host_time_s, self._bound(self._age_lo))

    # -- ages and spans (s, node time) ----------------------------------------------------

    def _same_edge_age(self, sample: EncoderSample, host_dt: float) -> tuple[float, float]:
        """Age interval of an edge already latched at the reference frame."""
        if not sample.since_edge_saturated:
            lo = sample.since_edge_ms * SINCE_EDGE_LSB_S
            return lo, lo + SINCE_EDGE_LSB_S
        return max(_SATURATED_AGE_S, self._age_lo + host_dt), self._age_hi + max(host_dt, 0.0)

    def _new_edge_age(self, sample: EncoderSample, host_dt: float) -> tuple[float, float]:
        """Age interval of an edge that arrived after the reference frame's sampling instant."""
        if not sample.since_edge_saturated:
            lo = sample.since_edge_ms * SINCE_EDGE_LSB_S
            return lo, lo + SINCE_EDGE_LSB_S
        return _SATURATED_AGE_S, max(_SATURATED_AGE_S, host_dt + self._p.clock_tolerance_s)

    def _edge_span(
        self,
        ref: EncoderSample,
        sample: EncoderSample,
        host_dt: float,
        age_lo: float,
        age_hi: float,
    ) -> tuple[int, bool] | None:
        """Node ticks between the two latched edges, unwrapped against the host clock.

        The true span is ``EdgeTime`` difference modulo the timer wrap plus a whole number of
        wraps; host time bounds it: host Δt ± tolerance + age at the reference − age now.
        Returns (ticks, unique) with the smallest consistent span, or None if none fits
        (older data, or a node whose counters restarted).
        """
        tol = self._p.clock_tolerance_s
        lo_s = host_dt - tol + self._age_lo - age_hi
        hi_s = host_dt + tol + self._age_hi - age_lo
        lo_ticks = max(lo_s * self._hz - _SLACK_TICKS, 1.0)
        hi_ticks = hi_s * self._hz + _SLACK_TICKS
        modulus = self._p.time_modulus
        span = forward_delta(sample.edge_time, ref.edge_time, modulus)
        if span < lo_ticks:
            span += modulus * math.ceil((lo_ticks - span) / modulus)
        if span > hi_ticks:
            return None
        return span, span + modulus > hi_ticks

    # -- estimates ------------------------------------------------------------------------

    def _bound(self, age_lo: float) -> float:
        """Upper bound on |ω| (rad/s) with no edge for ``age_lo`` seconds (inf if ~0)."""
        age = age_lo - _SLACK_TICKS * self._tick_s
        return self._step / age if age > 0.0 else math.inf

    def _angle(self) -> float:
        return self._angle_counts * self._step

    def _invalid(self, host_time_s: float, bound: float) -> VelocityEstimate:
        return VelocityEstimate(
            velocity_rad_s=0.0,
            valid=False,
            bounded=False,
            source=VelocitySource.NONE,
            speed_bound_rad_s=bound,
            angle_rad=self._angle(),
            edge_age_s=self._age_lo,
            host_time_s=host_time_s,
        )

    def _make(
        self, sample: EncoderSample, velocity: float, source: VelocitySource, age_lo: float
    ) -> VelocityEstimate:
        return VelocityEstimate(
            velocity_rad_s=velocity,
            valid=True,
            bounded=source in (VelocitySource.BOUND, VelocitySource.STANDSTILL),
            source=source,
            speed_bound_rad_s=self._bound(age_lo),
            angle_rad=self._angle(),
            edge_age_s=age_lo,
            host_time_s=sample.host_time_s,
        )

    def _window_estimate(
        self, sample: EncoderSample, velocity: float, unique_span: bool, age_lo: float
    ) -> VelocityEstimate:
        """New edges: the exact mean over the window, an upper bound, or nothing.

        A window that starts at an edge latched during a node's boot or a sensor fault may not
        start at a real edge (the node's boot pseudo-edge: Δx can be one step too many), so it
        gives no estimate; the next window starts at a real edge. A window whose node-time span
        is only known from below (the reference edge's age had saturated before the estimator
        saw it) gives an upper bound of its mean: BOUND.
        """
        if not self._window_trusted:
            self._window_trusted = True
            self._held = None
            return self._invalid(sample.host_time_s, self._bound(age_lo))
        self._held = abs(velocity)
        self._held_exact = unique_span
        self._held_sign = (velocity > 0.0) - (velocity < 0.0)
        source = VelocitySource.MT if unique_span else VelocitySource.BOUND
        return self._make(sample, velocity, source, age_lo)

    def _no_edge_estimate(self, sample: EncoderSample, age_lo: float) -> VelocityEstimate:
        """No new edge: hold the last M/T value under the decaying bound, 0 after max age."""
        if age_lo >= self._p.max_edge_age_s:
            return self._make(sample, 0.0, VelocitySource.STANDSTILL, age_lo)
        bound = self._bound(age_lo)
        sign = 1.0 if sample.forward else -1.0
        held = self._held
        if held is None:
            if math.isinf(bound):
                return self._invalid(sample.host_time_s, bound)
            return self._make(sample, sign * bound, VelocitySource.BOUND, age_lo)
        same_sign = self._held_sign == 0 or self._held_sign == sign
        if held <= bound and self._held_exact and same_sign:
            return self._make(sample, self._held_sign * held, VelocitySource.HELD, age_lo)
        magnitude = min(held, bound)
        velocity = sign * magnitude if magnitude > 0.0 else 0.0
        return self._make(sample, velocity, VelocitySource.BOUND, age_lo)
