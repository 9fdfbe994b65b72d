"""``ssmp sim``: the firmware and the simulated platform in closed loop.

The firmware is the vehicle's (:func:`firmware_py.runtime.firmware.build_firmware`); the harness
owns the time. Two links:

* ``bus`` (default): the firmware loop and the ``sim_bus`` simulator node talk CAN frames of
  ``config/ssmp.dbc`` on an in-process lockstep channel (:class:`hal.lockstep_bus.FrameChannel`:
  compact ``(frame_id, bytes)`` frames, no python-can ``Message``; CiA 402 drives, whose canopen
  stack runs on python-can, on the ``lockstep`` python-can interface instead), encoded and
  E2E-checked for real, in lockstep on one :class:`~hal.clock.SimClock`: the node handles each
  frame as it is sent, so a SYNC advances the plant to the clock's time and its answers
  (encoder, localisation, driver frames) are waiting when the loop reads.  Deterministic, as
  fast as the CPU.
* ``direct``: the same loop and supervisor on :class:`~ssmp_tools.direct_link.DirectIO` — the
  controller is handed the plant's true pose and body velocity and its torques are held for one
  period: the control core and the loop, no CAN, no estimation.

Errors in the report are always the plant's TRUE pose against the desired one.
"""

from __future__ import annotations

import copy
import importlib.metadata
import itertools
import math
import os
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import can

from firmware_py.config import (
    ConfigError,
    Settings,
    controller_settings,
    dump,
    plant_surface,
    settings_of,
    trajectory_section,
)
from firmware_py.mission.runtime import MissionRuntime
from firmware_py.runtime.buses import bus_section, open_node_bus
from firmware_py.runtime.firmware import build_firmware, mission_runtime_settings, stop_safely
from firmware_py.runtime.io import CONTROLLER_NODE, FirmwareIO
from firmware_py.runtime.loop import FirmwareLoop, TickResult
from firmware_py.runtime.telemetry import FULL_COLUMN_NAMES, TelemetryWriter, config_digest
from firmware_py.runtime.telemetry_rows import telemetry_row
from firmware_py.safety.supervisor import FaultReason, State, Supervisor
from firmware_py.trajectory import CommandReference, Trajectory, make_trajectory
from hal.bus import open_bus
from hal.clock import Clock, RealClock, SimClock
from hal.codec import Codec
from hal.frame_port import ChannelPort, FramePort, MessagePort, bus_port, frame_of
from hal.lockstep_bus import FrameChannel
from hal.packed import Frame, PackedCodec, to_message
from hal.timestamps import KernelTimestamps
from sim_bus.command_source import CommandRow, CommandSchedule
from sim_bus.node import SimulatorNode, UnsupportedProtocol
from sim_bus.parameters import PlantParameters
from sim_bus.physical_parameters import PhysicalParameters
from sim_bus.plant.ideal import IdealPlant
from sim_bus.plant.physical import PhysicalPlant
from sim_bus.settings import SimSettingsError
from ssmp_config.schema import to_document
from ssmp_tools.direct_link import DirectIO
from ssmp_tools.metrics import path_geometry, summarize
from ssmp_tools.recorder import RunRecorder
from ssmp_tools.settings import sim_settings

Plant = IdealPlant | PhysicalPlant
Progress = Callable[[float], None]
_CHANNELS = itertools.count()
#: The channel name frames carry in a ``--can-log`` file: the same every run (the in-process
#: buses have a per-run name).
LOG_CHANNEL = "can0"


class PlantStartError(RuntimeError):
    """The separate ``ssmp plant`` process did not start; the message is its own error line."""


class _StableChannel(can.Listener):
    """A log writer that sees every frame on :data:`LOG_CHANNEL`, whatever bus it came from."""

    def __init__(self, writer: can.Listener) -> None:
        self.writer = writer

    def on_message_received(self, msg: can.Message) -> None:
        logged = copy.copy(msg)
        logged.channel = LOG_CHANNEL
        self.writer.on_message_received(logged)

    def stop(self) -> None:
        self.writer.stop()


@dataclass
class SimulationOutcome:
    record: Any  # RunRecord
    report: dict[str, Any]
    loop: FirmwareLoop | None = None
    node: SimulatorNode | None = None


def initial_pose(
    trajectory: Trajectory, offset: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Start pose: the desired pose at t = 0 moved by (forward m, lateral m, heading rad)."""
    d = trajectory.sample(0.0)
    fwd, lat, dphi = offset
    c, s = math.cos(d.phi), math.sin(d.phi)
    return d.x + c * fwd - s * lat, d.y + s * fwd + c * lat, d.phi + dphi


def build_plant(cfg: Settings | Mapping[str, Any]) -> Plant:
    """The plant ``sim.plant`` names, on the platform of the config."""
    conf = settings_of(cfg)
    params = PlantParameters.from_settings(conf.platform, plant_surface(conf))
    if conf.sim.plant == "physical":
        physical = PhysicalParameters.from_section(conf.sim.physical)
        return PhysicalPlant(params, physical, max_step_s=conf.sim.max_step_s)
    return IdealPlant(params, conf.controller.constraint_set, max_step_s=conf.sim.max_step_s)


def simulator_node(
    cfg: Settings | Mapping[str, Any],
    plant: Plant,
    link: can.BusABC | FramePort,
    clock: Clock,
) -> SimulatorNode:
    """The simulator's devices around ``plant``, on ``link`` (a frame port, or a python-can bus
    behind the :class:`~hal.frame_port.MessagePort` edge), as the config's ``sim`` says, on
    the harness's ``clock``, with the emulated drives of ``drivers.protocol``."""
    conf = settings_of(cfg)
    port = bus_port(link) if isinstance(link, can.BusABC) else link
    try:
        return SimulatorNode(
            plant,
            port,
            PackedCodec.default(),
            sim_settings(conf),
            clock=clock,
            period_s=1.0 / conf.controller.rate_hz,
            drive_section=conf.drivers,
            torque_limit_nm=conf.platform.torque_limit,
            wheel_radius_m=conf.platform.wheel_radius,
        )
    except UnsupportedProtocol as exc:  # a firmware plugin the simulator has no drive for
        raise ConfigError(str(exc)) from None


def fault_lines(sup: Supervisor, origin: float = 0.0) -> list[str]:
    """One line per transition into FAULT or ESTOP, for reports; times in s since ``origin``
    (the run's start on the loop clock: RealClock counts from boot)."""
    return [
        f"{t.target.name} at t = {t.time - origin:.3f} s: {t.reason.name.lower()} ({t.detail})"
        for t in sup.transitions
        if t.target in (State.FAULT, State.ESTOP)
    ]


def fault_summary(sup: Supervisor) -> dict[str, Any]:
    """The supervisor's state, reason and transitions, for the report's ``supervisor``."""
    return {
        "state": sup.state.name,
        "reason": FaultReason(sup.reason).name,
        "detail": sup.detail,
        "transitions": [
            {
                "t": t.time,
                "from": t.source.name,
                "to": t.target.name,
                "reason": t.reason.name,
                "detail": t.detail,
            }
            for t in sup.transitions
        ],
    }


def run_simulation(
    cfg: Mapping[str, Any],
    *,
    trajectory: Trajectory | None = None,
    plant: Plant | None = None,
    progress: Progress | None = None,
    link: str | None = None,
    can_log: Path | None = None,
    node_hook: Callable[[SimulatorNode], None] | None = None,
    commands: Sequence[CommandRow] | None = None,
    telemetry: Path | None = None,
    interrupt: threading.Event | None = None,
    on_tick: Callable[[TickResult], None] | None = None,
) -> SimulationOutcome:
    """Run ``sim.duration_s`` seconds of tracking in lockstep; the record and the report.

    ``commands`` (``ssmp sim --commands``): the simulator side sends them as MotionCommand
    frames at ``COMMAND_RATE_HZ`` from the start of RUNNING (row times are s from then) and
    falls silent after the last row; the firmware must run ``trajectory.kind: command`` on the
    bus link. ``telemetry``: the daemon's telemetry (``.mcap`` or CSV) of every tick.
    ``interrupt`` set (a signal handler's doing) ends the run at the next tick, with zero torque;
    the record and report then cover the part that ran.  ``on_tick``: called with every tick's
    result (the controller's full output, e.g. its ground estimate), after the recorder.
    """
    conf = settings_of(cfg)
    link = link if link is not None else conf.sim.link
    settings = controller_settings(conf)
    duration = conf.sim.duration_s
    plant = plant if plant is not None else build_plant(conf)
    clock = SimClock()
    recorder = RunRecorder(conf.platform.wheel_radius)
    node: SimulatorNode | None = None
    channel = f"ssmp-sim-{os.getpid()}-{next(_CHANNELS)}"
    codec = Codec.default()
    tap: FramePort | None = None
    writer = None
    links: list[Any] = []  # buses and channel endpoints to shut down
    schedule = CommandSchedule(commands, COMMAND_RATE_HZ) if commands is not None else None
    if schedule is not None and link == "direct":
        raise ConfigError("--commands: needs sim.link bus (the commands travel as CAN frames)")
    firmware: list[FirmwareLoop] = []  # the loop, once built, for the command sender
    recorder_telemetry = _telemetry_writer(cfg, telemetry) if telemetry is not None else None
    try:
        if link == "direct":
            io: Any = DirectIO(plant)
            loop = build_firmware(conf, clock, io=io, trajectory=trajectory)
        else:
            firmware_port, node_port, tap, answer_with = _lockstep_link(
                conf, channel, links, tap=can_log is not None
            )
            if can_log is not None:
                writer = can.Logger(str(can_log))
            node = simulator_node(conf, plant, node_port, clock)
            try:
                node.stream_truth_log()  # lockstep: rows to sim.truth_log as they come
            except SimSettingsError as exc:
                node = None  # it has not run: no truth log to write at the end
                raise ConfigError(str(exc)) from None
            if node_hook is not None:
                node_hook(node)
            handler = node.handle
            if schedule is not None:
                handler = _command_sender(node, node_port, schedule, firmware, clock)
            answer_with(handler)
            loop = build_firmware(
                conf, clock, port=firmware_port, codec=codec, trajectory=trajectory
            )
        firmware.append(loop)
        frame_codec = getattr(loop.io, "codec", None)  # FirmwareIO's; the direct link has none
        runtime = None
        if schedule is not None or isinstance(loop.trajectory, CommandReference):
            if not isinstance(loop.trajectory, CommandReference):
                raise ConfigError("--commands: needs trajectory.kind command")
            runtime = MissionRuntime(loop, mission_runtime_settings(conf.runtime))
        # one thread, one clock: nothing can arrive while the loop would wait for its answers
        loop.settings = replace(loop.settings, collect_timeout_s=0.0, collect_poll=False)
        plant.reset(*initial_pose(loop.trajectory, conf.sim.initial_offset))

        rejected_before = 0
        add, now, running = recorder.add, clock.now, State.RUNNING

        def observe(result: TickResult) -> None:
            nonlocal rejected_before
            if recorder_telemetry is not None:
                rejected = sum(frame_codec.rejections.values()) if frame_codec else 0
                row = telemetry_row(result, loop, rejected - rejected_before, runtime)
                recorder_telemetry.record(row)
                rejected_before = rejected
            output = result.output
            if output is not None and result.state is running:
                truth = node.truth if node is not None else None  # a PlantTruth is never falsy
                if truth is None:
                    truth = plant.truth()
                add(now(), truth, result.desired, output)
                if progress is not None and len(recorder) % 250 == 0:
                    progress(min(1.0, len(recorder) / (duration * settings.rate_hz)))
            if on_tick is not None:
                on_tick(result)
            if tap is not None and writer is not None:
                while (frame := tap.recv(0.0)) is not None:
                    logged = to_message(frame, clock.now())  # the log is a real-bus edge
                    logged.channel = LOG_CHANNEL
                    writer.on_message_received(logged)

        loop.observer = observe
        give_up = duration + conf.runtime.startup_timeout_s + 1.0
        try:
            loop.run(
                duration_s=duration,
                stop=_stopper(loop.supervisor, clock, give_up, interrupt),
            )
        finally:
            stop_safely(loop)
    finally:
        if node is not None:
            node.close()  # finishes the truth log's CSV (sim.truth_log)
        for closable in (writer,):
            if closable is not None:
                closable.stop()
        for link_end in links:
            link_end.shutdown()
        telemetry_stats = recorder_telemetry.close() if recorder_telemetry is not None else None
    if progress is not None:
        progress(1.0)
    record = recorder.record(fault_lines(loop.supervisor), loop.controller.model.m - 2)
    meta = _run_meta(cfg, loop, link, record)
    geometry = (
        path_geometry(loop.trajectory, meta["duration_s"], record.desired)
        if len(record.time) > 1
        else None
    )
    report = (
        summarize(record, meta, geometry) if len(record.time) else {**meta, "faults": record.faults}
    )
    report["supervisor"] = fault_summary(loop.supervisor)
    if link != "direct":
        report["rejected_frames"] = rejection_counts(loop.io.codec)
    if runtime is not None:
        report["final_speed_m_s"] = final_speed(record)
        report["commands"] = {
            "sent": schedule.sent if schedule is not None else 0,
            "accepted": runtime.counters.accepted,
            "clipped": runtime.counters.clipped,
            "ignored": runtime.counters.ignored,
            "rejected": runtime.counters.rejected,
            "timeouts": runtime.commands.timeouts if runtime.commands is not None else 0,
        }
    if telemetry_stats is not None:
        report["telemetry"] = {
            "path": str(telemetry),
            "rows": telemetry_stats.rows_written,
            "dropped": telemetry_stats.dropped,
        }
    return SimulationOutcome(record, report, loop, node)


COMMAND_RATE_HZ = 50.0  # MotionCommand frames per second from ``--commands`` (DBC cycle 20 ms)
FINAL_SPEED_WINDOW_S = 1.0


def final_speed(record: Any) -> float:
    """Mean speed (m/s) of the plant's true reference point over the record's last second."""
    import numpy as np

    time = np.asarray(record.time, dtype=float)
    if len(time) < 3:
        return math.nan
    pose = np.asarray(record.pose, dtype=float)
    last = time >= time[-1] - FINAL_SPEED_WINDOW_S
    if int(last.sum()) < 3:
        return math.nan
    velocity = np.gradient(pose[last, :2], time[last], axis=0)
    return float(np.mean(np.hypot(velocity[:, 0], velocity[:, 1])))


LinkParts = tuple[FramePort, FramePort, FramePort | None, Callable[[Callable[[Frame], None]], None]]
"""The firmware's port, the node's port, the log tap's (or None), and how to make the node
answer each frame inside its sender's ``send``."""


def _lockstep_link(conf: Settings, channel: str, links: list[Any], *, tap: bool) -> LinkParts:
    """The in-process lockstep link of ``conf``'s drives (with ``tap``: a log tap that hears
    everything): native drives on a :class:`FrameChannel` (compact frames end to end), CiA 402
    (canopen runs on python-can) on the ``lockstep`` python-can interface. Every bus and
    endpoint opened is appended to ``links`` (to be shut down)."""
    if conf.drivers.protocol == "native":
        return frame_channel_link(channel, links, tap=tap)
    return python_can_link(conf, channel, links, tap=tap)


def frame_channel_link(channel: str, links: list[Any], *, tap: bool) -> LinkParts:
    """Firmware and node as endpoints of one :class:`FrameChannel` (the firmware hears the
    DBC's ids, the node and the tap everything)."""
    frames = FrameChannel(channel)
    firmware_end = frames.connect(PackedCodec.default().receive_ids())
    node_end = frames.connect()
    tap_end = frames.connect() if tap else None
    links.extend(end for end in (tap_end, node_end, firmware_end) if end is not None)
    tap_port = ChannelPort(tap_end) if tap_end is not None else None
    return ChannelPort(firmware_end), ChannelPort(node_end), tap_port, node_end.answer_with


def python_can_link(conf: Settings, channel: str, links: list[Any], *, tap: bool) -> LinkParts:
    """Firmware and node on the python-can ``lockstep`` interface behind :class:`MessagePort`
    edges (every frame a ``can.Message``): CiA 402's link, and the reference the frame channel
    is checked against. No DBC filters: CiA 402 needs the CANopen ids too (SDO, PDO, NMT)."""
    bus_settings = replace(conf.bus, interface="lockstep", channel=channel)
    firmware_bus = open_bus(bus_settings, apply_filters=False)
    sim_can = can.Bus(interface="lockstep", channel=channel)
    tap_bus = can.Bus(interface="lockstep", channel=channel) if tap else None
    links.extend(bus for bus in (tap_bus, sim_can, firmware_bus) if bus is not None)

    def answer_with(handler: Callable[[Frame], None]) -> None:
        sim_can.answer_with(lambda msg: handler(frame_of(msg)))

    tap_port = MessagePort(tap_bus) if tap_bus is not None else None
    return MessagePort(firmware_bus), MessagePort(sim_can), tap_port, answer_with


def _command_sender(
    node: SimulatorNode,
    port: FramePort,
    schedule: CommandSchedule,
    firmware: list[FirmwareLoop],
    clock: Clock,
) -> Callable[[Frame], None]:
    """The node's frame handler plus a teleop client on the simulator's side of the bus: on
    each Sync, the MotionCommand frames due by then (row times from the start of RUNNING)."""
    sender = PackedCodec.default()  # the Planner node's own E2E counters
    sync_id = sender.frame("Sync").frame_id

    def handle(frame: Frame) -> None:
        node.handle(frame)
        if frame[0] != sync_id or not firmware:
            return
        started = firmware[0].run_started_at
        if started is None:
            return
        for signals in schedule.due(max(0.0, clock.now() - started)):
            port.send(sender.encode_signals("MotionCommand", signals))

    return handle


def _telemetry_writer(cfg: Mapping[str, Any], path: Path) -> TelemetryWriter:
    """The daemon's telemetry writer for a simulated run: every tick kept (the queue holds the
    whole run, since lockstep runs faster than the writer thread)."""
    conf = settings_of(cfg)
    rate = conf.controller.rate_hz
    ticks = (conf.sim.duration_s + conf.runtime.startup_timeout_s + 2.0) * rate
    return TelemetryWriter(
        path,
        FULL_COLUMN_NAMES,
        queue_size=int(ticks) + 1024,
        metadata={"config_sha256": config_digest(cfg), "bus": "simulation"},
        keep_previous=0,
    )


def provenance(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """What a report needs to be re-run: the package version, the seed, the start offset, the
    trajectory's parameters, the plant's surface and the time base of every time in it."""
    try:
        version = importlib.metadata.version("ssmp")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    conf = settings_of(cfg)
    trajectory = to_document(conf.trajectory)
    return {
        "ssmp_version": version,
        "seed": conf.sim.seed,
        "initial_offset": list(conf.sim.initial_offset),
        "trajectory": {k: v for k, v in trajectory.items() if v not in (None, {})},
        "plant_surface": to_document(plant_surface(conf)),
        "time_base": "s from the start of the run (the first tick)",
    }


def _run_meta(cfg: Mapping[str, Any], loop: FirmwareLoop, link: str, record: Any) -> dict[str, Any]:
    """The report's description of a run: what ran, how long, how many missed deadlines."""
    settings = controller_settings(cfg)
    return {
        "provenance": provenance(cfg),
        "constraint_set": settings.constraint_set.label,
        "trajectory": loop.trajectory.name,
        "plant": settings_of(cfg).sim.plant,
        "control_rate_hz": settings.rate_hz,
        "slip_compensation": settings.slip_compensation,
        "link": link,
        "duration_s": float(len(record.time) / settings.rate_hz),
        "deadline_misses": loop.stats.misses,
    }


def rejection_counts(codec: PackedCodec | Codec) -> dict[str, int]:
    """Frames the codec rejected, per reason (lower-case names), for reports."""
    return {str(reason.value).lower(): int(n) for reason, n in codec.rejections.items() if n}


FAULT_LINGER_S = 0.1  # keep simulating this long after a FAULT/ESTOP: the drives' reaction


def _stopper(
    sup: Supervisor, clock: Any, give_up: float, interrupt: threading.Event | None = None
) -> Callable[[], bool]:
    """End a simulated run shortly after a FAULT/ESTOP, when it never got going, or when
    ``interrupt`` is set."""

    latched = (State.FAULT, State.ESTOP)

    def stop() -> bool:
        if interrupt is not None and interrupt.is_set():
            return True
        now = clock.now()
        if sup.state in latched and sup.transitions:
            return now - sup.transitions[-1].time >= FAULT_LINGER_S
        return now > give_up

    return stop


def run_realtime_simulation(
    cfg: Mapping[str, Any],
    *,
    bus_spec: str | None = None,
    progress: Progress | None = None,
    can_log: Path | None = None,
    interrupt: threading.Event | None = None,
) -> SimulationOutcome:
    """Wall-clock pacing: the plant serves the bus on its own (a thread on the in-process virtual
    bus, or an ``ssmp plant`` process on ``bus_spec``) and the firmware loop runs on RealClock.

    With a separate plant process the firmware cannot see the plant's truth; the record then uses
    the localisation frames (the truth quantised by the DBC) as the pose. Times in the record
    and the report are seconds from the first tick, as in lockstep (RealClock counts from boot).
    """
    conf = settings_of(cfg)
    settings = controller_settings(conf)
    duration = conf.sim.duration_s
    separate = bus_spec is not None and not bus_spec.startswith("virtual")
    section = bus_section(conf, bus_spec)
    if not separate:
        section = replace(section, interface="virtual", channel=f"ssmp-rt-{os.getpid()}")
    firmware_codec = Codec.default()
    recorder = RunRecorder(conf.platform.wheel_radius)
    clock = RealClock()
    started_at = clock.now()
    stop_plant = threading.Event()
    plant_thread: threading.Thread | None = None
    plant_proc: subprocess.Popen[str] | None = None
    plant: Plant | None = None
    node: SimulatorNode | None = None
    sim_can: can.BusABC | None = None
    config_file = None
    plant_errors: Any = None
    try:
        if separate:
            with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as config_file:
                config_file.write(dump(cfg))
            plant_errors = tempfile.TemporaryFile("w+", encoding="utf-8")  # noqa: SIM115 - closed below
            plant_proc = subprocess.Popen(
                [
                    *(sys.executable, "-m", "ssmp_tools", "plant"),
                    *("--config", config_file.name, "--bus", bus_spec or ""),
                ],
                stdout=subprocess.PIPE,
                stderr=plant_errors,
                text=True,
            )
            assert plant_proc.stdout is not None
            line = plant_proc.stdout.readline()
            if not line.startswith("READY plant"):
                plant_proc.wait(5.0)
                plant_errors.seek(0)
                said = [text.strip() for text in plant_errors if text.strip()]
                raise PlantStartError(
                    f"ssmp sim: the plant process on {bus_spec} did not start: "
                    f"{said[-1] if said else f'exit status {plant_proc.returncode}'}"
                )
        with open_node_bus(conf, section, (CONTROLLER_NODE,), firmware_codec) as firmware_bus:
            if not separate:  # the drives must be there for the drivers' start-up (CiA 402 SDO)
                plant = build_plant(conf)
                trajectory = make_trajectory(trajectory_section(conf))
                plant.reset(*initial_pose(trajectory, conf.sim.initial_offset))
                sim_can = can.Bus(interface="virtual", channel=section.channel)
                node = simulator_node(conf, plant, sim_can, clock)
                ready = threading.Event()
                plant_thread = threading.Thread(
                    target=node.run_realtime, args=(stop_plant, ready.set), daemon=True
                )
                plant_thread.start()
                ready.wait(5.0)
            loop = build_firmware(
                conf,
                clock,
                bus=firmware_bus,
                codec=firmware_codec,
                timestamps=KernelTimestamps(clock.now),
            )
            io = loop.io
            assert isinstance(io, FirmwareIO)
            writer = _StableChannel(can.Logger(str(can_log))) if can_log is not None else None
            origin: list[float] = []  # the first tick's time on RealClock, set by it

            def observe(result: TickResult) -> None:
                if not origin:
                    origin.append(result.time)
                if result.state is State.RUNNING and result.output is not None:
                    truth = plant.truth() if plant is not None else _truth_from(io, result.time)
                    recorder.add(result.time - origin[0], truth, result.desired, result.output)
                    if progress is not None and len(recorder) % 50 == 0:
                        progress(min(1.0, len(recorder) / (duration * settings.rate_hz)))

            loop.observer = observe
            tap = open_bus(section, apply_filters=False) if writer is not None else None
            tap_notifier = can.Notifier(tap, [writer], timeout=0.05) if tap is not None else None
            give_up = clock.now() + duration + conf.runtime.startup_timeout_s + 1.0
            try:
                loop.run(
                    duration_s=duration,
                    stop=_stopper(loop.supervisor, clock, give_up, interrupt),
                )
            finally:
                stop_safely(loop)
                if tap_notifier is not None:
                    tap_notifier.stop()
                if tap is not None:
                    tap.shutdown()
                if writer is not None:
                    writer.stop()
    finally:
        stop_plant.set()
        if plant_thread is not None:
            plant_thread.join(2.0)
        if node is not None:
            node.close()  # finishes the truth log's CSV (sim.truth_log)
        if sim_can is not None:
            sim_can.shutdown()
        if plant_proc is not None:
            plant_proc.terminate()
            try:
                plant_proc.wait(5.0)
            except subprocess.TimeoutExpired:
                plant_proc.kill()
        if config_file is not None:
            os.unlink(config_file.name)
        if plant_errors is not None:
            plant_errors.close()
    if progress is not None:
        progress(1.0)
    faults = fault_lines(loop.supervisor, origin=origin[0] if origin else started_at)
    record = recorder.record(faults, loop.controller.model.m - 2)
    meta = _run_meta(cfg, loop, f"realtime {section.interface}:{section.channel}", record)
    meta["pose_source"] = "localization frames" if plant is None else "plant truth"
    meta["max_lateness_s"] = loop.stats.max_lateness
    geometry = (
        path_geometry(loop.trajectory, meta["duration_s"], record.desired)
        if len(record.time) > 1
        else None
    )
    report = summarize(record, meta, geometry) if len(record.time) else {**meta, "faults": faults}
    report["supervisor"] = fault_summary(loop.supervisor)
    return SimulationOutcome(record, report, loop, node)


@dataclass
class _MeasuredTruth:
    x: float
    y: float
    phi: float
    vy: float


def _truth_from(io: FirmwareIO, now: float) -> _MeasuredTruth:
    pose = io.measurement(now).pose
    return _MeasuredTruth(pose.x, pose.y, pose.phi, io.localization.vy)
