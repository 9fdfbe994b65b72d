"""The mission wiring of the loop: motion commands in, mission requests, status and odometry out.

:class:`MissionRuntime` is the loop's tick hook (``FirmwareLoop.tick_hook``), called once per
tick after the torques went out. Each call it

- keeps the reference: the loop's trajectory is a :class:`ActiveReference` that follows, in
  turn, the config's trajectory, a ``CommandReference`` (``trajectory.kind: command``), a
  mission path wrapped in a ``PausablePath``, or a hold at the platform's pose after the
  controller left RUNNING during a mission;
- takes the requests the mission socket posted (``MissionMailbox.take``, never blocking),
  decides them with :class:`~firmware_py.mission.protocol.Mission` and carries out the effect;
  ``reset`` calls the daemon's explicit reset (``reset_faults``), nothing else;
- publishes the :class:`~firmware_py.mission.protocol.MissionStatus` snapshot the server
  answers ``status`` from;
- sends the OdometryPose/OdometryTwist pair every ``odometry_period_s``;
- sets ``loop.motion_state`` (the heartbeat's MotionState).

Motion commands reach the command reference through :meth:`MissionRuntime.on_motion_command`,
subscribed to the MotionCommand frame on the firmware IO (``FirmwareIO.subscribe``): in the
daemon and in ``ssmp sim --commands`` alike. Times handed to the references are s of the run
(the loop clock minus ``loop.run_started_at``).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from firmware_py.control.governor import PathState, SpeedGovernor
from firmware_py.control.tracking import ControlOutput, Measurement
from firmware_py.mission.odometry import POSE_FRAME, TWIST_FRAME, OdometrySchedule, odometry_signals
from firmware_py.mission.protocol import (
    Decision,
    Effect,
    Mission,
    MissionMailbox,
    MissionPhase,
    MissionRequest,
    MissionStatus,
)
from firmware_py.safety.supervisor import FaultReason, State
from firmware_py.trajectory import (
    CommandReference,
    CommandState,
    CommandVerdict,
    MotionCommand,
    PausablePath,
    Trajectory,
    TrajectoryError,
    TrajectorySample,
)
from firmware_py.trajectory.base import new_sample

if TYPE_CHECKING:
    from firmware_py.runtime.loop import FirmwareLoop

COMMAND_FRAME = "MotionCommand"
ResetFaults = Callable[[str], bool]
"""The daemon's explicit reset: called with the requester's name, True if it reset."""


class MotionState(enum.IntEnum):
    """ControllerHeartbeat.MotionState: what the reference is doing."""

    PATH = 0  # following a path (the config's or a mission's)
    FOLLOWING = 1  # following motion commands
    STOPPING = 2  # a controlled stop (command timeout, Stop, pause, mission stop)
    HOLDING = 3  # at standstill, holding


@dataclass(frozen=True)
class MissionRuntimeSettings:
    """What the hook needs from ``runtime.mission`` and ``runtime.odometry``."""

    pause_ramp_s: float = 2.0  # s: path-speed ratio 1 -> 0 on a pause or a stop
    max_start_offset_m: float = 0.5  # m: a path starting farther from the platform is refused
    odometry_period_s: float | None = 0.02  # s; None: no odometry out


class ActiveReference:
    """The loop's trajectory: samples whichever source is active, in that source's time.

    ``sample(t)`` (t: s of the run) returns ``source.sample(t - offset)``; :meth:`switch`
    changes the source from run time ``t`` on.
    """

    def __init__(self, source: Trajectory) -> None:
        self.source = source
        self.offset_s = 0.0

    @property
    def name(self) -> str:
        return self.source.name

    @property
    def retimable(self) -> bool:
        """Whether the loop's feasible-speed governor may sample the active source at its own
        path time: only a stateless path may be re-timed; a stateful source sampled at
        monotonic run time says so with ``retimable = False`` — a CommandReference (never
        re-timed: integrated from the operator's commands) and a mission path (a
        :class:`GovernedPath` is governed by this hook instead, a plain PausablePath only when
        there is no governor)."""
        return bool(getattr(self.source, "retimable", True))

    @property
    def duration_s(self) -> float | None:
        return None

    def admissible(self) -> bool:
        return self.source.admissible()

    def sample(self, t: float) -> TrajectorySample:
        s = self.source.sample(max(0.0, t - self.offset_s))
        return new_sample(t, s.x, s.y, s.phi, s.v, s.omega, s.v_dot, s.omega_dot)

    def switch(self, source: Trajectory, t: float, offset_s: float | None = None) -> None:
        """Follow ``source`` from run time ``t`` (s); its own time is ``t - offset_s``
        (default: it starts at its own time 0 at ``t``)."""
        self.source = source
        self.offset_s = t if offset_s is None else offset_s


@dataclass
class GovernedPath(PausablePath):
    """A mission path under the feasible-speed governor, paused and resumed in wall time.

    The path runs at the product of two path-speed ratios: the operator's pause ramp ṗ(t)
    (:class:`PausablePath`, jerk-limited in wall time, 0 when paused) and the governor's ṡ_g
    (``controller.governor``: slows where the ground cannot give what the path asks, brakes
    before its turns, turns a heading jump through).  So the path time advances at ṗ·ṡ_g and
    the reference is the governor's sample with that product (chain rule in
    :meth:`SpeedGovernor.desired`).  A pause still stops in the pause ramp's wall time (ṡ_g
    only slows the path further), and ṗ·ṡ_g ≤ 1.  The governor sees the controller's limit
    usage through :meth:`govern`, once per RUNNING tick (the mission hook calls it).  The
    loop's own governor leaves it alone (``retimable`` False: it is governed here).
    """

    def __init__(self, base: Trajectory, governor: SpeedGovernor, ramp_s: float = 2.0) -> None:
        super().__init__(base, ramp_s)
        self.governor = governor
        self._governed: PathState = governor.initial()

    @property
    def path_time_s(self) -> float:
        return self._governed.s

    @property
    def path_speed_ratio(self) -> float:
        """ṗ·ṡ_g: the pause ramp's ratio times the governor's (0 when stopped on the path)."""
        return self._rate.value * self._governed.s_dot

    @property
    def governor_ratio(self) -> float:
        """ṡ_g, the governor's share of the path-speed ratio (-)."""
        return self._governed.s_dot

    @property
    def progress(self) -> float | None:
        duration = self.base.duration_s
        return None if duration is None else min(1.0, self._governed.s / duration)

    def sample(self, t: float) -> TrajectorySample:
        """The desired state at ``t`` (s of this path's own time, >= the last time fed in)."""
        self._advance(t)
        s = self.governor.desired(self.base, self._governed, self._rate.value, self._rate.rate)
        return new_sample(self._t, s.x, s.y, s.phi, s.v, s.omega, s.v_dot, s.omega_dot)

    def govern(self, usage: float) -> None:
        """One governor period on the controller's limit usage ρ of this tick (see
        :meth:`SpeedGovernor.advance`); the path time moves on by ṗ·ṡ_g·dt."""
        governed = self.governor.advance(
            self._governed, usage, trajectory=self.base, scale=self._rate.value
        )
        duration = self.base.duration_s
        if duration is not None and governed.s > duration:
            governed = governed._replace(s=duration)
        self._governed = governed


class CommandCounters:
    """Motion commands seen by the hook, by verdict (reserved Mode values count as rejected)."""

    accepted: int = 0
    clipped: int = 0
    ignored: int = 0
    rejected: int = 0

    def count(self, verdict: CommandVerdict) -> None:
        """One more command with ``verdict`` (each counter is named as its verdict's value)."""
        setattr(self, verdict.value, getattr(self, verdict.value) + 1)


class MissionRuntime:
    """The tick hook of one loop (see the module docstring)."""

    def __init__(
        self,
        loop: FirmwareLoop,
        settings: MissionRuntimeSettings,
        *,
        mailbox: MissionMailbox | None = None,
        reset_faults: ResetFaults | None = None,
    ) -> None:
        self.loop = loop
        self.settings = settings
        self.mailbox = mailbox
        self.reset_faults = reset_faults
        self.mission = Mission()
        configured = loop.trajectory
        self.commands: CommandReference | None = (
            configured if isinstance(configured, CommandReference) else None
        )
        self.reference = ActiveReference(configured)
        self.path: PausablePath | None = None
        self.hold: CommandReference | None = None
        self.counters = CommandCounters()
        self.last_command_clipped = False
        self._odometry = (
            OdometrySchedule(settings.odometry_period_s)
            if settings.odometry_period_s is not None
            else None
        )
        self._previous_state = loop.supervisor.state
        self._tick_run_s = 0.0  # run time (s) of the latest tick
        loop.trajectory = self.reference
        loop.tick_hook = self.after_control
        subscribe = getattr(loop.io, "subscribe", None)  # FirmwareIO; a direct link has none
        if self.commands is not None and subscribe is not None:
            subscribe(COMMAND_FRAME, self.on_motion_command)

    # ---------------------------------------------------------------------------- commands
    def on_motion_command(self, frame: Any, now: float) -> None:
        """FirmwareIO subscriber of MotionCommand: ``frame.signals`` received at ``now`` (s)."""
        command = MotionCommand.from_signals(frame.signals)
        if command is None or self.commands is None:
            self.counters.rejected += 1
            return
        loop = self.loop
        running = (
            loop.supervisor.state is State.RUNNING
            and self.reference.source is self.commands
            and loop.run_started_at is not None
        )
        # A frame read in a tick's collect window arrives after that tick's start, which the
        # reference is sampled at next: the command counts from the previous tick's time.
        t = min(now - loop.run_started_at, self._tick_run_s) if running else 0.0
        try:
            verdict = self.commands.command(max(0.0, t), command, running=running)
        except TrajectoryError:  # a time the reference cannot take: refused, never a crash
            verdict = CommandVerdict.REJECTED
        self.counters.count(verdict)
        if verdict in (CommandVerdict.ACCEPTED, CommandVerdict.CLIPPED):
            self.last_command_clipped = verdict is CommandVerdict.CLIPPED

    # -------------------------------------------------------------------------------- hook
    def after_control(
        self, now: float, state: State, measurement: Measurement, output: ControlOutput | None
    ) -> None:
        """The loop's hook, once per tick at ``now`` (s, loop clock), torques already sent."""
        loop = self.loop
        t_run = now - loop.run_started_at if loop.run_started_at is not None else 0.0
        self._tick_run_s = t_run
        pose = measurement.pose
        if state is not State.RUNNING and self._previous_state is State.RUNNING:
            self.mission.controller_left_running()
        if state is State.READY:
            self._restart_reference(t_run, (pose.x, pose.y, pose.phi))
        self._previous_state = state
        source = self.reference.source
        if state is State.RUNNING and output is not None and isinstance(source, GovernedPath):
            source.govern(output.limit_usage)
        if self.mailbox is not None:
            self._handle_all(self.mailbox.take(), t_run, state, measurement)
        self._back_to_commands(t_run)
        loop.motion_state = int(self.motion_state)
        if self.mailbox is not None:
            self.mailbox.publish(self.status(now, state, measurement))
        # half a period early counts: a tick's jitter must not skip a slot of its own rate
        if self._odometry is not None and self._odometry.due(now + 0.5 * loop.settings.period):
            self._send_odometry(state, measurement, output)

    def _restart_reference(self, t_run: float, pose: tuple[float, float, float]) -> None:
        """While READY: the next RUNNING starts at rest where the platform is (a command
        reference or a hold), or continues a mission path paused by a fault from a hold."""
        if self.reference.source is self.commands and self.commands is not None:
            self.commands.reset(t_run, pose)
        elif self.mission.phase in (MissionPhase.PAUSED, MissionPhase.LOADED) and (
            self.path is not None
        ):
            self.hold = CommandReference(start=pose)
            self.hold.reset(t_run, pose)
            self.reference.switch(self.hold, t_run, 0.0)

    def _back_to_commands(self, t_run: float) -> None:
        """After a mission stop has come to rest on its path: the motion commands take over
        again (``trajectory.kind: command``), from the path's final pose."""
        path, commands = self.path, self.commands
        if (
            commands is None
            or path is None
            or self.reference.source is not path
            or self.mission.phase is not MissionPhase.LOADED
            or path.path_speed_ratio != 0.0
        ):
            return
        end = self.reference.sample(t_run)
        commands.reset(t_run, (end.x, end.y, end.phi))
        self.reference.switch(commands, t_run, 0.0)

    # ---------------------------------------------------------------------------- requests
    def _handle_all(
        self, requests: list[MissionRequest], t_run: float, state: State, measurement: Measurement
    ) -> None:
        """Decide ``requests`` in order. If one raises (a defect), it and the rest are answered
        with an error before the exception goes on to the loop (FAULT ``TickHookError``), so
        no client waits for its reply timeout."""
        for index, request in enumerate(requests):
            try:
                self._handle(request, t_run, state, measurement)
            except Exception as exc:
                why = f"internal error ({type(exc).__name__}): the controller faulted"
                for pending in requests[index:]:
                    if not pending.done:
                        pending.complete(Decision(False, error=f"{pending.command.verb}: {why}"))
                raise

    def _handle(
        self, request: MissionRequest, t_run: float, state: State, measurement: Measurement
    ) -> None:
        command = request.command
        if command.verb == "start" and self.mission.phase is MissionPhase.LOADED:
            refusal = self._start_refusal(measurement)
            if refusal:
                request.complete(Decision(False, error=refusal))
                return
        decision = self.mission.apply(command, state.name)
        extra: dict[str, Any] = {"mission": str(self.mission.phase)}
        if decision.ok:
            extra.update(self._carry_out(decision, t_run, state))
        request.complete(decision, **extra)

    def _start_refusal(self, measurement: Measurement) -> str:
        trajectory = self.mission.trajectory
        if trajectory is None:
            return ""
        first = trajectory.sample(0.0)
        pose = measurement.pose
        distance = math.hypot(first.x - pose.x, first.y - pose.y)
        limit = self.settings.max_start_offset_m
        if not distance <= limit:
            return (
                f"start: the path starts {distance:.2f} m from the platform "
                f"(runtime.mission.max_start_offset_m = {limit} m)"
            )
        return ""

    def _carry_out(self, decision: Decision, t_run: float, state: State) -> dict[str, Any]:
        effect = decision.effect
        path = self.path
        if effect is Effect.START and decision.trajectory is not None:
            governor = getattr(self.loop.controller, "governor", None)
            self.path = (
                GovernedPath(decision.trajectory, governor, self.settings.pause_ramp_s)
                if governor is not None
                else PausablePath(decision.trajectory, self.settings.pause_ramp_s)
            )
            self.path.resume(0.0)
            self.reference.switch(self.path, t_run)
            if state is State.READY:
                self.loop.supervisor.start()
        elif effect in (Effect.PAUSE, Effect.STOP) and path is not None:
            if self.reference.source is path:
                path.pause(max(path.time_s, t_run - self.reference.offset_s))
        elif effect is Effect.RESUME and path is not None:
            if self.reference.source is not path:  # back from a hold: continue where it paused
                self.reference.switch(path, t_run, t_run - path.time_s)
            path.resume(max(path.time_s, t_run - self.reference.offset_s))
        elif effect is Effect.FAULT_RESET:
            done = self.reset_faults("mission socket") if self.reset_faults else False
            return {"reset": done}
        return {}

    # ------------------------------------------------------------------------------ status
    @property
    def motion_state(self) -> MotionState:
        source = self.reference.source
        if isinstance(source, CommandReference):
            return {
                CommandState.FOLLOWING: MotionState.FOLLOWING,
                CommandState.STOPPING: MotionState.STOPPING,
                CommandState.HOLDING: MotionState.HOLDING,
            }[source.state]
        if isinstance(source, PausablePath) and source.paused:
            return MotionState.HOLDING if source.path_speed_ratio == 0.0 else MotionState.STOPPING
        return MotionState.PATH

    def status(self, now: float, state: State, measurement: Measurement) -> MissionStatus:
        """The snapshot of this tick (``status`` replies)."""
        pose = measurement.pose
        path = self.path if self.mission.phase is not MissionPhase.IDLE else None
        loaded = self.mission.trajectory
        return MissionStatus(
            t_s=now,
            tick=self.loop.tick_index,
            state=state.name,
            fault_reason=FaultReason(self.loop.supervisor.reason).name,
            mission=str(self.mission.phase),
            trajectory=loaded.name if loaded is not None else self.reference.name,
            pose=(pose.x, pose.y, pose.phi),
            path_time_s=path.path_time_s if path is not None else math.nan,
            progress=path.progress if path is not None else None,
            path_speed_ratio=path.path_speed_ratio if path is not None else math.nan,
            motion=self.motion_state.name.lower(),
            commands_ignored=self.counters.ignored,
            commands_clipped=self.counters.clipped,
        )

    def _send_odometry(
        self, state: State, measurement: Measurement, output: ControlOutput | None
    ) -> None:
        pose, nu = measurement.pose, measurement.body_velocity
        slip = output.lateral_slip_estimate if output is not None else math.nan
        signals = odometry_signals(
            (pose.x, pose.y, pose.phi), (nu[0], nu[1], nu[2]), int(state), slip
        )
        io = self.loop.io
        io.send_frame(POSE_FRAME, signals.pose)
        io.send_frame(TWIST_FRAME, signals.twist)
