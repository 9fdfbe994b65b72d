"""The simulator node: the plant's CAN face (encoders, drivers, localization, fault injector).

Time is the injected clock's (:class:`hal.clock.Clock`, the harness's): the node never reads the
wall clock itself. Frames are compact ``(frame_id, data)`` tuples (:data:`hal.packed.Frame`),
encoded and checked by a :class:`hal.packed.PackedCodec`, read from and written to a
:class:`hal.frame_port.FramePort`: a :class:`~hal.frame_port.ChannelPort` in-process, a
:class:`~hal.frame_port.MessagePort` at a real bus (python-can ``Message`` only there).
Lockstep (:meth:`SimulatorNode.handle` for each frame as it is sent, see
:meth:`hal.lockstep_bus.FrameEndpoint.answer_with`, or :meth:`SimulatorNode.poll` to drain the
port):

1. A frame with the Sync's identifier advances the simulated world to the clock's time
   (:meth:`SimulatorNode.advance_to`, the first Sync sets the origin), stepping the plant with
   the torques the drivers apply (zero-order hold; never backwards); the encoder counters
   follow the wheel angles (linear between Syncs), the drivers supervise their timeouts, a
   truth-log row is written, and delayed frames that are due and babble frames go out. The
   physics depends neither on the fault injector nor on the frame's content: a dropped,
   corrupt or bus-off Sync still advances time.
2. The frame then passes the fault injector's receive path; what comes out reaches the
   devices: the drives' own frames (native TorqueCommand; CiA 402 NMT, RPDO, SDO request),
   EStop and heartbeat go to the drives; a Sync makes the devices sample and send
   WheelEncoder1..4 (on_sync mode), LocalizationPose, LocalizationTwist, then the drives
   answer (native DriverStatusL, DriverStatusR; CiA 402 TPDO 1), in that order, each through
   the injector's send path.

The drives are protocol-neutral to the node: :data:`EMULATED_DRIVES` builds the two of
``drivers.protocol`` behind :class:`sim_bus.devices.emulated_drive.EmulatedDrive`, and every
raw frame a drive produces (SDO answers, TPDOs, heartbeats on the node's clock) goes out
through the injector's send path too.

Real time (:meth:`SimulatorNode.run_realtime`, one :meth:`SimulatorNode.serve_once` at a time): the
same handling on frames from a blocking ``recv``; every frame is handled at its arrival time
(its kernel receive stamp mapped onto the clock), and a backlog
is drained before drive timeouts are supervised at wall time, so a node that was stalled does not
time out drives whose commands and heartbeats came on time; simulated time follows the wall
time between Syncs, each interval clamped to
[0, 5 · the control period]; driver timeouts run on wall time; driver status also goes out every
``sim.driver.status_period_s`` of wall time. The physics runs off the Sync's critical path:
once both drives have a command after a Sync, the plant is stepped right away to the expected
time of the next Sync with the torques they now apply (the same zero-order hold as in lockstep,
where the torque in force at a Sync is held over the interval before it). A Sync then only steps
what is still owed when it came more than a quarter period late (a missed tick, a lost
command); a smaller difference is carried into the next step, so simulated time does not drift
from wall time. A command or drive timeout between the early step and the Sync takes effect one
period later than in lockstep; lockstep itself is unchanged and bit-for-bit repeatable.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import can
import numpy as np

from hal.clock import Clock
from hal.errors import BusError, EncodeError
from hal.frame_port import FramePort
from hal.packed import Frame, FrameEncoder, PackedCodec
from hal.timestamps import KernelTimestamps
from sim_bus.devices.emulated_drive import EmulatedDrive
from sim_bus.devices.encoder_node import ENCODER_FIELDS, EncoderBoot, EncoderNode, boot_counters
from sim_bus.devices.localization import POSE_FRAME, TWIST_FRAME, LocalizationNode
from sim_bus.devices.motor_driver import (
    DEFAULT_ESTOP_TIMEOUT_S,
    DEFAULT_HEARTBEAT_TIMEOUT_S,
    EmulatedDriver,
)
from sim_bus.faults import FaultInjector
from sim_bus.plant.ideal import PlantTruth
from sim_bus.settings import SimSettings, SimSettingsError
from sim_bus.sync_answers import DriveAnswer, SampledFrame, build_sync_answers
from sim_bus.truth_log import TruthLog
from ssmp_config.schema import DriversSection

SIMULATED_NODES = (  # the DBC nodes this node stands in for (it need not hear their frames)
    "EncoderNode1",
    "EncoderNode2",
    "EncoderNode3",
    "EncoderNode4",
    "DriverL",
    "DriverR",
    "Localization",
)
REALTIME_MAX_PERIODS = 5  # a real-time step is at most this many control periods
REALTIME_CATCH_UP = 0.25  # real time: a Sync steps what is owed only beyond this many periods
LINK_DOWN_RETRY_S = 0.01  # s between receive attempts while the bus raises (link down)
REALTIME_POLL_S = 0.05  # longest blocking recv in real time (how soon ``stop`` is noticed)
UNSAVED_TRUTH_ROWS = 16_384  # lockstep without sim.truth_log: recent rows kept (~5 MB)
REALTIME_UNSAVED_TRUTH_ROWS = 65_536  # real time without sim.truth_log: rows kept (~19 MB)
MISSED_CYCLES_FOR_TIMEOUT = 3  # heartbeat / EStop lost after this many of their DBC cycles
ENCODER_STREAM = 10  # RNG stream of encoder i: ENCODER_STREAM + i
LOCALIZATION_STREAM = 2
SYNC_FRAME = "Sync"
SYNC_COUNTER_MODULUS = 256  # the truth log's Sync counter wraps like the DBC's SyncCounter
ESTOP_FRAME = "EStop"
HEARTBEAT_FRAME = "ControllerHeartbeat"


@dataclass(frozen=True)
class DriveLimits:
    """What every emulated drive is built with: ``torque_limit_nm`` (N·m) clips its torque;
    ``command_timeout_s``, ``heartbeat_timeout_s``, ``estop_timeout_s`` (s) are its timeouts
    (the native drive's command and heartbeat supervision; the E-stop for both)."""

    torque_limit_nm: float
    command_timeout_s: float
    heartbeat_timeout_s: float
    estop_timeout_s: float


DriveBuilder = Callable[[str, DriveLimits, DriversSection], EmulatedDrive]
"""``builder(side "L"/"R", limits, drivers section) -> the emulated drive of that side``."""


def _native_drive(side: str, limits: DriveLimits, section: DriversSection) -> EmulatedDrive:
    return EmulatedDriver(side, **dataclasses.asdict(limits))  # the same keyword names


def _cia402_drive(side: str, limits: DriveLimits, section: DriversSection) -> EmulatedDrive:
    # imported here: a native run needs no canopen
    from sim_bus.devices.cia402_device import Cia402DriveDevice

    return Cia402DriveDevice(
        side,
        node_id=section.left_node_id if side == "L" else section.right_node_id,
        rated_torque_nm=section.rated_torque_nm,
        torque_limit_nm=limits.torque_limit_nm,
        estop_timeout_s=limits.estop_timeout_s,
    )


EMULATED_DRIVES: dict[str, DriveBuilder] = {"native": _native_drive, "cia402": _cia402_drive}
"""The simulator's side of ``drivers.protocol``: the emulated drive of each protocol it runs,
all behind :class:`sim_bus.devices.emulated_drive.EmulatedDrive`."""


class UnsupportedProtocol(ValueError):
    """``drivers.protocol`` names a protocol the simulator has no emulated drive for."""


class Plant(Protocol):
    """The plant API the node needs (``IdealPlant`` and ``PhysicalPlant`` both provide it)."""

    def step(self, tau1: float, tau4: float, dt: float) -> None:
        """Advance ``dt`` s holding the wheel-1 and wheel-4 torques (N·m)."""

    def truth(self) -> PlantTruth:
        """Ground truth at the current state."""
        ...


class DriverPair(NamedTuple):
    """The two emulated drives: ``left`` (wheel 1) and ``right`` (wheel 4)."""

    left: EmulatedDrive
    right: EmulatedDrive


def _timeout_from_dbc(codec: PackedCodec, frame: str, fallback_s: float) -> float:
    cycle_ms = codec.frame(frame).cycle_time_ms
    return MISSED_CYCLES_FOR_TIMEOUT * cycle_ms / 1e3 if cycle_ms else fallback_s


class SimulatorNode:
    """Encoders 1..4, drivers L/R and the localization node on ``port`` for ``plant``.

    ``codec`` encodes everything the node sends and checks everything it receives. ``clock``
    gives the time (s); ``period_s`` is the firmware's control period (s), which paces the
    real-time mode. ``torque_limit_nm`` (N·m) clips the drivers; ``wheel_radius_m`` (m) is used
    by the truth log. ``drive_section`` (the typed ``drivers`` section; default: a native one)
    picks the emulated drives of its ``protocol`` from :data:`EMULATED_DRIVES` and gives the
    CiA 402 node ids and rated torque (:class:`UnsupportedProtocol` if the simulator has no
    emulated drive for the protocol). ``stamp_clock`` is the scale of the frames' receive stamps
    (python-can's wall-clock seconds). ``encoder_boot`` fixes the raw counters of the four nodes
    at boot (default: drawn from ``settings.seed``). The plant is used as it is: reset it before
    the first Sync.
    """

    def __init__(
        self,
        plant: Plant,
        port: FramePort,
        codec: PackedCodec,
        settings: SimSettings,
        *,
        clock: Clock,
        period_s: float,
        torque_limit_nm: float,
        wheel_radius_m: float,
        encoder_boot: Sequence[EncoderBoot] | None = None,
        stamp_clock: Callable[[], float] = time.time,
        drive_section: DriversSection | None = None,
    ) -> None:
        if not isinstance(settings, SimSettings):
            raise ValueError(f"settings: expected SimSettings, got {type(settings).__name__}")
        if not isinstance(codec, PackedCodec):
            raise ValueError(f"codec: expected hal.packed.PackedCodec, got {type(codec).__name__}")
        section = drive_section if drive_section is not None else DriversSection()
        drive = EMULATED_DRIVES.get(section.protocol)
        if drive is None:
            raise UnsupportedProtocol(
                f"drivers.protocol: {section.protocol!r} has no emulated drive in the simulator "
                f"(it emulates: {', '.join(EMULATED_DRIVES)})"
            )
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s: must be > 0 s, got {period_s!r}")
        self.settings = settings
        self._clock = clock
        self._period_s = period_s
        self._plant = plant
        self._port = port
        self._port_send = port.send  # bound once: a ChannelPort's is its endpoint's own
        self._codec = codec
        self._sync_id = codec.frame(SYNC_FRAME).frame_id
        self._estop_id = codec.frame(ESTOP_FRAME).frame_id
        self._heartbeat_id = codec.frame(HEARTBEAT_FRAME).frame_id
        self._estop_active_at = codec.signal_positions(ESTOP_FRAME)["Active"]
        self._sample_on_sync = settings.encoder.mode == "on_sync"
        seed = settings.seed
        boots = boot_counters(encoder_boot, np.random.default_rng([seed, ENCODER_STREAM]))
        self.encoders: tuple[EncoderNode, ...] = tuple(
            EncoderNode(
                wheel, settings.encoder, np.random.default_rng([seed, ENCODER_STREAM + wheel]), boot
            )
            for wheel, boot in zip((1, 2, 3, 4), boots, strict=True)
        )
        self._encoder_outputs = tuple(
            SampledFrame.of(codec, e.frame_name, ENCODER_FIELDS, e.sample, e.name)
            for e in self.encoders
        )
        heartbeat_s = _timeout_from_dbc(codec, HEARTBEAT_FRAME, DEFAULT_HEARTBEAT_TIMEOUT_S)
        estop_s = _timeout_from_dbc(codec, ESTOP_FRAME, DEFAULT_ESTOP_TIMEOUT_S)
        command_s = settings.driver.command_timeout_s
        limits = DriveLimits(torque_limit_nm, command_s, heartbeat_s, estop_s)
        self.drivers = DriverPair(drive("L", limits, section), drive("R", limits, section))
        self._drive_outputs = tuple(DriveAnswer.of(codec, d) for d in self.drivers)
        self._driver_by_name = {d.name: d for d in self.drivers}
        by_frame_id: dict[int, list[EmulatedDrive]] = {}
        for d in self.drivers:
            for frame_id in d.frame_ids(codec):
                by_frame_id.setdefault(frame_id, []).append(d)  # NMT goes to every CiA 402 drive
        self._drivers_by_frame_id = {k: tuple(v) for k, v in by_frame_id.items()}
        ranges = {
            (frame, signal.name): signal
            for frame in (POSE_FRAME, TWIST_FRAME)
            for signal in codec.frame(frame).signals
        }
        self.localization = LocalizationNode(
            settings.localization, np.random.default_rng([seed, LOCALIZATION_STREAM]), ranges
        )
        self.injector = FaultInjector(codec.catalog, settings.faults, seed=seed)
        self.truth_log = TruthLog(wheel_radius_m)
        if settings.truth_log is None:  # nobody will read it: keep memory bounded
            self.truth_log.limit(UNSAVED_TRUTH_ROWS)
        self.syncs_seen = 0
        self.frames_received = 0
        self._sent_by_id: defaultdict[int, int] = defaultdict(int)
        self.send_errors = 0
        self.receive_errors = 0  # recv raised (link down, bus-off): the node keeps serving
        self.encode_errors = 0
        self.last_error = ""
        self._origin: float | None = None  # clock time (s) of the first Sync (set by it)
        self._time_s = 0.0
        self._applied = (0.0, 0.0)
        self._truth: PlantTruth | None = None
        self._realtime = False
        self._wall_start = 0.0
        self._last_sync_wall = 0.0
        self._next_status = 0.0  # real time: when the next periodic DriverStatus is due (s)
        self._target_s = 0.0  # real time: where simulated time should be at the latest Sync
        self._arrival_wall: float | None = None  # real time: arrival of the frame in hand (s)
        self._last_arrival_wall = -math.inf
        self._stamps = KernelTimestamps(clock.now, wall=stamp_clock)
        self._commanded: set[str] = set()  # drives with a command since the latest Sync
        self._truth_ahead: PlantTruth | None = None  # truth after the early step, if current
        self._answer_sync = build_sync_answers(  # module doc, step 2
            codec=codec,
            encoders=self._encoder_outputs if self._sample_on_sync else (),
            localization=self.localization,
            drives=self._drive_outputs,
            injector=self.injector,
            port_send=self._port_send,
            sent=self._sent_by_id,
            send_one=self._send,
            flush=self._flush,
            encode_failed=self._encode_failed,
            send_failed=self._send_failed,
        )
        for driver in self.drivers:  # what the drives sent at power-on (CiA 402 boot-up)
            self._flush(driver)

    # ------------------------------------------------------------------ views
    @property
    def time(self) -> float:
        """Simulated time (s) since the first Sync."""
        return self._time_s

    @property
    def time_us(self) -> int:
        """Simulated time (µs) since the first Sync."""
        return round(self._time_s * 1e6)

    @property
    def truth(self) -> PlantTruth | None:
        """Plant truth at the latest Sync (None before the first)."""
        return self._truth

    @property
    def sent(self) -> Counter[str]:
        """Frames sent, by DBC name (hex id for a frame the DBC does not define)."""
        sent: Counter[str] = Counter()
        for frame_id, count in self._sent_by_id.items():
            sent[self.injector.frame_name((frame_id, b""))] += count
        return sent

    @property
    def applied_torques(self) -> tuple[float, float]:
        """Torques (N·m, wheel 1, wheel 4) the drivers apply now."""
        return (self.drivers.left.applied_torque_nm, self.drivers.right.applied_torque_nm)

    # ------------------------------------------------------------------ run modes
    def poll(self) -> int:
        """Lockstep: handle every frame waiting on the port, in order; returns how many."""
        handled = 0
        while (frame := self._port.recv(0.0)) is not None:
            self.handle(frame)
            handled += 1
        return handled

    def run_realtime(
        self,
        stop: threading.Event,
        ready: Callable[[], None],
        *,
        poll_s: float = REALTIME_POLL_S,
    ) -> None:
        """Real time: serve the bus until ``stop`` is set; ``ready()`` is called once, when the
        node is listening. Each pass is one :meth:`serve_once`."""
        if not (math.isfinite(poll_s) and poll_s > 0):
            raise ValueError(f"poll_s: must be > 0 s, got {poll_s!r}")
        self.start_realtime()
        try:
            ready()
            while not stop.is_set():
                self.serve_once(poll_s)
        finally:
            self._realtime = False

    def start_realtime(self) -> None:
        """Enter real-time mode: device time counts from the clock's now."""
        if self.settings.truth_log is None:  # nobody will read it: keep memory bounded
            self.truth_log.limit(REALTIME_UNSAVED_TRUTH_ROWS)
        self._realtime = True
        self._wall_start = self._clock.now()
        self._last_sync_wall = self._wall_start
        self._next_status = self.settings.driver.status_period_s

    def serve_once(self, poll_s: float) -> None:
        """One real-time pass: block in ``recv`` until a frame, the next DriverStatus, the
        earliest drive timeout (:meth:`MotorDriver.next_deadline_us`) or ``poll_s`` s, whichever
        comes first (no idle polling: a wake-up per poll is expensive in a UML guest); handle the
        backlog, supervise the drives, send the periodic status when due."""
        wake = self._next_status
        for driver in self.drivers:
            deadline_us = driver.next_deadline_us()
            if deadline_us is not None:
                wake = min(wake, deadline_us / 1e6)
        wait = min(poll_s, max(0.0, wake - self._wall_s()))
        frame = self._receive(wait)
        if frame is not None:
            # the whole backlog first, each frame at its arrival time; then supervise at wall
            # time, so a stalled node does not time out drives whose commands and heartbeats
            # came on time but were still queued
            self._stamps.refresh()
            while frame is not None:
                self._arrival_wall = self._arrival(self._port.timestamp)
                try:
                    self.handle(frame)
                finally:
                    self._arrival_wall = None
                frame = self._receive(None)  # past the node's own echoes too
        now_us = self._device_now_us()
        for driver in self.drivers:
            driver.update(now_us)
            self._flush(driver)
        wall = self._wall_s()
        if wall >= self._next_status:
            self._send_statuses()
            self._next_status = max(self._next_status + self.settings.driver.status_period_s, wall)

    def _receive(self, wait: float | None) -> Frame | None:
        """The next frame within ``wait`` s (None: only one already queued). A bus error
        (``ip link set DEV down``, bus-off) is counted in :attr:`receive_errors`, not raised:
        the node waits ``wait`` s (at least :data:`LINK_DOWN_RETRY_S`) and serves on, so it
        is there when the link comes back (issue 12 item 11)."""
        try:
            return self._port.recv(wait if wait is not None else 0.0)
        except (can.CanError, OSError) as exc:
            self.receive_errors += 1
            self.last_error = f"receive failed: {exc}"
            if wait is not None:
                self._clock.sleep_until(self._clock.now() + max(wait, LINK_DOWN_RETRY_S))
            return None

    def stream_truth_log(self) -> None:
        """Stream the truth log's rows to ``sim.truth_log`` (if one is configured) from now on,
        keeping a bounded tail in memory. For lockstep runs: in real time a chunk written inside
        the Sync handling would stall the node for milliseconds, so there the log is written at
        :meth:`close`. :class:`SimSettingsError` naming the key if the file cannot be written."""
        path = self.settings.truth_log
        if path is None or self.truth_log.streaming_path is not None:
            return
        try:
            self.truth_log.stream_to(path)
        except OSError as exc:
            raise SimSettingsError(
                f"sim.truth_log: {path!r}: cannot write ({exc.strerror or exc})"
            ) from None

    def close(self) -> None:
        """Write the truth log to ``sim.truth_log`` if one is configured, or finish streaming
        it there (the bus is the caller's to shut down)."""
        if self.truth_log.streaming_path is not None:
            self.truth_log.close()
        elif self.settings.truth_log is not None:
            self.truth_log.write_csv(self.settings.truth_log)

    # ------------------------------------------------------------------ clocks
    def _wall_s(self) -> float:
        return self._clock.now() - self._wall_start

    def _arrival(self, stamp: float) -> float:
        """Monotonic time (s) a frame arrived, from its kernel ``stamp``; now if the stamp is
        missing, in the future, older than 1 s, or before the previous frame's."""
        now = self._clock.now()
        at = min(self._stamps.stamp(stamp, now), now)
        at = max(at, self._last_arrival_wall)
        self._last_arrival_wall = at
        return at

    def _device_now_us(self) -> int:
        """The drivers' clock: simulated µs in lockstep; in real time wall µs since start, the
        arrival time of the frame being handled while there is one."""
        if self._realtime:
            wall = self._arrival_wall if self._arrival_wall is not None else self._clock.now()
            return round((wall - self._wall_start) * 1e6)
        return round(self._time_s * 1e6)

    # ------------------------------------------------------------------ receive
    def handle(self, frame: Frame) -> None:
        """Handle one frame from the port (module doc: a Sync first moves the world to now;
        an extended, remote or error frame's id carries its flag, so it is never a Sync)."""
        self.frames_received += 1
        if frame[0] == self._sync_id:
            self._on_clock_sync()
        now_us = self._device_now_us() if self._realtime else round(self._time_s * 1e6)
        if frame[0] in self.injector.touched_rx:
            for delivered in self.injector.incoming(frame):
                self._deliver(delivered, now_us)
        else:  # no fault can act on it now: what incoming() would hand on
            self._deliver(frame, now_us)

    def _deliver(self, frame: Frame, now_us: int) -> None:
        """Hand one frame (after the injector) to the devices that consume it at ``now_us``."""
        frame_id = frame[0]
        injector = self.injector
        deaf = injector.deaf
        drives = self._drivers_by_frame_id.get(frame_id)
        if drives is not None:
            for driver in drives:
                if driver.name in deaf and not injector.hears(driver.name, frame):
                    continue
                commanded = driver.on_frame(frame, self._codec, now_us)
                if driver.sends_raw_frames:
                    self._flush(driver)
                if commanded and self._realtime:
                    self._commanded.add(driver.name)
                    if len(self._commanded) == len(self.drivers):
                        self._step_ahead()
            return
        values = self._codec.decode(frame_id, frame[1])
        if values is None:
            return
        if frame_id == self._sync_id:  # module doc, step 2
            self._answer_sync(frame, now_us, self._truth)
        elif frame_id == self._estop_id:
            for drive in self.drivers:
                if drive.name not in deaf or injector.hears(drive.name, frame):
                    drive.on_estop(bool(values[self._estop_active_at]), now_us)
                    self._flush(drive)
        elif frame_id == self._heartbeat_id:
            for drive in self.drivers:
                if drive.name not in deaf or injector.hears(drive.name, frame):
                    drive.on_heartbeat(now_us)

    def advance_to(self, at: float) -> None:
        """Lockstep: step the plant to clock time ``at`` (s) holding the torques the drives
        apply now (zero-order hold); no step before the first Sync or backwards."""
        if self._origin is None:
            return
        left, right = self.drivers
        applied = self._applied = (left.applied_torque_nm, right.applied_torque_nm)
        dt = (at - self._origin) - self._time_s
        if dt > 0.0:
            self._plant.step(applied[0], applied[1], dt)
            self._time_s += dt

    def _on_clock_sync(self) -> None:
        """Advance the simulated world to this Sync (see the module doc, step 1)."""
        sync_counter = self.syncs_seen % SYNC_COUNTER_MODULUS
        wall = self._arrival_wall if self._arrival_wall is not None else self._clock.now()
        if self.syncs_seen == 0:
            self._origin = wall
            at_boot = self._plant.truth()
            for encoder, angle in zip(self.encoders, at_boot.wheel_angle, strict=True):
                encoder.boot(0.0, angle)
            self._applied = (0.0, 0.0)
            self._target_s = self._time_s
        elif self._realtime:
            period = self._period_s
            elapsed = wall - self._last_sync_wall
            self._target_s += min(max(elapsed, 0.0), REALTIME_MAX_PERIODS * period)
            owed = self._target_s - self._time_s
            if owed > REALTIME_CATCH_UP * period:
                self._advance(owed)
        else:
            self.advance_to(wall)
        self._last_sync_wall = wall
        self._commanded.clear()
        self.syncs_seen += 1
        truth = self._truth_ahead if self._truth_ahead is not None else self._plant.truth()
        self._truth_ahead = None
        self._truth = truth
        now_s = self._time_s
        e1, e2, e3, e4 = self.encoders
        a1, a2, a3, a4 = truth.wheel_angle
        cyclic: tuple[Sequence[Sequence[int]], ...] = ()  # the cyclic samples due, per node
        if self._sample_on_sync:  # nothing is due here: the Sync's answers carry the samples
            e1.advance(now_s, a1)
            e2.advance(now_s, a2)
            e3.advance(now_s, a3)
            e4.advance(now_s, a4)
        else:
            cyclic = (
                e1.advance(now_s, a1),
                e2.advance(now_s, a2),
                e3.advance(now_s, a3),
                e4.advance(now_s, a4),
            )
        injector = self.injector
        sim_us = round(now_s * 1e6)
        events = injector.on_sync(sim_us)
        now_us = self._device_now_us() if self._realtime else sim_us
        left, right = self.drivers
        for answer in self._drive_outputs:
            answer.drive.update(now_us)
            if answer.sends_raw:
                self._flush(answer.drive)
        for event in events:
            faulted = self._driver_by_name[event.node]
            faulted.inject_fault(event.fault, event.duration_s)
            self._flush(faulted)
        self.truth_log.record(
            now_s,
            sync_counter,
            truth,
            self._applied,
            (left.state_code, right.state_code),
            (left.fault_bits, right.fault_bits),
        )
        if not injector.idle:
            for released in injector.due("rx"):
                if injector.released(released, "rx", None):
                    self._deliver(released, now_us)
            for released in injector.due("tx"):
                if injector.released(released, "tx", injector.sender_of(released)):
                    self._send(released)
            for babble in injector.babble():
                self._send(babble)
        for output, readings in zip(self._encoder_outputs, cyclic, strict=False):
            for reading in readings:
                self._emit(output.encode, reading, output.sender)

    def _advance(self, step_s: float) -> None:
        """Real time: step the plant ``step_s`` s with the torques the drives apply now."""
        self._applied = self.applied_torques
        self._plant.step(self._applied[0], self._applied[1], step_s)
        self._time_s += step_s
        self._truth_ahead = None

    def _step_ahead(self) -> None:
        """Real time, both drives commanded: step to the next Sync's expected time now."""
        ahead = self._target_s + self._period_s - self._time_s
        if self.syncs_seen == 0 or ahead <= 0:
            return
        self._advance(ahead)
        self._truth_ahead = self._plant.truth()

    # ------------------------------------------------------------------ send
    def _send_statuses(self) -> None:
        for answer in self._drive_outputs:
            if answer.status is not None:
                self._emit(answer.status.encode, answer.status.sample(), answer.sender)

    def _flush(self, driver: EmulatedDrive) -> None:
        """Send the raw frames ``driver`` produced (CiA 402: SDO answers, TPDOs, heartbeats,
        EMCY) through the injector's send path."""
        for raw in driver.take_outgoing():
            for out in self.injector.outgoing(raw, driver.name):
                self._send(out)

    def _emit(self, encode: FrameEncoder, values: Sequence[int | float], sender: str) -> None:
        """Encode a device's payload ``values`` (its frame's positional encoder) and send it as
        ``sender``; an encode error is counted, not raised."""
        try:
            frame = encode(*values)
        except EncodeError as exc:
            self._encode_failed(exc)
            return
        touched = self.injector.touched_tx
        if touched and (frame[0] in touched or sender in touched):
            for out in self.injector.outgoing(frame, sender):
                self._send(out)
        else:  # no fault can act on it now: what outgoing() would return
            self._send(frame)

    def _send(self, frame: Frame) -> None:
        try:
            self._port_send(frame)
        except BusError as exc:
            self._send_failed(exc)
            return
        self._sent_by_id[frame[0]] += 1

    def _encode_failed(self, exc: EncodeError) -> None:
        self.encode_errors += 1
        self.last_error = str(exc)

    def _send_failed(self, exc: BusError) -> None:
        self.send_errors += 1
        self.last_error = str(exc)
