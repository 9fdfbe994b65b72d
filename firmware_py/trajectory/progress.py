"""Pause and resume a path without leaving it: a time warp with a jerk-limited progress rate.

:class:`PausablePath` traverses any :class:`Trajectory` with a path time ``s(t)`` whose rate
``ṡ`` (the path-speed ratio: 1 = the path's own speed, 0 = stopped on the path) follows
:meth:`pause` (``ṡ → 0``) and :meth:`resume` (``ṡ → 1``) under a rate-of-change limit
(``1/ramp_s`` per second) and a jerk limit, so a pause is a controlled stop along the path and
the desired velocity and acceleration stay continuous. With ṡ the desired velocities scale by
ṡ and their derivatives pick up the chain-rule terms, as in :mod:`~.ramp`.

Stateful but pure: no clock; ``sample(t)`` advances the progress to ``t`` (non-decreasing).
"""

from __future__ import annotations

from firmware_py.trajectory.base import (
    Trajectory,
    TrajectoryError,
    TrajectorySample,
    check_sample_time,
    real_parameter,
)
from firmware_py.trajectory.command import MAX_STEP_S, JerkLimitedAxis


class PausablePath:
    """``base`` with pause/resume; ``ramp_s`` (s): time to go from full speed to a stop.

    It starts paused (ṡ = 0) at path time 0 unless ``running`` is True. It carries its own
    path-speed ratio and must be sampled at monotonic run time, so the feasible-speed governor
    does not re-time it (``retimable``).
    """

    retimable = False

    def __init__(self, base: Trajectory, ramp_s: float = 2.0, *, running: bool = False) -> None:
        self.base = base
        self.ramp_s = real_parameter("PausablePath", "ramp_s", ramp_s, unit="s", positive=True)
        self._rate = JerkLimitedAxis(value=1.0 if running else 0.0)
        self._target = 1.0 if running else 0.0
        self._t = 0.0
        self._s = 0.0

    @property
    def name(self) -> str:
        return self.base.name

    @property
    def duration_s(self) -> float | None:
        return None  # a pause lasts as long as the operator wants

    def admissible(self) -> bool:
        return self.base.admissible()

    @property
    def path_time_s(self) -> float:
        """s: how far along the base trajectory the reference is (s of base time)."""
        return self._s

    @property
    def time_s(self) -> float:
        """s: the latest time this path was advanced to (its own time base)."""
        return self._t

    @property
    def path_speed_ratio(self) -> float:
        """ṡ: 1 at the path's own speed, 0 when stopped on it."""
        return self._rate.value

    @property
    def progress(self) -> float | None:
        """Fraction of the base trajectory done (0..1); None for a periodic one."""
        duration = self.base.duration_s
        return None if duration is None else min(1.0, self._s / duration)

    @property
    def paused(self) -> bool:
        return self._target == 0.0

    def pause(self, t: float) -> None:
        """From ``t`` (s) on, bring ṡ to 0: a controlled stop on the path."""
        self._advance(t)
        self._target = 0.0

    def resume(self, t: float) -> None:
        """From ``t`` (s) on, bring ṡ back to 1."""
        self._advance(t)
        self._target = 1.0

    def sample(self, t: float) -> TrajectorySample:
        """The desired state at ``t`` (s, >= the last time fed in)."""
        self._advance(t)
        rate, accel = self._rate.value, self._rate.rate
        b = self.base.sample(self._s)
        return TrajectorySample(
            t=self._t,
            x=b.x,
            y=b.y,
            phi=b.phi,
            v=b.v * rate,
            omega=b.omega * rate,
            v_dot=b.v_dot * rate * rate + b.v * accel,
            omega_dot=b.omega_dot * rate * rate + b.omega * accel,
        )

    def _advance(self, t: float) -> None:
        t = check_sample_time("PausablePath", t)
        if t < self._t:
            raise TrajectoryError(
                f"PausablePath.sample: t = {t!r} s is before the last sample {self._t!r} s"
            )
        max_change = 1.0 / self.ramp_s  # ṡ̈ limit, 1/s
        max_jerk = 4.0 * max_change / self.ramp_s  # reaches the ṡ̈ limit in ramp_s / 4
        duration = self.base.duration_s
        while self._t < t:
            last_step = t - self._t <= MAX_STEP_S
            dt = t - self._t if last_step else MAX_STEP_S
            before = self._rate.value
            self._rate.step(self._target, max_change, max_jerk, dt)
            self._s += 0.5 * (before + self._rate.value) * dt
            if duration is not None:
                self._s = min(self._s, duration)
            self._t = t if last_step else self._t + dt
