"""The fixed-rate firmware loop: SYNC → collect → estimate → control → command → heartbeat.

One loop for the vehicle (``RealClock``, real bus), for real-time simulation and for lockstep
(``SimClock``: the in-process simulator answers each frame as it is sent, so the answers to a
SYNC are waiting when the loop reads).  The loop knows no simulator: time is the clock's, the
plant is behind the IO (:class:`LoopIO`).  Ticks are scheduled at absolute deadlines t0 + k·T; a
tick that overruns its period is counted as a miss and the schedule skips to the next future
deadline — never "catching up" by bursting.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np

from firmware_py.control.factory import Controller
from firmware_py.control.governor import PathState
from firmware_py.control.tracking import ControllerState, ControlOutput, Measurement
from firmware_py.safety.supervisor import FaultReason, Health, State, Supervisor
from firmware_py.trajectory import Trajectory, TrajectorySample
from hal.clock import Clock

SYNC_COUNTER_MODULUS = 256
SYNC_PAYLOAD = ("ControllerTime", "SyncCounter", "CyclePeriod")  # the Sync tuple's order
HEARTBEAT_PAYLOAD = ("State", "FaultReason", "TickCounter", "MotionState")  # the heartbeat's
"""The loop hands these frames to ``send_frame`` as tuples in the DBC's payload order (one
positional encode each); a test holds these names to the DBC."""
CONTROLLER_TIME_MODULUS = 1 << 28  # µs, the DBC's ControllerTime width
IDLE_RECEIVE_GUARD_S = 0.0003
"""previous_cycle in real time: frames are read in the idle time up to this long before the
next deadline (one frame's handling, at worst, must not make the tick late)."""


_isfinite = math.isfinite


_READY, _RUNNING, _SAFE = State.READY, State.RUNNING, State.SAFE  # enum attributes cost ~0.1 µs
_NO_TORQUE = (0.0, 0.0)


def _all_finite(
    values: np.ndarray | tuple[float, ...], a: float = 0.0, b: float = 0.0, c: float = 0.0
) -> bool:
    """True if every element of ``values`` (a float array or floats) and ``a``, ``b``, ``c`` are
    finite (no NaN, no ±inf). A finite sum says so at once (an infinity or a NaN makes the sum
    non-finite); only a non-finite sum, or one that overflowed, checks element by element."""
    if type(values) is np.ndarray:
        values = values.tolist() if values.ndim == 1 else values.ravel().tolist()
    total = sum(values, a + b + c)
    return total - total == 0.0 or (
        all(map(_isfinite, values)) and _isfinite(a) and _isfinite(b) and _isfinite(c)
    )


class LoopIO(Protocol):
    """What the loop needs of its side of the world (:class:`~firmware_py.runtime.io.FirmwareIO`
    over CAN; a simulation's direct link). Times are s on the loop clock."""

    frames_in: int
    frames_out: int
    last_encoder_time: float | None

    def begin_cycle(self, start: float) -> None: ...

    def receive(self, now: float, timeout: float = 0.0, poll_clock: Clock | None = None) -> int: ...

    def receive_until(self, until: float, clock: Clock) -> int: ...

    def send_frame(self, name: str, signals: Mapping[str, float | int] | tuple) -> None: ...

    def measurement(self, now: float) -> Measurement: ...

    def health(self, now: float, misses: int, non_finite: bool) -> Health: ...

    def command(self, torques: tuple[float, float] | None, now: float, enable: bool) -> None: ...

    def clear_latched(self) -> None: ...

    def close(self) -> None: ...


class TickStats:
    """Per-tick figures in a fixed ring of row tuples (a tenth of a numpy row's cost to store;
    each replaces the one ``capacity`` ticks older) plus running counters."""

    FIELDS = ("time", "lateness", "compute", "frames_in", "frames_out", "io_latency", "state")

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.data: list[tuple[float, ...] | None] = [None] * capacity  # the rows, FIELDS order
        self.count = 0
        self.misses = 0
        self.consecutive_misses = 0
        self.max_lateness = 0.0
        self.max_tick = 0.0  # s, the longest tick (its start to its end): a stall shows here
        self.max_sync_gap = 0.0  # s, the longest time between two Syncs sent
        self.last_sync: float | None = None  # s, loop clock, when the latest Sync went out

    def record_sync(self, at: float) -> None:
        """Note a Sync sent at ``at`` (s, loop clock) for :attr:`max_sync_gap`."""
        last = self.last_sync
        if last is not None and at - last > self.max_sync_gap:
            self.max_sync_gap = at - last
        self.last_sync = at

    def recent(self) -> np.ndarray:
        """The rows still held, oldest first (float64, one column per field)."""
        start = self.count % self.capacity if self.count > self.capacity else 0
        rows = self.data[start:] + self.data[:start] if start else self.data[: self.count]
        return np.array(rows, dtype=np.float64).reshape(len(rows), len(self.FIELDS))


class TickResult(NamedTuple):
    """What one tick did (for simulation records and tests)."""

    time: float
    state: State
    torque: tuple[float, float]
    output: ControlOutput | None
    desired: TrajectorySample | None


_new_tick_result = partial(tuple.__new__, TickResult)  # TickResult(*fields), a third the cost


TickObserver = Callable[[TickResult], None]
TickHook = Callable[[float, State, Measurement, ControlOutput | None], None]
"""Called once per tick after the torques went out: (now s, state, measurement, output). An
exception it raises ends in FAULT ``TickHookError`` with zero torque in the same tick; the loop
goes on ticking (the next reset may clear it)."""


HOOK_FAILURE_TEXT_CHARS = 200  # of the exception's message kept in the fault detail


def hook_failure(hook: TickHook, exc: Exception) -> str:
    """The fault detail of an exception ``exc`` raised by ``hook``: which hook, the exception's
    type and message, and where it was raised (file:line of the innermost frame)."""
    name = getattr(hook, "__qualname__", type(hook).__name__)
    message = str(exc)
    if len(message) > HOOK_FAILURE_TEXT_CHARS:
        message = message[:HOOK_FAILURE_TEXT_CHARS] + "..."
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(frames[-1].filename).name}:{frames[-1].lineno}" if frames else ""
    return f"tick hook {name} raised {type(exc).__name__}: {message}{where}"


@dataclass(frozen=True)
class LoopSettings:
    """The loop's constants (frozen: what the tick derives from them is derived once, here)."""

    rate_hz: float
    collect_timeout_s: float = 0.0005
    collect_poll: bool = False  # poll the bus during the collect wait instead of blocking
    measurement: str = "current_cycle"  # or "previous_cycle": see FirmwareLoop.tick
    heartbeat_period_s: float = 0.01
    tick_history: int = 4096
    previous_cycle: bool = field(init=False)  # measurement == "previous_cycle"
    cycle_period_us: int = field(init=False)  # the Sync's CyclePeriod, round(period in µs)

    def __post_init__(self) -> None:
        object.__setattr__(self, "previous_cycle", self.measurement == "previous_cycle")
        object.__setattr__(self, "cycle_period_us", round(self.period * 1e6))

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


@dataclass
class FirmwareLoop:
    settings: LoopSettings
    io: LoopIO
    clock: Clock
    controller: Controller
    trajectory: Trajectory
    supervisor: Supervisor
    observer: TickObserver | None = None
    auto_start: bool = True
    tick_hook: TickHook | None = None  # the mission runtime (mission_runtime.MissionRuntime)
    motion_state: int = 0  # ControllerHeartbeat.MotionState, kept by the tick hook
    stats: TickStats = field(init=False)
    tick_index: int = 0
    run_started_at: float | None = None
    _controller_state: ControllerState = field(default_factory=ControllerState)
    _path: PathState = field(default_factory=PathState)  # the governor's place on the path
    _next_deadline: float | None = None
    _frames_in_mark: int = 0  # frame counters at the end of the previous tick
    _frames_out_mark: int = 0
    _last_heartbeat: float = -math.inf

    @property
    def path_speed_ratio(self) -> float:
        """ṡ of the feasible-speed governor (-): 1 while the reference runs on the clock."""
        return self._path.s_dot

    def __post_init__(self) -> None:
        self.stats = TickStats(self.settings.tick_history)
        if self.auto_start:
            self.supervisor.start()

    # -- scheduling ---------------------------------------------------------------------------
    def run(
        self, *, duration_s: float | None = None, stop: Callable[[], bool] | None = None
    ) -> None:
        """Tick until ``duration_s`` of RUNNING have passed, ``stop()`` says so, or SAFE."""
        period = self.settings.period
        idle_receive = self.settings.previous_cycle
        clock, stats, sup, tick = self.clock, self.stats, self.supervisor, self.tick
        now, sleep_until = clock.now, clock.sleep_until
        until = math.inf if duration_s is None else duration_s - 0.5 * period  # s of RUNNING
        deadline = self._next_deadline = now()
        while True:
            if idle_receive:
                self.io.receive_until(deadline - IDLE_RECEIVE_GUARD_S, clock)
            sleep_until(deadline)
            start = now()
            started = self.run_started_at
            if started is not None and start - started >= until:
                return
            if stop is not None and stop():
                sup.request_stop(start, "stop requested")
            tick(start, start - deadline)
            end = now()
            nxt = deadline + period
            if end > nxt:
                stats.misses += 1
                stats.consecutive_misses += 1
                skipped = math.floor((end - deadline) / period)
                nxt = deadline + (skipped + 1) * period
            else:
                stats.consecutive_misses = 0
            deadline = self._next_deadline = nxt
            if sup.state is _SAFE:
                return

    # -- one tick -----------------------------------------------------------------------------
    def tick(self, now: float, lateness: float = 0.0) -> TickResult:
        """One control period at ``now`` (s, loop clock; ``lateness`` s after its deadline).

        ``measurement: current_cycle``: send SYNC, collect its answers, control on them.
        ``previous_cycle``: control on what has arrived before this SYNC — the answers to the
        previous one, mostly decoded already by :meth:`run` while it waited for the deadline; the
        rest first thing here — so the plant's round trip is not inside the tick, at the price of
        one period of measurement delay.
        """
        io, sup, stats, settings = self.io, self.supervisor, self.stats, self.settings
        previous_cycle = settings.previous_cycle
        k = self.tick_index
        self.tick_index = k + 1
        if previous_cycle:
            io.receive(now)
        io.begin_cycle(now)
        controller_time = int(now * 1e6) % CONTROLLER_TIME_MODULUS  # µs; SYNC_PAYLOAD order
        io.send_frame("Sync", (controller_time, k % SYNC_COUNTER_MODULUS, settings.cycle_period_us))
        stats.record_sync(now)
        if not previous_cycle:
            poll_clock = self.clock if settings.collect_poll else None
            io.receive(now, timeout=settings.collect_timeout_s, poll_clock=poll_clock)
        measurement = io.measurement(now)
        misses = stats.consecutive_misses
        pose = measurement.pose
        non_finite = sup.state is _RUNNING and not _all_finite(
            measurement.body_velocity, pose.x, pose.y, pose.phi
        )
        state = sup.update(io.health(now, misses, non_finite))
        output: ControlOutput | None = None
        desired: TrajectorySample | None = None
        torque = _NO_TORQUE
        if state is _RUNNING:
            if self.run_started_at is None:
                self.run_started_at = now
            trajectory, controller = self.trajectory, self.controller
            governor = controller.governor
            if governor is not None and not getattr(trajectory, "retimable", True):
                governor = None  # motion commands (a mission path governs itself: GovernedPath)
            if governor is None:
                desired = trajectory.sample(now - self.run_started_at)
            else:
                desired = governor.desired(trajectory, self._path)
            new_state, output = controller.step(self._controller_state, measurement, desired)
            tau1, tau4 = output.torque.tolist()
            if _all_finite(output.factitious, tau1, tau4):
                self._controller_state = new_state
                if governor is not None:
                    self._path = governor.advance(
                        self._path, output.limit_usage, trajectory=trajectory
                    )
                torque = (tau1, tau4)
                io.command(torque, now, True)
            else:
                sup.update(io.health(now, misses, True))
                io.command(None, now, False)
                state = sup.state
        else:
            io.command(None, now, state is _READY)
        if self.tick_hook is not None:
            try:
                self.tick_hook(now, state, measurement, output)
            except Exception as exc:  # a defect in the hook must not end the loop: FAULT
                sup.fault(now, FaultReason.TICK_HOOK_ERROR, hook_failure(self.tick_hook, exc))
                if state in (_RUNNING, _READY):  # torque or Enable already went out
                    io.command(None, now, enable=False)
                torque = _NO_TORQUE
        scheduled = now - lateness  # the tick's deadline: heartbeats keep the loop's cadence
        if scheduled - self._last_heartbeat >= settings.heartbeat_period_s - 1e-9:
            self._last_heartbeat = scheduled
            heartbeat = (int(sup.state), int(sup.reason), k % (1 << 32), self.motion_state)
            io.send_frame("ControllerHeartbeat", heartbeat)  # HEARTBEAT_PAYLOAD order
        end = self.clock.now()
        took = end - now
        encoder_time = io.last_encoder_time
        frames_in, frames_out = io.frames_in, io.frames_out
        if lateness > stats.max_lateness:  # max(stats.max_lateness, lateness), NaN included
            stats.max_lateness = lateness
        if took > stats.max_tick:
            stats.max_tick = took
        state, count = sup.state, stats.count
        stats.count = count + 1
        stats.data[count % stats.capacity] = (  # the tick's row, TickStats.FIELDS order
            now,
            lateness,
            took,
            frames_in - self._frames_in_mark,
            frames_out - self._frames_out_mark,
            end - encoder_time if encoder_time is not None else math.nan,
            float(state),
        )
        self._frames_in_mark, self._frames_out_mark = frames_in, frames_out
        result = _new_tick_result((now, state, torque, output, desired))
        if self.observer is not None:
            self.observer(result)
        return result
