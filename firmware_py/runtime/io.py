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
from firmware_py.runtime.supervisor import Health
from hal.bus import send
from hal.clock import Clock
from hal.codec import Codec, DecodedFrame
from hal.drivers.base import DriverError, DriverSide, DriverState, MotorDriver
from hal.drivers.factory import DriverSet
from hal.errors import BusError
from hal.timestamps import KernelTimestamps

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
        estimator_section: Mapping[str, Any],
        drivers: DriverSet,
        timestamps: KernelTimestamps | None = None,
    ) -> None:
        self.bus = bus
        self.timestamps = timestamps
        self.codec = codec
        self.encoders = EncoderPort(EncoderPortConfig.from_mapping(estimator_section))
        self.driver_set = drivers
        self.drivers: dict[DriverSide, MotorDriver] = drivers.drivers
        self._frames = drivers.frames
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

    @property
    def cycle_complete(self) -> bool:
        """Every encoder and localisation frame of this cycle has arrived (frames that arrived
        before the cycle's Sync answer an earlier one: used, but not counted)."""
        return self._cycle_seen >= CYCLE_FRAMES

    def receive(self, now: float, timeout: float = 0.0, poll_clock: Clock | None = None) -> int:
        """Read and dispatch frames until the bus is empty; returns how many were read.

        ``timeout`` (s): wait that long for each next frame while this cycle is incomplete,
        blocked in ``recv``. With ``poll_clock`` the wait polls instead (``recv(timeout=0)``
        until the cycle completes or ``poll_clock.now()`` passes the start plus ``timeout``):
        a reader blocked between frames is woken once per frame, which costs tens of µs each
        on a virtual machine; polling costs CPU only within the collect window.
        """
        count = 0
        stamps = self.timestamps
        if stamps is not None:
            stamps.refresh()
        deadline = poll_clock.now() + timeout if poll_clock is not None else math.inf
        wait = timeout if poll_clock is None else 0.0
        while True:
            try:
                msg = self._next_frame(wait)
            except can.CanError as exc:
                self.bus_error = f"receive failed: {exc}"
                return count
            if msg is None:
                if poll_clock is None or self.cycle_complete or poll_clock.now() >= deadline:
                    return count
                continue
            count += 1
            self._take(msg, now)
            if wait and self.cycle_complete:
                wait = 0.0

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
            self._take(msg, clock.now())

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

    def health(self, now: float, misses: int, non_finite: bool) -> Health:
        readings = self.wheel_readings(now)
        driver_age: list[float | None] = []
        driver_fault: list[bool] = []
        driver_enabled: list[bool] = []
        for side in (DriverSide.LEFT, DriverSide.RIGHT):
            driver = self.drivers[side]
            status = driver.status(now)
            heard = driver.last_heard
            driver_age.append(None if heard is None else now - heard)
            driver_fault.append(status is not None and status.state is DriverState.FAULT)
            driver_enabled.append(status is not None and status.state is DriverState.ENABLED)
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
        )

    # -- send ---------------------------------------------------------------------------------
    def send_frame(self, name: str, signals: Mapping[str, float | int]) -> None:
        try:
            send(self.bus, self.codec.encode(name, signals))
            self.frames_out += 1
        except BusError as exc:
            self.bus_error = str(exc)

    def command(self, torques: tuple[float, float] | None, now: float, enable: bool) -> None:
        """Torques (τ1, τ4) N·m when allowed; otherwise zero torque with the drivers disabled."""
        for index, side in enumerate((DriverSide.LEFT, DriverSide.RIGHT)):
            driver = self.drivers[side]
            try:
                if torques is not None:
                    driver.set_torque(torques[index], now)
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

    def clear_latched(self) -> None:
        """Forget the latched bus and driver errors (an explicit reset): if the cause is still
        there, the next send latches it again."""
        self.bus_error = None
        self.driver_error = None

    def close(self) -> None:
        self.driver_set.close()
