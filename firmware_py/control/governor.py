"""The feasible-speed governor: the reference runs along the path at s(t) with 0 ≤ ṡ ≤ 1.

A trajectory is a time law p(t).  When the ground cannot give what p asks at full speed, the
platform should follow the same geometry more slowly instead of spinning a wheel out.  The
governor keeps the *path time* s (s) and its rate ṡ (dimensionless, the path-speed ratio) and the
reference becomes p(s(t)).  Chain rule, with p the sample at s::

    v_ref = ṡ·v(s),  ω_ref = ṡ·ω(s),  v̇_ref = s̈·v(s) + ṡ²·v̇(s),  ω̇_ref = s̈·ω(s) + ṡ²·ω̇(s)

so the pose stays on the path's geometry and the kinematic law gets consistent derivatives.

ṡ is driven by the controller's own report of the last tick, its *limit usage* ρ ≥ 0: the
largest, over the driven wheels, of |τ_i|/τ_max and |v_s,i|/a_i (slip against the traction
limiter's allowed slip; ρ ≥ 1: a limit acts).  An integral law keeps ρ at ``target_usage``::

    s̈ = clip(gain·(ρ* − ρ), −deceleration, acceleration),   ṡ ∈ [min_ratio, 1]

so ṡ slows before the limits bite, rises back to 1 when the ground allows (ρ < ρ*), and never
jumps (s̈ bounded, ṡ continuous): the reference is C¹ in pose.  A continuous ρ, not an on/off
"limited" flag, is what avoids the limit cycle an on/off rule produces (slow, recover, hit the
limit again).  An optional cap ṡ ≤ ``ratio_cap`` comes from the caller.  Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

from firmware_py.control.corner_lookahead import BRAKING_SHARE, CornerLookahead, turn_limit_table
from firmware_py.model.parameters import PlatformParameters
from firmware_py.trajectory.base import Trajectory, TrajectorySample, new_sample


class GovernorSettingsError(ValueError):
    """A governor setting outside its admissible range (the message names the config key)."""


@dataclass(frozen=True, slots=True)
class GovernorSettings:
    """``controller.governor``: rates in 1/s (ṡ per second), ``min_ratio`` dimensionless."""

    enabled: bool = True
    deceleration: float = 0.5  # 1/s, the fastest ṡ may fall
    acceleration: float = 0.1  # 1/s, the fastest ṡ may recover towards 1
    min_ratio: float = 0.02  # lowest ṡ, in [0, 1]
    target_usage: float = 0.8  # ρ*, the limit usage the governor holds, in (0, 1]
    gain: float = 2.0  # 1/s per unit of usage error
    count_torque_limit: bool = False  # ρ also counts |τ asked|/τ_max (not only the slip)
    lookahead_s: float = 2.0  # s of path time the corner look-ahead scans (0: off)
    lookahead_step_s: float = 0.05  # s of path time per look-ahead interval
    heading_tolerance: float = 0.5  # rad: ρ also counts |φd − φ|/this (0: off)
    corner_yaw_acceleration: float = 0.5  # rad/s²: a heading jump is turned through (0: off)

    def __post_init__(self) -> None:
        if not (0.0 < self.target_usage <= 1.0):
            raise GovernorSettingsError(
                f"controller.governor.target_usage: must be in (0, 1], got {self.target_usage!r}"
            )
        for key in ("deceleration", "acceleration", "gain"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise GovernorSettingsError(
                    f"controller.governor.{key}: must be a positive number, got {value!r}"
                )
        for key in ("lookahead_s", "heading_tolerance", "corner_yaw_acceleration"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0.0):
                raise GovernorSettingsError(
                    f"controller.governor.{key}: must be a number >= 0, got {value!r}"
                )
        if not (math.isfinite(self.lookahead_step_s) and self.lookahead_step_s > 0.0):
            raise GovernorSettingsError(
                "controller.governor.lookahead_step_s: must be a positive number, "
                f"got {self.lookahead_step_s!r}"
            )
        if self.lookahead_step_s > self.lookahead_s > 0.0:
            raise GovernorSettingsError(
                "controller.governor.lookahead_step_s: must be <= lookahead_s "
                f"({self.lookahead_s!r}), got {self.lookahead_step_s!r}"
            )
        if not (0.0 <= self.min_ratio <= 1.0):
            raise GovernorSettingsError(
                f"controller.governor.min_ratio: must be in [0, 1], got {self.min_ratio!r}"
            )


class PathState(NamedTuple):
    """Where the reference is on the path: s (s of path time), ṡ (-) and the last s̈ (1/s);
    the heading jump still to turn through (see :class:`HeadingShaper`): the offset of the
    reference heading from the path's (rad, world frame), its rate (rad/s) and acceleration
    (rad/s²) in wall time, and the turn's ratio q (-); and the path's own heading (rad) and yaw
    rate (rad per s of path time) at the previous tick's path time ``path_s`` (s), to spot a
    jump between that tick and this one (NaN: not known yet)."""

    s: float = 0.0
    s_dot: float = 1.0
    s_ddot: float = 0.0
    heading_offset: float = 0.0
    heading_rate: float = 0.0
    heading_accel: float = 0.0
    turn_ratio: float = 1.0
    path_phi: float = math.nan
    path_omega: float = 0.0
    path_s: float = 0.0


_new_path = partial(tuple.__new__, PathState)
"""``_new_path((s, s_dot, …))`` is ``PathState(s, s_dot, …)`` without the named tuple's own
``__new__`` (a third of its cost; every field given)."""
_NO_TURN = tuple(PathState())[3:]  # the heading shaper's fields at rest


def reference_at(trajectory: Trajectory, s: float, s_dot: float, s_ddot: float) -> TrajectorySample:
    """The desired sample at path time ``s`` moving at ``s_dot`` (chain rule, see module doc).

    The returned sample's ``t`` is the path time s, not the wall time.
    """
    return _chain_rule(trajectory.sample(max(0.0, s)), s_dot, s_ddot)


def _chain_rule(p: TrajectorySample, s_dot: float, s_ddot: float) -> TrajectorySample:
    v, omega, s_dot_sq = p.v, p.omega, s_dot * s_dot
    return new_sample(
        p.t,
        p.x,
        p.y,
        p.phi,
        s_dot * v,
        s_dot * omega,
        s_ddot * v + s_dot_sq * p.v_dot,
        s_ddot * omega + s_dot_sq * p.omega_dot,
    )


HEADING_JUMP_RAD = 0.01  # rad: a heading change per tick beyond ω·Δs larger than this is a jump
TURN_RATIO_RATE = 0.5  # 1/s: the fastest the turn's ratio q may fall or rise


class HeadingShaper:
    """Turns a heading jump of the path into a turn with bounded yaw acceleration.

    A jump of the path heading by Δ (the paper's square: ±π/2 at each corner, ω = 0) is moved
    into an offset o of the reference heading: φ_ref = φ(s) + o with o ← o − Δ at the jump, so
    φ_ref stays continuous; o then returns to 0 along the time-optimal profile of a bounded yaw
    acceleration A (wall time), slowed by the turn's own ratio q ∈ [0, 1]::

        r* = −sign(o)·q·sqrt(2·A·|o|),   ȯ = r,   r moves towards r* by at most A·dt

    so the reference's yaw rate ω_ref = ṡ·ω(s) + r is continuous and its acceleration bounded by
    A: the law's torque rises with the yaw acceleration instead of stepping.  q follows the
    controller's limit usage like ṡ does (:meth:`SpeedGovernor.advance`): the turn waits while a
    driven wheel slips or the platform lags the turning reference.  A =
    ``corner_yaw_acceleration``.
    """

    def __init__(self, acceleration: float) -> None:
        self.acceleration = acceleration

    def step(
        self, offset: float, rate: float, dt: float, ratio: float = 1.0
    ) -> tuple[float, float, float]:
        """(offset rad, rate rad/s, acceleration rad/s²) one period ``dt`` (s) later;
        ``ratio`` ∈ [0, 1] is the turn's ratio q."""
        if offset == 0.0 and rate == 0.0:
            return 0.0, 0.0, 0.0
        a = self.acceleration
        half = 0.5 * dt  # the braking rate of the discrete profile (trapezoidal steps)
        braking = a * (math.sqrt(half * half + 2.0 * abs(offset) / a) - half)
        wanted = math.copysign(ratio * braking, -offset)
        new_rate = rate + min(a * dt, max(-a * dt, wanted - rate))
        new_offset = offset + 0.5 * (rate + new_rate) * dt
        if (new_offset * offset <= 0.0 or abs(new_offset) < a * dt * dt) and abs(rate) <= a * dt:
            return 0.0, 0.0, -rate / dt  # arrived: the last step stops the turn (|ṙ| ≤ A)
        return new_offset, new_rate, (new_rate - rate) / dt


class SpeedGovernor:
    """The pure update of :class:`PathState`; holds the constant settings (and the look-ahead's
    window over the path's turn ratios, see :mod:`~firmware_py.control.corner_lookahead`).

    ``params``: the platform whose steady-turn limits the look-ahead brakes for (None: no
    look-ahead, the governor is reactive only).
    """

    def __init__(
        self, settings: GovernorSettings, dt: float, params: PlatformParameters | None = None
    ) -> None:
        if not dt > 0.0:
            raise ValueError(f"control period must be > 0 s, got {dt!r}")
        self.settings = settings
        self.dt = dt
        self.lookahead = (
            CornerLookahead(
                turn_limit_table(params),
                settings.lookahead_s,
                min(settings.lookahead_step_s, settings.lookahead_s),
                BRAKING_SHARE * settings.deceleration,
            )
            if params is not None and settings.lookahead_s > 0.0
            else None
        )
        self.heading_shaper = (
            HeadingShaper(settings.corner_yaw_acceleration)
            if settings.corner_yaw_acceleration > 0.0
            else None
        )
        # what desired() found (trajectory, path state, the path's φ and ω at s, the heading
        # offset with a jump absorbed): advance() of the same tick on the same path state
        # reuses it instead of sampling the path again (a memo; it changes no result)
        self._seen: tuple[Trajectory, PathState, float, float, float] | None = None
        # the settings advance() reads every tick, hoisted (rates 1/s, ratios -)
        self._acceleration = settings.acceleration
        self._deceleration = settings.deceleration
        self._min_ratio = settings.min_ratio
        self._target_usage = settings.target_usage
        self._gain = settings.gain
        self._heading_tolerance = settings.heading_tolerance

    def initial(self) -> PathState:
        return PathState()

    def desired(
        self, trajectory: Trajectory, path: PathState, scale: float = 1.0, scale_rate: float = 0.0
    ) -> TrajectorySample:
        """The reference for this tick (the heading offset of a jump being turned through
        added to the path's heading, its rate and acceleration to ω and ω̇).

        ``scale`` (-) and ``scale_rate`` (1/s): a second path-speed ratio the path runs at on
        top of the governor's, e.g. a mission's pause ramp: the path then moves at scale·ṡ
        (chain rule: s̈ → scale_rate·ṡ + scale·s̈)."""
        s_dot, s_ddot = path.s_dot, path.s_ddot
        if scale != 1.0 or scale_rate != 0.0:
            s_dot, s_ddot = scale * s_dot, scale_rate * s_dot + scale * s_ddot
        s = path.s
        p = trajectory.sample(s if s > 0.0 else 0.0)  # max(0.0, s)
        v, omega, s_dot_sq = p.v, p.omega, s_dot * s_dot
        phi, v_ref, omega_ref = p.phi, s_dot * v, s_dot * omega  # the chain rule (_chain_rule)
        v_dot_ref = s_ddot * v + s_dot_sq * p.v_dot
        omega_dot_ref = s_ddot * omega + s_dot_sq * p.omega_dot
        if self.heading_shaper is not None:
            offset = _absorb_jump(path, phi, omega)
            self._seen = (trajectory, path, phi, omega, offset)
            if offset != 0.0 or path.heading_rate != 0.0:
                phi = math.remainder(phi + offset, 2.0 * math.pi)
                omega_ref = omega_ref + path.heading_rate
                omega_dot_ref = omega_dot_ref + path.heading_accel
        return new_sample(p.t, p.x, p.y, phi, v_ref, omega_ref, v_dot_ref, omega_dot_ref)

    def advance(
        self,
        path: PathState,
        usage: float,
        ratio_cap: float = 1.0,
        trajectory: Trajectory | None = None,
        scale: float = 1.0,
    ) -> PathState:
        """The path state one period later.

        ``usage``: the last tick's limit usage ρ (see the module doc; NaN counts as 1);
        ``ratio_cap``: the largest ṡ allowed at the current path point (1: no cap);
        ``trajectory``: the path, for the look-ahead's cap (None: no look-ahead this tick);
        ``scale``: the second path-speed ratio of :meth:`desired` (s advances at scale·ṡ).
        """
        dt = self.dt
        shaper = self.heading_shaper if trajectory is not None else None
        offset, phi, omega = path.heading_offset, math.nan, 0.0
        if shaper is not None:
            seen = self._seen
            if seen is not None and seen[0] is trajectory and seen[1] is path:
                _, _, phi, omega, offset = seen
            else:
                assert trajectory is not None
                p = trajectory.sample(max(0.0, path.s))
                phi, omega = p.phi, p.omega
                offset = _absorb_jump(path, phi, omega)
        if trajectory is not None and self.lookahead is not None:
            cap = self.lookahead.ratio_cap(trajectory, path.s)
            ratio_cap = cap if cap < ratio_cap else ratio_cap
        # min(a, b) is ``b if b < a else a`` and max(a, b) ``b if b > a else a``, spelled out
        # (the same float, NaN and signed zeros included, without a builtin call each)
        finite_usage = usage if math.isfinite(usage) else 1.0
        rho = finite_usage
        if self._heading_tolerance > 0.0 and offset != 0.0:
            ratio = abs(offset) / self._heading_tolerance
            rho = ratio if ratio > rho else rho
        min_ratio, deceleration, old_s_dot = self._min_ratio, self._deceleration, path.s_dot
        ceiling = ratio_cap if ratio_cap > min_ratio else min_ratio
        ceiling = ceiling if ceiling < 1.0 else 1.0
        rate = self._gain * (self._target_usage - rho)
        rate = rate if rate > -deceleration else -deceleration
        rate = rate if rate < self._acceleration else self._acceleration
        s_dot = old_s_dot + rate * dt
        if s_dot > ceiling:
            braked = old_s_dot - deceleration * dt
            s_dot = braked if braked > ceiling else ceiling
        s_dot = s_dot if s_dot > min_ratio else min_ratio
        s_dot = s_dot if s_dot < 1.0 else 1.0
        s_ddot = (s_dot - old_s_dot) / dt
        s_next = path.s + 0.5 * (old_s_dot + s_dot) * dt * scale
        if shaper is None:
            return _new_path((s_next, s_dot, s_ddot, *_NO_TURN))
        q_rate = self._gain * (self._target_usage - finite_usage)
        q_rate = q_rate if q_rate > -TURN_RATIO_RATE else -TURN_RATIO_RATE
        q_rate = q_rate if q_rate < TURN_RATIO_RATE else TURN_RATIO_RATE
        q = path.turn_ratio + q_rate * dt
        q = q if q > 0.0 else 0.0
        q = q if q < 1.0 else 1.0
        offset, turn, turn_accel = shaper.step(offset, path.heading_rate, dt, q)
        return _new_path((s_next, s_dot, s_ddot, offset, turn, turn_accel, q, phi, omega, path.s))


def _absorb_jump(path: PathState, phi: float, omega: float) -> float:
    """The heading offset (rad) with a jump of the path heading between the previous tick's
    path time and ``path.s`` moved into it: the heading change there beyond what the path's own
    yaw rate explains, ``wrap(φ − φ_prev) − ½(ω_prev + ω)·(s − s_prev)``, if above
    :data:`HEADING_JUMP_RAD` (see :class:`HeadingShaper`)."""
    offset = path.heading_offset
    if math.isnan(path.path_phi):
        return offset
    turned = math.remainder(phi - path.path_phi, 2.0 * math.pi)
    jump = turned - 0.5 * (path.path_omega + omega) * (path.s - path.path_s)
    if abs(jump) > HEADING_JUMP_RAD:  # NaN (a broken sample) is no jump
        offset = math.remainder(offset - jump, 2.0 * math.pi)
    return offset
