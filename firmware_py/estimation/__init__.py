"""Wheel-velocity estimation from encoder frames (pure: no CAN, no clock, no I/O).

- :class:`MTEstimator` — mixed frequency/period (M/T) velocity and accumulated angle of one
  wheel from WheelEncoder samples, with the no-edge bound and anomaly handling.
- :mod:`.methods` — the pure M (count per window) and pure T (edge period) methods.
- :mod:`.ideal_encoder` — a reference model of an ideal encoder node (tests, benchmark).
"""

from firmware_py.estimation.methods import (
    CountPerWindowEstimator,
    MethodInputError,
    count_per_window_velocity,
    edge_period_velocity,
)
from firmware_py.estimation.mt import MTEstimator
from firmware_py.estimation.params import EstimatorParameterError, MTParameters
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
    EncoderSampleError,
)

__all__ = [
    "ALIVE_COUNTER_MODULUS",
    "SINCE_EDGE_LSB_S",
    "SINCE_EDGE_SATURATED",
    "AnomalyCounters",
    "CountPerWindowEstimator",
    "EncoderSample",
    "EncoderSampleError",
    "EstimatorParameterError",
    "FrameVerdict",
    "MTEstimator",
    "MTParameters",
    "MethodInputError",
    "VelocityEstimate",
    "VelocitySource",
    "count_per_window_velocity",
    "edge_period_velocity",
]
