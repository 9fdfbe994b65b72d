"""The composition root: one function builds the firmware from a config, a bus and a clock.

:func:`build_firmware` wires codec, motor drivers (``drivers.protocol``), the encoder and
estimator bank, :class:`FirmwareIO`, supervisor, controller, trajectory and
:class:`FirmwareLoop`. The daemon (``ssmp run``), the lockstep and the real-time simulation and the
benchmarks all call it, so they run the same firmware; a harness may hand in its own ``io`` (the
simulation's direct link) and everything above the IO stays the same. :func:`stop_safely` is the
one shutdown sequence: zero torque with the drives disabled, repeated one period apart.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import can

from firmware_py.config import (
    Settings,
    controller_settings,
    platform_parameters,
    settings_of,
    trajectory_section,
)
from firmware_py.control.factory import build_controller
from firmware_py.mission.runtime import MissionRuntimeSettings
from firmware_py.runtime import safety_settings
from firmware_py.runtime.io import FirmwareIO
from firmware_py.runtime.loop import FirmwareLoop, LoopIO, LoopSettings, TickObserver
from firmware_py.runtime.tick_safety import tick_safety
from firmware_py.safety.supervisor import Supervisor, SupervisorLimits
from firmware_py.trajectory import Trajectory, make_trajectory
from hal.clock import Clock
from hal.codec import Codec
from hal.drivers.factory import make_drivers
from hal.frame_port import FramePort, bus_port
from hal.packed import PackedCodec
from hal.timestamps import KernelTimestamps
from ssmp_config.schema import RuntimeSection

ZERO_TORQUE_REPEATS = 3
"""Frames of zero torque with the drives disabled sent after the loop ends (one period apart), so
one lost frame cannot leave a drive enabled."""


def supervisor_limits(
    cfg: Settings | Mapping[str, Any], codec: Codec | None = None
) -> SupervisorLimits:
    """Every supervisor timeout (s) and limit of ``cfg`` (``runtime`` and ``safety``): the
    E-stop timeout, when ``safety.estop_timeout_s`` is null, from ``codec``'s EStop frame
    (default the DBC's)."""
    estop = (codec if codec is not None else Codec.default()).frame("EStop")
    return safety_settings.supervisor_limits(settings_of(cfg), estop)


def loop_settings(cfg: Settings | Mapping[str, Any]) -> LoopSettings:
    """Rate (Hz), collect window (s), measurement cycle and heartbeat period (s) of the loop."""
    settings = settings_of(cfg)
    rt = settings.runtime
    return LoopSettings(
        rate_hz=settings.controller.rate_hz,
        collect_timeout_s=rt.collect_timeout_s,
        collect_poll=rt.collect_poll,
        measurement=rt.measurement,
        heartbeat_period_s=rt.heartbeat_period_s,
        tick_history=rt.tick_history,
    )


def mission_runtime_settings(runtime: RuntimeSection) -> MissionRuntimeSettings:
    """The mission hook's settings (pause ramp s, start offset m, odometry period s) from the
    ``runtime`` section."""
    return MissionRuntimeSettings(
        pause_ramp_s=runtime.mission.pause_ramp_s,
        max_start_offset_m=runtime.mission.max_start_offset_m,
        odometry_period_s=runtime.odometry.period_s,
    )


def firmware_io(
    cfg: Settings | Mapping[str, Any],
    port: FramePort,
    codec: PackedCodec,
    timestamps: KernelTimestamps | None = None,
    clock: Clock | None = None,
) -> FirmwareIO:
    """The firmware's CAN side on ``port`` (compact frames, ``codec`` its E2E endpoint): the
    drivers ``drivers.protocol`` names, the encoder bank and the safety objects of ``cfg``
    (receive budget measured on ``clock``, torque ramps, fault reset, second-sender counter).
    ``timestamps``: map kernel receive stamps onto the loop clock (real time only)."""
    settings = settings_of(cfg)
    drivers = make_drivers(
        settings.drivers,
        port,
        codec,
        torque_limit_nm=settings.platform.torque_limit,
        command_timeout_s=settings.drivers.command_timeout_s,
    )
    safety = tick_safety(settings, codec.frames, drivers.sent_ids)
    return FirmwareIO(
        port, codec, settings.estimator, drivers, timestamps, safety=safety, clock=clock
    )


def build_firmware(
    cfg: Settings | Mapping[str, Any],
    clock: Clock,
    *,
    bus: can.BusABC | None = None,
    port: FramePort | None = None,
    codec: Codec | None = None,
    io: LoopIO | None = None,
    timestamps: KernelTimestamps | None = None,
    trajectory: Trajectory | None = None,
    observer: TickObserver | None = None,
) -> FirmwareLoop:
    """The whole firmware on ``clock``: over CAN on ``bus`` (a python-can bus, the real edge)
    or ``port`` (a :class:`hal.frame_port.FramePort`, e.g. over an in-process
    :class:`hal.lockstep_bus.FrameChannel`), or on a given ``io``. ``codec``: the one the bus
    filters were built from (default the DBC's); the IO's packed codec (``loop.io.codec``, its
    rejection statistics) is built from its catalogue. ``trajectory`` replaces the
    config's; ``observer`` sees every tick's result. ``cfg``: the typed settings (a validated
    document is typed here, once)."""
    settings = settings_of(cfg)
    if io is None:
        if port is None:
            if bus is None:
                raise ValueError("build_firmware: needs a bus, a port or an io")
            port = bus_port(bus)
        codec = codec if codec is not None else Codec.default()
        packed = PackedCodec(codec.catalog, max_lost_frames=codec.max_lost_frames)
        io = firmware_io(settings, port, packed, timestamps, clock)
    controller = build_controller(
        settings.controller, platform_parameters(settings), controller_settings(settings)
    )
    return FirmwareLoop(
        loop_settings(settings),
        io,
        clock,
        controller,
        trajectory if trajectory is not None else make_trajectory(trajectory_section(settings)),
        Supervisor(supervisor_limits(settings, codec)),
        observer=observer,
    )


def stop_safely(loop: FirmwareLoop) -> None:
    """After the loop: zero torque with the drives disabled, :data:`ZERO_TORQUE_REPEATS` times
    one loop period apart on the loop's clock, then release the drivers."""
    clock, period = loop.clock, loop.settings.period
    try:
        for _ in range(ZERO_TORQUE_REPEATS):
            now = clock.now()
            loop.io.command(None, now, enable=False)
            clock.sleep_until(now + period)
    finally:
        loop.io.close()
