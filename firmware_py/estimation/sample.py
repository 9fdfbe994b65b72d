"""One WheelEncoder frame as the estimator sees it: raw node integers plus the host receive time.

Field meanings (the frame layout is fixed by ``config/ssmp.dbc``):

- ``edge_count``: wrapping signed quadrature edge count (``EdgeCount``, raw uint16): +1 per
  forward edge, -1 per backward edge.
- ``edge_time``: node-timer time of the latest edge (``EdgeTime``, raw uint24 ticks, node
  clock domain, wraps).
- ``since_edge_ms``: node time from the latest edge to the sampling instant of the frame
  (``SinceEdge``, ms, truncated, saturating at 255 = "255 ms or more").
- ``forward``: the latest edge was a forward edge (``EdgeDirection`` = 1).
- ``node_reset``: the node booted less than 100 ms ago (``NodeReset`` = 1).
- ``sensor_fault``: the node reports a sensor fault (``SensorFault`` = 1).
- ``alive_counter``: E2E alive counter, 0..14, +1 per frame (``AliveCounter``).
- ``host_time_s``: host time (s) at which the frame was received (the runtime's clock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SINCE_EDGE_LSB_S = 1.0e-3  # SinceEdge resolution, s
SINCE_EDGE_SATURATED = 255  # SinceEdge value meaning ">= 255 ms"
ALIVE_COUNTER_MODULUS = 15  # E2E profile-1 counter: 0..14 (matches hal.e2e)


class EncoderSampleError(ValueError):
    """A sample field is outside the range its frame signal can carry."""


@dataclass(frozen=True, slots=True)
class EncoderSample:
    """Raw content of one WheelEncoder frame plus its host receive time (see module doc)."""

    host_time_s: float
    alive_counter: int
    edge_count: int
    edge_time: int
    since_edge_ms: int
    forward: bool
    node_reset: bool = False
    sensor_fault: bool = False

    def same_payload(self, other: EncoderSample) -> bool:
        """True when every node-side field equals ``other``'s (receive time ignored)."""
        return (
            self.alive_counter == other.alive_counter
            and self.edge_count == other.edge_count
            and self.edge_time == other.edge_time
            and self.since_edge_ms == other.since_edge_ms
            and self.forward == other.forward
            and self.node_reset == other.node_reset
            and self.sensor_fault == other.sensor_fault
        )

    @property
    def since_edge_saturated(self) -> bool:
        """True when ``SinceEdge`` only says "255 ms or more"."""
        return self.since_edge_ms >= SINCE_EDGE_SATURATED


def check_sample(sample: EncoderSample, count_modulus: int, time_modulus: int) -> None:
    """Raise :class:`EncoderSampleError` naming the signal when a field is out of range."""
    if not math.isfinite(sample.host_time_s):
        raise EncoderSampleError(f"receive timestamp must be finite, got {sample.host_time_s!r}")
    for signal, value, modulus in (
        ("AliveCounter", sample.alive_counter, ALIVE_COUNTER_MODULUS),
        ("EdgeCount", sample.edge_count, count_modulus),
        ("EdgeTime", sample.edge_time, time_modulus),
        ("SinceEdge", sample.since_edge_ms, SINCE_EDGE_SATURATED + 1),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < modulus:
            raise EncoderSampleError(f"{signal}={value!r} outside 0..{modulus - 1}")
