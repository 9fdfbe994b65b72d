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

from firmware_py.control.corner_lookahead import BRAKING_SHARE, CornerLookahead, turn_limit_table
from firmware_py.model.parameters import PlatformParameters
from firmware_py.trajectory.base import Trajectory, TrajectorySample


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
        for key in ("lookahead_s", "heading_tolerance"):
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


@dataclass(frozen=True, slots=True)
class PathState:
    """Where the reference is on the path: s (s of path time), ṡ (-) and the last s̈ (1/s)."""

    s: float = 0.0
    s_dot: float = 1.0
    s_ddot: float = 0.0


def reference_at(trajectory: Trajectory, s: float, s_dot: float, s_ddot: float) -> TrajectorySample:
    """The desired sample at path time ``s`` moving at ``s_dot`` (chain rule, see module doc).

    The returned sample's ``t`` is the path time s, not the wall time.
    """
    p = trajectory.sample(max(0.0, s))
    return TrajectorySample(
        t=p.t,
        x=p.x,
        y=p.y,
        phi=p.phi,
        v=s_dot * p.v,
        omega=s_dot * p.omega,
        v_dot=s_ddot * p.v + s_dot * s_dot * p.v_dot,
        omega_dot=s_ddot * p.omega + s_dot * s_dot * p.omega_dot,
    )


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

    def initial(self) -> PathState:
        return PathState()

    def desired(self, trajectory: Trajectory, path: PathState) -> TrajectorySample:
        """The reference for this tick."""
        return reference_at(trajectory, path.s, path.s_dot, path.s_ddot)

    def advance(
        self,
        path: PathState,
        usage: float,
        ratio_cap: float = 1.0,
        trajectory: Trajectory | None = None,
    ) -> PathState:
        """The path state one period later.

        ``usage``: the last tick's limit usage ρ (see the module doc; NaN counts as 1);
        ``ratio_cap``: the largest ṡ allowed at the current path point (1: no cap);
        ``trajectory``: the path, for the look-ahead's cap (None: no look-ahead this tick).
        """
        cfg = self.settings
        if trajectory is not None and self.lookahead is not None:
            ratio_cap = min(ratio_cap, self.lookahead.ratio_cap(trajectory, path.s))
        rho = usage if math.isfinite(usage) else 1.0
        ceiling = min(1.0, max(cfg.min_ratio, ratio_cap))
        rate = min(cfg.acceleration, max(-cfg.deceleration, cfg.gain * (cfg.target_usage - rho)))
        s_dot = path.s_dot + rate * self.dt
        if s_dot > ceiling:
            s_dot = max(ceiling, path.s_dot - cfg.deceleration * self.dt)
        s_dot = min(1.0, max(cfg.min_ratio, s_dot))
        s_ddot = (s_dot - path.s_dot) / self.dt
        return PathState(path.s + 0.5 * (path.s_dot + s_dot) * self.dt, s_dot, s_ddot)
