"""What the M/T estimator reports: the estimate, how a frame was handled, anomaly counts."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class VelocitySource(enum.Enum):
    """Where the reported velocity comes from."""

    NONE = "none"  # no estimate: nothing yet, re-initialising, sensor fault, gap
    MT = "mt"  # new edges: Δposition / Δ(edge time) over whole edge periods (exact mean)
    HELD = "held"  # no new edge; the last M/T value is still below the no-edge bound
    BOUND = "bound"  # an upper bound: the no-edge bound 2π/CPR / age, or a window of unsure span
    STANDSTILL = "standstill"  # no edge for max_edge_age_s: reported as 0


class FrameVerdict(enum.Enum):
    """How :meth:`MTEstimator.update` handled one frame."""

    ACCEPTED = "accepted"  # used; the estimate was updated
    ANCHORED = "anchored"  # first frame of a new window (start, after fault or gap): invalid
    REPEATED = "repeated"  # same payload as the last frame: ignored
    LATE = "late"  # older than the last accepted frame (out of order): ignored
    FAULT = "fault"  # SensorFault set: estimate invalid, window dropped
    NODE_RESET = "node_reset"  # NodeReset rising edge: re-initialised, invalid
    INCONSISTENT = "inconsistent"  # count/time jumped inconsistently (unflagged reset): re-init
    STALE_GAP = "stale_gap"  # frame after a gap longer than stale_after_s: window re-anchored


@dataclass(frozen=True, slots=True)
class VelocityEstimate:
    """Wheel state after the latest accepted frame (wheel frame; forward = positive).

    - ``velocity_rad_s``: wheel angular velocity (rad/s); 0.0 when ``valid`` is False.
    - ``valid``: the value may be used (two consecutive good frames since (re)initialisation).
    - ``bounded``: the value is an upper-bound estimate (no edge in the window, or a window
      whose node-time span is only known from below), not an exact mean.
    - ``speed_bound_rad_s``: upper bound on the mean |velocity| since the latest edge,
      2π/CPR divided by the (lower estimate of the) time since that edge; ``inf`` right at it.
    - ``angle_rad``: accumulated wheel angle (rad), continuous across node resets.
    - ``edge_age_s``: lower estimate of the time from the latest edge to the frame's sampling.
    - ``host_time_s``: host receive time (s) of the frame this estimate comes from.
    """

    velocity_rad_s: float
    valid: bool
    bounded: bool
    source: VelocitySource
    speed_bound_rad_s: float
    angle_rad: float
    edge_age_s: float
    host_time_s: float


@dataclass(frozen=True, slots=True)
class AnomalyCounters:
    """Per-wheel anomaly counts since the estimator was created.

    ``missing`` counts frames inferred lost from alive-counter gaps; ``repeated``, ``late``
    and ``fault_frames`` count frames; ``node_resets`` counts NodeReset rising edges after the
    first frame; ``inconsistent`` counts unflagged resets found from count/time jumps;
    ``stale_gaps`` counts gaps longer than ``stale_after_s``.
    """

    accepted: int = 0
    missing: int = 0
    repeated: int = 0
    late: int = 0
    fault_frames: int = 0
    node_resets: int = 0
    inconsistent: int = 0
    stale_gaps: int = 0

    @property
    def reset_count(self) -> int:
        """Re-initialisations caused by a node reset, flagged or found from inconsistent data."""
        return self.node_resets + self.inconsistent
