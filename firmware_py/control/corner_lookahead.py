"""The governor's look-ahead: slow the path *before* a turn the ground cannot take at full speed.

The reactive part of the governor (:mod:`~firmware_py.control.governor`) slows ṡ when a limit
already bites, i.e. at the corner, when the platform arrives at full speed and overshoots.  A
driver brakes before the corner.  This module gives the largest ṡ allowed now so that the
reference can still brake, at the governor's deceleration, to what each turn ahead allows.

The path ahead is cut into intervals j of ``step`` s of path time, [σ_j, σ_j + δ] with σ_j = j·δ.
On interval j the path turns at the path-time yaw rate w_j = |Δφ_j|/δ (rad per s of path time,
Δφ_j the heading change over the interval, wrapped; a heading jump of the paper's square gives a
huge w_j) at the path speed v_j (m/s at ṡ = 1).  Run at ratio a, the platform must hold the yaw
rate a·w_j at speed a·v_j; the steady-turn model (:mod:`~firmware_py.model.steady_turn`) says
it holds at most ω_max(v) on the model's ground, on that side.  So the interval allows::

    a_j = min(1, ω_max(v_j) / w_j)        (ω_max at the full-speed v_j: ω_max changes little)

Braking at a constant s̈ = −D (1/s) from ṡ to a_j covers (ṡ² − a_j²)/(2D) of path time, so the
ratio allowed at the current path time s is::

    cap(s) = min over the intervals j ahead within the horizon of sqrt(a_j² + 2·D·max(0, σ_j − s))

the speed profile of a braking point: cap = a_j on the interval, rising as sqrt of the distance
before it.  D is a fraction (:data:`BRAKING_SHARE`) of the governor's deceleration, so the
governor, which may fall at the full deceleration, always meets the profile despite the discrete
ticks.  A jump of the heading gives a_j → 0; the governor's ``min_ratio`` is the floor, and the
heading term of the limit usage holds ṡ low after the corner while the platform turns.

ω_max(v) comes from a table of the steady-turn limits at a few speeds (:data:`TABLE_SPEEDS`,
linear in between, computed once per platform and cached).  A frictionless model ground gives no
limit (the ideal plant of the paper), and the look-ahead then never caps.  The a_j are memoised per
trajectory (they depend on the path alone).  Pure apart from that cache: no clock, no I/O.
"""

from __future__ import annotations

import bisect
import functools
import math

from firmware_py.model.parameters import PlatformParameters
from firmware_py.model.steady_turn import SteadyTurnModel
from firmware_py.trajectory.base import Trajectory

TABLE_SPEEDS: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 2.0)  # m/s
BRAKING_SHARE = 0.8  # D = this × the governor's deceleration
MEMO_LIMIT = 100_000  # intervals memoised per trajectory before the memo is cleared


class TurnLimitTable:
    """ω_max(v) (rad/s, magnitude) for left and right turns, linear between table speeds."""

    def __init__(
        self, speeds: tuple[float, ...], left: tuple[float, ...], right: tuple[float, ...]
    ):
        if not (len(speeds) == len(left) == len(right) >= 1):
            raise ValueError("TurnLimitTable: speeds, left and right must have the same length")
        self.speeds = speeds
        self.left = left
        self.right = right

    @classmethod
    def unlimited(cls) -> TurnLimitTable:
        return cls((0.0,), (math.inf,), (math.inf,))

    def max_yaw_rate(self, speed: float, direction: float) -> float:
        """Largest steady |ω| at forward speed |speed| (m/s), left (direction > 0) or right."""
        values = self.left if direction > 0.0 else self.right
        v = abs(speed)
        speeds = self.speeds
        if v <= speeds[0]:
            return values[0]
        if v >= speeds[-1]:
            return values[-1]
        i = bisect.bisect_right(speeds, v) - 1
        share = (v - speeds[i]) / (speeds[i + 1] - speeds[i])
        return values[i] + share * (values[i + 1] - values[i])


@functools.lru_cache(maxsize=16)
def turn_limit_table(params: PlatformParameters) -> TurnLimitTable:
    """The steady-turn limits of ``params`` on its own ground model at :data:`TABLE_SPEEDS`."""
    if params.ground.is_frictionless:
        return TurnLimitTable.unlimited()
    model = SteadyTurnModel(params)
    limits = [model.limits(v) for v in TABLE_SPEEDS]
    return TurnLimitTable(
        TABLE_SPEEDS,
        tuple(lim.max_yaw_rate_left for lim in limits),
        tuple(lim.max_yaw_rate_right for lim in limits),
    )


class CornerLookahead:
    """The ratio cap of the module doc for one platform (its turn limits) and governor."""

    def __init__(
        self, limits: TurnLimitTable, horizon_s: float, step_s: float, braking: float
    ) -> None:
        if not (step_s > 0.0 and horizon_s >= step_s and braking > 0.0):
            raise ValueError(
                f"CornerLookahead: need horizon >= step > 0 and braking > 0, got "
                f"{horizon_s!r}, {step_s!r}, {braking!r}"
            )
        self.limits = limits
        self.horizon_s = horizon_s
        self.step_s = step_s
        self.braking = braking
        self._owner: Trajectory | None = None
        self._memo: dict[int, float] = {}

    def interval_ratio(self, trajectory: Trajectory, j: int) -> float:
        """a_j: the largest ṡ at which the platform can follow interval j of the path."""
        if trajectory is not self._owner or len(self._memo) > MEMO_LIMIT:
            self._owner = trajectory
            self._memo = {}
        ratio = self._memo.get(j)
        if ratio is None:
            ratio = self._compute(trajectory, j)
            self._memo[j] = ratio
        return ratio

    def _compute(self, trajectory: Trajectory, j: int) -> float:
        start = self._clamp(trajectory, j * self.step_s)
        end = self._clamp(trajectory, (j + 1) * self.step_s)
        if end <= start:
            return 1.0
        p0, p1 = trajectory.sample(start), trajectory.sample(end)
        turn = math.remainder(p1.phi - p0.phi, 2.0 * math.pi)  # wrapped; NaN stays NaN
        path_yaw_rate = abs(turn) / (end - start)
        speed = max(abs(p0.v), abs(p1.v))
        if path_yaw_rate == 0.0 or not (math.isfinite(path_yaw_rate) and math.isfinite(speed)):
            return 1.0  # straight, or a broken sample: the controller's own checks fault on it
        allowed = self.limits.max_yaw_rate(speed, turn)
        if math.isinf(allowed):
            return 1.0
        return min(1.0, allowed / path_yaw_rate)

    @staticmethod
    def _clamp(trajectory: Trajectory, sigma: float) -> float:
        duration = trajectory.duration_s
        return sigma if duration is None else min(sigma, duration)

    def ratio_cap(self, trajectory: Trajectory, s: float) -> float:
        """The largest ṡ (-) allowed at path time ``s`` (s) so that every turn ahead is met."""
        s = max(0.0, s)
        first = math.floor(s / self.step_s)
        last = math.floor((s + self.horizon_s) / self.step_s)
        cap = 1.0
        two_d = 2.0 * self.braking
        for j in range(first, last + 1):
            a = self.interval_ratio(trajectory, j)
            if a >= 1.0:
                continue
            distance = max(0.0, j * self.step_s - s)
            cap = min(cap, math.sqrt(a * a + two_d * distance))
        return cap
