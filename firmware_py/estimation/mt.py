"""Mixed frequency/period (M/T) wheel-velocity estimation from WheelEncoder frames. Pure code.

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

Internally everything is plain floats and ints: the reference frame is kept as separate
fields, the estimate as one tuple, and :class:`VelocityEstimate` is built only when
:attr:`MTEstimator.estimate` is read. :meth:`MTEstimator.update_fields` takes the frame's
values directly (no :class:`EncoderSample` per frame); :meth:`MTEstimator.update` is the same
on a sample.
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
from firmware_py.slot_constructor import slot_constructor

_SATURATED_AGE_S = SINCE_EDGE_SATURATED * SINCE_EDGE_LSB_S
_BEHIND = (ALIVE_COUNTER_MODULUS + 1) // 2  # alive deltas >= this mean "behind" (out of order)
_SLACK_TICKS = 2  # node rounding of EdgeTime / SinceEdge, in timer ticks
_INF = math.inf
_NONE, _MT, _HELD = VelocitySource.NONE, VelocitySource.MT, VelocitySource.HELD
_BOUND, _STANDSTILL = VelocitySource.BOUND, VelocitySource.STANDSTILL
_new_counters = slot_constructor(AnomalyCounters)
# verdicts as module constants: one global load each on the hot path
_ACCEPTED = FrameVerdict.ACCEPTED
_ANCHORED = FrameVerdict.ANCHORED
_FAULT = FrameVerdict.FAULT
_INCONSISTENT = FrameVerdict.INCONSISTENT
_LATE = FrameVerdict.LATE
_NODE_RESET = FrameVerdict.NODE_RESET
_REPEATED = FrameVerdict.REPEATED
_STALE_GAP = FrameVerdict.STALE_GAP

# The estimate as a tuple, in VelocityEstimate field order:
# (velocity_rad_s, valid, bounded, source, speed_bound_rad_s, angle_rad, edge_age_s, host_time_s)
EstimateValues = tuple[float, bool, bool, VelocitySource, float, float, float, float]


class MTEstimator:
    """M/T velocity and accumulated angle of one wheel, updated once per WheelEncoder frame."""

    __slots__ = (
        "_after_fault",
        "_age_hi",
        "_age_lo",
        "_angle_counts",
        "_count_half",
        "_count_modulus",
        "_estimate",
        "_had_data",
        "_has_ref",
        "_held",
        "_held_exact",
        "_held_sign",
        "_hz",
        "_last_payload",
        "_max_age",
        "_max_speed",
        "_n_accepted",
        "_n_fault_frames",
        "_n_inconsistent",
        "_n_late",
        "_n_missing",
        "_n_node_resets",
        "_n_repeated",
        "_n_stale_gaps",
        "_p",
        "_prev_reset_flag",
        "_ref_host",
        "_ref_payload",
        "_slack_s",
        "_stale_after",
        "_step",
        "_tick_s",
        "_time_modulus",
        "_tolerance",
        "_values",
        "_window_trusted",
        "condition_counts",
    )

    def __init__(self, params: MTParameters) -> None:
        if not isinstance(params, MTParameters):
            raise TypeError(f"params must be MTParameters, got {type(params).__name__}")
        self._p = params
        self._step = params.step_rad
        self._hz = params.timer_hz
        self._tick_s = 1.0 / params.timer_hz
        self._slack_s = _SLACK_TICKS * self._tick_s
        self._count_modulus = params.count_modulus
        self._count_half = params.count_modulus // 2
        self._time_modulus = params.time_modulus
        self._max_speed = params.max_speed_rad_s
        self._stale_after = params.stale_after_s
        self._max_age = params.max_edge_age_s
        self._tolerance = params.clock_tolerance_s
        # the anomaly counters (AnomalyCounters' fields, in its order)
        self._n_accepted = self._n_missing = self._n_repeated = self._n_late = 0
        self._n_fault_frames = self._n_node_resets = self._n_inconsistent = self._n_stale_gaps = 0
        self.condition_counts: tuple[int, int, int] = (0, 0, 0)
        """``(fault_frames, reset_count, stale_gaps)`` of :attr:`counters`, kept as each
        changes (read once per tick, never built): the counts that tell why a reading turned
        invalid."""
        self._angle_counts = 0
        # node-side fields of the last received frame (alive, count, time, since, forward,
        # reset, fault), None before the first
        self._last_payload: tuple[int, int, int, int, bool, bool, bool] | None = None
        # the reference frame of the current window (``_has_ref`` False: none)
        self._has_ref = False
        self._ref_payload: tuple[int, int, int, int, bool, bool, bool] | None = None
        self._ref_host = 0.0
        self._prev_reset_flag = False
        self._had_data = False
        self._after_fault = False
        self._age_lo = 0.0  # latest-edge age at the reference frame's sampling instant (s)
        self._age_hi = _INF
        self._window_trusted = False  # the reference frame's latched edge is a real edge
        self._held: float | None = None  # |ω| of the last edge window
        self._held_exact = False
        self._held_sign = 0
        self._values: EstimateValues = self._invalid(math.nan, _INF)
        self._estimate: VelocityEstimate | None = None

    @property
    def params(self) -> MTParameters:
        """The parameters this estimator was built with."""
        return self._p

    @property
    def estimate(self) -> VelocityEstimate:
        """The estimate after the latest handled frame (built on first read after a frame)."""
        estimate = self._estimate
        if estimate is None:
            estimate = self._estimate = VelocityEstimate(*self._values)
        return estimate

    @property
    def estimate_values(self) -> EstimateValues:
        """The estimate as a plain tuple in :class:`VelocityEstimate` field order (no object)."""
        return self._values

    @property
    def counters(self) -> AnomalyCounters:
        """Snapshot of the anomaly counters."""
        return _new_counters(
            self._n_accepted,
            self._n_missing,
            self._n_repeated,
            self._n_late,
            self._n_fault_frames,
            self._n_node_resets,
            self._n_inconsistent,
            self._n_stale_gaps,
        )

    @property
    def reset_count(self) -> int:
        """``counters.reset_count`` without building the snapshot: node resets, flagged or
        found from inconsistent counts and times."""
        return self._n_node_resets + self._n_inconsistent

    def update(self, sample: EncoderSample) -> FrameVerdict:
        """Feed one frame; returns how it was handled. Raises EncoderSampleError on bad fields."""
        return self.update_fields(
            sample.host_time_s,
            sample.alive_counter,
            sample.edge_count,
            sample.edge_time,
            sample.since_edge_ms,
            sample.forward,
            sample.node_reset,
            sample.sensor_fault,
        )

    def update_fields(
        self,
        host_time_s: float,
        alive_counter: int,
        edge_count: int,
        edge_time: int,
        since_edge_ms: int,
        forward: bool,
        node_reset: bool = False,
        sensor_fault: bool = False,
    ) -> FrameVerdict:
        """:meth:`update` on the frame's values (the fields of :class:`EncoderSample`); the
        three flags may be the frame's 0/1 signals as they decode (the same as False/True)."""
        if not (
            host_time_s.__class__ is float
            and host_time_s - host_time_s == 0.0
            and alive_counter.__class__ is int
            and edge_count.__class__ is int
            and edge_time.__class__ is int
            and since_edge_ms.__class__ is int
            and 0 <= alive_counter < ALIVE_COUNTER_MODULUS
            and 0 <= edge_count < self._count_modulus
            and 0 <= edge_time < self._time_modulus
            and 0 <= since_edge_ms <= SINCE_EDGE_SATURATED
        ):  # the slow, exact check: raises naming the field, or passes (int subclasses, ...)
            check_sample(
                EncoderSample(
                    host_time_s,
                    alive_counter,
                    edge_count,
                    edge_time,
                    since_edge_ms,
                    forward,
                    node_reset,
                    sensor_fault,
                ),
                self._count_modulus,
                self._time_modulus,
            )
        return self.update_in_range(
            host_time_s,
            alive_counter,
            edge_count,
            edge_time,
            since_edge_ms,
            forward,
            node_reset,
            sensor_fault,
        )

    def update_in_range(
        self,
        host_time_s: float,
        alive_counter: int,
        edge_count: int,
        edge_time: int,
        since_edge_ms: int,
        forward: bool,
        node_reset: bool,
        sensor_fault: bool,
    ) -> FrameVerdict:
        """:meth:`update_fields` without its checks, for values known good: a finite host
        time (s), the four counts ints in range (alive ``0..14``, count and time below the
        parameters' moduli, since ``0..255`` ms: what a DBC decoder whose signal ranges lie
        inside those yields), the flags bool or 0/1. The per-frame hot path of
        :class:`~firmware_py.runtime.io.FirmwareIO`; anything else is undefined here."""
        payload = (
            alive_counter,
            edge_count,
            edge_time,
            since_edge_ms,
            forward,
            node_reset,
            sensor_fault,
        )
        if payload == self._last_payload:
            self._n_repeated += 1
            return _REPEATED
        self._last_payload = payload
        self._estimate = None
        previous_flag = self._prev_reset_flag
        self._prev_reset_flag = node_reset
        if sensor_fault:
            self._n_fault_frames += 1
            self._count_conditions()
            self._has_ref = False
            self._after_fault = True
            self._values = self._invalid(host_time_s, _INF)
            return _FAULT
        if node_reset and not previous_flag:
            counted = self._had_data
            if counted:
                self._n_node_resets += 1
                self._count_conditions()
            self._anchor(payload, host_time_s, trusted=False)
            return _NODE_RESET if counted else _ANCHORED
        if not self._has_ref:
            self._anchor(payload, host_time_s, trusted=not (node_reset or self._after_fault))
            return _ANCHORED
        # The frame advances the window (``_advance`` of earlier versions, inlined: the hot path).
        host_dt = host_time_s - self._ref_host
        ref_alive, ref_count, ref_time, ref_since, ref_forward, _, _ = self._ref_payload  # type: ignore[misc]
        alive_delta = (alive_counter - ref_alive) % ALIVE_COUNTER_MODULUS
        edge_same = edge_count == ref_count and edge_time == ref_time and forward == ref_forward
        saturated = since_edge_ms >= SINCE_EDGE_SATURATED
        if edge_same:
            # older data; with equal (saturated) ages only the alive counter can tell
            if since_edge_ms < ref_since or (since_edge_ms == ref_since and alive_delta >= _BEHIND):
                return self._older(payload, host_time_s, alive_delta >= _BEHIND, previous_flag)
            # age interval of an edge already latched at the reference frame
            if not saturated:
                age_lo = since_edge_ms * SINCE_EDGE_LSB_S
                age_hi = age_lo + SINCE_EDGE_LSB_S
            else:
                age_lo = max(_SATURATED_AGE_S, self._age_lo + host_dt)
                age_hi = self._age_hi + max(host_dt, 0.0)
            step = self._step  # no step between the two latched edges: no velocity, no angle
        else:
            # age interval of an edge that arrived after the reference frame's sampling instant
            if not saturated:
                age_lo = since_edge_ms * SINCE_EDGE_LSB_S
                age_hi = age_lo + SINCE_EDGE_LSB_S
            else:
                age_lo = _SATURATED_AGE_S
                age_hi = max(_SATURATED_AGE_S, host_dt + self._tolerance)
            # node ticks between the two latched edges, unwrapped against the host clock: the
            # true span is the EdgeTime difference modulo the wrap plus whole wraps; host time
            # bounds it (host dt +- tolerance + age at the reference - age now). The smallest
            # consistent span; none fits: older data, or a node whose counters restarted.
            tol = self._tolerance
            hz = self._hz
            lo_ticks = (host_dt - tol + self._age_lo - age_hi) * hz - _SLACK_TICKS
            if lo_ticks < 1.0:  # max(lo_ticks, 1.0)
                lo_ticks = 1.0
            hi_ticks = (host_dt + tol + self._age_hi - age_lo) * hz + _SLACK_TICKS
            modulus = self._time_modulus
            span_ticks = (edge_time - ref_time) % modulus
            if span_ticks < lo_ticks:
                span_ticks += modulus * math.ceil((lo_ticks - span_ticks) / modulus)
            if span_ticks > hi_ticks:
                return self._older(payload, host_time_s, alive_delta >= _BEHIND, previous_flag)
            exact = span_ticks + modulus > hi_ticks
            half = self._count_half
            delta_count = (edge_count - ref_count + half) % self._count_modulus - half
            delta_x = delta_count + (1 if ref_forward else 0) - (1 if forward else 0)
            step = self._step
            velocity = step * delta_x * hz / span_ticks if span_ticks else 0.0
            max_speed = self._max_speed
            if velocity > max_speed or velocity < -max_speed:
                return self._inconsistent(payload, host_time_s)
            self._angle_counts += delta_count
        if alive_delta > 1:
            self._n_missing += alive_delta - 1
        self._ref_payload = payload  # the new reference frame (``_set_ref``, inlined)
        self._ref_host = host_time_s
        self._age_lo, self._age_hi = age_lo, age_hi
        # a long gap on the host with no frame lost is a late read (a loaded host), not lost
        # data: the node's times still make the window exact (issue 12 item 8)
        if host_dt > self._stale_after and alive_delta > 1:
            self._n_stale_gaps += 1
            self._count_conditions()
            self._window_trusted = self._window_trusted or not edge_same
            self._held = None
            self._values = self._invalid(host_time_s, self._bound(age_lo))
            return _STALE_GAP
        self._n_accepted += 1
        if edge_same:
            # no new edge: hold the last M/T value under the decaying bound, 0 after max age
            age = age_lo - self._slack_s
            bound = step / age if age > 0.0 else _INF
            angle = self._angle_counts * step
            held = self._held
            if age_lo >= self._max_age:
                self._values = (0.0, True, True, _STANDSTILL, bound, angle, age_lo, host_time_s)
            elif held is None:
                if bound == _INF:
                    self._values = (0.0, False, False, _NONE, bound, angle, age_lo, host_time_s)
                else:
                    velocity = bound if forward else -bound
                    self._values = (velocity, True, True, _BOUND, bound, angle, age_lo, host_time_s)
            else:
                sign = 1.0 if forward else -1.0
                held_sign = self._held_sign
                if held <= bound and self._held_exact and (held_sign == 0 or held_sign == sign):
                    velocity = held_sign * held
                    self._values = (velocity, True, False, _HELD, bound, angle, age_lo, host_time_s)
                else:
                    magnitude = bound if bound < held else held  # min(held, bound)
                    velocity = sign * magnitude if magnitude > 0.0 else 0.0
                    self._values = (velocity, True, True, _BOUND, bound, angle, age_lo, host_time_s)
        elif self._window_trusted:
            # new edges: the exact mean over the window (MT), or, when the node-time span is
            # only known from below (the reference edge's age had saturated before the
            # estimator saw it), an upper bound of it (BOUND)
            self._held = abs(velocity)
            self._held_exact = exact
            self._held_sign = (velocity > 0.0) - (velocity < 0.0)
            age = age_lo - self._slack_s
            self._values = (
                velocity,
                True,
                not exact,
                _MT if exact else _BOUND,
                step / age if age > 0.0 else _INF,
                self._angle_counts * step,
                age_lo,
                host_time_s,
            )
        else:
            # a window that starts at an edge latched during a node's boot or a sensor fault
            # may not start at a real edge (the boot pseudo-edge: Δx can be one step too
            # many): no estimate; the next window starts at a real edge
            self._window_trusted = True
            self._held = None
            self._values = self._invalid(host_time_s, self._bound(age_lo))
        return _ACCEPTED

    # -- frame handling -------------------------------------------------------------------

    def _count_conditions(self) -> None:
        self.condition_counts = (
            self._n_fault_frames,
            self._n_node_resets + self._n_inconsistent,
            self._n_stale_gaps,
        )

    def _set_ref(
        self, payload: tuple[int, int, int, int, bool, bool, bool], host_time_s: float
    ) -> None:
        self._has_ref = True
        self._ref_payload = payload
        self._ref_host = host_time_s

    def _older(
        self,
        payload: tuple[int, int, int, int, bool, bool, bool],
        host_time_s: float,
        behind: bool,
        previous_flag: bool,
    ) -> FrameVerdict:
        """Data older than the reference: a late frame if the alive counter agrees, else reset.

        A late frame leaves the node-reset flag as it was before it (``previous_flag``)."""
        if behind:
            self._n_late += 1
            self._last_payload = self._ref_payload
            self._prev_reset_flag = previous_flag
            return _LATE
        return self._inconsistent(payload, host_time_s)

    def _inconsistent(
        self, payload: tuple[int, int, int, int, bool, bool, bool], host_time_s: float
    ) -> FrameVerdict:
        self._n_inconsistent += 1
        self._count_conditions()
        self._anchor(payload, host_time_s, trusted=False)
        return _INCONSISTENT

    def _anchor(
        self,
        payload: tuple[int, int, int, int, bool, bool, bool],
        host_time_s: float,
        trusted: bool,
    ) -> None:
        """Start a new window at this frame: no velocity yet, accumulated angle kept."""
        self._set_ref(payload, host_time_s)
        self._had_data = True
        self._after_fault = False
        self._window_trusted = trusted
        self._held = None
        since = payload[3]
        if since >= SINCE_EDGE_SATURATED:
            self._age_lo, self._age_hi = _SATURATED_AGE_S, _INF
        else:
            self._age_lo = since * SINCE_EDGE_LSB_S
            self._age_hi = self._age_lo + SINCE_EDGE_LSB_S
        self._values = self._invalid(host_time_s, self._bound(self._age_lo))

    # -- estimates ------------------------------------------------------------------------

    def _bound(self, age_lo: float) -> float:
        """Upper bound on |ω| (rad/s) with no edge for ``age_lo`` seconds (inf if ~0)."""
        age = age_lo - self._slack_s
        return self._step / age if age > 0.0 else _INF

    def _invalid(self, host_time_s: float, bound: float) -> EstimateValues:
        return (
            0.0,
            False,
            False,
            _NONE,
            bound,
            self._angle_counts * self._step,
            self._age_lo,
            host_time_s,
        )
