"""The firmware's side of the bus: frames in → measurements and health; commands → frames out.

Everything CAN-specific the loop needs sits here, on top of the HAL: the codec (E2E checks), the
encoder port (M/T velocities), the localisation frames (pose in the world frame, twist in the
body frame) and the motor-driver adapters.  Frames are stamped with their arrival time on the
injected clock's scale: the kernel's receive stamp mapped by :class:`KernelTimestamps` in real
time, the tick's ``now`` in lockstep (or without stamps), so every age compares times of one clock
and a loop that reads the bus late does not see its frames bunched together.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from firmware_py.control.samson import Pose
from firmware_py.control.tracking import Measurement
from firmware_py.estimation.encoder_port import EncoderPort, EncoderPortConfig
from firmware_py.runtime.encoder_condition import WheelObservation, wheel_slips
from firmware_py.runtime.supervisor import Health
from firmware_py.runtime.tick_safety import TickSafety
from hal.bus import send
from hal.clock import Clock
from hal.codec import Codec, DecodedFrame
from hal.drivers.base import DriverError, DriverSide, DriverState, MotorDriver
from hal.drivers.factory import DriverSet
from hal.errors import BusError
from hal.timestamps import KernelTimestamps
from ssmp_config.schema import EstimatorSection

CONTROLLER_NODE = "Controller"  # the firmware's DBC node: it never needs to hear its own frames
ENCODER_FRAMES = tuple(f"WheelEncoder{w}" for w in (1, 2, 3, 4))
CYCLE_FRAMES = frozenset((*ENCODER_FRAMES, "LocalizationPose", "LocalizationTwist"))
FrameSubscriber = Callable[[DecodedFrame, float], None]
"""Called with a decoded frame and its arrival time (s, loop clock) on the loop's thread."""


@dataclass
class Localization:
    """Latest pose (world frame) and twist (body frame) with their receive times (s)."""

    x: float = math.nan
    y: float = math.nan
    phi: float = math.nan
    vx: float = math.nan
    vy: float = math.nan
    omega: float = math.nan
    pose_valid: bool = False
    pose_time: float | None = None
    twist_time: float | None = None

    def age(self, now: float) -> float | None:
        if self.pose_time is None or self.twist_time is None:
            return None
        return now - min(self.pose_time, self.twist_time)


class FirmwareIO:
    """Owns nothing but the objects it is given; :meth:`close` releases the drivers."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        estimator_section: EstimatorSection,
        drivers: DriverSet,
        timestamps: KernelTimestamps | None = None,
        safety: TickSafety | None = None,
        clock: Clock | None = None,
    ) -> None:
        """``safety``: the receive budget, second-sender counter, torque ramps, fault reset and
        encoder classification of the run (None: none of them, as before issue 12);
        ``clock``: the loop clock the receive budget's time is measured on (None: frames only).
        """
        self.bus = bus
        self.safety = safety
        self.clock = clock
        self.timestamps = timestamps
        self.codec = codec
        self.encoders = EncoderPort(EncoderPortConfig.from_section(estimator_section))
        self.driver_set = drivers
        self.drivers: dict[DriverSide, MotorDriver] = drivers.drivers
        self._frames = drivers.frames
        self._consumed_ids = drivers.consumed_ids  # the adapters read these themselves
        self.localization = Localization()
        self.estop_active = False
        self.frames_in = 0
        self.frames_out = 0
        self.last_encoder_time: float | None = None
        self.bus_error: str | None = None
        self.driver_error: str | None = None
        self._cycle_seen: set[str] = set()
        self._cycle_start = -math.inf
        self._readings: tuple[Any, ...] = ()
        self._readings_at = math.nan
        self.estop_time: float | None = None  # receive time (s) of the latest valid EStop
        self._previous_cycle_start: float | None = None
        self._tick_gap: float | None = None
        self._last_command_sent: float | None = None  # loop clock (s) of the last command frames
        self._flood_ticks = 0
        self._commanded = (0.0, 0.0)  # torque (N·m) last sent to each drive, left, right
        self._reset_pending = False
        self._subscribers: dict[str, FrameSubscriber] = {}

    def subscribe(self, frame_name: str, subscriber: FrameSubscriber) -> None:
        """Route every accepted ``frame_name`` frame to ``subscriber`` (one per frame name; the
        frames the IO handles itself cannot be taken over)."""
        if frame_name in CYCLE_FRAMES or frame_name == "EStop":
            raise ValueError(f"FirmwareIO.subscribe: {frame_name} is handled by the IO itself")
        self._subscribers[frame_name] = subscriber

    # -- receive ------------------------------------------------------------------------------
    def begin_cycle(self, start: float = -math.inf) -> None:
        """A new cycle whose Sync goes out at ``start`` (s, loop clock): only frames that arrive
        from then on count towards :attr:`cycle_complete`."""
        self._cycle_seen.clear()
        self._cycle_start = start
        previous = self._previous_cycle_start
        self._tick_gap = None if previous is None else start - previous
        self._previous_cycle_start = start

    @property
    def cycle_complete(self) -> bool:
        """Every encoder and localisation frame of this cycle has arrived (frames that arrived
        before the cycle's Sync answer an earlier one: used, but not counted)."""
        return self._cycle_seen >= CYCLE_FRAMES

    def receive(self, now: float, timeout: float = 0.0, poll_clock: Clock | None = None) -> int:
        """Read and dispatch frames until the bus is empty or the tick's receive budget is
        spent; returns how many were read.

        ``timeout`` (s): wait that long for each next frame while this cycle is incomplete,
        blocked in ``recv``. With ``poll_clock`` the wait polls instead (``recv(timeout=0)``
        until the cycle completes or ``poll_clock.now()`` passes the start plus ``timeout``):
        a reader blocked between frames is woken once per frame, which costs tens of µs each
        on a virtual machine; polling costs CPU only within the collect window.

        With a receive budget (``safety.budget``) the drain stops after its frames or its time
        (each wait capped at the time left), so the tick sends its commands on time; a drain
        that ran out of *frames* (more than a legitimate bus carries in a period) is
        *exhausted* and counts towards ``Health.flood_ticks`` (one call per tick).
        """
        count = 0
        stamps = self.timestamps
        if stamps is not None:
            stamps.refresh()
        safety = self.safety
        budget = None if safety is None else safety.budget
        budget_clock = poll_clock if poll_clock is not None else self.clock
        timed = budget is not None and budget_clock is not None
        clock_now = poll_clock.now() if poll_clock is not None else None
        if clock_now is None and timed:
            clock_now = budget_clock.now()  # type: ignore[union-attr]
        started = clock_now if clock_now is not None else 0.0
        deadline = started + timeout if poll_clock is not None else math.inf
        wait = timeout if poll_clock is None else 0.0
        # the collect window the config asks for is always honoured
        max_time = max(budget.max_time_s, timeout) if budget is not None else math.inf
        exhausted = False
        while True:
            frame_wait = wait
            if budget is not None:
                elapsed = clock_now - started if timed and clock_now is not None else 0.0
                if count >= budget.max_frames or elapsed >= max_time:
                    # more frames than the bus can legitimately carry in a period: a flood.
                    # Out of time only bounds the tick (a slow host, a backlog): the frames
                    # left are read next tick, and frames that grow old fault on their own
                    exhausted = count >= budget.max_frames
                    break
                frame_wait = min(wait, max_time - elapsed)
            try:
                msg = self._next_frame(frame_wait)
            except can.CanError as exc:
                self.bus_error = f"receive failed: {exc}"
                break
            if msg is None:
                if poll_clock is None or self.cycle_complete:
                    break
                clock_now = poll_clock.now()
                if clock_now >= deadline or clock_now - started >= max_time:
                    break  # out of time while the bus is idle: not a flood
                continue
            count += 1
            self._route(msg, now)
            if wait and self.cycle_complete:
                wait = 0.0
            if timed:
                clock_now = budget_clock.now()  # type: ignore[union-attr]
        if safety is not None:
            self._flood_ticks = safety.flood.record(exhausted)
        return count

    def receive_until(self, until: float, clock: Clock) -> int:
        """Read and dispatch frames as they arrive until ``clock.now()`` reaches ``until`` (s),
        blocked in ``recv`` between them; returns how many were read. The loop's idle time with
        ``runtime.measurement: previous_cycle``: the answers to a Sync are decoded while the
        loop waits for its next deadline, not inside the next tick."""
        count = 0
        stamps = self.timestamps
        if stamps is not None:
            stamps.refresh()
        while True:
            remaining = until - clock.now()
            if remaining <= 0.0:
                return count
            try:
                msg = self._next_frame(remaining)
            except can.CanError as exc:
                self.bus_error = f"receive failed: {exc}"
                return count
            if msg is None:
                return count
            count += 1
            self._route(msg, clock.now())

    def _route(self, msg: can.Message, now: float) -> None:
        """One frame read by a drain: the drive protocol's own traffic (CiA 402 TPDOs, SDO
        answers, heartbeats: its adapters read it from their network) is skipped; anything
        else is checked for a second sender, then decoded."""
        if msg.arbitration_id in self._consumed_ids and not msg.is_extended_id:
            return
        if self.safety is not None:
            self.safety.foreign.observe(msg)
        self._take(msg, now)

    def _next_frame(self, timeout: float) -> can.Message | None:
        """The next frame within ``timeout`` s from the reader the drivers leave the runtime."""
        return self._frames.recv(timeout)

    def _take(self, msg: can.Message, now: float) -> None:
        """Decode one received frame (arrival: its kernel stamp, else ``now``) and route it."""
        stamps = self.timestamps
        at = now if stamps is None else stamps.stamp(msg.timestamp, now)
        frame = self.codec.decode(msg, received_at=at)
        if frame is not None:
            self._dispatch(frame, at)

    def _dispatch(self, frame: DecodedFrame, now: float) -> None:
        """Route one frame; ``now`` is its arrival time (s, loop clock)."""
        self.frames_in += 1
        name = frame.name
        if name in CYCLE_FRAMES and now >= self._cycle_start:
            self._cycle_seen.add(name)
        if name.startswith("WheelEncoder"):
            self.encoders.update(frame)
            self._readings_at = math.nan
            self.last_encoder_time = now
        elif name == "LocalizationPose":
            s = frame.signals
            loc = self.localization
            loc.x, loc.y = float(s["PositionX"]), float(s["PositionY"])
            loc.pose_valid = bool(s["PoseValid"])
            loc.pose_time = now
        elif name == "LocalizationTwist":
            s = frame.signals
            loc = self.localization
            loc.phi = float(s["Heading"])
            loc.vx, loc.vy, loc.omega = (
                float(s["VelocityX"]),
                float(s["VelocityY"]),
                float(s["YawRate"]),
            )
            loc.twist_time = now
        elif name == "EStop":
            self.estop_active = bool(frame.signals["Active"])
            self.estop_time = now
        elif (subscriber := self._subscribers.get(name)) is not None:
            subscriber(frame, now)
        else:
            for driver in self.drivers.values():
                if driver.handle_frame(frame, now):
                    break

    # -- views --------------------------------------------------------------------------------
    def wheel_readings(self, now: float) -> tuple[Any, ...]:
        """The four encoder readings at ``now``, computed once per tick."""
        if self._readings_at != now:
            self._readings = self.encoders.readings(now)
            self._readings_at = now
        return self._readings

    def measurement(self, now: float) -> Measurement:
        """Pose and ν = (vx, vy, ω, θ̇1..θ̇4) from localisation and the encoder port."""
        loc = self.localization
        rates = [r.velocity_rad_s for r in self.wheel_readings(now)]
        nu = np.array([loc.vx, loc.vy, loc.omega, *rates])
        return Measurement(Pose(loc.x, loc.y, loc.phi), nu)

    def _command_gap(self) -> float | None:
        """How long (s) the drives have gone without a command as of now: the longer of the gap
        between this tick's start and the previous one and the time since the last command
        frames went out, read on the loop clock — so a stall inside a tick (a SIGSTOP, a long GC
        pause after the Sync) counts as much as one between ticks."""
        gap = self._tick_gap
        if self.clock is None or self._last_command_sent is None:
            return gap
        since = self.clock.now() - self._last_command_sent
        return since if gap is None else max(gap, since)

    def health(self, now: float, misses: int, non_finite: bool) -> Health:
        readings = self.wheel_readings(now)
        driver_age: list[float | None] = []
        driver_fault: list[bool] = []
        driver_enabled: list[bool] = []
        driver_disabled: list[bool] = []
        driver_torque: list[float | None] = []
        for side in (DriverSide.LEFT, DriverSide.RIGHT):
            driver = self.drivers[side]
            status = driver.status(now)
            heard = driver.last_heard
            driver_age.append(None if heard is None else now - heard)
            driver_fault.append(status is not None and status.state is DriverState.FAULT)
            driver_enabled.append(status is not None and status.state is DriverState.ENABLED)
            driver_disabled.append(status is not None and status.state is DriverState.DISABLED)
            driver_torque.append(None if status is None else status.measured_torque_nm)
        safety = self.safety
        conditions = gaps = slips = None
        foreign_frames, foreign_frame, reset_failure = 0, "", None
        if safety is not None:
            conditions, gaps, slips = self._encoder_views(safety, readings, now)
            foreign_frames, foreign_frame = safety.foreign.count, safety.foreign.latest
            reset_failure = safety.fault_reset.failure
        return Health(
            now=now,
            encoder_age=tuple(
                None if r.age_s is None or math.isinf(r.age_s) else r.age_s for r in readings
            ),
            encoder_valid=tuple(r.valid for r in readings),
            localization_age=self.localization.age(now),
            driver_age=(driver_age[0], driver_age[1]),
            driver_fault=(driver_fault[0], driver_fault[1]),
            driver_enabled=(driver_enabled[0], driver_enabled[1]),
            rejected_frames=sum(self.codec.rejections.values()),
            consecutive_misses=misses,
            non_finite=non_finite,
            bus_error=self.bus_error,
            estop_active=self.estop_active,
            driver_error=self.driver_error,
            estop_age=None if self.estop_time is None else now - self.estop_time,
            driver_disabled=(driver_disabled[0], driver_disabled[1]),
            encoder_condition=conditions,
            encoder_gap=gaps,
            driver_torque=(driver_torque[0], driver_torque[1]),
            commanded_torque=self._commanded,
            foreign_frames=foreign_frames,
            foreign_frame=foreign_frame,
            tick_gap=self._command_gap(),
            flood_ticks=self._flood_ticks,
            wheel_slip=slips,
            fault_reset_failure=reset_failure,
        )

    def _encoder_views(
        self, safety: TickSafety, readings: tuple[Any, ...], now: float
    ) -> tuple[Any, tuple[float | None, ...], tuple[float, ...] | None]:
        """Each wheel's condition and latest frame gap (s), and its slip (m/s) when the
        localisation twist is known."""
        tracker = safety.encoder_conditions
        observations = [
            WheelObservation(
                valid=r.valid,
                age_s=r.age_s,
                frame_time_s=now - r.age_s if math.isfinite(r.age_s) else math.nan,
                counters=self.encoders.anomalies(wheel),
            )
            for wheel, r in enumerate(readings, start=1)
        ]
        conditions = tracker.classify(observations)
        loc = self.localization
        slips = None
        if loc.twist_time is not None and math.isfinite(loc.vx) and math.isfinite(loc.omega):
            geometry = safety.geometry
            slips = wheel_slips(
                [r.velocity_rad_s for r in readings],
                loc.vx,
                loc.omega,
                geometry.wheel_radius_m,
                geometry.half_width_m,
            )
        return conditions, tracker.gaps, slips

    # -- send ---------------------------------------------------------------------------------
    def send_frame(self, name: str, signals: Mapping[str, float | int]) -> None:
        try:
            send(self.bus, self.codec.encode(name, signals))
            self.frames_out += 1
        except BusError as exc:
            self.bus_error = str(exc)

    def command(self, torques: tuple[float, float] | None, now: float, enable: bool) -> None:
        """Torques (τ1, τ4) N·m when allowed; otherwise zero torque with the drivers disabled.

        With ``safety``: each torque is clipped by its drive's :class:`TorqueRamp` (from zero
        after any enable); after an explicit reset (:meth:`clear_latched`) the drive fault
        reset runs first — its level goes out as the drive's fault reset, Enable 0 and zero
        torque meanwhile, whatever was asked."""
        safety = self.safety
        levels: tuple[bool, bool] | None = None
        if safety is not None:
            levels = self._fault_reset_levels(safety, now)
        commanded = [0.0, 0.0]
        for index, side in enumerate((DriverSide.LEFT, DriverSide.RIGHT)):
            driver = self.drivers[side]
            try:
                if levels is not None:
                    if levels[index]:
                        driver.reset_fault(now)
                    else:
                        driver.disable(now)
                elif torques is not None:
                    torque = torques[index]
                    if safety is not None:
                        status = driver.status(now)
                        enabled = status is not None and status.state is DriverState.ENABLED
                        torque = safety.ramps[index].apply(torque, now, enabled)
                    driver.set_torque(torque, now)
                    commanded[index] = torque
                elif enable:
                    driver.enable(now)
                else:
                    driver.disable(now)
                self.frames_out += 1
            except Exception as exc:  # any driver failure must end in zero torque
                # the adapter refused (drive not enabled, bad value): a driver fault; else bus
                what = f"{side.value} driver: {exc}"
                if isinstance(exc, DriverError):
                    self.driver_error = what
                else:
                    self.bus_error = what
                with contextlib.suppress(Exception):  # already faulting: nothing more to do
                    driver.disable(now)
            if torques is None and safety is not None:
                safety.ramps[index].apply(0.0, now, enabled=False)
        self._commanded = (commanded[0], commanded[1])
        self._last_command_sent = self.clock.now() if self.clock is not None else now

    def _fault_reset_levels(self, safety: TickSafety, now: float) -> tuple[bool, bool] | None:
        """The fault-reset level per drive while the reset sequence runs, else None."""
        sequence = safety.fault_reset
        if self._reset_pending:
            self._reset_pending = False
            sequence.begin(now)
        if not sequence.active:
            return None
        statuses = [self.drivers[side].status(now) for side in (DriverSide.LEFT, DriverSide.RIGHT)]
        faulted = tuple(s is not None and s.state is DriverState.FAULT for s in statuses)
        fresh = tuple(s is not None for s in statuses)
        levels = sequence.step(now, (faulted[0], faulted[1]), (fresh[0], fresh[1]))
        return levels if sequence.active else None

    def clear_latched(self) -> None:
        """Forget the latched bus and driver errors (an explicit reset): if the cause is still
        there, the next send latches it again. With ``safety`` the next :meth:`command` starts
        the drives' fault reset (native FaultReset, CiA 402 controlword bit 7)."""
        self.bus_error = None
        self.driver_error = None
        if self.safety is not None:
            self._reset_pending = True

    def close(self) -> None:
        self.driver_set.close()
