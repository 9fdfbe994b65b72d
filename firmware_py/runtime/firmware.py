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

from firmware_py.config import controller_settings, platform_parameters, trajectory_section
from firmware_py.control.factory import build_controller
from firmware_py.runtime.io import FirmwareIO
from firmware_py.runtime.loop import FirmwareLoop, LoopIO, LoopSettings, TickObserver
from firmware_py.runtime.mission_runtime import MissionRuntimeSettings
from firmware_py.runtime.supervisor import Supervisor, SupervisorLimits
from firmware_py.trajectory import Trajectory, make_trajectory
from hal.clock import Clock
from hal.codec import Codec
from hal.drivers.factory import make_drivers
from hal.timestamps import KernelTimestamps

ZERO_TORQUE_REPEATS = 3
"""Frames of zero torque with the drives disabled sent after the loop ends (one period apart), so
one lost frame cannot leave a drive enabled."""


def supervisor_limits(runtime: Mapping[str, Any]) -> SupervisorLimits:
    """The supervisor's timeouts (s) and limits from the ``runtime`` section."""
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
    """Rate (Hz), collect window (s), measurement cycle and heartbeat period (s) of the loop."""
    rt = cfg["runtime"]
    return LoopSettings(
        rate_hz=cfg["controller"]["rate_hz"],
        collect_timeout_s=rt["collect_timeout_s"],
        collect_poll=rt["collect_poll"],
        measurement=rt["measurement"],
        heartbeat_period_s=rt["heartbeat_period_s"],
        tick_history=rt["tick_history"],
    )


def mission_runtime_settings(runtime: Mapping[str, Any]) -> MissionRuntimeSettings:
    """The mission hook's settings (pause ramp s, start offset m, odometry period s) from the
    ``runtime`` section."""
    return MissionRuntimeSettings(
        pause_ramp_s=runtime["mission"]["pause_ramp_s"],
        max_start_offset_m=runtime["mission"]["max_start_offset_m"],
        odometry_period_s=runtime["odometry"]["period_s"],
    )


def firmware_io(
    cfg: Mapping[str, Any],
    bus: can.BusABC,
    codec: Codec,
    timestamps: KernelTimestamps | None = None,
) -> FirmwareIO:
    """The firmware's CAN side: the drivers ``drivers.protocol`` names and the encoder bank.
    ``timestamps``: map kernel receive stamps onto the loop clock (real time only)."""
    drivers = make_drivers(
        cfg["drivers"],
        bus,
        codec,
        torque_limit_nm=cfg["platform"]["torque_limit"],
        command_timeout_s=cfg["drivers"]["command_timeout_s"],
    )
    return FirmwareIO(bus, codec, cfg["estimator"], drivers, timestamps)


def build_firmware(
    cfg: Mapping[str, Any],
    clock: Clock,
    *,
    bus: can.BusABC | None = None,
    codec: Codec | None = None,
    io: LoopIO | None = None,
    timestamps: KernelTimestamps | None = None,
    trajectory: Trajectory | None = None,
    observer: TickObserver | None = None,
) -> FirmwareLoop:
    """The whole firmware on ``clock``: over CAN on ``bus`` (``codec``: the one the bus filters
    were built from; default the DBC's), or on a given ``io``. ``trajectory`` replaces the
    config's; ``observer`` sees every tick's result."""
    if io is None:
        if bus is None:
            raise ValueError("build_firmware: needs a bus or an io")
        io = firmware_io(cfg, bus, codec if codec is not None else Codec.default(), timestamps)
    controller = build_controller(cfg, platform_parameters(cfg), controller_settings(cfg))
    return FirmwareLoop(
        loop_settings(cfg),
        io,
        clock,
        controller,
        trajectory if trajectory is not None else make_trajectory(trajectory_section(cfg)),
        Supervisor(supervisor_limits(cfg["runtime"])),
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
