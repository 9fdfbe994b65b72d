"""``ssmp sim``: the firmware and the simulated platform in closed loop.

Two links:

* ``bus`` (default): the firmware loop (:class:`~firmware_py.runtime.loop.FirmwareLoop`) and the
  ``sim_bus`` simulator node talk CAN frames of ``config/ssmp.dbc`` on an in-process python-can
  bus (the ``lockstep`` interface of :mod:`hal.lockstep_bus`: the ``virtual`` interface's
  semantics without its per-frame deep copy), encoded and E2E-checked for real, in lockstep:
  each SYNC the loop sends lets the node advance the plant one control period and answer with
  encoder, localisation and driver frames.  Deterministic, as fast as the CPU.
* ``direct``: the controller is handed the plant's true pose and body velocity and its torques
  are held for one period — the control core alone, no CAN, no estimation.

Errors in the report are always the plant's TRUE pose against the desired one.
"""

from __future__ import annotations

import copy
import itertools
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware_py.config import (
    controller_settings,
    plant_surface,
    platform_parameters,
    trajectory_section,
)
from firmware_py.control.factory import Controller, build_controller
from firmware_py.control.samson import Pose
from firmware_py.control.tracking import ControllerState, Measurement
from firmware_py.runtime.clock import SimClock
from firmware_py.runtime.io import CONTROLLER_NODE, FirmwareIO
from firmware_py.runtime.loop import FirmwareLoop, LoopSettings, TickResult
from firmware_py.runtime.metrics import path_geometry, summarize
from firmware_py.runtime.recorder import RunRecorder
from firmware_py.runtime.supervisor import State, Supervisor, SupervisorLimits
from firmware_py.trajectory import Trajectory, make_trajectory
from hal.bus import open_bus
from hal.codec import Codec
from hal.drivers.factory import make_drivers
from hal.timestamps import KernelTimestamps
from sim_bus.node import SimulatorNode
from sim_bus.parameters import PlantParameters
from sim_bus.physical_parameters import PhysicalParameters
from sim_bus.plant.ideal import IdealPlant
from sim_bus.plant.physical import PhysicalPlant
from sim_bus.settings import SimSettings

Plant = IdealPlant | PhysicalPlant
Progress = Callable[[float], None]
_CHANNELS = itertools.count()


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


def build_plant(cfg: Mapping[str, Any]) -> Plant:
    """The plant ``sim.plant`` names, on the platform of the config."""
    params = PlantParameters.from_config(cfg["platform"], plant_surface(cfg))
    if cfg["sim"]["plant"] == "physical":
        physical = PhysicalParameters.from_config(cfg["sim"]["physical"])
        return PhysicalPlant(params, physical, max_step_s=cfg["sim"]["max_step_s"])
    return IdealPlant(
        params, cfg["controller"]["constraint_set"], max_step_s=cfg["sim"]["max_step_s"]
    )


def supervisor_limits(runtime: Mapping[str, Any]) -> SupervisorLimits:
    return SupervisorLimits(
        encoder_timeout_s=runtime["encoder_timeout_s"],
        localization_timeout_s=runtime["localization_timeout_s"],
        driver_timeout_s=runtime["driver_timeout_s"],
        e2e_reject_limit=runtime["e2e_reject_limit"],
        e2e_reject_window_s=runtime["e2e_reject_window_s"],
        max_consecutive_misses=runtime["max_consecutive_misses"],
        startup_timeout_s=runtime["startup_timeout_s"],
    )


def loop_settings(cfg: Mapping[str, Any]) -> LoopSettings:
    rt = cfg["runtime"]
    return LoopSettings(
        rate_hz=cfg["controller"]["rate_hz"],
        collect_timeout_s=rt["collect_timeout_s"],
        collect_poll=rt["collect_poll"],
        measurement=rt["measurement"],
        heartbeat_period_s=rt["heartbeat_period_s"],
        tick_history=rt["tick_history"],
    )


def simulator_node(cfg: Mapping[str, Any], plant: Plant, bus: can.BusABC) -> SimulatorNode:
    """The simulator's devices around ``plant``, on ``bus``, as the config's ``sim`` says."""
    return SimulatorNode(
        plant,
        bus,
        Codec.default(),
        SimSettings.from_mapping(cfg["sim"]),
        torque_limit_nm=cfg["platform"]["torque_limit"],
        wheel_radius_m=cfg["platform"]["wheel_radius"],
    )


def firmware_io(
    cfg: Mapping[str, Any],
    bus: can.BusABC,
    codec: Codec,
    timestamps: KernelTimestamps | None = None,
) -> FirmwareIO:
    """The firmware's CAN side: encoder port and the drivers ``drivers.protocol`` names.
    ``timestamps``: map kernel receive stamps onto the loop clock (real time only)."""
    drivers = make_drivers(
        cfg["drivers"],
        bus,
        codec,
        torque_limit_nm=cfg["platform"]["torque_limit"],
        command_timeout_s=cfg["drivers"]["command_timeout_s"],
    )
    return FirmwareIO(bus, codec, cfg["estimator"], drivers, timestamps)


def fault_lines(sup: Supervisor, origin: float = 0.0) -> list[str]:
    """One line per transition into FAULT or ESTOP, for reports; times in s since ``origin``
    (the run's start on the loop clock: RealClock counts from boot)."""
    return [
        f"{t.target.name} at t = {t.time - origin:.3f} s: {t.reason.name.lower()} ({t.detail})"
        for t in sup.transitions
        if t.target in (State.FAULT, State.ESTOP)
    ]


def run_simulation(
    cfg: Mapping[str, Any],
    *,
    trajectory: Trajectory | None = None,
    plant: Plant | None = None,
    progress: Progress | None = None,
    link: str | None = None,
    can_log: Path | None = None,
    node_hook: Callable[[SimulatorNode], None] | None = None,
) -> SimulationOutcome:
    """Run ``sim.duration_s`` seconds of tracking in lockstep; the record and the report."""
    link = link if link is not None else cfg["sim"]["link"]
    params = platform_parameters(cfg)
    settings = controller_settings(cfg)
    controller = build_controller(cfg, params, settings)
    trajectory = trajectory if trajectory is not None else make_trajectory(trajectory_section(cfg))
    plant = plant if plant is not None else build_plant(cfg)
    offset = cfg["sim"]["initial_offset"]
    plant.reset(*initial_pose(trajectory, (offset[0], offset[1], offset[2])))
    meta = {
        "constraint_set": settings.constraint_set.label,
        "trajectory": trajectory.name,
        "plant": cfg["sim"]["plant"],
        "control_rate_hz": settings.rate_hz,
        "slip_compensation": settings.slip_compensation,
        "link": link,
    }
    if link == "direct":
        record, misses, extra = _run_direct(cfg, controller, trajectory, plant, progress)
        loop = node = None
    else:
        record, misses, loop, node = _run_over_bus(
            cfg, controller, trajectory, plant, progress, can_log, node_hook
        )
        extra = {
            "supervisor": loop.fault_summary(),
            "rejected_frames": rejection_counts(loop.io.codec),
        }
    meta["duration_s"] = float(len(record.time) / settings.rate_hz)
    meta["deadline_misses"] = misses
    geometry = path_geometry(trajectory, meta["duration_s"]) if len(record.time) else None
    report = (
        summarize(record, meta, geometry) if len(record.time) else {**meta, "faults": record.faults}
    )
    report.update(extra)
    return SimulationOutcome(record, report, loop, node)


def rejection_counts(codec: Codec) -> dict[str, int]:
    """Frames the codec rejected, per reason (lower-case names), for reports."""
    return {str(reason.value).lower(): int(n) for reason, n in codec.rejections.items() if n}


FAULT_LINGER_S = 0.1  # keep simulating this long after a FAULT/ESTOP: the drives' reaction


def _stopper(sup: Supervisor, clock: Any, give_up: float) -> Callable[[], bool]:
    """End a simulated run shortly after a FAULT/ESTOP, or when it never got going."""

    def stop() -> bool:
        now = clock.now()
        if sup.state in (State.FAULT, State.ESTOP) and sup.transitions:
            return now - sup.transitions[-1].time >= FAULT_LINGER_S
        return now > give_up

    return stop


def _run_direct(
    cfg: Mapping[str, Any],
    controller: Controller,
    trajectory: Trajectory,
    plant: Plant,
    progress: Progress | None,
) -> tuple[Any, int, dict[str, Any]]:
    dt = controller.dt
    ticks = round(cfg["sim"]["duration_s"] * controller.settings.rate_hz)
    recorder = RunRecorder(cfg["platform"]["wheel_radius"])
    faults: list[str] = []
    state = ControllerState()
    report_every = max(1, ticks // 200)
    governor = controller.governor  # issue 11: the reference at path time s, not at t
    path = governor.initial() if governor is not None else None
    for k in range(ticks):
        t = k * dt
        truth = plant.truth()
        sample = trajectory.sample(t) if path is None else governor.desired(trajectory, path)
        nu = np.array([truth.vx, truth.vy, truth.omega, *truth.wheel_rate])
        state, out = controller.step(
            state, Measurement(Pose(truth.x, truth.y, truth.phi), nu), sample
        )
        if not (np.all(np.isfinite(out.torque)) and np.all(np.isfinite(out.factitious))):
            faults.append(f"non-finite controller output at t = {t:.3f} s: zero torque")
            break
        recorder.add(t, truth, sample, out)
        if path is not None:
            path = governor.advance(path, out.limit_usage)
        plant.step(float(out.torque[0]), float(out.torque[1]), dt)
        if progress is not None and k % report_every == 0:
            progress(k / ticks)
    if progress is not None:
        progress(1.0)
    return recorder.record(faults, controller.model.m - 2), 0, {}


def _run_over_bus(
    cfg: Mapping[str, Any],
    controller: Controller,
    trajectory: Trajectory,
    plant: Plant,
    progress: Progress | None,
    can_log: Path | None,
    node_hook: Callable[[SimulatorNode], None] | None,
) -> tuple[Any, int, FirmwareLoop, SimulatorNode]:
    duration = cfg["sim"]["duration_s"]
    channel = f"ssmp-sim-{os.getpid()}-{next(_CHANNELS)}"
    bus_cfg = {**cfg["bus"], "interface": "lockstep", "channel": channel}
    firmware_codec = Codec.default()
    recorder = RunRecorder(cfg["platform"]["wheel_radius"])
    clock = SimClock()
    with (
        open_bus(bus_cfg, codec=firmware_codec) as firmware_bus,
        can.Bus(interface="lockstep", channel=channel) as sim_can,
    ):
        tap = can.Bus(interface="lockstep", channel=channel) if can_log is not None else None
        writer = can.Logger(str(can_log)) if can_log is not None else None
        node = simulator_node(cfg, plant, sim_can)
        if node_hook is not None:
            node_hook(node)
        io = firmware_io(cfg, firmware_bus, firmware_codec)
        sup = Supervisor(supervisor_limits(cfg["runtime"]))

        def observe(result: TickResult) -> None:
            if result.state is State.RUNNING and result.output is not None:
                truth = node.truth if node.truth is not None else plant.truth()
                recorder.add(clock.now(), truth, result.desired, result.output)
                if progress is not None and len(recorder) % 250 == 0:
                    progress(min(1.0, len(recorder) / (duration * controller.settings.rate_hz)))
            if tap is not None and writer is not None:
                while (msg := tap.recv(timeout=0)) is not None:
                    logged = copy.copy(msg)  # lockstep frames are shared: never mutate one
                    logged.timestamp = clock.now()
                    writer.on_message_received(logged)

        loop = FirmwareLoop(
            loop_settings(cfg),
            io,
            clock,
            controller,
            trajectory,
            sup,
            lockstep=node.poll,
            observer=observe,
        )
        give_up = duration + cfg["runtime"]["startup_timeout_s"] + 1.0
        try:
            loop.run(duration_s=duration, stop=_stopper(sup, clock, give_up))
            node.poll()  # deliver the last tick's commands (no SYNC: the plant does not move)
        finally:
            io.close()
            if writer is not None:
                writer.stop()
            if tap is not None:
                tap.shutdown()
    if progress is not None:
        progress(1.0)
    faults = fault_lines(sup)
    return recorder.record(faults, controller.model.m - 2), loop.stats.misses, loop, node


def run_realtime_simulation(
    cfg: Mapping[str, Any],
    *,
    bus_spec: str | None = None,
    progress: Progress | None = None,
    can_log: Path | None = None,
) -> SimulationOutcome:
    """Wall-clock pacing: the plant serves the bus on its own (a thread on the in-process virtual
    bus, or an ``ssmp plant`` process on ``bus_spec``) and the firmware loop runs on RealClock.

    With a separate plant process the firmware cannot see the plant's truth; the record then uses
    the localisation frames (the truth quantised by the DBC) as the pose.
    """
    import subprocess
    import sys
    import tempfile
    import threading

    from firmware_py.config import dump
    from firmware_py.runtime.buses import bus_section, open_node_bus
    from firmware_py.runtime.clock import RealClock

    params = platform_parameters(cfg)
    settings = controller_settings(cfg)
    controller = build_controller(cfg, params, settings)
    trajectory = make_trajectory(trajectory_section(cfg))
    duration = cfg["sim"]["duration_s"]
    separate = bus_spec is not None and not bus_spec.startswith("virtual")
    section = bus_section(cfg, bus_spec)
    if not separate:
        section = {**section, "interface": "virtual", "channel": f"ssmp-rt-{os.getpid()}"}
    firmware_codec = Codec.default()
    recorder = RunRecorder(cfg["platform"]["wheel_radius"])
    clock = RealClock()
    started_at = clock.now()
    stop_plant = threading.Event()
    plant_thread: threading.Thread | None = None
    plant_proc: subprocess.Popen[str] | None = None
    plant: Plant | None = None
    node: SimulatorNode | None = None
    sim_can: can.BusABC | None = None
    config_file = None
    try:
        if separate:
            with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as config_file:
                config_file.write(dump(cfg))
            plant_proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "firmware_py",
                    "plant",
                    "--config",
                    config_file.name,
                    "--bus",
                    bus_spec or "",
                ],
                stdout=subprocess.PIPE,
                text=True,
            )
            assert plant_proc.stdout is not None
            line = plant_proc.stdout.readline()
            if not line.startswith("READY plant"):
                raise RuntimeError(f"ssmp plant did not start (said {line.strip()!r})")
        else:
            plant = build_plant(cfg)
            offset = cfg["sim"]["initial_offset"]
            plant.reset(*initial_pose(trajectory, (offset[0], offset[1], offset[2])))
            sim_can = can.Bus(interface="virtual", channel=section["channel"])
            node = simulator_node(cfg, plant, sim_can)
            ready = threading.Event()
            plant_thread = threading.Thread(
                target=node.run_realtime, args=(stop_plant, ready.set), daemon=True
            )
            plant_thread.start()
            ready.wait(5.0)
        with open_node_bus(cfg, section, (CONTROLLER_NODE,), firmware_codec) as firmware_bus:
            io = firmware_io(cfg, firmware_bus, firmware_codec, KernelTimestamps(clock.now))
            sup = Supervisor(supervisor_limits(cfg["runtime"]))
            writer = can.Logger(str(can_log)) if can_log is not None else None

            def observe(result: TickResult) -> None:
                if result.state is State.RUNNING and result.output is not None:
                    truth = plant.truth() if plant is not None else _truth_from(io, result.time)
                    recorder.add(result.time, truth, result.desired, result.output)
                    if progress is not None and len(recorder) % 50 == 0:
                        progress(min(1.0, len(recorder) / (duration * settings.rate_hz)))

            tap = open_bus(section, apply_filters=False) if writer is not None else None
            tap_notifier = can.Notifier(tap, [writer], timeout=0.05) if tap is not None else None
            loop = FirmwareLoop(
                loop_settings(cfg), io, clock, controller, trajectory, sup, observer=observe
            )
            give_up = clock.now() + duration + cfg["runtime"]["startup_timeout_s"] + 1.0
            try:
                loop.run(duration_s=duration, stop=_stopper(sup, clock, give_up))
            finally:
                for _ in range(3):
                    io.command(None, clock.now(), enable=False)
                io.close()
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
    if progress is not None:
        progress(1.0)
    faults = fault_lines(sup, origin=started_at)
    record = recorder.record(faults, controller.model.m - 2)
    meta = {
        "constraint_set": settings.constraint_set.label,
        "trajectory": trajectory.name,
        "plant": cfg["sim"]["plant"],
        "control_rate_hz": settings.rate_hz,
        "slip_compensation": settings.slip_compensation,
        "link": f"realtime {section['interface']}:{section['channel']}",
        "pose_source": "localization frames" if plant is None else "plant truth",
        "duration_s": float(len(record.time) / settings.rate_hz),
        "deadline_misses": loop.stats.misses,
        "max_lateness_s": loop.stats.max_lateness,
    }
    geometry = path_geometry(trajectory, meta["duration_s"]) if len(record.time) else None
    report = summarize(record, meta, geometry) if len(record.time) else {**meta, "faults": faults}
    report["supervisor"] = loop.fault_summary()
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
