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
limit (the ideal plant of the paper), and the look-ahead then never caps.  The a_j depend on the
path alone, so each is computed once, when the horizon reaches it, and the minimum over the
window is kept incrementally (:class:`CornerLookahead`).  Pure apart from that window: no
clock, no I/O.
"""

from __future__ import annotations

import bisect
import collections
import functools
import math

from firmware_py.model.parameters import PlatformParameters
from firmware_py.model.steady_turn import SteadyTurnModel
from firmware_py.trajectory.base import Trajectory, TrajectorySample

TABLE_SPEEDS: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 2.0)  # m/s
BRAKING_SHARE = 0.8  # D = this × the governor's deceleration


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
    """The ratio cap of the module doc for one platform (its turn limits) and governor.

    Per tick the cap is a minimum over the ⌈horizon/step⌉ + 1 intervals of the window
    [first, last] (first = ⌊s/δ⌋, last = ⌊(s + horizon)/δ⌋).  For every interval but the first
    σ_j ≥ s, so its term is sqrt(k_j − 2D·s) with k_j = a_j² + 2D·σ_j, which depends on the path
    alone: the interval that gives the minimum is the one with the smallest k_j, and that is a
    sliding-window minimum.  The window is kept as a monotonic queue of the limited intervals
    (a_j < 1) with increasing k_j; each tick drops the intervals s has passed, appends the ones
    the horizon reached (each a_j is computed once, two path samples shared with its neighbour)
    and reads the front: O(1) amortised instead of one look-up per interval of the horizon.  The
    cap of the winning interval is evaluated with the direct formula, so it agrees with the brute
    force min_j sqrt(a_j² + 2D·max(0, σ_j − s)) bit for bit except when two intervals' caps tie
    to rounding (then the two differ by an ulp).  s going backwards, or another trajectory,
    restarts the window.
    """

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
        self._last_s = math.inf  # forces a restart on the first call
        self._first = 0  # the interval that holds the current s
        self._first_ratio = 1.0  # its a_j
        self._scanned = -1  # the last interval whose a_j is known
        self._scan_end: TrajectorySample | None = None  # the path sample at its end
        self._window: collections.deque[tuple[int, float]] = collections.deque()  # (j, a_j)
        self._limited: collections.deque[tuple[int, float, float]] = collections.deque()

    def interval_ratio(self, trajectory: Trajectory, j: int) -> float:
        """a_j: the largest ṡ at which the platform can follow interval j of the path."""
        start = self._clamp(trajectory, j * self.step_s)
        return self._ratio(trajectory, trajectory.sample(start), j, start)[0]

    def _ratio(
        self, trajectory: Trajectory, p0: TrajectorySample, j: int, start: float
    ) -> tuple[float, TrajectorySample]:
        """a_j from the sample ``p0`` at the interval's start; also the sample at its end."""
        end = self._clamp(trajectory, (j + 1) * self.step_s)
        if end <= start:
            return 1.0, p0
        p1 = trajectory.sample(end)
        turn = math.remainder(p1.phi - p0.phi, 2.0 * math.pi)  # wrapped; NaN stays NaN
        path_yaw_rate = abs(turn) / (end - start)
        speed = max(abs(p0.v), abs(p1.v))
        if path_yaw_rate == 0.0 or not (math.isfinite(path_yaw_rate) and math.isfinite(speed)):
            return 1.0, p1  # straight, or a broken sample: the controller's own checks fault on it
        allowed = self.limits.max_yaw_rate(speed, turn)
        if math.isinf(allowed):
            return 1.0, p1
        return min(1.0, allowed / path_yaw_rate), p1

    @staticmethod
    def _clamp(trajectory: Trajectory, sigma: float) -> float:
        duration = trajectory.duration_s
        return sigma if duration is None else min(sigma, duration)

    def _restart(self, trajectory: Trajectory, first: int) -> None:
        self._owner = trajectory
        self._window.clear()
        self._limited.clear()
        self._scanned = first - 1
        self._scan_end = trajectory.sample(self._clamp(trajectory, first * self.step_s))

    def _scan_to(self, trajectory: Trajectory, last: int) -> None:
        """Compute a_j up to interval ``last`` and queue them (the monotonic queue's push)."""
        two_d = 2.0 * self.braking
        window, limited = self._window, self._limited
        j = self._scanned
        p0 = self._scan_end
        assert p0 is not None
        while j < last:
            j += 1
            a, p0 = self._ratio(trajectory, p0, j, self._clamp(trajectory, j * self.step_s))
            window.append((j, a))
            if a < 1.0:
                key = a * a + two_d * (j * self.step_s)
                while limited and limited[-1][2] >= key:
                    limited.pop()
                limited.append((j, a, key))
        self._scanned = j
        self._scan_end = p0

    def ratio_cap(self, trajectory: Trajectory, s: float) -> float:
        """The largest ṡ (-) allowed at path time ``s`` (s) so that every turn ahead is met."""
        s = s if s > 0.0 else 0.0  # max(0.0, s) without the builtin's call, NaN included
        step = self.step_s
        first = math.floor(s / step)
        last = math.floor((s + self.horizon_s) / step)
        if trajectory is not self._owner or s < self._last_s or first > self._scanned:
            self._restart(trajectory, first)
        self._last_s = s
        if last > self._scanned:
            self._scan_to(trajectory, last)
        window, limited = self._window, self._limited
        while window[0][0] < first:
            window.popleft()
        while limited and limited[0][0] <= first:
            limited.popleft()
        a_first = window[0][1]
        cap = a_first if a_first < 1.0 else 1.0
        if limited:
            j, a, _ = limited[0]
            distance = j * step - s
            distance = distance if distance > 0.0 else 0.0
            braked = math.sqrt(a * a + 2.0 * self.braking * distance)
            cap = braked if braked < cap else cap  # min(cap, braked)
        return cap
