"""``trajectory.kind: command``: a reference unicycle driven by motion commands.

A higher-level node (teleop, planner, a ROS bridge) sends motion commands — forward speed ``v``
(m/s, body frame, geometry_msgs/Twist ``linear.x``) and yaw rate ``omega`` (rad/s, ``angular.z``)
— over CAN (DBC frame MotionCommand). :class:`CommandReference` turns the latest command into a
desired trajectory the Samson law can track: it integrates a reference unicycle whose ``v`` and
``omega`` follow the command under acceleration and jerk limits, so the desired velocity and
acceleration stay continuous whatever the command stream does.

States (:class:`CommandState`):

- ``HOLDING``: at standstill (before the first command, and after every completed stop);
- ``FOLLOWING``: tracking the latest valid command;
- ``STOPPING``: a controlled stop along the current reference: ``v`` falls to 0 at the
  configured deceleration (jerk-limited) while ``omega`` keeps the path's curvature
  (``omega = kappa·v``, kappa frozen when the stop began) as long as that brakes ``omega`` within
  its acceleration limit; otherwise (a turn on the spot, a very tight arc) each of ``v`` and
  ``omega`` brakes on its own. A stop starts on a command timeout (no valid command for
  ``timeout_s``), on a command with ``mode = STOP``, or on :meth:`CommandReference.stop`. It
  ends in ``HOLDING``. A timeout is a state, not a fault; a new valid command resumes.

Commands whose magnitude exceeds the speed or yaw-rate limit are clipped (the verdict says so
and ``clipped_commands`` counts them); commands offered while the controller is not running are
ignored and counted (``ignored_commands``); non-finite commands are rejected and counted
(``rejected_commands``), leaving the reference untouched.

Pure: no clock, no bus. The caller feeds ``command(t, ...)`` with the receive time of each
command and asks ``sample(t)`` once per control tick; both need non-decreasing t (s, the run's
time base). The state advances only through those calls.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass

from firmware_py.trajectory.base import (
    TrajectoryError,
    TrajectorySample,
    check_sample_time,
    real_parameter,
    wrap_angle,
)

MAX_STEP_S = 0.005  # integration sub-step (s) when the sample times are far apart
SETTLE_SPEED_M_S = 1e-6  # below this |v| (and |omega| in rad/s) a stop counts as complete


class CommandMode(enum.IntEnum):
    """MotionCommand.Mode: 0 = controlled stop, 1 = follow the velocities."""

    STOP = 0
    VELOCITY = 1


class CommandState(enum.StrEnum):
    """What the reference is doing (see the module docstring)."""

    HOLDING = "holding"
    FOLLOWING = "following"
    STOPPING = "stopping"


class CommandVerdict(enum.StrEnum):
    """What :meth:`CommandReference.command` did with one command."""

    ACCEPTED = "accepted"
    CLIPPED = "clipped"  # accepted, magnitude reduced to the limits
    IGNORED = "ignored"  # controller not running: not used, counted
    REJECTED = "rejected"  # non-finite value or unknown mode: not used, counted


@dataclass(frozen=True)
class MotionCommand:
    """One motion command: body-frame forward speed (m/s) and yaw rate (rad/s, CCW positive)."""

    v: float  # m/s, geometry_msgs/Twist linear.x
    omega: float  # rad/s, geometry_msgs/Twist angular.z
    mode: CommandMode = CommandMode.VELOCITY

    @classmethod
    def from_signals(cls, signals: Mapping[str, float]) -> MotionCommand | None:
        """From a decoded MotionCommand frame's signals; None for a reserved Mode value."""
        try:
            mode = CommandMode(int(signals["Mode"]))
        except ValueError:
            return None
        return cls(float(signals["LinearVelocity"]), float(signals["YawRate"]), mode)


@dataclass(frozen=True)
class CommandLimits:
    """Limits of the reference unicycle (``trajectory.command``); every value > 0."""

    max_speed_m_s: float = 1.0  # |v| above this is clipped
    max_yaw_rate_rad_s: float = 1.0  # |omega| above this is clipped
    max_accel_m_s2: float = 0.5  # |dv/dt|
    max_yaw_accel_rad_s2: float = 1.0  # |domega/dt|
    max_jerk_m_s3: float = 2.0  # |d²v/dt²|
    max_yaw_jerk_rad_s3: float = 4.0  # |d²omega/dt²|
    stop_decel_m_s2: float = 0.5  # |dv/dt| of a controlled stop
    timeout_s: float = 0.5  # no valid command for this long -> controlled stop

    def __post_init__(self) -> None:
        units = {
            "max_speed_m_s": "m/s",
            "max_yaw_rate_rad_s": "rad/s",
            "max_accel_m_s2": "m/s^2",
            "max_yaw_accel_rad_s2": "rad/s^2",
            "max_jerk_m_s3": "m/s^3",
            "max_yaw_jerk_rad_s3": "rad/s^3",
            "stop_decel_m_s2": "m/s^2",
            "timeout_s": "s",
        }
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            number = real_parameter(
                "CommandLimits", field.name, value, unit=units[field.name], positive=True
            )
            object.__setattr__(self, field.name, number)


@dataclass
class JerkLimitedAxis:
    """One jerk-limited velocity channel: value (m/s or rad/s) and its rate."""

    value: float = 0.0
    rate: float = 0.0

    def step(self, target: float, max_rate: float, max_jerk: float, dt: float) -> None:
        """Move ``value`` toward ``target`` over ``dt`` s, |rate| <= max_rate, |jerk| <= max_jerk.

        The wanted rate is the one from which braking at ``max_jerk`` lands on the target
        (about sqrt(2·J·|error|), corrected for the step), capped at ``max_rate``; the rate moves
        toward it at most ``max_jerk·dt`` per step. Arriving, value and rate snap to
        (target, 0): a rate step of at most about ``max_jerk·dt``.
        """
        error = target - self.value
        ahead = error - self.rate * dt  # the error one step ahead at the current rate
        # largest rate r from which braking by max_jerk·dt per step ends on the target:
        # r²/(2J) + r·dt/2 = |error|
        half_step = 0.5 * dt
        braking = max_jerk * (
            math.sqrt(half_step * half_step + 2.0 * abs(ahead) / max_jerk) - half_step
        )
        wanted = math.copysign(min(max_rate, braking), ahead)
        change = max(-max_jerk * dt, min(max_jerk * dt, wanted - self.rate))
        new_rate = self.rate + change
        new_value = self.value + 0.5 * (self.rate + new_rate) * dt
        if (new_value - target) * error > 0.0 or (
            abs(target - new_value) < max_jerk * dt * dt and abs(new_rate) <= max_jerk * dt
        ):
            new_value, new_rate = target, 0.0  # arrived (never overshoot the target)
        self.value, self.rate = new_value, new_rate


class CommandReference:
    """The reference unicycle of ``trajectory.kind: command`` (a stateful Trajectory).

    ``start`` is the world-frame pose (x m, y m, phi rad) the reference starts from, at rest.
    It is integrated in real time from the commands, so the feasible-speed governor must not
    re-time it (``retimable``): sampled at a lagging path time it would run backwards.
    """

    retimable = False

    def __init__(
        self,
        limits: CommandLimits | None = None,
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.limits = limits if limits is not None else CommandLimits()
        self.ignored_commands = 0
        self.clipped_commands = 0
        self.rejected_commands = 0
        self.timeouts = 0
        self.reset(0.0, start)

    # ------------------------------------------------------------------ Trajectory protocol
    @property
    def name(self) -> str:
        return "command"

    @property
    def duration_s(self) -> float | None:
        return None  # runs as long as commands arrive

    def admissible(self) -> bool:
        return True  # a unicycle integrated from v and omega is always admissible

    def sample(self, t: float) -> TrajectorySample:
        """The reference at ``t`` (s, >= the last time fed in), advancing the state to it."""
        self._advance(check_sample_time("CommandReference", t))
        v, omega = self._speed.value, self._yaw.value
        return TrajectorySample(
            t=self._t,
            x=self._x,
            y=self._y,
            phi=wrap_angle(self._phi),
            v=v,
            omega=omega,
            v_dot=self._speed.rate,
            omega_dot=self._yaw.rate,
        )

    # --------------------------------------------------------------------------- inputs
    @property
    def state(self) -> CommandState:
        return self._state

    @property
    def last_clipped(self) -> bool:
        """True when the latest used command was clipped to the limits (for telemetry)."""
        return self._last_clipped

    def reset(self, t: float, start: tuple[float, float, float]) -> None:
        """Restart at rest at world pose ``start`` (x m, y m, phi rad) at time ``t`` (s).

        Call it when the controller enters RUNNING, with the measured pose, so the reference
        starts where the platform is. Counters are kept.
        """
        t = check_sample_time("CommandReference", t)
        x, y, phi = (real_parameter("CommandReference", "start", c, unit="m, rad") for c in start)
        self._t = t
        self._x, self._y, self._phi = x, y, phi
        self._speed = JerkLimitedAxis()
        self._yaw = JerkLimitedAxis()
        self._state = CommandState.HOLDING
        self._target = (0.0, 0.0)
        self._last_command_t: float | None = None
        self._stop_curvature: float | None = None
        self._last_clipped = False

    def command(self, t: float, command: MotionCommand, *, running: bool) -> CommandVerdict:
        """Offer one command received at ``t`` (s); ``running``: the controller is RUNNING.

        The reference first advances to ``t`` under the previous command, then takes the new
        one. Times before the last sample are taken as the last sample time.
        """
        t = max(check_sample_time("CommandReference", t), self._t)
        if not running:
            self.ignored_commands += 1
            return CommandVerdict.IGNORED
        if (
            not isinstance(command.mode, CommandMode)
            or not math.isfinite(command.v)
            or not math.isfinite(command.omega)
        ):
            self.rejected_commands += 1
            return CommandVerdict.REJECTED
        self._advance(t)
        self._last_command_t = t
        if command.mode is CommandMode.STOP:
            self._last_clipped = False
            self._begin_stop()
            return CommandVerdict.ACCEPTED
        v_max, omega_max = self.limits.max_speed_m_s, self.limits.max_yaw_rate_rad_s
        v = max(-v_max, min(v_max, command.v))
        omega = max(-omega_max, min(omega_max, command.omega))
        self._last_clipped = (v, omega) != (command.v, command.omega)
        self._target = (v, omega)
        self._state = CommandState.FOLLOWING
        self._stop_curvature = None
        if self._last_clipped:
            self.clipped_commands += 1
            return CommandVerdict.CLIPPED
        return CommandVerdict.ACCEPTED

    def stop(self, t: float) -> None:
        """Begin a controlled stop at ``t`` (s) (a mission pause); a new command resumes."""
        self._advance(max(check_sample_time("CommandReference", t), self._t))
        self._begin_stop()

    # ---------------------------------------------------------------------- integration
    def _begin_stop(self) -> None:
        if self._state is CommandState.HOLDING:
            return
        self._state = CommandState.STOPPING
        self._target = (0.0, 0.0)
        v, omega = self._speed.value, self._yaw.value
        curvature = omega / v if abs(v) > SETTLE_SPEED_M_S else math.inf
        # keep the path's curvature unless that would brake the yaw rate beyond its limit
        keeps_path = (
            abs(curvature) * self.limits.stop_decel_m_s2 <= self.limits.max_yaw_accel_rad_s2
        )
        self._stop_curvature = curvature if keeps_path else None

    def _advance(self, t: float) -> None:
        if t < self._t:
            raise TrajectoryError(
                f"CommandReference.sample: t = {t!r} s is before the last sample {self._t!r} s"
            )
        while self._t < t:
            self._timeout_check()
            last_step = t - self._t <= MAX_STEP_S
            dt = t - self._t if last_step else MAX_STEP_S
            self._step(dt)
            self._t = t if last_step else self._t + dt
        self._timeout_check()

    def _timeout_check(self) -> None:
        if (
            self._state is CommandState.FOLLOWING
            and self._last_command_t is not None
            and self._t - self._last_command_t > self.limits.timeout_s
        ):
            self.timeouts += 1
            self._begin_stop()

    def _step(self, dt: float) -> None:
        limits = self.limits
        v0, omega0 = self._speed.value, self._yaw.value
        if self._state is CommandState.STOPPING:
            self._speed.step(0.0, limits.stop_decel_m_s2, limits.max_jerk_m_s3, dt)
            if self._stop_curvature is not None:
                self._yaw.value = self._stop_curvature * self._speed.value
                self._yaw.rate = self._stop_curvature * self._speed.rate
            else:
                self._yaw.step(0.0, limits.max_yaw_accel_rad_s2, limits.max_yaw_jerk_rad_s3, dt)
            if (
                abs(self._speed.value) < SETTLE_SPEED_M_S
                and abs(self._yaw.value) < SETTLE_SPEED_M_S
            ):
                self._speed = JerkLimitedAxis()
                self._yaw = JerkLimitedAxis()
                self._state = CommandState.HOLDING
        elif self._state is CommandState.FOLLOWING:
            v_target, omega_target = self._target
            self._speed.step(v_target, limits.max_accel_m_s2, limits.max_jerk_m_s3, dt)
            self._yaw.step(
                omega_target, limits.max_yaw_accel_rad_s2, limits.max_yaw_jerk_rad_s3, dt
            )
        v = 0.5 * (v0 + self._speed.value)
        omega = 0.5 * (omega0 + self._yaw.value)
        heading = self._phi + 0.5 * omega * dt  # midpoint rule along the arc
        self._x += v * dt * math.cos(heading)
        self._y += v * dt * math.sin(heading)
        self._phi = math.remainder(self._phi + omega * dt, 2.0 * math.pi)
