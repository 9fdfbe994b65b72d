"""The firmware's side of the bus: frames in → measurements and health; commands → frames out.

Everything CAN-specific the loop needs sits here, on top of the HAL: the packed codec (E2E
checks), the encoder port (M/T velocities), the localisation frames (pose in the world frame,
twist in the body frame) and the motor-driver adapters.  Frames are compact ``(frame_id, data)``
tuples read from and written to one :class:`hal.frame_port.FramePort` (python-can messages only
at a real bus's edge); each received id goes through a table of handlers built once here (the
drivers' own, the encoders', localisation, EStop, subscribers), so a frame costs one dict
lookup, one generated decoder and its handler.  Frames are stamped with their arrival time on the
injected clock's scale: the kernel's receive stamp mapped by :class:`KernelTimestamps` in real
time, the tick's ``now`` in lockstep (or without stamps), so every age compares times of one clock
and a loop that reads the bus late does not see its frames bunched together.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import can

from firmware_py.control.samson import Pose
from firmware_py.control.tracking import Measurement
from firmware_py.estimation import EncoderSampleError
from firmware_py.estimation.encoder_port import (
    EncoderFrameError,
    EncoderPort,
    EncoderPortConfig,
    WheelColumns,
)
from firmware_py.runtime.tick_safety import TickSafety
from firmware_py.safety.encoder_condition import wheel_slips
from firmware_py.safety.supervisor import Health, new_health
from firmware_py.slot_constructor import slot_constructor
from hal.clock import Clock
from hal.codec import DecodedFrame
from hal.drivers.base import DriverError, DriverSide, DriverState, FrameHandler, MotorDriver
from hal.drivers.factory import DriverSet
from hal.errors import BusError
from hal.frame_port import FramePort
from hal.frames import FrameSpec
from hal.packed import REMOTE_FLAG, PackedCodec, Values
from hal.timestamps import KernelTimestamps
from ssmp_config.schema import EstimatorSection

CONTROLLER_NODE = "Controller"  # the firmware's DBC node: it never needs to hear its own frames
ENCODER_FRAMES = tuple(f"WheelEncoder{w}" for w in (1, 2, 3, 4))
CYCLE_FRAMES = frozenset((*ENCODER_FRAMES, "LocalizationPose", "LocalizationTwist"))
_CYCLE_BIT = {name: 1 << index for index, name in enumerate(sorted(CYCLE_FRAMES))}
_WHOLE_CYCLE = (1 << len(CYCLE_FRAMES)) - 1  # every cycle frame's bit: the cycle is complete
FrameSubscriber = Callable[[DecodedFrame, float], None]
"""Called with a decoded frame (``signals`` by name) and its arrival time (s, loop clock) on the
loop's thread."""
_FLAGS = 0xE000_0000  # the kind flags of a received id (hal.packed: extended, remote, error)
RawHandler = Callable[[bytes, float], bool | None]
"""One entry of the dispatch table: ``handler(data, arrival time s)``; True: a frame accepted
that the handler did not count in ``frames_in`` itself (a sink decoder's)."""
# one of each per tick, never mutated: the supervisor's and the controller's inputs
_new_pose, _new_measurement = slot_constructor(Pose), slot_constructor(Measurement)
_INF, _NAN = math.inf, math.nan
_UNBOUNDED = 1 << 62  # the frame limit of a drain without a receive budget
_FAULT, _ENABLED, _DISABLED = DriverState.FAULT, DriverState.ENABLED, DriverState.DISABLED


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


class FirmwareIO:
    """Owns nothing but the objects it is given; :meth:`close` releases the drivers."""

    def __init__(
        self,
        port: FramePort,
        codec: PackedCodec,
        estimator_section: EstimatorSection,
        drivers: DriverSet,
        timestamps: KernelTimestamps | None = None,
        safety: TickSafety | None = None,
        clock: Clock | None = None,
    ) -> None:
        """``port``: where :meth:`send_frame` writes (the drivers send on theirs); frames are
        read from ``drivers.frames``. ``safety``: the receive budget, second-sender counter,
        torque ramps, fault reset and encoder classification of the run (None: none of them,
        as before issue 12); ``clock``: the loop clock the receive budget's time is measured on
        (None: frames only).
        """
        self.port = port
        self.safety = safety
        self.clock = clock
        self.timestamps = timestamps
        self.codec = codec
        self.encoders = EncoderPort(EncoderPortConfig.from_section(estimator_section))
        self.driver_set = drivers
        self.drivers: dict[DriverSide, MotorDriver] = drivers.drivers
        self._sides = tuple((i, side, self.drivers[side]) for i, side in enumerate(DriverSide))
        self._frames = drivers.frames
        self.localization = Localization()
        self.estop_active = False
        self.frames_in = 0
        self.frames_out = 0
        self.last_encoder_time: float | None = None
        self.bus_error: str | None = None
        self.driver_error: str | None = None
        self._cycle_seen = 0  # bits (_CYCLE_BIT) of the cycle frames seen since begin_cycle
        self._cycle_start = -math.inf
        self._wheels: WheelColumns = ((), (), ())
        self._wheels_at = _NAN  # the ``now`` _wheels was computed for (nan: after a receive)
        self.estop_time: float | None = None  # receive time (s) of the latest valid EStop
        self._previous_cycle_start: float | None = None
        self._tick_gap: float | None = None
        self._last_command_sent: float | None = None  # loop clock (s) of the last command frames
        self._flood_ticks = 0
        self._commanded = (0.0, 0.0)  # torque (N·m) last sent to each drive, left, right
        self._reset_pending = False
        self._subscribers: dict[str, FrameSubscriber] = {}
        self._sunk: set[str] = set()  # frames decoded straight into the IO's or a drive's sink
        self._handlers = self._dispatch_table(drivers)
        self._encoders = {spec.name: codec.encoder(spec.name) for spec in codec.frames}

    def subscribe(self, frame_name: str, subscriber: FrameSubscriber) -> None:
        """Route every accepted ``frame_name`` frame to ``subscriber`` (one per frame name; the
        frames the IO or its drivers handle themselves cannot be taken over)."""
        if frame_name in self._sunk:
            raise ValueError(f"FirmwareIO.subscribe: {frame_name} is handled by the IO itself")
        self._subscribers[frame_name] = subscriber

    # -- receive ------------------------------------------------------------------------------
    def begin_cycle(self, start: float = -math.inf) -> None:
        """A new cycle whose Sync goes out at ``start`` (s, loop clock): only frames that arrive
        from then on count towards :attr:`cycle_complete`."""
        self._cycle_seen = 0
        self._cycle_start = start
        previous = self._previous_cycle_start
        self._tick_gap = None if previous is None else start - previous
        self._previous_cycle_start = start

    @property
    def cycle_complete(self) -> bool:
        """Every encoder and localisation frame of this cycle has arrived (frames that arrived
        before the cycle's Sync answer an earlier one: used, but not counted)."""
        return self._cycle_seen == _WHOLE_CYCLE

    def receive(self, now: float, timeout: float = 0.0, poll_clock: Clock | None = None) -> int:
        """Read and dispatch frames until the bus is empty or the tick's receive budget is
        spent; returns how many were read.

        ``timeout`` (s): wait that long for each next frame while this cycle is incomplete,
        blocked in the port's ``take`` (which hands over every frame already queued at once).
        With ``poll_clock`` the wait polls instead (``take`` with timeout 0 until the cycle
        completes or ``poll_clock.now()`` passes the start plus ``timeout``): a blocked reader
        is woken once per frame, tens of µs each on a VM; polling costs CPU only in the window.

        With a receive budget (``safety.budget``) the drain stops after its frames or its time
        (each wait capped at the time left), so the tick sends its commands on time; a drain
        that ran out of *frames* (more than a legitimate bus carries in a period) is
        *exhausted* and counts towards ``Health.flood_ticks`` (one call per tick).
        """
        stamps, safety = self.timestamps, self.safety
        if stamps is not None:
            stamps.refresh()
        budget = None if safety is None else safety.budget
        budget_clock = poll_clock if poll_clock is not None else self.clock
        budget_now = None if budget is None or budget_clock is None else budget_clock.now
        clock_now = poll_clock.now() if poll_clock is not None else budget_now and budget_now()
        started = clock_now if clock_now is not None else 0.0
        deadline = started + timeout if poll_clock is not None else math.inf
        wait = timeout if poll_clock is None else 0.0
        # the collect window the config asks for is always honoured
        max_time = max(budget.max_time_s, timeout) if budget is not None else math.inf
        max_frames = budget.max_frames if budget is not None else _UNBOUNDED
        count, exhausted, port, handlers = 0, False, self._frames, self._handlers
        while True:
            frame_wait = wait
            if budget is not None:
                elapsed = clock_now - started if budget_now is not None else 0.0
                if count >= max_frames or elapsed >= max_time:
                    # more frames than a legitimate bus carries in a period: a flood. Out of
                    # time only bounds the tick (slow host, backlog): the rest is read next tick
                    exhausted = count >= max_frames
                    break
                left = max_time - elapsed
                frame_wait = left if left < wait else wait  # min(wait, left)
            try:
                batch = port.take(max_frames - count, frame_wait)  # all queued, in one call
            except can.CanError as exc:
                self.bus_error = f"receive failed: {exc}"
                break
            if not batch:
                if poll_clock is None or self._cycle_seen == _WHOLE_CYCLE:
                    break
                clock_now = poll_clock.now()
                if clock_now >= deadline or clock_now - started >= max_time:
                    break  # out of time while the bus is idle: not a flood
                continue
            first = accepted = count
            try:  # each to its id's handler; arrival: the kernel stamp on the loop clock, else now
                for frame_id, data in batch:
                    if budget_now and count != first and budget_now() - started >= max_time:
                        break  # out of time between two frames: as if read one by one
                    count += 1
                    handle = handlers.get(frame_id)
                    if handle is None:
                        self._unhandled(frame_id)
                    elif handle(data, now if stamps is None else stamps.stamp(port.timestamp, now)):
                        accepted += 1  # a sink decoder's accepted frame (True)
            finally:  # frames not handled (out of time, a handler raised) stay queued, in order
                self.frames_in += accepted - first
                self._wheels_at = _NAN  # encoder frames may have come: columns computed anew
                if count - first < len(batch):
                    port.unread(batch[count - first :])
            if count - first < len(batch):  # out of time within the batch: not a flood
                break
            if wait and self._cycle_seen == _WHOLE_CYCLE:
                wait = 0.0
            if budget_now is not None:
                clock_now = budget_now()
        if safety is not None:
            self._flood_ticks = safety.flood.record(exhausted)
        return count

    def receive_until(self, until: float, clock: Clock) -> int:
        """Read and dispatch frames as they arrive until ``clock.now()`` reaches ``until`` (s),
        blocked in ``recv`` between them; returns how many were read. The loop's idle time with
        ``runtime.measurement: previous_cycle``: the answers to a Sync are decoded while the
        loop waits for its next deadline, not inside the next tick."""
        count, port = 0, self._frames
        stamps = self.timestamps
        if stamps is not None:
            stamps.refresh()
        while True:
            remaining = until - clock.now()
            if remaining <= 0.0:
                return count
            try:
                frame = port.recv(remaining)
            except can.CanError as exc:
                self.bus_error = f"receive failed: {exc}"
                return count
            if frame is None:
                return count
            count += 1
            handler, at = self._handlers.get(frame[0]), clock.now()  # as in receive
            self._wheels_at = _NAN
            if handler is None:
                self._unhandled(frame[0])
            elif handler(frame[1], at if stamps is None else stamps.stamp(port.timestamp, at)):
                self.frames_in += 1

    def _unhandled(self, frame_id: int) -> None:
        """A received id without a handler: rejected (unknown, remote or error frame: counted);
        a remote request on one of the daemon's own ids is a second sender's."""
        self.codec.reject_unknown(frame_id)
        if frame_id & _FLAGS == REMOTE_FLAG and self.safety is not None:
            self.safety.foreign.observe_id(frame_id & 0x7FF)

    # -- the dispatch table: built once -------------------------------------------------------
    def _dispatch_table(self, drivers: DriverSet) -> dict[int, RawHandler]:
        """Frame id -> handler: the drive protocol's own traffic (CiA 402 TPDOs, SDO answers,
        heartbeats: its adapters read it from their network) is skipped; the daemon's own ids
        are counted as a second sender's, then decoded; every other DBC frame is decoded and
        handed to what consumes it."""
        codec = self.codec
        driver_handlers: dict[int, FrameHandler] = {}
        for driver in drivers.drivers.values():
            driver_handlers.update(driver.frame_handlers())
        table: dict[int, RawHandler] = {}
        sinks = {
            **dict.fromkeys(ENCODER_FRAMES, self._encoder_sink),
            "LocalizationPose": self._pose_sink,
            "LocalizationTwist": self._twist_sink,
            "EStop": self._estop_sink,
        }
        for spec in codec.frames:  # a frame's decoder straight into its consumer, if it has one
            sink_of, frame_id = sinks.get(spec.name), spec.frame_id
            sink = driver_handlers.get(frame_id) if sink_of is None else sink_of(spec.name)
            if sink is not None:
                table[frame_id] = codec.sink_decoder(frame_id, sink)
                self._sunk.add(spec.name)  # its consumer is fixed: no subscriber takes it over
            else:
                table[frame_id] = self._other_handler(codec.decoder(frame_id), spec)
        if self.safety is not None:
            for frame_id in self.safety.foreign.own_ids:
                table[frame_id] = self._foreign_handler(frame_id, table.get(frame_id))
        for frame_id in drivers.consumed_ids:  # the adapters read these themselves
            table[frame_id] = _skip
        return table

    # Each sink takes ``now`` and the frame's signals in DBC order, its parameters named after
    # them (checked by sink_decoder): the decoder calls it with plain values, no tuple.
    def _encoder_sink(self, name: str) -> Callable[..., None]:
        bit, wheel = _CYCLE_BIT[name], ENCODER_FRAMES.index(name) + 1
        checked = self.encoders.updater(wheel)
        update = self.encoders.frame_updater(wheel, self.codec.frame(name).signals)

        def sink(
            now: float,
            crc: int,
            alive_counter: int,
            node_reset: int,
            edge_direction: int,
            sensor_fault: int,
            edge_count: int,
            edge_time: int,
            since_edge: int,
        ) -> None:
            if now >= self._cycle_start:
                self._cycle_seen |= bit
            try:  # a time that is not finite: the checked update names it
                (update if now - now == 0.0 else checked)(
                    now,
                    alive_counter,
                    edge_count,
                    edge_time,
                    since_edge,
                    edge_direction,
                    node_reset,
                    sensor_fault,
                )
            except EncoderSampleError as exc:
                self.frames_in += 1  # accepted by the decoder (receive counts it on return)
                raise EncoderFrameError(f"{name}: {exc}") from exc
            self.last_encoder_time = now

        return sink

    def _pose_sink(self, name: str) -> Callable[..., None]:
        bit, loc = _CYCLE_BIT[name], self.localization

        def sink(
            now: float,
            crc: int,
            alive_counter: int,
            pose_valid: int,
            pose_reset: int,
            position_x: float,
            position_y: float,
        ) -> None:
            if now >= self._cycle_start:
                self._cycle_seen |= bit
            loc.x, loc.y, loc.pose_valid = float(position_x), float(position_y), bool(pose_valid)
            loc.pose_time = now

        return sink

    def _twist_sink(self, name: str) -> Callable[..., None]:
        bit, loc = _CYCLE_BIT[name], self.localization

        def sink(
            now: float,
            crc: int,
            alive_counter: int,
            heading: float,
            velocity_x: float,
            velocity_y: float,
            yaw_rate: float,
        ) -> None:
            if now >= self._cycle_start:
                self._cycle_seen |= bit
            loc.phi, loc.vx, loc.vy = float(heading), float(velocity_x), float(velocity_y)
            loc.omega, loc.twist_time = float(yaw_rate), now

        return sink

    def _estop_sink(self, name: str) -> Callable[..., None]:
        def sink(now: float, crc: int, alive_counter: int, active: int, source: int) -> None:
            self.estop_active, self.estop_time = bool(active), now

        return sink

    def _other_handler(
        self, decoder: Callable[[bytes], Values | None], spec: FrameSpec
    ) -> RawHandler:
        """A subscriber's frame (signals by name), else accepted and counted only."""
        frame_id, name = spec.frame_id, spec.name
        names = tuple(sig.name for sig in spec.signals)
        lost_before = self.codec.lost_before
        subscribers = self._subscribers

        def handle(data: bytes, now: float) -> None:
            values = decoder(data)
            if values is None:
                return
            self.frames_in += 1
            subscriber = subscribers.get(name)
            if subscriber is not None:
                signals = dict(zip(names, values, strict=True))
                subscriber(DecodedFrame(name, frame_id, signals, now, lost_before[frame_id]), now)

        return handle

    def _foreign_handler(self, frame_id: int, decoded: RawHandler | None) -> RawHandler:
        """A frame on one of the daemon's own ids: a second sender's (counted), then decoded
        as any other."""
        foreign = self.safety.foreign  # type: ignore[union-attr]  # only built with safety
        reject = self.codec.reject_unknown

        def handle(data: bytes, now: float) -> bool | None:
            foreign.observe_id(frame_id)
            if decoded is None:
                return reject(frame_id)
            return decoded(data, now)

        return handle

    # -- views --------------------------------------------------------------------------------
    def _wheel_columns(self, now: float) -> WheelColumns:
        """The encoder port's four wheels at ``now`` (:meth:`EncoderPort.columns`), computed
        once per tick (a new encoder frame makes the next call compute them again)."""
        if self._wheels_at != now:
            self._wheels = self.encoders.columns(now)
            self._wheels_at = now
        return self._wheels

    def measurement(self, now: float) -> Measurement:
        """Pose (world frame) and ν = (vx, vy, ω, θ̇1..θ̇4) (m/s, rad/s, body frame; a tuple of
        seven floats, no array) from localisation and the encoder port."""
        loc = self.localization
        nu = (loc.vx, loc.vy, loc.omega) + self._wheel_columns(now)[0]
        return _new_measurement(_new_pose(loc.x, loc.y, loc.phi), nu)

    def health(self, now: float, misses: int, non_finite: bool) -> Health:
        """What the supervisor judges this tick at ``now`` (s): a new :class:`Health`."""
        velocities, valid, ages = self._wheel_columns(now)
        (_, _, left), (_, _, right) = self._sides
        left_status, right_status = left.status(now), right.status(now)
        left_state = left_torque = right_state = right_torque = None
        if left_status is not None:
            left_state, left_torque = left_status.state, left_status.measured_torque_nm
        if right_status is not None:
            right_state, right_torque = right_status.state, right_status.measured_torque_nm
        left_heard, right_heard = left.last_heard, right.last_heard
        loc = self.localization
        pose_time, twist_time = loc.pose_time, loc.twist_time
        localization_age = None
        if pose_time is not None and twist_time is not None:
            localization_age = now - (pose_time if pose_time < twist_time else twist_time)
        safety = self.safety
        conditions = gaps = slips = None
        foreign_frames, foreign_frame, reset_failure = 0, "", None
        if safety is not None:
            tracker = safety.encoder_conditions
            conditions = tracker.classify(now, valid, ages, self.encoders.condition_counts())
            gaps = tracker.gaps
            vx, omega = loc.vx, loc.omega
            if twist_time is not None and vx - vx == 0.0 and omega - omega == 0.0:  # finite
                geometry = safety.geometry
                slips = wheel_slips(
                    velocities, vx, omega, geometry.wheel_radius_m, geometry.half_width_m
                )
            foreign_frames, foreign_frame = safety.foreign.count, safety.foreign.latest
            reset_failure = safety.fault_reset.failure
        # how long the drives have gone without a command: the longer of the gap between this
        # tick's start and the previous one and the time since the last command frames went
        # out (loop clock), so a stall inside a tick (SIGSTOP, a GC pause) counts as much
        tick_gap, clock, sent = self._tick_gap, self.clock, self._last_command_sent
        if clock is not None and sent is not None:
            since = clock.now() - sent
            tick_gap = since if tick_gap is None or since > tick_gap else tick_gap
        first, second, third, fourth = ages
        return new_health(  # by position, Health's field order (tests/test_io_health_order.py)
            now,
            (
                None if first == _INF else first,
                None if second == _INF else second,
                None if third == _INF else third,
                None if fourth == _INF else fourth,
            ),
            valid,
            localization_age,
            (
                None if left_heard is None else now - left_heard,
                None if right_heard is None else now - right_heard,
            ),
            (left_state is _FAULT, right_state is _FAULT),
            (left_state is _ENABLED, right_state is _ENABLED),
            sum(self.codec.rejections.values()),
            misses,
            non_finite,
            self.bus_error,
            self.estop_active,
            self.driver_error,
            None if self.estop_time is None else now - self.estop_time,
            (left_state is _DISABLED, right_state is _DISABLED),
            conditions,
            gaps,
            (left_torque, right_torque),
            self._commanded,
            foreign_frames,
            foreign_frame,
            tick_gap,
            self._flood_ticks,
            slips,
            reset_failure,
        )

    # -- send ---------------------------------------------------------------------------------
    def send_frame(self, name: str, signals: Mapping[str, float | int] | tuple) -> None:
        """Encode frame ``name`` from its payload ``signals`` (by name, or a tuple in the DBC's
        payload order; EncodeError if they are wrong) and send it; a bus failure is latched in
        :attr:`bus_error`."""
        encode = self._encoders.get(name) if type(signals) is tuple else None
        frame = self.codec.encode_signals(name, signals) if encode is None else encode(*signals)
        try:
            self.port.send(frame)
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
        if safety is not None and (self._reset_pending or safety.fault_reset.active):
            levels = self._fault_reset_levels(safety, now)
        ramps = safety.ramps if safety is not None else None
        commanded, sent = [0.0, 0.0], 0
        for index, side, driver in self._sides:
            try:
                if levels is None and torques is not None:
                    torque = torques[index]
                    if ramps is not None:
                        status = driver.status(now)
                        enabled = status is not None and status.state is _ENABLED
                        torque = ramps[index].apply(torque, now, enabled)
                    driver.set_torque(torque, now)
                    commanded[index] = torque
                elif levels is not None and levels[index]:
                    driver.reset_fault(now)
                elif enable and levels is None:
                    driver.enable(now)
                else:
                    driver.disable(now)
                sent += 1
            except Exception as exc:  # any driver failure must end in zero torque
                # the adapter refused (drive not enabled, bad value): a driver fault; else bus
                what = f"{side.value} driver: {exc}"
                if isinstance(exc, DriverError):
                    self.driver_error = what
                else:
                    self.bus_error = what
                with contextlib.suppress(Exception):  # already faulting: nothing more to do
                    driver.disable(now)
            if torques is None and ramps is not None:
                ramps[index].apply(0.0, now, False)
        self.frames_out += sent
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
        statuses = [driver.status(now) for _, _, driver in self._sides]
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


def _skip(data: bytes, now: float) -> None:
    """A frame the drive adapters read from their own network."""
